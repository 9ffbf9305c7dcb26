//! The kernels under the model, at the paper's shapes (B=6, T=256, f32): each
//! GEMM shape the model runs, through `gemm` (which picks the register-tiled
//! kernel or faer) and, as `faer_<name>`, always through faer (GFLOP/s from `Throughput::Elements(2 m n k)`,
//! criterion prints it as "elem/s" = FLOP/s), one 512^3 GEMM as this machine's
//! measured GEMM peak, and the activation kernels. The LSTM cell step is in
//! `benches/lstm.rs`. Run: `cargo bench --bench kernels`.

#[path = "common/step.rs"]
mod step;

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use fivebar::kernels::activation::{
    relu_backward, relu_forward, relu_inplace, sigmoid_inplace, tanh_inplace,
};
use fivebar::kernels::{gemm, gemm_faer, Mat, MatMut, Op};
use step::fill;

const B: usize = 6;
const T: usize = 256;
const K: usize = 5;
const F: usize = 36;
const H: usize = 64;

/// One GEMM `C (m, n) = A (m, k) B (k, n)`; `b_t` stores B as `(n, k)` (Op::T),
/// as the layers store PyTorch-layout weights. `reps` GEMMs per iteration (e.g.
/// one per batch element), throughput counts all of them.
fn bench_gemm(
    cr: &mut Criterion,
    name: &str,
    (m, n, k): (usize, usize, usize),
    b_t: bool,
    reps: usize,
) {
    bench_gemm_with(cr, name, (m, n, k), b_t, reps, gemm);
    bench_gemm_with(cr, &format!("faer_{name}"), (m, n, k), b_t, reps, gemm_faer);
}

type GemmFn = fn(MatMut<'_, f32>, bool, Mat<'_, f32>, Op, Mat<'_, f32>, Op, f32);

fn bench_gemm_with(
    cr: &mut Criterion,
    name: &str,
    (m, n, k): (usize, usize, usize),
    b_t: bool,
    reps: usize,
    gemm: GemmFn,
) {
    let a = fill(m * k, 1);
    let bm = fill(k * n, 2);
    let mut c = vec![0.0f32; m * n];
    let mut g = cr.benchmark_group("gemm");
    g.throughput(Throughput::Elements((2 * m * n * k * reps) as u64));
    g.bench_function(name, |bn| {
        bn.iter(|| {
            for _ in 0..reps {
                let (bmat, op) = if b_t {
                    (Mat::new(&bm, n, k), Op::T)
                } else {
                    (Mat::new(&bm, k, n), Op::N)
                };
                let (amat, op_a) = if name.contains("_dw") {
                    (Mat::new(black_box(&a), k, m), Op::T)
                } else {
                    (Mat::new(black_box(&a), m, k), Op::N)
                };
                gemm(MatMut::new(&mut c, m, n), false, amat, op_a, bmat, op, 1.0);
            }
            black_box(c[0])
        })
    });
    g.finish();
}

fn gemms(cr: &mut Criterion) {
    // Conv im2col per batch element, B of them per layer.
    bench_gemm(cr, "conv1_im2col_256x60x36_x6", (T, F, K * 12), true, B);
    bench_gemm(cr, "conv2_im2col_256x180x36_x6", (T, F, K * F), true, B);
    // LSTM input projection, one direction.
    bench_gemm(cr, "lstm_in_proj_1536x36x256", (B * T, 4 * H, F), true, 1);
    // LSTM recurrence, one step of one direction (W_hh pre-transposed: Op::N).
    // `gemm` sends these few-row products to the small-matrix kernel; the
    // `faer_` rows are the same shapes through faer, for comparison.
    bench_gemm(cr, "lstm_recur_6x64x256", (B, 4 * H, H), false, 1);
    bench_gemm_with(
        cr,
        "faer_lstm_recur_6x64x256",
        (B, 4 * H, H),
        false,
        1,
        gemm_faer,
    );
    // Backward recurrence dh_prev = d_pre W_hh, and the B=1 inference step.
    bench_gemm(cr, "lstm_recur_bwd_6x256x64", (B, H, 4 * H), false, 1);
    bench_gemm_with(
        cr,
        "faer_lstm_recur_bwd_6x256x64",
        (B, H, 4 * H),
        false,
        1,
        gemm_faer,
    );
    bench_gemm(cr, "lstm_recur_1x64x256", (1, 4 * H, H), false, 1);
    bench_gemm_with(
        cr,
        "faer_lstm_recur_1x64x256",
        (1, 4 * H, H),
        false,
        1,
        gemm_faer,
    );
    // Backward of one LSTM direction: weight gradients d_pre^T x and (per
    // batch row) d_pre^T h_prev take A transposed ("_dw" in the name), and
    // the input gradient d_pre W_ih.
    bench_gemm(cr, "lstm_dw_ih_256x36x1536", (4 * H, F, B * T), false, 1);
    bench_gemm(cr, "lstm_dw_hh_256x64x256_x6", (4 * H, H, T), false, B);
    bench_gemm(cr, "lstm_dx_1536x36x256", (B * T, F, 4 * H), false, 1);
    bench_gemm(cr, "fc1_1536x128x64", (B * T, 64, 2 * H), true, 1);
    bench_gemm(cr, "fc2_1536x64x2", (B * T, 2, 64), true, 1);
    bench_gemm_with(cr, "square_512", (512, 512, 512), false, 1, gemm_faer);
}

fn activations(cr: &mut Criterion) {
    let n = B * T * 4 * H; // the LSTM gates of the whole batch, 393,216
    let src = fill(n, 3);
    let mut x = src.clone();
    let mut g = cr.benchmark_group("activation");
    g.throughput(Throughput::Elements(n as u64));
    // Each iteration restores the input first so the values stay in range; the
    // copy is a small part of the time and the same in every row.
    g.bench_function("sigmoid_inplace_393216", |bn| {
        bn.iter(|| {
            x.copy_from_slice(&src);
            sigmoid_inplace(black_box(&mut x));
        })
    });
    g.bench_function("tanh_inplace_393216", |bn| {
        bn.iter(|| {
            x.copy_from_slice(&src);
            tanh_inplace(black_box(&mut x));
        })
    });
    let m = B * T * F; // a conv block's activations
    let (xs, dy) = (fill(m, 4), fill(m, 5));
    let mut y = vec![0.0f32; m];
    let mut dx = vec![0.0f32; m];
    g.throughput(Throughput::Elements(m as u64));
    g.bench_function("relu_forward_55296", |bn| {
        bn.iter(|| relu_forward(black_box(&xs), &mut y))
    });
    g.bench_function("relu_inplace_55296", |bn| {
        bn.iter(|| {
            y.copy_from_slice(&xs);
            relu_inplace(black_box(&mut y));
        })
    });
    relu_forward(&xs, &mut y);
    g.bench_function("relu_backward_55296", |bn| {
        bn.iter(|| relu_backward(black_box(&y), &dy, &mut dx))
    });
    g.finish();
}

criterion_group!(benches, gemms, activations);
criterion_main!(benches);
