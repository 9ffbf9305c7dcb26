"""PyTorch's recurrent layers on CPU at the paper's sizes, timed like fivebar's
`benches/recurrent.rs`, and optionally alternated with it in one session.

    python3 benches/peers/pytorch_recurrent.py                        # PyTorch alone, 1 and 2 threads
    python3 benches/peers/pytorch_recurrent.py --fivebar --rounds 3   # alternate with cargo bench --bench recurrent
    python3 benches/peers/pytorch_recurrent.py --bench cnn_bigru_step --threads 1

Shapes: B=6, T=256, C=36 inputs (the conv filters), H=64, bidirectional, float32,
``batch_first=True``, PyTorch's default initialisation. Benches (each one call of
the closure; ``*_fwd_bwd`` zero the gradients, run forward with autograd recording
and ``out.backward(dy)``, as a training step does):

- ``gru_forward``, ``gru_fwd_bwd``: ``nn.GRU(36, 64, bidirectional=True)``;
- ``rnn_forward``, ``rnn_fwd_bwd``: ``nn.RNN(36, 64, nonlinearity="tanh", bidirectional=True)``;
- ``lstm_fwd_bwd``: ``nn.LSTM(36, 64, bidirectional=True)``, for scale;
- ``cnn_bigru_step``: one whole training step (forward in training mode, MSELoss,
  backward, clip_grad_norm_(p, 1.0) per parameter tensor, Adam(lr=3e-4)) of the
  paper's model (fixtures/pytorch/model.py, PaperNet: 12 inputs, conv 2 x 36 k5,
  BatchNorm, ReLU, FC 64, 2 outputs) with its BiLSTM replaced by ``nn.GRU(36, 64,
  bidirectional=True)``: the CNN-BiGRU. fivebar's counterpart is the model's
  training step once the GRU is plugged into it (not in benches/recurrent.rs).

Prints one JSON line per (bench, threads): median and min wall time in ms over
``--iters`` timed calls after ``--warmup`` untimed ones. With ``--fivebar`` each
round runs, per thread count and bench, fivebar's criterion bench first
(``cargo bench --bench recurrent -- --exact wall/<id>``, ``RAYON_NUM_THREADS=n``;
its min and median per-iteration time from criterion's ``sample.json``) and
PyTorch's right after it, so both see the same load; the summary gives, per bench,
each side's minimum over rounds at its best thread count and the ratio
PyTorch / fivebar (above 1: fivebar faster). Min-of-N because the machine is shared.
Needs PyTorch (``pip install torch``); nothing in fivebar's build or tests does.
"""

import argparse
import json
import os
import statistics
import subprocess

import torch

from common import (B, C_IN, OUT, ROOT, T, adam, cargo_bench, criterion_dir, pick, reference_models, target_dir,
                    threads_list, time_it, train_step_fn)

PaperNet = reference_models().PaperNet
C, H = 36, 64
BENCHES = ("gru_forward", "gru_fwd_bwd", "rnn_forward", "rnn_fwd_bwd", "lstm_fwd_bwd", "cnn_bigru_step")
# PyTorch bench -> fivebar's criterion id in benches/recurrent.rs (None: no layer bench).
FIVEBAR = {
    "gru_forward": "wall/gru_forward_b6_t256_c36_h64_bi",
    "gru_fwd_bwd": "wall/gru_fwd_bwd_b6_t256_c36_h64_bi",
    "rnn_forward": "wall/rnn_forward_b6_t256_c36_h64_bi",
    "rnn_fwd_bwd": "wall/rnn_fwd_bwd_b6_t256_c36_h64_bi",
    "lstm_fwd_bwd": "wall/lstm_fwd_bwd_b6_t256_c36_h64_bi",
    "cnn_bigru_step": None,
}


def layer_fn(bench):
    """The closure one timed call runs."""
    torch.manual_seed(0)
    if bench == "cnn_bigru_step":
        model = PaperNet(c_in=C_IN, out=OUT)
        model.lstm = torch.nn.GRU(36, H, batch_first=True, bidirectional=True)
        model.train()
        opt = adam(model)
        x, y = torch.randn(B, T, C_IN), 0.5 * torch.randn(B, T, OUT)
        return train_step_fn(model, opt, x, y)
    kind, what = bench.split("_", 1)
    layer = {
        "gru": lambda: torch.nn.GRU(C, H, batch_first=True, bidirectional=True),
        "rnn": lambda: torch.nn.RNN(C, H, nonlinearity="tanh", batch_first=True, bidirectional=True),
        "lstm": lambda: torch.nn.LSTM(C, H, batch_first=True, bidirectional=True),
    }[kind]()
    x = torch.randn(B, T, C, requires_grad=True)
    dy = torch.randn(B, T, 2 * H)
    if what == "forward":
        return lambda: layer(x)

    def fwd_bwd():
        layer.zero_grad(set_to_none=False)
        x.grad = None
        out, _ = layer(x)
        out.backward(dy)
    return fwd_bwd


def time_torch(bench, threads, warmup, iters):
    torch.set_num_threads(threads)
    ts = time_it(layer_fn(bench), warmup, iters)
    return statistics.median(ts), min(ts)


def criterion_ms(tdir, bench_id):
    """(median, min) per-iteration time of `bench_id`'s last run, from sample.json, in ms."""
    found = criterion_dir(tdir, bench_id)
    if found is None:
        raise SystemExit(f"criterion wrote no samples for {bench_id!r} under {os.path.join(tdir, 'criterion')}")
    with open(os.path.join(found, "sample.json")) as f:
        s = json.load(f)
    per = [t / n / 1e6 for t, n in zip(s["times"], s["iters"])]
    return statistics.median(per), min(per)


def time_fivebar(bench_id, threads, args, tdir):
    cargo_bench("recurrent", bench_id, threads, args.warmup_s, args.measure_s)
    return criterion_ms(tdir, bench_id)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    ap.add_argument("--bench", default=",".join(BENCHES), help="comma-separated subset of " + ", ".join(BENCHES))
    ap.add_argument("--warmup", type=int, default=10, help="PyTorch untimed calls")
    ap.add_argument("--iters", type=int, default=50, help="PyTorch timed calls")
    ap.add_argument("--fivebar", action="store_true", help="alternate with fivebar's criterion bench")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--warmup-s", type=float, default=1.0, help="criterion warm-up time (s)")
    ap.add_argument("--measure-s", type=float, default=3.0, help="criterion measurement time (s)")
    args = ap.parse_args()
    benches = pick(ap, args.bench, BENCHES)
    threads = threads_list(args.threads)
    tdir = None
    if args.fivebar:
        subprocess.run(["cargo", "bench", "--no-run", "-q", "--bench", "recurrent"], cwd=ROOT, check=True)
        tdir = target_dir()
    ours, theirs = {}, {}
    for r in range(args.rounds):
        for n in threads:
            for b in benches:
                row = {"round": r + 1, "bench": b, "threads": n, "torch": torch.__version__}
                if args.fivebar and FIVEBAR[b]:
                    med, mn = time_fivebar(FIVEBAR[b], n, args, tdir)
                    ours.setdefault((b, n), []).append(mn)
                    row.update(fivebar_median_ms=round(med, 4), fivebar_min_ms=round(mn, 4))
                med, mn = time_torch(b, n, args.warmup, args.iters)
                theirs.setdefault((b, n), []).append(mn)
                row.update(pytorch_median_ms=round(med, 4), pytorch_min_ms=round(mn, 4))
                print(json.dumps(row), flush=True)
    if not args.fivebar:
        return
    print(f"\nminimum over {args.rounds} round(s), each side at its best thread count; "
          f"ratio = PyTorch / fivebar; load {os.getloadavg()[0]:.1f}")
    print(f"{'bench':<14} {'fivebar ms':>11} {'thr':>4} {'PyTorch ms':>11} {'thr':>4} {'ratio':>7}")
    for b in benches:
        if not FIVEBAR[b]:
            continue
        o, on = min((min(ours[(b, n)]), n) for n in threads)
        t, tn = min((min(theirs[(b, n)]), n) for n in threads)
        print(f"{b:<14} {o:>11.3f} {on:>4} {t:>11.3f} {tn:>4} {t / o:>7.2f}")


if __name__ == "__main__":
    main()
