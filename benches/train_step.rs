//! One full training step of the paper's model at the paper's shapes (B=6,
//! T=256, f32): forward in training mode, MSE, backward, per-tensor L2 clipping
//! at 1, Adam; plus inference (eval-mode forward) at B=1 and B=6.
//! Run: `cargo bench --bench train_step` (compare with benches/peers/).
//!
//! Each bench runs twice: under its plain id with criterion's wall clock (the
//! ids `benches/peers/side_by_side.py` reads), and as `cpu/<id>` with the CPU
//! time of the whole process (all threads, from `/proc/self/task/*/schedstat`):
//! on the shared 2-core machine wall time swings with other people's load, CPU
//! time is what our code costs (it includes rayon's brief spin-waits).

mod common;
#[path = "common/step.rs"]
mod step;

use common::{wall_and_cpu_main, CpuTime};
use criterion::measurement::{Measurement, WallTime};
use criterion::{black_box, Criterion};
use fivebar::nn::flops::{forward_flops, train_step_flops};
use fivebar::nn::{Mode, Model, ModelConfig};
use step::{fill, TrainStep};

const T: usize = 256;

fn bench_wall(cr: &mut Criterion<WallTime>) {
    bench_train_step(cr, "");
}

fn bench_cpu(cr: &mut Criterion<CpuTime>) {
    bench_train_step(cr, "cpu/");
}

fn bench_train_step<M: Measurement + 'static>(cr: &mut Criterion<M>, prefix: &str) {
    let cfg = ModelConfig::default();
    let b = 6;
    let mut model = Model::<f32>::new(cfg.clone(), 1);
    let mut s = TrainStep::new(&model, b, T);
    cr.bench_function(&format!("{prefix}train_step_b6_t256_paper"), |bn| {
        bn.iter(|| black_box(s.run(&mut model)))
    });
    // Criterion hands back no median, so time a few more steps for the GFLOP/s line.
    report_gflops(
        "train_step_b6_t256_paper",
        train_step_flops(&cfg, b, T),
        || {
            s.run(&mut model);
        },
    );
    for b in [1usize, 6] {
        let x = fill(b * T * cfg.c_in, 4);
        let mut ws = model.workspace(b, T);
        cr.bench_function(&format!("{prefix}inference_b{b}_t256_paper"), |bn| {
            bn.iter(|| black_box(model.forward(&mut ws, black_box(&x), Mode::Eval)[0]))
        });
        report_gflops(
            &format!("inference_b{b}_t256_paper"),
            forward_flops(&cfg, b, T),
            || {
                black_box(model.forward(&mut ws, &x, Mode::Eval)[0]);
            },
        );
    }
}

/// Prints the GEMM GFLOP/s (see `fivebar::nn::flops`) at the median wall time
/// of 30 calls of `f`.
fn report_gflops(id: &str, flops: u64, mut f: impl FnMut()) {
    let mut ns: Vec<u128> = (0..30)
        .map(|_| {
            let t0 = std::time::Instant::now();
            f();
            t0.elapsed().as_nanos()
        })
        .collect();
    ns.sort_unstable();
    let med = ns[ns.len() / 2].max(1) as f64;
    println!(
        "{id}: {:.1} MFLOP, median {:.3} ms wall -> {:.2} GFLOP/s",
        flops as f64 / 1e6,
        med / 1e6,
        flops as f64 / med
    );
}

wall_and_cpu_main!(bench_wall, bench_cpu);
