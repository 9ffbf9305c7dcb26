"""Runs fivebar's criterion benches and every peer (PyTorch, ONNX Runtime, JAX)
alternately in one session on this machine and prints each median and every ratio.

    python3 benches/peers/side_by_side.py                   # 3 rounds, 1 and 2 threads, all peers
    python3 benches/peers/side_by_side.py --rounds 1 --threads 1 --peers onnxruntime
    python3 benches/peers/side_by_side.py --bench kinds --peers pytorch   # the model kinds of Table 3

Each round runs, for every thread count n, first our benches (RAYON_NUM_THREADS=n,
one `cargo bench` per bench), then each peer's script once with all of its benches
at n threads (PyTorch: torch.set_num_threads(n); ONNX Runtime: intra_op_num_threads
= n; JAX: n pinned CPUs and XLA's thread pool of n), so all sides see the same
machine load within a minute or so. Our median is criterion's
(target/criterion/<id>/new/estimates.json), a peer's the median of its timed
iterations. The table gives, per bench and per thread count (1, 2, and "best":
each side at its own best thread count, i.e. the smaller of its medians over
rounds), every side's median over rounds and ratio = peer / fivebar (above 1:
fivebar faster). The bench binary is built once first (`cargo bench --no-run`),
with the release profile criterion uses. Needs the peers' packages (`pip install
torch onnxruntime onnx jax`); nothing else in the project does.
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys

from common import HERE, ROOT, cargo_bench, criterion_dir, pick, target_dir, threads_list

# Bench name -> (our cargo bench target, our criterion benchmark id).
OURS = {
    "train_step": ("train_step", "train_step_b6_t256_paper"),
    "infer_b1": ("train_step", "inference_b1_t256_paper"),
    "infer_b6": ("train_step", "inference_b6_t256_paper"),
}

# The model kinds of Table 3 (benches/model_kinds.rs against
# pytorch_model_kinds.py): "<kind>/<forward|backward|train_step>", B = 6, T = 256.
KINDS = ("cnn-bilstm", "cnn-bigru", "cnn-birnn", "cnn-lstm", "bilstm", "cnn-bilstm-2layer", "mlp")
KIND_BENCHES = ("forward", "backward", "train_step")
for _k in KINDS:
    for _b in KIND_BENCHES:
        OURS[f"{_k}/{_b}"] = ("model_kinds", f"model_kinds/{_k}/{_b}_b6_t256")
KIND_SCRIPT = "pytorch_model_kinds.py"

# Peer -> (script, the benches it has, extra arguments).
PEERS = {
    "pytorch": ("pytorch_paper_model.py",
                ("train_step", "infer_b1", "infer_b6") + tuple(f"{k}/{b}" for k in KINDS for b in KIND_BENCHES)),
    "onnxruntime": ("onnxruntime_paper_model.py", ("infer_b1", "infer_b6")),
    "jax": ("jax_paper_model.py", ("train_step", "infer_b1", "infer_b6")),
}


def criterion_median_ms(tdir, bench_id):
    """Criterion's median point estimate of `bench_id` from its last run, in ms."""
    found = criterion_dir(tdir, bench_id)
    if found is None:
        raise SystemExit(f"criterion wrote no estimates for {bench_id!r} under {os.path.join(tdir, 'criterion')}; "
                         f"check OURS in {__file__}")
    with open(os.path.join(found, "estimates.json")) as f:
        return json.load(f)["median"]["point_estimate"] / 1e6


def run_ours(target, bench_id, threads, args, tdir):
    cargo_bench(target, bench_id, threads, args.warmup_s, args.measure_s)
    return criterion_median_ms(tdir, bench_id)


def run_kinds(benches, threads, args):
    """PyTorch's model-kind benches: {"<kind>/<bench>": (median ms, version)}."""
    kinds = sorted({b.split("/")[0] for b in benches})
    which = sorted({b.split("/")[1] for b in benches})
    cmd = [sys.executable, os.path.join(HERE, KIND_SCRIPT), "--threads", str(threads), "--kinds", ",".join(kinds),
           "--bench", ",".join(which), "--iters", str(args.iters), "--warmup", str(args.peer_warmup)]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{run.stdout}\n{run.stderr}")
    rows = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    out = {f"{r['kind']}/{r['bench']}": (r["median_ms"], r.get("torch", "?")) for r in rows}
    return {b: v for b, v in out.items() if b in benches}


def run_peer(peer, benches, threads, args):
    """{bench: (median ms, version)} from one run of the peer's script."""
    kinds = [b for b in benches if "/" in b]
    if kinds:
        rest = [b for b in benches if "/" not in b]
        out = run_kinds(kinds, threads, args)
        if rest:
            out.update(run_peer(peer, rest, threads, args))
        return out
    script, _ = PEERS[peer]
    iters = args.ort_iters if peer == "onnxruntime" else args.iters
    cmd = [sys.executable, os.path.join(HERE, script), "--threads", str(threads), "--bench", ",".join(benches),
           "--iters", str(iters), "--warmup", str(args.peer_warmup)]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{run.stdout}\n{run.stderr}")
    rows = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    return {r["bench"]: (r["median_ms"], r.get(peer, r.get("torch", "?"))) for r in rows}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--bench", default="train_step,infer_b1,infer_b6",
                    help="comma-separated subset of " + ", ".join(OURS) + "; 'kinds' = every model-kind bench")
    ap.add_argument("--peers", default=",".join(PEERS), help="comma-separated subset of " + ", ".join(PEERS))
    ap.add_argument("--warmup-s", type=float, default=1.0, help="criterion warm-up time (s)")
    ap.add_argument("--measure-s", type=float, default=3.0, help="criterion measurement time (s)")
    ap.add_argument("--iters", type=int, default=50, help="PyTorch and JAX timed iterations")
    ap.add_argument("--ort-iters", type=int, default=200, help="ONNX Runtime timed iterations")
    ap.add_argument("--peer-warmup", type=int, default=10, help="peers' untimed iterations")
    args = ap.parse_args()
    if shutil.which("cargo") is None:
        raise SystemExit("cargo not found")
    benches = [b for b in args.bench.split(",") if b]
    if "kinds" in benches:
        benches = [b for b in benches if b != "kinds"] + [f"{k}/{b}" for k in KINDS for b in KIND_BENCHES]
    for b in benches:
        if b not in OURS:
            ap.error(f"unknown bench {b!r}; known: {', '.join(OURS)}")
    peers = pick(ap, args.peers, PEERS, "peer")
    threads = threads_list(args.threads)
    tdir = target_dir()
    for target in sorted({OURS[b][0] for b in benches}):
        subprocess.run(["cargo", "bench", "--no-run", "-q", "--bench", target], cwd=ROOT, check=True)
    times = {}  # (side, bench, threads) -> [ms per round]
    versions = {}
    for r in range(args.rounds):
        for n in threads:
            for b in benches:
                target, bench_id = OURS[b]
                ms = run_ours(target, bench_id, n, args, tdir)
                times.setdefault(("fivebar", b, n), []).append(ms)
                print(json.dumps({"round": r + 1, "side": "fivebar", "bench": b, "threads": n,
                                  "median_ms": round(ms, 4)}), flush=True)
            for p in peers:
                mine = [b for b in benches if b in PEERS[p][1]]
                if not mine:
                    continue
                for b, (ms, version) in run_peer(p, mine, n, args).items():
                    versions[p] = version
                    times.setdefault((p, b, n), []).append(ms)
                    print(json.dumps({"round": r + 1, "side": p, "bench": b, "threads": n,
                                      "median_ms": round(ms, 4)}), flush=True)
    print(f"\nmedians over {args.rounds} round(s), ms; ratio = peer / fivebar (above 1: fivebar faster); "
          + ", ".join(f"{p} {v}" for p, v in versions.items()))
    width = max(11, max(len(b) for b in benches))
    head = f"{'bench':<{width}} {'threads':>7} {'fivebar':>9}"
    for p in peers:
        head += f" {p:>12} {'ratio':>6}"
    print(head)

    def median(side, b, n):
        v = times.get((side, b, n))
        return statistics.median(v) if v else None

    for b in benches:
        for n in threads + ["best"]:
            if n == "best":
                ours = min(median("fivebar", b, k) for k in threads)
            else:
                ours = median("fivebar", b, n)
            line = f"{b:<{width}} {n:>7} {ours:>9.3f}"
            for p in peers:
                if n == "best":
                    vals = [median(p, b, k) for k in threads]
                    vals = [v for v in vals if v is not None]
                    theirs = min(vals) if vals else None
                else:
                    theirs = median(p, b, n)
                line += f" {theirs:>12.3f} {theirs / ours:>6.2f}" if theirs else f" {'-':>12} {'-':>6}"
            print(line)


if __name__ == "__main__":
    main()
