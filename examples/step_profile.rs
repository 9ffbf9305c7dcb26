//! Where a training step of the paper's model (B=6, T=256) spends its time:
//! forward, loss, backward, clipping and Adam, each the minimum and median
//! over many steps (the minimum is the figure least disturbed by other load on
//! a shared machine). A quick companion to `cargo bench --bench train_step`.
//!
//! ```text
//! cargo run --release --example step_profile            # rayon's default threads
//! RAYON_NUM_THREADS=1 cargo run --release --example step_profile
//! ```

use fivebar::nn::{mse_backward, mse_forward, Mode, Model, ModelConfig};
use fivebar::train::{clip, Adam, ClipMethod};
use std::time::Instant;

const T: usize = 256;
const B: usize = 6;
const STEPS: usize = 200;

fn fill(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = fivebar::nn::gradcheck::SplitMix(seed);
    (0..n).map(|_| rng.uniform() as f32).collect()
}

fn main() {
    let cfg = ModelConfig::default();
    let mut model = Model::<f32>::new(cfg.clone(), 1);
    let x = fill(B * T * cfg.c_in, 2);
    let y = fill(B * T * cfg.out, 3);
    let mut ws = model.workspace(B, T);
    let mut dout = vec![0.0f32; B * T * cfg.out];
    let mut adam = Adam::<f32>::new(model.num_params(), 3e-4);
    let tensors = model.tensors();
    let method = ClipMethod::PerTensorL2 { threshold: 1.0 };
    const PHASES: [&str; 6] = ["forward", "loss", "backward", "clip", "adam", "step"];
    let mut times = vec![Vec::with_capacity(STEPS); PHASES.len()];
    for step in 0..STEPS + 10 {
        let t0 = Instant::now();
        let out = model.forward(&mut ws, &x, Mode::Train);
        let t1 = Instant::now();
        let loss = mse_forward(out, &y);
        mse_backward(out, &y, &mut dout);
        let t2 = Instant::now();
        model.zero_grad();
        model.backward(&mut ws, &dout);
        let t3 = Instant::now();
        clip(&mut model.grads, &tensors, method);
        let t4 = Instant::now();
        adam.step(&mut model.params, &model.grads);
        let t5 = Instant::now();
        assert!(loss.is_finite());
        if step >= 10 {
            let marks = [t0, t1, t2, t3, t4, t5];
            for (p, w) in marks.windows(2).enumerate() {
                times[p].push((w[1] - w[0]).as_secs_f64() * 1e3);
            }
            times[5].push((t5 - t0).as_secs_f64() * 1e3);
        }
    }
    println!(
        "training step, paper model, B={B}, T={T}, {} rayon threads, {STEPS} steps",
        rayon::current_num_threads()
    );
    println!("{:<10} {:>9} {:>9}", "phase", "min ms", "median ms");
    for (name, mut t) in PHASES.iter().zip(times) {
        t.sort_by(f64::total_cmp);
        println!("{name:<10} {:>9.3} {:>9.3}", t[0], t[t.len() / 2]);
    }
}
