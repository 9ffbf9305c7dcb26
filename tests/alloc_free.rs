//! The engine's promise: once the workspace exists, a whole training step
//! (forward in training mode, MSE loss and its gradient, backward, per-tensor
//! clipping, Adam) allocates nothing, for the paper's model and every other
//! model kind.
//!
//! A counting global allocator (`tests/counting_alloc`) wraps `System`; every
//! allocation on every thread (rayon workers included) increments one counter.
//! This file holds a single test so no other test allocates concurrently.

use counting_alloc::ALLOCATIONS;
use fivebar::nn::{mse_backward, mse_forward, Mode, Model, ModelConfig};
use fivebar::train::config::{Arch, PRESETS};
use fivebar::train::{clip, Adam, ClipMethod};
use std::sync::atomic::Ordering;

mod counting_alloc;

/// Deterministic pseudo-random values in [-1, 1) without an allocating RNG.
fn fill(buf: &mut [f32], mut s: u64) {
    for v in buf {
        s = s
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        *v = ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0;
    }
}

/// Allocations during training steps 2 to 4 of `cfg` at B = 6, T = 256 (the
/// first warms up).
fn allocations_after_warm_up(name: &str, cfg: &ModelConfig) -> usize {
    let (b, t) = (6, 256);
    let mut model = Model::<f32>::new(cfg.clone(), 7);
    let mut ws = model.workspace(b, t);
    let mut adam = Adam::<f32>::new(model.num_params(), 1e-3);
    let mut x = vec![0.0f32; b * t * cfg.c_in];
    let mut y = vec![0.0f32; b * t * cfg.out];
    let mut dout = vec![0.0f32; b * t * cfg.out];
    let mut side = vec![0.0f32; b * t * cfg.side_channels()];
    fill(&mut x, 1);
    fill(&mut y, 2);
    fill(&mut side, 3);
    let tensors = model.tensors();
    let method = ClipMethod::PerTensorL2 { threshold: 1.0 };

    let mut step = |model: &mut Model<f32>| -> (f32, f64) {
        model.zero_grad();
        let pred = model.forward_with_side(&mut ws, &x, &side, Mode::Train);
        let loss = mse_forward(pred, &y);
        mse_backward(pred, &y, &mut dout);
        model.backward(&mut ws, &dout);
        let norm = clip(&mut model.grads, &tensors, method);
        adam.step(&mut model.params, &model.grads);
        (loss, norm)
    };

    // Warm-up: starts rayon's pool, gives every pool thread its GEMM scratch
    // (as the trainer does; which thread runs which product varies between
    // steps) and lets any other lazily created state exist.
    fivebar::on_every_thread(fivebar::kernels::reserve_scratch);
    let (l0, _) = step(&mut model);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let (l1, norm) = step(&mut model);
    step(&mut model);
    step(&mut model);
    let after = ALLOCATIONS.load(Ordering::SeqCst);

    assert!(before > 0, "the counting allocator is not installed");
    // The step really ran: finite loss and gradient, and the parameters moved.
    assert!(l0.is_finite() && l1.is_finite(), "{name}: losses {l0} {l1}");
    assert!(
        norm.is_finite() && norm > 0.0,
        "{name}: gradient norm {norm}"
    );
    assert_ne!(
        l0, l1,
        "{name}: the second step saw the same loss: Adam did nothing"
    );
    after - before
}

/// The paper's model and every other model kind (the Table 3 presets, conv
/// blocks without recurrence, and the paper's network with the kinematic head).
///
/// The steps run on a thread of rayon's pool, as a caller that must not
/// allocate runs them: a `join` from outside the pool enqueues its job in
/// rayon's global injector, whose queue allocates a new 63-job block as it
/// fills (from outside the pool the paper model's step allocated 1.5 KB about
/// every sixth step); inside the pool joins go to the worker's own deque.
#[test]
fn training_step_of_every_model_kind_allocates_nothing() {
    let mut kinds: Vec<(String, ModelConfig)> = PRESETS
        .iter()
        .map(|name| {
            (
                name.to_string(),
                Arch::preset(name).unwrap().describe(12, 2),
            )
        })
        .filter(|(_, cfg)| cfg.validate().is_ok())
        .collect();
    assert_eq!(
        kinds[0].1,
        ModelConfig::default(),
        "the paper's model first"
    );
    assert_eq!(kinds.len(), PRESETS.len(), "every preset builds");
    kinds.push((
        "cnn-none".into(),
        ModelConfig {
            recurrent: None,
            ..ModelConfig::default()
        },
    ));
    kinds.push((
        "cnn-bilstm, kinematic head".into(),
        ModelConfig {
            head: fivebar::nn::HeadKind::Kinematic,
            kinematic: Some(fivebar::nn::KinematicParams::default()),
            ..ModelConfig::default()
        },
    ));
    for (name, cfg) in &kinds {
        let n = rayon::scope(|_| allocations_after_warm_up(name, cfg));
        assert_eq!(n, 0, "{name}: a training step allocated {n} times");
    }
}
