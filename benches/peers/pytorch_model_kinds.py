"""PyTorch's equivalent of every model kind fivebar benches (benches/model_kinds.rs),
timed the same way, so the two can be compared on the same machine.

    python3 benches/peers/pytorch_model_kinds.py                        # every kind, 1 and 2 threads
    python3 benches/peers/pytorch_model_kinds.py --kinds mlp,cnn-bigru --threads 1 --iters 30

Each kind is ``Net(**description)`` from fixtures/pytorch/model.py with exactly
the description fivebar builds for it (``Arch::preset(name).describe(12, 2)``,
repeated in KINDS below; ``cnn-none`` is the paper's network without the
recurrent layer), at B=6, T=256, 12 inputs, 2 outputs, float32, model.train():

- ``forward``: one forward pass with autograd recording (what training runs);
- ``backward``: ``loss.backward(retain_graph=True)`` on one recorded forward,
  repeated (the backward pass alone, as fivebar's bench reuses one forward's
  cache; gradients accumulate, which costs the same as assigning them);
- ``train_step``: zero_grad, forward, nn.MSELoss (mean), backward,
  clip_grad_norm_(p, 1.0) on every parameter tensor separately, Adam(lr=3e-4,
  eps 1e-8).

Prints one JSON line per (kind, bench, threads): median, min and max wall time in
ms over ``--iters`` timed runs after ``--warmup`` untimed ones, and the parameter
count (which must equal fivebar's: the same state_dict).
"""

import argparse
import json

import torch
import torch.nn.functional as F

from common import B, C_IN, OUT, T, adam, pick, reference_models, stats_ms, threads_list, time_it, train_step_fn

Net = reference_models().Net
BENCHES = ("forward", "backward", "train_step")

PAPER_CONV = [{"filters": 36, "kernel": 5}] * 2


def rec(kind="lstm", bidirectional=True, layers=1, hidden=64):
    return {"kind": kind, "bidirectional": bidirectional, "layers": layers, "hidden": hidden}


def desc(conv=PAPER_CONV, recurrent=rec(), fc=(64,), window=1):
    return {"c_in": C_IN, "window": window, "conv": conv, "recurrent": recurrent, "fc": list(fc), "out": OUT,
            "head": "direct"}


# The Table 3 presets (src/train/config.rs, Arch::preset) and cnn-none.
KINDS = {
    "cnn-bilstm": desc(),
    "cnn-bigru": desc(recurrent=rec("gru")),
    "cnn-birnn": desc(recurrent=rec("rnn")),
    "cnn-lstm": desc(recurrent=rec(bidirectional=False)),
    "bilstm": desc(conv=[]),
    "cnn-bilstm-2layer": desc(recurrent=rec(layers=2)),
    "mlp": desc(conv=[], recurrent=None, fc=(256, 128), window=9),
    "cnn-none": desc(recurrent=None),
}


def make(kind, seed=0):
    torch.manual_seed(seed)
    model = Net(**KINDS[kind])
    model.train()
    opt = adam(model)
    x = torch.randn(B, T, C_IN)
    y = 0.5 * torch.randn(B, T, OUT)
    return model, opt, x, y


def bench_fn(bench, model, opt, x, y):
    if bench == "forward":
        return lambda: model(x)
    if bench == "backward":
        loss = F.mse_loss(model(x), y)
        return lambda: loss.backward(retain_graph=True)
    return train_step_fn(model, opt, x, y)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", default="1,2", help="comma-separated torch.set_num_threads values")
    ap.add_argument("--kinds", default=",".join(KINDS), help="comma-separated subset of " + ", ".join(KINDS))
    ap.add_argument("--bench", default=",".join(BENCHES), help="comma-separated subset of " + ", ".join(BENCHES))
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--iters", type=int, default=50)
    args = ap.parse_args()
    kinds = pick(ap, args.kinds, KINDS, "kind")
    benches = pick(ap, args.bench, BENCHES)
    for threads in threads_list(args.threads):
        torch.set_num_threads(threads)
        for kind in kinds:
            for bench in benches:
                model, opt, x, y = make(kind)
                n_params = sum(p.numel() for p in model.parameters())
                ts = time_it(bench_fn(bench, model, opt, x, y), args.warmup, args.iters)
                print(json.dumps({
                    "peer": "pytorch", "torch": torch.__version__, "kind": kind, "bench": bench,
                    "id": f"model_kinds/{kind}/{bench}_b6_t256", "threads": threads, "batch": B, "steps": T,
                    "params": n_params, "iters": args.iters, **stats_ms(ts),
                }), flush=True)


if __name__ == "__main__":
    main()
