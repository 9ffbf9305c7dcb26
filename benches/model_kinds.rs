//! One row per model kind (Table 3, `Arch::preset`): the forward pass in training
//! mode, the backward pass alone (after one forward, whose cache it reuses),
//! and a full training step (forward, MSE, backward, per-tensor L2 clipping at
//! 1, Adam), f32 at B = 6, T = 256, 12 inputs, 2 outputs.
//! Run: `cargo bench --bench model_kinds` (PyTorch's equivalents:
//! `python3 benches/peers/pytorch_model_kinds.py`).
//!
//! Kinds: the Table 3 presets (`fivebar::train::config::PRESETS`:
//! cnn-bilstm (the paper), cnn-bigru, cnn-birnn, cnn-lstm, bilstm,
//! cnn-bilstm-2layer, mlp) and `cnn-none` (the paper's conv blocks straight to
//! the FC layers). Ids: `model_kinds/<kind>/{forward,backward,train_step}_b6_t256`.
//! Each kind also prints its parameter count and GEMM GFLOP/s of the training
//! step at the median of 30 steps (see `fivebar::nn::flops`).

#[path = "common/step.rs"]
mod step;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fivebar::nn::flops::train_step_flops;
use fivebar::nn::{mse_backward, Mode, Model, ModelConfig};
use fivebar::train::config::{Arch, PRESETS};
use step::TrainStep;

const B: usize = 6;
const T: usize = 256;

/// Every kind, by name.
fn kinds() -> Vec<(String, ModelConfig)> {
    let mut kinds: Vec<(String, ModelConfig)> = PRESETS
        .iter()
        .filter_map(|n| Some((n.to_string(), Arch::preset(n)?.describe(12, 2))))
        .collect();
    kinds.push((
        "cnn-none".into(),
        ModelConfig {
            recurrent: None,
            ..ModelConfig::default()
        },
    ));
    kinds
}

fn bench_kinds(cr: &mut Criterion) {
    fivebar::on_every_thread(fivebar::kernels::reserve_scratch);
    for (name, cfg) in kinds() {
        let mut model = Model::<f32>::new(cfg.clone(), 1);
        let mut s = TrainStep::new(&model, B, T);
        let id = |bench: &str| format!("model_kinds/{name}/{bench}_b6_t256");
        cr.bench_function(&id("forward"), |bn| {
            bn.iter(|| black_box(model.forward(&mut s.ws, black_box(&s.x), Mode::Train)[0]))
        });
        let out = model.forward(&mut s.ws, &s.x, Mode::Train);
        mse_backward(out, &s.y, &mut s.dout);
        cr.bench_function(&id("backward"), |bn| {
            bn.iter(|| {
                model.zero_grad();
                model.backward(&mut s.ws, black_box(&s.dout));
                black_box(model.grads[0])
            })
        });
        let mut step = || s.run(&mut model);
        cr.bench_function(&id("train_step"), |bn| bn.iter(|| black_box(step())));
        let mut ns: Vec<u128> = (0..30)
            .map(|_| {
                let t0 = std::time::Instant::now();
                black_box(step());
                t0.elapsed().as_nanos()
            })
            .collect();
        ns.sort_unstable();
        let med = ns[ns.len() / 2].max(1) as f64;
        let flops = train_step_flops(&cfg, B, T);
        println!(
            "{name}: {} parameters, training step {:.1} MFLOP, median {:.3} ms wall -> {:.2} GFLOP/s",
            model.num_params(),
            flops as f64 / 1e6,
            med / 1e6,
            flops as f64 / med
        );
    }
}

criterion_group!(benches, bench_kinds);
criterion_main!(benches);
