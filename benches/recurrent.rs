//! The recurrent layers at the paper's sizes (B=6, T=256, C=36, H=64,
//! bidirectional, f32): GRU and Elman RNN forward, backward and both together
//! (what a training step costs them), the LSTM's forward + backward beside them
//! for scale, and the fused GRU / RNN cells over one time step's batch.
//! Run: `cargo bench --bench recurrent`; PyTorch's same layers:
//! `python3 benches/peers/pytorch_recurrent.py` (which can also alternate with
//! this bench, `--fivebar`).
//!
//! The layer benchmarks run twice: `wall/..` (criterion's wall clock) and
//! `cpu/..` (CPU time summed over all threads of the process, see
//! `benches/common`): on a shared 2-core machine wall time swings with other
//! people's load; CPU time is what our code costs.

mod common;

use common::CpuTime;
use criterion::measurement::{Measurement, WallTime};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fivebar::kernels::{gru_cell, rnn_cell};
use fivebar::nn::gru::GruCell;
use fivebar::nn::lstm::LstmCell;
use fivebar::nn::recurrent::{Cell, RecurrentCache, RecurrentLayer};
use fivebar::nn::rnn::RnnCell;

const B: usize = 6;
const T: usize = 256;
const C: usize = 36;
const H: usize = 64;

/// Deterministic values in [-scale, scale) without pulling a generator in.
fn fill(n: usize, seed: u64, scale: f32) -> Vec<f32> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = fivebar::seed::splitmix64(s);
            ((s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

fn bench_wall(cr: &mut Criterion<WallTime>) {
    bench_layers(cr, "wall");
    bench_cells(cr);
}

fn bench_cpu(cr: &mut Criterion<CpuTime>) {
    bench_layers(cr, "cpu");
}

/// Benches `forward`, `backward` and `fwd_bwd` (gradients zeroed, forward,
/// backward: the layer's share of a training step) of one layer kind.
fn bench_layer<K: Cell, M: Measurement + 'static>(cr: &mut Criterion<M>, tag: &str) {
    let layer = RecurrentLayer::<K>::new(C, H, true, 0);
    let p = fill(layer.num_params(), 1, layer.init_bound() as f32);
    let x = fill(B * T * C, 2, 1.0);
    let dy = fill(B * T * 2 * H, 3, 1.0);
    let mut cache = RecurrentCache::<K, f32>::new(&layer, B, T);
    let mut y = vec![0.0f32; B * T * 2 * H];
    let mut g = vec![0.0f32; p.len()];
    let mut dx = vec![0.0f32; x.len()];
    let id = |what: &str| format!("{tag}/{}_{what}_b6_t256_c36_h64_bi", K::NAME);
    cr.bench_function(&id("forward"), |bn| {
        bn.iter(|| layer.forward(&p, black_box(&x), &mut y, &mut cache, B, T))
    });
    layer.forward(&p, &x, &mut y, &mut cache, B, T);
    cr.bench_function(&id("backward"), |bn| {
        bn.iter(|| {
            layer.backward(
                &p,
                &x,
                black_box(&dy),
                &mut cache,
                &mut g,
                Some(&mut dx),
                B,
                T,
            )
        })
    });
    cr.bench_function(&id("fwd_bwd"), |bn| {
        bn.iter(|| {
            g.fill(0.0);
            dx.fill(0.0);
            layer.forward(&p, black_box(&x), &mut y, &mut cache, B, T);
            layer.backward(&p, &x, &dy, &mut cache, &mut g, Some(&mut dx), B, T);
            black_box(g[0])
        })
    });
}

fn bench_layers<M: Measurement + 'static>(cr: &mut Criterion<M>, tag: &str) {
    fivebar::on_every_thread(fivebar::kernels::reserve_scratch);
    bench_layer::<GruCell, M>(cr, tag);
    bench_layer::<RnnCell, M>(cr, tag);
    bench_layer::<LstmCell, M>(cr, tag);
}

/// The cells alone (sub-microsecond, below the resolution of the CPU-time
/// counter, so wall clock only): one step of the batch, B rows.
fn bench_cells(cr: &mut Criterion<WallTime>) {
    let pre = fill(B * 3 * H, 4, 2.0);
    let hg = fill(B * 3 * H, 5, 1.0);
    let b_hn = fill(H, 6, 0.1);
    let h_prev = fill(B * H, 7, 1.0);
    let mut gates = pre.clone();
    let (mut hn, mut h) = (vec![0.0f32; B * H], vec![0.0f32; B * H]);
    let (g3, rows) = (3 * H, 0..B);
    cr.bench_function("wall/gru_cell_forward_b6_h64", |bn| {
        bn.iter(|| {
            gates.copy_from_slice(&pre);
            for r in rows.clone() {
                gru_cell::forward(
                    &mut gates[r * g3..(r + 1) * g3],
                    &hg[r * g3..(r + 1) * g3],
                    &b_hn,
                    &h_prev[r * H..(r + 1) * H],
                    &mut hn[r * H..(r + 1) * H],
                    &mut h[r * H..(r + 1) * H],
                );
            }
        })
    });
    let dy = fill(B * H, 8, 1.0);
    let mut dh = vec![0.0f32; B * H];
    let (mut d_in, mut d_rec) = (vec![0.0f32; B * g3], vec![0.0f32; B * g3]);
    cr.bench_function("wall/gru_cell_backward_b6_h64", |bn| {
        bn.iter(|| {
            for r in rows.clone() {
                gru_cell::backward(
                    &gates[r * g3..(r + 1) * g3],
                    &hn[r * H..(r + 1) * H],
                    &h_prev[r * H..(r + 1) * H],
                    &dy[r * H..(r + 1) * H],
                    &mut dh[r * H..(r + 1) * H],
                    &mut d_in[r * g3..(r + 1) * g3],
                    &mut d_rec[r * g3..(r + 1) * g3],
                );
            }
        })
    });
    let pre = fill(B * H, 9, 2.0);
    cr.bench_function("wall/rnn_cell_forward_b6_h64", |bn| {
        bn.iter(|| {
            for r in rows.clone() {
                rnn_cell::forward(&pre[r * H..(r + 1) * H], &mut h[r * H..(r + 1) * H]);
            }
        })
    });
    let mut d_pre = vec![0.0f32; B * H];
    cr.bench_function("wall/rnn_cell_backward_b6_h64", |bn| {
        bn.iter(|| {
            for r in rows.clone() {
                rnn_cell::backward(
                    &h[r * H..(r + 1) * H],
                    &dy[r * H..(r + 1) * H],
                    &dh[r * H..(r + 1) * H],
                    &mut d_pre[r * H..(r + 1) * H],
                );
            }
        })
    });
}

criterion_group!(wall, bench_wall);
criterion_group! {
    name = cpu;
    config = Criterion::default().with_measurement(CpuTime);
    targets = bench_cpu
}
criterion_main!(wall, cpu);
