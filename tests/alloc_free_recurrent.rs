//! The GRU and Elman RNN layers keep the engine's promise (`tests/alloc_free.rs`):
//! once their cache exists, forward and backward at the paper's sizes (B=6, T=256,
//! C=36, H=64, bidirectional, f32) allocate nothing, so a model built on them can
//! keep a training step allocation-free.
//!
//! A counting global allocator (`tests/counting_alloc`) wraps `System`; every
//! allocation on every thread (rayon workers included) increments one counter.
//! This file holds a single test so no other test allocates concurrently.

use counting_alloc::ALLOCATIONS;
use fivebar::nn::gru::{Gru, GruCache};
use fivebar::nn::rnn::{Rnn, RnnCache};
use std::sync::atomic::Ordering;

mod counting_alloc;

/// Deterministic pseudo-random values in [-s, s) without an allocating RNG.
fn fill(buf: &mut [f32], mut seed: u64, s: f32) {
    for v in buf {
        seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        *v = (((seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0) * s;
    }
}

const B: usize = 6;
const T: usize = 256;
const C: usize = 36;
const H: usize = 64;

#[test]
fn gru_and_rnn_forward_backward_allocate_nothing() {
    let gru = Gru::new(C, H, true, 0);
    let rnn = Rnn::new(C, H, true, gru.num_params());
    let mut p = vec![0.0f32; gru.num_params() + rnn.num_params()];
    fill(&mut p, 1, 0.125);
    let mut x = vec![0.0f32; B * T * C];
    fill(&mut x, 2, 1.0);
    let mut dy = vec![0.0f32; B * T * 2 * H];
    fill(&mut dy, 3, 1.0);
    let mut y = vec![0.0f32; B * T * 2 * H];
    let mut g = vec![0.0f32; p.len()];
    let mut dx = vec![0.0f32; x.len()];
    let mut gc = GruCache::new(&gru, B, T);
    let mut rc = RnnCache::new(&rnn, B, T);

    let mut step = |g: &mut [f32], dx: &mut [f32]| -> f32 {
        g.fill(0.0);
        dx.fill(0.0);
        gru.forward(&p, &x, &mut y, &mut gc, B, T);
        let s: f32 = y.iter().sum();
        gru.backward(&p, &x, &dy, &mut gc, g, Some(&mut *dx), B, T);
        rnn.forward(&p, &x, &mut y, &mut rc, B, T);
        rnn.backward(&p, &x, &dy, &mut rc, g, Some(&mut *dx), B, T);
        s + y.iter().sum::<f32>()
    };

    // Warm-up: starts rayon's pool and gives every pool thread its GEMM
    // scratch (as the trainer does).
    fivebar::on_every_thread(fivebar::kernels::reserve_scratch);
    let s0 = step(&mut g, &mut dx);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let s1 = step(&mut g, &mut dx);
    let after = ALLOCATIONS.load(Ordering::SeqCst);

    assert!(before > 0, "the counting allocator is not installed");
    // The layers really ran: same finite outputs both times, gradients non-zero.
    assert!(s0.is_finite() && s0 == s1, "outputs {s0} {s1}");
    assert!(
        g[..gru.num_params()].iter().any(|&v| v != 0.0),
        "gru gradients"
    );
    assert!(
        g[gru.num_params()..].iter().any(|&v| v != 0.0),
        "rnn gradients"
    );
    assert!(dx.iter().all(|v| v.is_finite()) && dx.iter().any(|&v| v != 0.0));
    assert_eq!(
        after - before,
        0,
        "GRU + RNN forward and backward allocated {} times",
        after - before
    );
}
