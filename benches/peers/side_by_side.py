"""Runs fivebar's criterion benches and the PyTorch peer (pytorch_paper_model.py)
alternately in one session on this machine and prints each median and the ratio.

    python3 benches/peers/side_by_side.py            # 3 rounds, 1 and 2 threads
    python3 benches/peers/side_by_side.py --rounds 1 --threads 1

Each round runs, for every thread count, our bench (RAYON_NUM_THREADS=n) and then
PyTorch's (torch.set_num_threads(n)), so both see the same machine load. Our median
is criterion's (target/criterion/<id>/new/estimates.json), PyTorch's the median of
its timed iterations. The summary takes, per bench, the median over rounds of each
side at its best thread count; ratio = PyTorch / fivebar (above 1: fivebar faster).
The bench binary is built once first (`cargo bench --no-run`), with the release
profile criterion uses. Needs PyTorch (`pip install torch`); nothing else in the
project does.
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))

# PyTorch bench name -> (our cargo bench target, our criterion benchmark id).
PAIRS = {
    "train_step": ("train_step", "train_step_b6_t256_paper"),
    "infer_b1": ("train_step", "inference_b1_t256_paper"),
    "infer_b6": ("train_step", "inference_b6_t256_paper"),
}


def target_dir():
    out = subprocess.run(["cargo", "metadata", "--format-version", "1", "--no-deps"], cwd=ROOT,
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out)["target_directory"]


def criterion_median_ms(tdir, bench_id):
    """Criterion's median point estimate of `bench_id` from its last run, in ms."""
    root = os.path.join(tdir, "criterion")
    for dirpath, _, files in os.walk(root):
        if os.path.basename(dirpath) == "new" and "benchmark.json" in files:
            with open(os.path.join(dirpath, "benchmark.json")) as f:
                if json.load(f).get("full_id") != bench_id:
                    continue
            with open(os.path.join(dirpath, "estimates.json")) as f:
                return json.load(f)["median"]["point_estimate"] / 1e6
    raise SystemExit(f"criterion wrote no estimates for {bench_id!r} under {root}; check PAIRS in {__file__}")


def run_ours(target, bench_id, threads, args, tdir):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    cmd = ["cargo", "bench", "-q", "--bench", target, "--", "--exact", bench_id,
           "--warm-up-time", str(args.warmup_s), "--measurement-time", str(args.measure_s), "--noplot"]
    run = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{run.stdout}\n{run.stderr}")
    return criterion_median_ms(tdir, bench_id)


def run_torch(bench, threads, args):
    cmd = [sys.executable, os.path.join(HERE, "pytorch_paper_model.py"), "--threads", str(threads),
           "--bench", bench, "--iters", str(args.iters), "--warmup", str(args.torch_warmup)]
    out = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return rows[0]["median_ms"], rows[0]["torch"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--bench", default=",".join(PAIRS), help="comma-separated subset of " + ", ".join(PAIRS))
    ap.add_argument("--warmup-s", type=float, default=1.0, help="criterion warm-up time (s)")
    ap.add_argument("--measure-s", type=float, default=3.0, help="criterion measurement time (s)")
    ap.add_argument("--iters", type=int, default=50, help="PyTorch timed iterations")
    ap.add_argument("--torch-warmup", type=int, default=10, help="PyTorch untimed iterations")
    args = ap.parse_args()
    if shutil.which("cargo") is None:
        raise SystemExit("cargo not found")
    benches = [b for b in args.bench.split(",") if b]
    threads = [int(t) for t in args.threads.split(",") if t]
    tdir = target_dir()
    for target in sorted({PAIRS[b][0] for b in benches}):
        subprocess.run(["cargo", "bench", "--no-run", "-q", "--bench", target], cwd=ROOT, check=True)
    ours = {}
    torch = {}
    version = "?"
    for r in range(args.rounds):
        for n in threads:
            for b in benches:
                target, bench_id = PAIRS[b]
                o = run_ours(target, bench_id, n, args, tdir)
                t, version = run_torch(b, n, args)
                ours.setdefault((b, n), []).append(o)
                torch.setdefault((b, n), []).append(t)
                print(json.dumps({"round": r + 1, "bench": b, "threads": n, "fivebar_ms": round(o, 4),
                                  "pytorch_ms": round(t, 4), "ratio": round(t / o, 3)}), flush=True)
    print(f"\nmedians over {args.rounds} round(s); PyTorch {version}; ratio = PyTorch / fivebar")
    print(f"{'bench':<12} {'threads':>7} {'fivebar ms':>11} {'PyTorch ms':>11} {'ratio':>7}")
    for b in benches:
        for n in threads:
            o, t = statistics.median(ours[(b, n)]), statistics.median(torch[(b, n)])
            print(f"{b:<12} {n:>7} {o:>11.3f} {t:>11.3f} {t / o:>7.2f}")
        o = min(statistics.median(ours[(b, n)]) for n in threads)
        t = min(statistics.median(torch[(b, n)]) for n in threads)
        print(f"{b:<12} {'best':>7} {o:>11.3f} {t:>11.3f} {t / o:>7.2f}")


if __name__ == "__main__":
    main()
