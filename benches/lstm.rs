//! The paper's BiLSTM layer (B=6, T=256, C=36, H=64) in f32: forward, backward,
//! and the fused cell step over one time step's batch (B rows of 4H gates).
//! Run: `cargo bench --bench lstm`.
//!
//! The layer benchmarks run twice: `wall/..` (criterion's wall clock) and
//! `cpu/..` (CPU time summed over all threads of the process, from
//! `/proc/self/task/*/schedstat`, which the kernel updates at scheduler ticks:
//! coarse per sample, fine as a median over many). On a shared 2-core machine
//! wall time swings with other people's load; CPU time is what our code costs.

mod common;

use common::CpuTime;
use criterion::measurement::{Measurement, WallTime};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fivebar::kernels::lstm_cell;
use fivebar::nn::lstm::{Lstm, LstmCache};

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
    bench_lstm(cr, "wall");
}

fn bench_cpu(cr: &mut Criterion<CpuTime>) {
    bench_lstm(cr, "cpu");
}

fn bench_lstm<M: Measurement + 'static>(cr: &mut Criterion<M>, tag: &str) {
    let lstm = Lstm::new(C, H, true, 0);
    let p = fill(lstm.num_params(), 1, lstm.init_bound() as f32);
    let x = fill(B * T * C, 2, 1.0);
    let dy = fill(B * T * 2 * H, 3, 1.0);
    let mut cache = LstmCache::new(&lstm, B, T);
    let mut y = vec![0.0f32; B * T * 2 * H];
    let mut g = vec![0.0f32; p.len()];
    let mut dx = vec![0.0f32; x.len()];

    cr.bench_function(&format!("{tag}/lstm_forward_b6_t256_c36_h64_bi"), |bn| {
        bn.iter(|| lstm.forward(&p, black_box(&x), &mut y, &mut cache, B, T))
    });
    lstm.forward(&p, &x, &mut y, &mut cache, B, T);
    cr.bench_function(&format!("{tag}/lstm_backward_b6_t256_c36_h64_bi"), |bn| {
        bn.iter(|| {
            lstm.backward(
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

    // The cell alone (sub-microsecond, below the resolution of the CPU-time
    // counter, so wall clock only): one step of the batch, B rows of 4H gates.
    if tag != "wall" {
        return;
    }
    let pre = fill(B * 4 * H, 4, 2.0);
    let c_prev = fill(B * H, 5, 1.0);
    let mut gates = pre.clone();
    let (mut c, mut tc, mut h) = (
        vec![0.0f32; B * H],
        vec![0.0f32; B * H],
        vec![0.0f32; B * H],
    );
    cr.bench_function(&format!("{tag}/lstm_cell_forward_b6_h64"), |bn| {
        bn.iter(|| {
            gates.copy_from_slice(&pre);
            for r in 0..B {
                lstm_cell::forward(
                    &mut gates[r * 4 * H..(r + 1) * 4 * H],
                    &c_prev[r * H..(r + 1) * H],
                    &mut c[r * H..(r + 1) * H],
                    &mut tc[r * H..(r + 1) * H],
                    &mut h[r * H..(r + 1) * H],
                );
            }
        })
    });
    let dh = fill(B * H, 6, 1.0);
    let mut dc = vec![0.0f32; B * H];
    let mut d_pre = vec![0.0f32; B * 4 * H];
    cr.bench_function(&format!("{tag}/lstm_cell_backward_b6_h64"), |bn| {
        bn.iter(|| {
            for r in 0..B {
                lstm_cell::backward(
                    &gates[r * 4 * H..(r + 1) * 4 * H],
                    &c_prev[r * H..(r + 1) * H],
                    &tc[r * H..(r + 1) * H],
                    &dh[r * H..(r + 1) * H],
                    &mut dc[r * H..(r + 1) * H],
                    &mut d_pre[r * 4 * H..(r + 1) * 4 * H],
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
