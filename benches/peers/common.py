"""What the peer scripts share: the repository's paths, the PyTorch reference models,
the training step fivebar's benches time, the timing loop, the command-line checks
and the criterion results of fivebar's own benches.

Imports nothing beyond the standard library at load time: PyTorch is imported by the
functions that need it, so side_by_side.py (no peer framework) can use this module.
"""

import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
# The paper's shapes: B = 6 sequences of T = 256 steps, 12 inputs, 2 outputs.
B, T, C_IN, OUT = 6, 256, 12, 2
# fivebar's training step: Adam at the paper's 3e-4, gradients clipped to norm 1.
LR, CLIP = 3e-4, 1.0


def reference_models():
    """The module `fixtures/pytorch/model.py` (PaperNet, Net), imported from its folder."""
    sys.path.insert(0, os.path.join(ROOT, "fixtures", "pytorch"))
    import model
    return model


def adam(model):
    """fivebar's optimiser: Adam(lr 3e-4, default betas, eps 1e-8)."""
    import torch
    return torch.optim.Adam(model.parameters(), lr=LR, eps=1e-8)


def train_step_fn(model, opt, x, y):
    """One training step as fivebar's: forward, MSE (mean), backward, every parameter
    tensor's gradient clipped to L2 norm 1 on its own (MATLAB's "l2norm"), Adam."""
    import torch
    import torch.nn.functional as F
    params = list(model.parameters())

    def step():
        opt.zero_grad(set_to_none=False)
        loss = F.mse_loss(model(x), y)
        loss.backward()
        for p in params:
            torch.nn.utils.clip_grad_norm_(p, CLIP)
        opt.step()
        return loss
    return step


def time_it(fn, warmup, iters):
    """Wall times in ms of `iters` calls of `fn` after `warmup` untimed ones."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(iters):
        t0 = time.perf_counter_ns()
        fn()
        ts.append((time.perf_counter_ns() - t0) / 1e6)
    return ts


def stats_ms(ts):
    """Median, min and max of the times `ts`, ms, rounded as every peer prints them."""
    return {"median_ms": round(statistics.median(ts), 4), "min_ms": round(min(ts), 4),
            "max_ms": round(max(ts), 4)}


def bench_args(doc, threads_help, benches, warmup, iters):
    """The options every paper-model peer takes: --threads, --bench (a subset of
    `benches`), --warmup and --iters with these defaults."""
    import argparse
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", default="1,2", help=threads_help)
    ap.add_argument("--bench", default=",".join(benches), help="comma-separated subset of " + ", ".join(benches))
    ap.add_argument("--warmup", type=int, default=warmup)
    ap.add_argument("--iters", type=int, default=iters)
    return ap


def pick(ap, text, known, what="bench"):
    """The comma-separated subset `text` of `known`; an unknown name is a usage error."""
    chosen = [s for s in text.split(",") if s]
    for s in chosen:
        if s not in known:
            ap.error(f"unknown {what} {s!r}; known: {', '.join(known)}")
    return chosen


def threads_list(text):
    """The comma-separated thread counts of `--threads`."""
    return [int(s) for s in text.split(",") if s]


def target_dir():
    """cargo's target directory of the repository."""
    out = subprocess.run(["cargo", "metadata", "--format-version", "1", "--no-deps"], cwd=ROOT,
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out)["target_directory"]


def criterion_dir(tdir, bench_id):
    """The folder of `bench_id`'s last criterion run (its `new/`), or None."""
    root = os.path.join(tdir, "criterion")
    for dirpath, _, files in os.walk(root):
        if os.path.basename(dirpath) == "new" and "benchmark.json" in files:
            with open(os.path.join(dirpath, "benchmark.json")) as f:
                if json.load(f).get("full_id") == bench_id:
                    return dirpath
    return None


def cargo_bench(target, bench_id, threads, warmup_s, measure_s):
    """Runs one criterion bench of fivebar at `threads` rayon threads."""
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    cmd = ["cargo", "bench", "-q", "--bench", target, "--", "--exact", bench_id,
           "--warm-up-time", str(warmup_s), "--measurement-time", str(measure_s), "--noplot"]
    run = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{run.stdout}\n{run.stderr}")
