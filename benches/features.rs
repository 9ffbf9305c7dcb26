//! The feature pipeline for the paper's inputs: resample a 500-sample trial
//! (0.5 s at 1 kHz) to 256 samples, build the 12 channels, normalise with fitted
//! statistics; for one trial and for a batch of 100 (`Sequences::from_trials`
//! and `Normaliser::apply`, as training and prediction run them).
//! Run: `cargo bench --bench features`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fivebar::data::dataset::{Preprocess, Sequences};
use fivebar::data::normalise::Normaliser;
use fivebar::data::trial::{RawTrial, TrialMeta};

const N: usize = 500;

/// A smooth synthetic trial: the pipeline's cost does not depend on the values.
fn trial(seed: usize) -> RawTrial {
    let s = seed as f64;
    let time: Vec<f64> = (0..N).map(|i| i as f64 * 1e-3).collect();
    let wave = |f: f64, ph: f64| -> Vec<f64> {
        time.iter().map(|&t| (f * t + ph + 0.1 * s).sin()).collect()
    };
    RawTrial {
        meta: TrialMeta {
            trial_index: seed,
            ..TrialMeta::default()
        },
        tau1: wave(3.0, 0.0),
        tau4: wave(5.0, 0.3),
        fx: wave(7.0, 0.5),
        fy: wave(11.0, 0.7),
        enc1: wave(2.0, 0.9),
        enc2: wave(4.0, 1.1),
        x: wave(1.0, 0.0),
        y: wave(1.5, 0.2),
        time,
    }
}

fn bench(cr: &mut Criterion) {
    let pre = Preprocess::default();
    let trials: Vec<RawTrial> = (0..100).map(trial).collect();
    let Ok(seqs) = Sequences::from_trials(&trials, &pre) else {
        panic!("synthetic trials are well formed");
    };
    let c = pre.features.c_in();
    let Ok(norm) = Normaliser::fit(&seqs.inputs, c, &seqs.targets, 2) else {
        panic!("synthetic trials have non-constant channels");
    };
    for n in [1usize, 100] {
        let batch = &trials[..n];
        cr.bench_function(
            &format!("features_resample_12ch_normalise/{n}_trials"),
            |b| {
                b.iter(|| {
                    let s =
                        Sequences::from_trials(black_box(batch), &pre).map_err(|e| e.to_string());
                    let s = s.and_then(|s| {
                        norm.inputs
                            .apply(&s.inputs, "inputs")
                            .map_err(|e| e.to_string())
                    });
                    black_box(s.map(|v| v.len()))
                })
            },
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
