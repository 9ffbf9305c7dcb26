"""The paper's CNN-BiLSTM written in JAX on CPU, timed the way fivebar's criterion
benches time it (see side_by_side.py).

    python3 benches/peers/jax_paper_model.py                        # all benches, 1 and 2 threads
    python3 benches/peers/jax_paper_model.py --threads 1 --bench train_step --iters 30

The model is PaperNet (fixtures/pytorch/model.py, the paper's sizes, 69,466
parameters) written with jax.numpy: Conv1d as ``lax.conv_general_dilated``,
BatchNorm1d (batch statistics and the running-statistics update in training, the
running statistics in eval), the bidirectional LSTM as two ``lax.scan`` loops over
time (the input projection of all steps as one matmul first, gate order i, f, g, o,
two biases), then fc1, ReLU, fc2. Its parameters are PyTorch's initial
``state_dict`` (same seed as pytorch_paper_model.py), and before timing the script
checks JAX's eval output and training-mode loss against PyTorch's (largest
differences printed; it stops if the output differs by more than 1e-4).

Benches:
- ``train_step``: one ``jax.jit`` of the whole step at B=6, T=256: forward in
  training mode, mean squared error, ``jax.grad``, each parameter tensor's gradient
  clipped to L2 norm 1 (as ``clip_grad_norm_(p, 1.0)`` per tensor), Adam (lr 3e-4,
  betas 0.9/0.999, eps 1e-8, PyTorch's update form), with the parameters, Adam
  moments and running statistics donated so XLA updates them in place.
- ``infer_b1`` / ``infer_b6``: one jitted eval-mode forward at B=1 / B=6.

Threads: XLA's CPU backend reads its thread count when JAX starts, so each thread
count runs in a fresh process (this script re-runs itself with ``--one``). That
process is pinned to the first n CPUs (``os.sched_setaffinity``) and started with
``XLA_FLAGS=--xla_cpu_multi_thread_eigen=<n > 1> intra_op_parallelism_threads=<n>``,
set before ``import jax``.

Prints one JSON line per (bench, threads): median, min and max wall time in ms over
``--iters`` timed runs (each ends with ``block_until_ready``) after ``--warmup``
untimed ones (the first compiles).
"""

import argparse
import json
import os
import subprocess
import sys

from common import B, CLIP, C_IN, LR, OUT, T, bench_args, pick, reference_models, stats_ms, threads_list, time_it

BETA1, BETA2, EPS_ADAM = 0.9, 0.999, 1e-8
BN_EPS, BN_MOMENTUM = 1e-5, 0.1
BENCHES = ("train_step", "infer_b1", "infer_b6")
TOLERANCE = 1e-4


def torch_reference():
    """PyTorch's initial weights, batches and reference results (numpy)."""
    import torch
    import torch.nn.functional as F
    PaperNet = reference_models().PaperNet
    torch.manual_seed(0)
    model = PaperNet(c_in=C_IN, out=OUT)
    x6 = torch.randn(B, T, C_IN)
    y6 = 0.5 * torch.randn(B, T, OUT)
    state = {k: v.detach().numpy().copy() for k, v in model.state_dict().items()}
    model.eval()
    with torch.no_grad():
        eval_out = model(x6).numpy()
    model.train()
    with torch.no_grad():
        train_loss = float(F.mse_loss(model(x6), y6))
    return state, x6.numpy(), y6.numpy(), eval_out, train_loss


def run_one(threads, benches, warmup, iters, unroll):
    os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[:threads]))
    os.environ["XLA_FLAGS"] = (f"--xla_cpu_multi_thread_eigen={'true' if threads > 1 else 'false'} "
                               f"intra_op_parallelism_threads={threads}")
    os.environ["JAX_PLATFORMS"] = "cpu"
    state, x6, y6, eval_out, train_loss = torch_reference()
    import jax
    import jax.numpy as jnp
    from jax import lax

    names = [k for k in state if not k.endswith("num_batches_tracked")]
    buffers = [k for k in names if "running_" in k]
    pnames = [k for k in names if k not in buffers]
    params = {k: jnp.asarray(state[k]) for k in pnames}
    stats = {k: jnp.asarray(state[k]) for k in buffers}

    def conv(p, name, x):                       # x (B, C, T)
        y = lax.conv_general_dilated(x, p[f"{name}.weight"], (1,), [(2, 2)],
                                     dimension_numbers=("NCH", "OIH", "NCH"))
        return y + p[f"{name}.bias"][None, :, None]

    def bn(p, s, name, x, train):               # x (B, C, T)
        if train:
            mean = x.mean(axis=(0, 2))
            var = ((x - mean[None, :, None]) ** 2).mean(axis=(0, 2))
            n = x.shape[0] * x.shape[2]
            new = {f"{name}.running_mean": (1 - BN_MOMENTUM) * s[f"{name}.running_mean"] + BN_MOMENTUM * mean,
                   f"{name}.running_var": (1 - BN_MOMENTUM) * s[f"{name}.running_var"]
                   + BN_MOMENTUM * var * n / (n - 1)}
        else:
            mean, var, new = s[f"{name}.running_mean"], s[f"{name}.running_var"], {}
        xh = (x - mean[None, :, None]) * lax.rsqrt(var + BN_EPS)[None, :, None]
        return p[f"{name}.weight"][None, :, None] * xh + p[f"{name}.bias"][None, :, None], new

    def lstm_dir(p, sfx, x, reverse):           # x (B, T, C) -> (B, T, H)
        w_ih, w_hh = p[f"lstm.weight_ih_l0{sfx}"], p[f"lstm.weight_hh_l0{sfx}"]
        pre = x @ w_ih.T + p[f"lstm.bias_ih_l0{sfx}"] + p[f"lstm.bias_hh_l0{sfx}"]
        hdim = w_hh.shape[1]

        def cell(carry, pre_t):
            h, c = carry
            g = pre_t + h @ w_hh.T
            i, f, gg, o = jnp.split(g, 4, axis=-1)
            c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(gg)
            h = jax.nn.sigmoid(o) * jnp.tanh(c)
            return (h, c), h

        zero = jnp.zeros((x.shape[0], hdim), x.dtype)
        _, hs = lax.scan(cell, (zero, zero), jnp.swapaxes(pre, 0, 1), reverse=reverse, unroll=unroll)
        return jnp.swapaxes(hs, 0, 1)

    def forward(p, s, x, train):
        z = jnp.swapaxes(x, 1, 2)
        z, s1 = bn(p, s, "bn1", conv(p, "conv1", z), train)
        z, s2 = bn(p, s, "bn2", conv(p, "conv2", jax.nn.relu(z)), train)
        z = jnp.swapaxes(jax.nn.relu(z), 1, 2)
        z = jnp.concatenate([lstm_dir(p, "", z, False), lstm_dir(p, "_reverse", z, True)], axis=-1)
        z = jax.nn.relu(z @ p["fc1.weight"].T + p["fc1.bias"])
        return z @ p["fc2.weight"].T + p["fc2.bias"], {**s1, **s2}

    def loss_fn(p, s, x, y):
        out, new_s = forward(p, s, x, True)
        return jnp.mean((out - y) ** 2), new_s

    def train_step(p, m, v, s, t, x, y):
        (loss, new_s), g = jax.value_and_grad(loss_fn, has_aux=True)(p, s, x, y)
        t = t + 1
        bc1, bc2 = 1 - BETA1 ** t, 1 - BETA2 ** t
        np_, nm, nv = {}, {}, {}
        for k in p:
            gk = g[k]
            norm = jnp.sqrt(jnp.sum(gk * gk))
            gk = gk * jnp.minimum(1.0, CLIP / (norm + 1e-6))
            nm[k] = BETA1 * m[k] + (1 - BETA1) * gk
            nv[k] = BETA2 * v[k] + (1 - BETA2) * gk * gk
            np_[k] = p[k] - LR * (nm[k] / bc1) / (jnp.sqrt(nv[k] / bc2) + EPS_ADAM)
        return np_, nm, nv, new_s, t, loss

    x6j, y6j = jnp.asarray(x6), jnp.asarray(y6)
    infer = jax.jit(lambda p, s, x: forward(p, s, x, False)[0])
    got = infer(params, stats, x6j)
    diff = float(jnp.max(jnp.abs(got - eval_out)))
    loss_diff = abs(float(loss_fn(params, stats, x6j, y6j)[0]) - train_loss)
    if not diff <= TOLERANCE:
        raise SystemExit(f"JAX's eval output differs from PyTorch by {diff} (> {TOLERANCE})")
    step = jax.jit(train_step, donate_argnums=(0, 1, 2, 3))

    for bench in benches:
        if bench == "train_step":
            # Fresh copies: donated buffers are consumed by the step.
            fresh = lambda d: {k: jnp.array(a, copy=True) for k, a in d.items()}  # noqa: E731
            zeros = lambda: {k: jnp.zeros_like(a) for k, a in params.items()}  # noqa: E731
            st = [fresh(params), zeros(), zeros(), fresh(stats), jnp.float32(0.0)]

            def fn():
                out = step(*st, x6j, y6j)
                st[:] = out[:5]
                out[5].block_until_ready()
        else:
            xb = x6j[:1] if bench == "infer_b1" else x6j

            def fn():
                infer(params, stats, xb).block_until_ready()
        ts = time_it(fn, warmup, iters)
        print(json.dumps({
            "peer": "jax", "jax": jax.__version__, "bench": bench, "threads": threads,
            "batch": 1 if bench == "infer_b1" else B, "steps": T,
            "params": int(sum(a.size for a in params.values())),
            "max_abs_diff_vs_torch": diff, "train_loss_diff_vs_torch": loss_diff,
            "xla_flags": os.environ["XLA_FLAGS"], "cpus": sorted(os.sched_getaffinity(0)), "scan_unroll": unroll,
            "iters": iters, **stats_ms(ts),
        }), flush=True)


def main():
    ap = bench_args(__doc__, "comma-separated thread counts (one process each)", BENCHES, 10, 50)
    ap.add_argument("--unroll", type=int, default=1, help="lax.scan unroll factor of the LSTM loops")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    benches = pick(ap, args.bench, BENCHES)
    threads = threads_list(args.threads)
    if args.one:
        run_one(threads[0], benches, args.warmup, args.iters, args.unroll)
        return
    for n in threads:
        cmd = [sys.executable, os.path.abspath(__file__), "--one", "--threads", str(n), "--bench", args.bench,
               "--warmup", str(args.warmup), "--iters", str(args.iters), "--unroll", str(args.unroll)]
        subprocess.run(cmd, check=True)


if __name__ == "__main__":
    main()
