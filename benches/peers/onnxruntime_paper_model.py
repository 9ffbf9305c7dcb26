"""The paper's CNN-BiLSTM exported from PyTorch and run by ONNX Runtime on CPU, timed
the way fivebar's criterion benches time inference (see side_by_side.py).

    python3 benches/peers/onnxruntime_paper_model.py                 # B=1 and B=6, 1 and 2 threads
    python3 benches/peers/onnxruntime_paper_model.py --threads 1 --bench infer_b1 --iters 200

What a team deploying the trained model on a controller would run: PaperNet
(fixtures/pytorch/model.py, the paper's sizes, 69,466 parameters) in eval mode,
exported once with ``torch.onnx.export`` (the TorchScript exporter, ``dynamo=False``,
which maps ``nn.LSTM`` to ONNX's fused ``LSTM`` operator; opset 17, dynamic batch
axis) to a temporary file, then loaded into an ``InferenceSession`` with every graph
optimisation (``ORT_ENABLE_ALL``), sequential execution, ``inter_op_num_threads = 1``
and ``intra_op_num_threads`` = the thread count, on the CPU execution provider.
Before timing, ORT's output for the timed batch is checked against PyTorch's
(largest absolute difference printed as ``max_abs_diff_vs_torch``; the script
stops if it exceeds 1e-4).

Benches: ``infer_b1`` / ``infer_b6``: one forward at B=1 / B=6, T=256, 12 inputs.
Prints one JSON line per (bench, threads): median, min and max wall time in ms over
``--iters`` timed runs after ``--warmup`` untimed ones.
"""

import json
import os
import tempfile

import numpy as np
import onnxruntime as ort
import torch

from common import C_IN, OUT, T, bench_args, pick, reference_models, stats_ms, threads_list, time_it

PaperNet = reference_models().PaperNet
BENCHES = {"infer_b1": 1, "infer_b6": 6}
TOLERANCE = 1e-4


def export(path, seed=0):
    """Exports PaperNet (eval mode) to `path`; returns the PyTorch model."""
    torch.manual_seed(seed)
    model = PaperNet(c_in=C_IN, out=OUT).eval()
    x = torch.randn(6, T, C_IN)
    torch.onnx.export(model, (x,), path, input_names=["x"], output_names=["y"],
                      dynamic_axes={"x": {0: "batch"}, "y": {0: "batch"}}, opset_version=17,
                      dynamo=False)
    return model


def session(path, threads):
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(path, sess_options=opts, providers=["CPUExecutionProvider"])


def main():
    ap = bench_args(__doc__, "comma-separated intra_op_num_threads values", BENCHES, 20, 200)
    args = ap.parse_args()
    benches = pick(ap, args.bench, BENCHES)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "papernet.onnx")
        model = export(path)
        ops = sorted({n.op_type for n in __import__("onnx").load(path).graph.node})
        for threads in threads_list(args.threads):
            sess = session(path, threads)
            for bench in benches:
                b = BENCHES[bench]
                torch.manual_seed(1)
                x = torch.randn(b, T, C_IN)
                with torch.no_grad():
                    want = model(x).numpy()
                xn = x.numpy()
                got = sess.run(["y"], {"x": xn})[0]
                diff = float(np.max(np.abs(got - want)))
                if not diff <= TOLERANCE:
                    raise SystemExit(f"ONNX Runtime differs from PyTorch by {diff} (> {TOLERANCE}) on {bench}")
                ts = time_it(lambda: sess.run(["y"], {"x": xn}), args.warmup, args.iters)
                print(json.dumps({
                    "peer": "onnxruntime", "onnxruntime": ort.__version__, "torch": torch.__version__,
                    "bench": bench, "threads": threads, "batch": b, "steps": T, "onnx_ops": ops,
                    "max_abs_diff_vs_torch": diff, "iters": args.iters, **stats_ms(ts),
                }), flush=True)


if __name__ == "__main__":
    main()
