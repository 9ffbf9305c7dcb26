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
#[path = "common/layer.rs"]
mod layer;

use common::{wall_and_cpu_main, CpuTime};
use criterion::measurement::{Measurement, WallTime};
use criterion::Criterion;
use fivebar::kernels::{gru_cell, rnn_cell};
use fivebar::nn::gru::GruCell;
use fivebar::nn::lstm::LstmCell;
use fivebar::nn::rnn::RnnCell;
use layer::{bench_layer, bench_rows, fill, B, H};

fn bench_wall(cr: &mut Criterion<WallTime>) {
    bench_layers(cr, "wall");
    bench_cells(cr);
}

fn bench_cpu(cr: &mut Criterion<CpuTime>) {
    bench_layers(cr, "cpu");
}

fn bench_layers<M: Measurement + 'static>(cr: &mut Criterion<M>, tag: &str) {
    fivebar::on_every_thread(fivebar::kernels::reserve_scratch);
    bench_layer::<GruCell, M>(cr, tag);
    bench_layer::<RnnCell, M>(cr, tag);
    bench_layer::<LstmCell, M>(cr, tag);
}

/// The fused GRU and RNN cells alone: one step of the batch, B rows.
fn bench_cells(cr: &mut Criterion<WallTime>) {
    let pre = fill(B * 3 * H, 4, 2.0);
    let hg = fill(B * 3 * H, 5, 1.0);
    let b_hn = fill(H, 6, 0.1);
    let h_prev = fill(B * H, 7, 1.0);
    let mut gates = pre.clone();
    let (mut hn, mut h) = (vec![0.0f32; B * H], vec![0.0f32; B * H]);
    let g3 = 3 * H;
    bench_rows(cr, "wall/gru_cell_forward_b6_h64", |r| {
        let gates = &mut gates[r * g3..(r + 1) * g3];
        gates.copy_from_slice(&pre[r * g3..(r + 1) * g3]);
        gru_cell::forward(
            gates,
            &hg[r * g3..(r + 1) * g3],
            &b_hn,
            &h_prev[r * H..(r + 1) * H],
            &mut hn[r * H..(r + 1) * H],
            &mut h[r * H..(r + 1) * H],
        );
    });
    let dy = fill(B * H, 8, 1.0);
    let mut dh = vec![0.0f32; B * H];
    let (mut d_in, mut d_rec) = (vec![0.0f32; B * g3], vec![0.0f32; B * g3]);
    bench_rows(cr, "wall/gru_cell_backward_b6_h64", |r| {
        gru_cell::backward(
            &gates[r * g3..(r + 1) * g3],
            &hn[r * H..(r + 1) * H],
            &h_prev[r * H..(r + 1) * H],
            &dy[r * H..(r + 1) * H],
            &mut dh[r * H..(r + 1) * H],
            &mut d_in[r * g3..(r + 1) * g3],
            &mut d_rec[r * g3..(r + 1) * g3],
        );
    });
    let pre = fill(B * H, 9, 2.0);
    bench_rows(cr, "wall/rnn_cell_forward_b6_h64", |r| {
        rnn_cell::forward(&pre[r * H..(r + 1) * H], &mut h[r * H..(r + 1) * H]);
    });
    let mut d_pre = vec![0.0f32; B * H];
    bench_rows(cr, "wall/rnn_cell_backward_b6_h64", |r| {
        rnn_cell::backward(
            &h[r * H..(r + 1) * H],
            &dy[r * H..(r + 1) * H],
            &dh[r * H..(r + 1) * H],
            &mut d_pre[r * H..(r + 1) * H],
        );
    });
}

wall_and_cpu_main!(bench_wall, bench_cpu);
