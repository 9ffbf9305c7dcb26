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
#[path = "common/layer.rs"]
mod layer;

use common::{wall_and_cpu_main, CpuTime};
use criterion::measurement::WallTime;
use criterion::Criterion;
use fivebar::kernels::lstm_cell;
use fivebar::nn::lstm::LstmCell;
use layer::{bench_layer, bench_rows, fill, B, H};

fn bench_wall(cr: &mut Criterion<WallTime>) {
    bench_layer::<LstmCell, _>(cr, "wall");
    bench_cell(cr);
}

fn bench_cpu(cr: &mut Criterion<CpuTime>) {
    bench_layer::<LstmCell, _>(cr, "cpu");
}

/// The cell alone: one step of the batch, B rows of 4H gates.
fn bench_cell(cr: &mut Criterion<WallTime>) {
    let pre = fill(B * 4 * H, 4, 2.0);
    let c_prev = fill(B * H, 5, 1.0);
    let mut gates = pre.clone();
    let (mut c, mut tc, mut h) = (
        vec![0.0f32; B * H],
        vec![0.0f32; B * H],
        vec![0.0f32; B * H],
    );
    let g4 = 4 * H;
    bench_rows(cr, "wall/lstm_cell_forward_b6_h64", |r| {
        let gates = &mut gates[r * g4..(r + 1) * g4];
        gates.copy_from_slice(&pre[r * g4..(r + 1) * g4]);
        lstm_cell::forward(
            gates,
            &c_prev[r * H..(r + 1) * H],
            &mut c[r * H..(r + 1) * H],
            &mut tc[r * H..(r + 1) * H],
            &mut h[r * H..(r + 1) * H],
        );
    });
    let dh = fill(B * H, 6, 1.0);
    let mut dc = vec![0.0f32; B * H];
    let mut d_pre = vec![0.0f32; B * g4];
    bench_rows(cr, "wall/lstm_cell_backward_b6_h64", |r| {
        lstm_cell::backward(
            &gates[r * g4..(r + 1) * g4],
            &c_prev[r * H..(r + 1) * H],
            &tc[r * H..(r + 1) * H],
            &dh[r * H..(r + 1) * H],
            &mut dc[r * H..(r + 1) * H],
            &mut d_pre[r * g4..(r + 1) * g4],
        );
    });
}

wall_and_cpu_main!(bench_wall, bench_cpu);
