"""The paper's CNN-BiLSTM in PyTorch on CPU, timed the way fivebar's criterion benches
time it, so the two can be compared on the same machine (see side_by_side.py).

    python3 benches/peers/pytorch_paper_model.py                     # all benches, 1 and 2 threads
    python3 benches/peers/pytorch_paper_model.py --threads 1 --bench train_step --iters 30

Same model (fixtures/pytorch/model.py, PaperNet with the paper's sizes: 69,466
parameters), same shapes (B=6, T=256, 12 input channels, 2 outputs) and same
optimiser as fivebar's training step: forward, nn.MSELoss (mean), backward,
clip_grad_norm_(p, 1.0) on every parameter tensor separately (MATLAB's "l2norm"
clipping, the paper's default), Adam(lr=3e-4, betas default, eps 1e-8).

Benches:
- ``train_step``: one full training step at B=6, T=256 (model.train()).
- ``infer_b1`` / ``infer_b6``: one forward at B=1 / B=6, T=256, model.eval(),
  under torch.no_grad().

Prints one JSON line per (bench, threads): median, min and max wall time in ms over
``--iters`` timed runs after ``--warmup`` untimed ones.
"""

import json

import torch

from common import (B, C_IN, OUT, T, adam, bench_args, pick, reference_models, stats_ms, threads_list, time_it,
                    train_step_fn)

PaperNet = reference_models().PaperNet
BENCHES = ("train_step", "infer_b1", "infer_b6")


def make(seed=0):
    torch.manual_seed(seed)
    model = PaperNet(c_in=C_IN, out=OUT)
    opt = adam(model)
    x6 = torch.randn(B, T, C_IN)
    y6 = 0.5 * torch.randn(B, T, OUT)
    x1 = x6[:1].clone()
    return model, opt, x1, x6, y6


def step_fn(bench, model, opt, x1, x6, y6):
    if bench == "train_step":
        model.train()
        return train_step_fn(model, opt, x6, y6)
    model.eval()
    x = x1 if bench == "infer_b1" else x6

    def infer():
        with torch.no_grad():
            return model(x)
    return infer


def main():
    ap = bench_args(__doc__, "comma-separated torch.set_num_threads values", BENCHES, 10, 50)
    args = ap.parse_args()
    benches = pick(ap, args.bench, BENCHES)
    n_params = sum(p.numel() for p in PaperNet(c_in=C_IN, out=OUT).parameters())
    for threads in threads_list(args.threads):
        torch.set_num_threads(threads)
        for bench in benches:
            model, opt, x1, x6, y6 = make()
            ts = time_it(step_fn(bench, model, opt, x1, x6, y6), args.warmup, args.iters)
            print(json.dumps({
                "peer": "pytorch", "torch": torch.__version__, "bench": bench, "threads": threads,
                "batch": 1 if bench == "infer_b1" else B, "steps": T, "params": n_params,
                "iters": args.iters, **stats_ms(ts),
            }), flush=True)


if __name__ == "__main__":
    main()
