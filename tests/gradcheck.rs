//! Finite-difference proofs of every backward pass, in f64, over random shapes
//! (B 1-4, T 1-40, channels 1-20, hidden 1-20, K in {1, 3, 5, 7}).
//! Run with `--release`: the model property does thousands of forward passes.

use fivebar::nn::gradcheck::{self, CheckResult, Tolerance};
use fivebar::nn::{mse_backward, mse_forward, ConvBlock, Mode, Model, ModelConfig, Recurrent};
use proptest::prelude::*;

/// Asserts every row passed and that kink skips stayed rare (so a check cannot
/// pass by skipping everything).
fn assert_all(rows: &[CheckResult]) {
    for r in rows {
        assert!(
            r.pass,
            "{}: max abs {:e}, max rel {:e} over {} coords",
            r.name, r.max_abs, r.max_rel, r.checked
        );
        assert!(
            r.skipped <= 2 + r.checked / 10,
            "{}: {} of {} coordinates skipped at ReLU kinks",
            r.name,
            r.skipped,
            r.checked + r.skipped
        );
    }
}

fn kernel() -> impl Strategy<Value = usize> {
    prop_oneof![Just(1usize), Just(3), Just(5), Just(7)]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn linear_gradients(seed in any::<u64>(), n in 1usize..=160, d_in in 1usize..=20, d_out in 1usize..=20) {
        assert_all(&gradcheck::check_linear(seed, n, d_in, d_out, 64, Tolerance::default()));
    }

    #[test]
    fn conv1d_gradients(seed in any::<u64>(), b in 1usize..=4, t in 1usize..=40, c_in in 1usize..=20, c_out in 1usize..=20, k in kernel()) {
        assert_all(&gradcheck::check_conv1d(seed, b, t, c_in, c_out, k, 64, Tolerance::default()));
    }

    #[test]
    fn batchnorm_gradients(seed in any::<u64>(), b in 1usize..=4, t in 1usize..=40, c in 1usize..=20, train in any::<bool>()) {
        assert_all(&gradcheck::check_batchnorm(seed, b * t, c, train, 64, Tolerance::default()));
    }

    #[test]
    fn lstm_gradients(seed in any::<u64>(), b in 1usize..=4, t in 1usize..=40, c in 1usize..=20, h in 1usize..=20, bidirectional in any::<bool>()) {
        assert_all(&gradcheck::check_lstm(seed, b, t, c, h, bidirectional, 24, Tolerance::default()));
    }

    #[test]
    fn relu_and_mse_gradients(seed in any::<u64>(), n in 1usize..=200) {
        assert_all(&gradcheck::check_relu(seed, n, Tolerance::default()));
        assert_all(&gradcheck::check_mse(seed, n, Tolerance::default()));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// The whole model, BatchNorm in training mode (and eval mode for a third of
    /// the cases), both LSTM directions, every parameter tensor and the input.
    #[test]
    fn model_gradients(
        seed in any::<u64>(),
        b in 1usize..=4,
        t in 1usize..=40,
        c_in in 1usize..=20,
        conv_layers in 1usize..=3,
        filters in 1usize..=20,
        k in kernel(),
        hidden in 1usize..=20,
        fc in 1usize..=20,
        out in 1usize..=3,
        eval in 0u8..3,
    ) {
        let cfg = ModelConfig {
            c_in,
            conv: ConvBlock::repeat(conv_layers, filters, k),
            recurrent: Some(Recurrent::bilstm(hidden)),
            fc: vec![fc],
            out,
            ..ModelConfig::default()
        };
        let mode = if eval == 0 { Mode::Eval } else { Mode::Train };
        let rows = gradcheck::check_model(seed, cfg, b, t, mode, 12, Tolerance::default()).unwrap();
        assert_all(&rows);
    }
}

/// The paper's shapes once, with the MSE loss in front: a short sequence keeps it fast.
#[test]
fn paper_model_gradients_in_training_mode() {
    let rows = gradcheck::check_model(
        3,
        ModelConfig::default(),
        2,
        9,
        Mode::Train,
        6,
        Tolerance::default(),
    )
    .unwrap();
    assert_eq!(rows.len(), 21, "every parameter tensor and the input");
    assert_all(&rows);
}

/// A broken gradient must be caught: perturbing one analytic value fails the check.
#[test]
fn the_check_can_fail() {
    let coords = [0usize, 1];
    let analytic = [2.0, 1.0 + 1e-4];
    let r = gradcheck::check_coords(
        "x^2 + y",
        &analytic,
        &coords,
        Tolerance::default(),
        0,
        &mut |i, d| {
            let (x, y) = (
                1.0 + if i == 0 { d } else { 0.0 },
                3.0 + if i == 1 { d } else { 0.0 },
            );
            (x * x + y, 0)
        },
    );
    assert!(!r.pass && r.max_abs > 5e-5 && r.checked == 2);
    let nan = gradcheck::check_coords(
        "nan",
        &[f64::NAN],
        &[0],
        Tolerance::default(),
        0,
        &mut |_, d| (d, 0),
    );
    assert!(!nan.pass, "a NaN gradient must fail");
}

fn train_step_bits(threads: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let cfg = ModelConfig {
            c_in: 5,
            conv: ConvBlock::repeat(2, 7, 5),
            recurrent: Some(Recurrent::bilstm(6)),
            fc: vec![5],
            ..ModelConfig::default()
        };
        let mut m = Model::<f32>::new(cfg, 11);
        let (b, t) = (5, 23);
        let mut rng = gradcheck::SplitMix(4);
        let x: Vec<f32> = rng
            .vec(b * t * 5, 1.0)
            .into_iter()
            .map(|v| v as f32)
            .collect();
        let y: Vec<f32> = rng
            .vec(b * t * 2, 1.0)
            .into_iter()
            .map(|v| v as f32)
            .collect();
        let mut ws = m.workspace(b, t);
        let out = m.forward(&mut ws, &x, Mode::Train).to_vec();
        let mut d = vec![0.0f32; out.len()];
        assert!(mse_forward(&out, &y) > 0.0);
        mse_backward(&out, &y, &mut d);
        m.zero_grad();
        m.backward(&mut ws, &d);
        (out, m.grads.clone(), ws.dx().to_vec(), m.state.clone())
    })
}

/// Same seed, same bits with 1 and 2 threads (outputs, every gradient, the input
/// gradient, the running statistics).
#[test]
fn training_step_bits_do_not_depend_on_thread_count() {
    let one = train_step_bits(1);
    let two = train_step_bits(2);
    assert_eq!(one, two);
    assert!(one.1.iter().any(|&g| g != 0.0));
}
