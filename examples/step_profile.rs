//! Where a training step of the paper's model (B=6, T=256) spends its time:
//! forward, loss, backward, clipping and Adam, each the minimum and median
//! over many steps (the minimum is the figure least disturbed by other load on
//! a shared machine); then eval-mode inference at B=1 and B=6. A quick
//! companion to `cargo bench --bench train_step`.
//!
//! ```text
//! cargo run --release --example step_profile            # rayon's default threads
//! RAYON_NUM_THREADS=1 cargo run --release --example step_profile
//! cargo run --release --example step_profile -- infer1 50   # one part, 50 runs
//! ```
//!
//! The optional first argument picks one part (`train`, `infer1`, `infer6`;
//! default all), the second the number of timed runs (default 200), e.g. to
//! count instructions under `valgrind --tool=callgrind`. The last line is a
//! fingerprint of the bits of the final parameters and outputs: builds that
//! compute the same bits print the same one.

use fivebar::nn::{mse_backward, mse_forward, Mode, Model, ModelConfig};
use fivebar::train::{clip, Adam, ClipMethod};
use std::time::Instant;

const T: usize = 256;
const B: usize = 6;

fn fill(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = fivebar::nn::gradcheck::SplitMix(seed);
    (0..n).map(|_| rng.uniform() as f32).collect()
}

/// FNV-1a over the bits of `v`, folded into `h`.
fn fingerprint(h: u64, v: &[f32]) -> u64 {
    v.iter().fold(h, |h, x| {
        (h ^ u64::from(x.to_bits())).wrapping_mul(0x100_0000_01b3)
    })
}

fn report(name: &str, mut t: Vec<f64>) {
    t.sort_by(f64::total_cmp);
    println!("{name:<10} {:>9.3} {:>9.3}", t[0], t[t.len() / 2]);
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let part = args.first().map(String::as_str).unwrap_or("all");
    let steps: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(200);
    let warm = steps.min(10);
    let cfg = ModelConfig::default();
    let mut model = Model::<f32>::new(cfg.clone(), 1);
    let mut print = 0xcbf2_9ce4_8422_2325u64;
    println!(
        "paper model, T={T}, {} rayon threads, {steps} runs; min and median ms",
        rayon::current_num_threads()
    );
    if part == "all" || part == "train" {
        let x = fill(B * T * cfg.c_in, 2);
        let y = fill(B * T * cfg.out, 3);
        let mut ws = model.workspace(B, T);
        let mut dout = vec![0.0f32; B * T * cfg.out];
        let mut adam = Adam::<f32>::new(model.num_params(), 3e-4);
        let tensors = model.tensors();
        let method = ClipMethod::PerTensorL2 { threshold: 1.0 };
        const PHASES: [&str; 6] = ["forward", "loss", "backward", "clip", "adam", "step"];
        let mut times = vec![Vec::with_capacity(steps); PHASES.len()];
        for step in 0..steps + warm {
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
            if step >= warm {
                let marks = [t0, t1, t2, t3, t4, t5];
                for (p, w) in marks.windows(2).enumerate() {
                    times[p].push((w[1] - w[0]).as_secs_f64() * 1e3);
                }
                times[5].push((t5 - t0).as_secs_f64() * 1e3);
            }
        }
        println!("training step, B={B}");
        for (name, t) in PHASES.iter().zip(times) {
            report(name, t);
        }
        print = fingerprint(fingerprint(print, &model.params), &model.grads);
    }
    for (b, name) in [(1usize, "infer1"), (6, "infer6")] {
        if part != "all" && part != name {
            continue;
        }
        let x = fill(b * T * cfg.c_in, 4);
        let mut ws = model.workspace(b, T);
        let mut t = Vec::with_capacity(steps);
        for run in 0..steps + warm {
            let t0 = Instant::now();
            let out = model.forward(&mut ws, &x, Mode::Eval);
            let dt = t0.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(out);
            if run >= warm {
                t.push(dt);
            }
        }
        println!("inference, B={b}");
        report("forward", t);
        print = fingerprint(print, ws.out());
    }
    println!("fingerprint {print:016x}");
}
