//! Finite-difference proofs of every backward pass, in f64, over random shapes
//! (B 1-4, T 1-40, channels 1-20, hidden 1-20, K in {1, 3, 5, 7}), and every
//! model kind whole (conv blocks or none, LSTM, GRU or RNN, one or two
//! directions, stacked layers, no recurrence, the MLP over a window).
//! Run with `--release`: the model property does thousands of forward passes.

use fivebar::nn::gradcheck::{self, CheckResult, Tolerance};
use fivebar::nn::{
    mse_backward, mse_forward, ConvBlock, HeadKind, KinematicParams, Mode, Model, ModelConfig,
    Recurrent, RecurrentKind, Store,
};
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

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// The kinematic head alone: pooling, IK and FK, starts in the workspace
    /// (scale 1) and mostly beyond reach (scale 8, the smooth extension).
    #[test]
    fn kinematic_head_gradients(seed in any::<u64>(), b in 1usize..=4, t in 1usize..=40, outside in any::<bool>()) {
        let scale = if outside { 8.0 } else { 1.0 };
        assert_all(&gradcheck::check_kinematic_head(seed, b, t, scale, 64, Tolerance::default()));
    }

    /// A whole CNN-BiLSTM with the kinematic head: every parameter tensor and
    /// the input, BatchNorm in training mode (eval for a third of the cases).
    #[test]
    fn kinematic_model_gradients(
        seed in any::<u64>(),
        b in 1usize..=3,
        t in 1usize..=24,
        s in sizes(),
        eval in 0u8..3,
    ) {
        let cfg = ModelConfig {
            out: 2,
            head: HeadKind::Kinematic,
            kinematic: Some(KinematicParams::default()),
            ..describe(Kind::CnnBiLstm, &s)
        };
        let mode = if eval == 0 { Mode::Eval } else { Mode::Train };
        let rows = gradcheck::check_model(seed, cfg, b, t, mode, 12, Tolerance::default()).unwrap();
        assert_all(&rows);
    }
}

/// The model kinds of Table 3 (see `Arch::preset`), each checked whole at
/// random sizes.
#[derive(Clone, Copy, Debug)]
enum Kind {
    /// Conv blocks and one bidirectional LSTM layer (the paper's shape).
    CnnBiLstm,
    /// One direction only.
    CnnLstm,
    /// No conv blocks: the BiLSTM reads the input (its input gradient is the model's).
    BiLstm,
    /// 2 or 3 stacked LSTM layers, one or two directions.
    Stacked,
    /// No recurrence: conv blocks straight to the FC layers.
    Cnn,
    /// The per-step MLP over a centred window of the input.
    Mlp,
    /// Conv blocks and a GRU stack (1 or 2 layers, one or two directions).
    Gru,
    /// Conv blocks and a tanh RNN stack (1 or 2 layers, one or two directions).
    Rnn,
}

/// Sizes drawn for one case; each kind uses the ones it has.
#[derive(Clone, Debug)]
struct Sizes {
    c_in: usize,
    conv: Vec<ConvBlock>,
    hidden: usize,
    layers: usize,
    bidirectional: bool,
    fc: Vec<usize>,
    out: usize,
    window: usize,
}

fn sizes() -> impl Strategy<Value = Sizes> {
    (
        1usize..=6,
        prop::collection::vec((1usize..=8, kernel()), 1..=2),
        1usize..=8,
        2usize..=3,
        any::<bool>(),
        prop::collection::vec(1usize..=8, 0..=2),
        1usize..=3,
        prop_oneof![Just(3usize), Just(5), Just(9)],
    )
        .prop_map(
            |(c_in, conv, hidden, layers, bidirectional, fc, out, window)| Sizes {
                c_in,
                conv: conv
                    .into_iter()
                    .map(|(filters, kernel)| ConvBlock { filters, kernel })
                    .collect(),
                hidden,
                layers,
                bidirectional,
                fc,
                out,
                window,
            },
        )
}

fn describe(kind: Kind, s: &Sizes) -> ModelConfig {
    let rec = |kind, bidirectional, layers| {
        Some(Recurrent {
            kind,
            bidirectional,
            layers,
            hidden: s.hidden,
        })
    };
    let lstm = |bidirectional, layers| rec(RecurrentKind::Lstm, bidirectional, layers);
    let base = ModelConfig {
        c_in: s.c_in,
        window: 1,
        conv: s.conv.clone(),
        recurrent: lstm(true, 1),
        fc: s.fc.clone(),
        out: s.out,
        head: HeadKind::Direct,
        kinematic: None,
    };
    match kind {
        Kind::CnnBiLstm => base,
        Kind::CnnLstm => ModelConfig {
            recurrent: lstm(false, 1),
            ..base
        },
        Kind::BiLstm => ModelConfig {
            conv: vec![],
            ..base
        },
        Kind::Stacked => ModelConfig {
            recurrent: lstm(s.bidirectional, s.layers),
            ..base
        },
        Kind::Cnn => ModelConfig {
            recurrent: None,
            ..base
        },
        Kind::Mlp => ModelConfig {
            window: s.window,
            conv: vec![],
            recurrent: None,
            ..base
        },
        Kind::Gru => ModelConfig {
            recurrent: rec(RecurrentKind::Gru, s.bidirectional, s.layers - 1),
            ..base
        },
        Kind::Rnn => ModelConfig {
            recurrent: rec(RecurrentKind::Rnn, s.bidirectional, s.layers - 1),
            ..base
        },
    }
}

/// Every parameter tensor and the input of `kind` at sizes `s`.
fn check_kind(kind: Kind, s: &Sizes, seed: u64, b: usize, t: usize, eval: bool) {
    let cfg = describe(kind, s);
    let mode = if eval { Mode::Eval } else { Mode::Train };
    let rows = gradcheck::check_model(seed, cfg.clone(), b, t, mode, 12, Tolerance::default())
        .unwrap_or_else(|e| panic!("{kind:?} {cfg:?}: {e}"));
    let m = Model::<f64>::zeroed(cfg).unwrap();
    let params = m
        .tensor_infos()
        .iter()
        .filter(|i| i.store == Store::Param)
        .count();
    assert_eq!(
        rows.len(),
        params + 1,
        "{kind:?}: every parameter tensor and the input"
    );
    assert_all(&rows);
}

macro_rules! kind_properties {
    ($($name:ident => $kind:expr),* $(,)?) => {
    // A fixed generator seed: CI sees the same cases every run. A random one
    // drew the case of `batchnorm_over_two_values_is_judged_at_a_finer_step`.
        proptest! {
            #![proptest_config(ProptestConfig { cases: 16, rng_seed: proptest::test_runner::RngSeed::Fixed(2026), ..ProptestConfig::default() })]
            $(
                #[test]
                fn $name(seed in any::<u64>(), s in sizes(), b in 1usize..=3, t in 1usize..=24, eval in 0u8..3) {
                    check_kind($kind, &s, seed, b, t, eval == 0);
                }
            )*
        }
    };
}

kind_properties! {
    cnn_bilstm_gradients => Kind::CnnBiLstm,
    cnn_lstm_gradients => Kind::CnnLstm,
    bilstm_without_conv_gradients => Kind::BiLstm,
    stacked_lstm_gradients => Kind::Stacked,
    cnn_without_recurrence_gradients => Kind::Cnn,
    mlp_gradients => Kind::Mlp,
    cnn_gru_gradients => Kind::Gru,
    cnn_rnn_gradients => Kind::Rnn,
}

/// The MLP's window layer alone: its backward is the transpose of its forward
/// (`sum(w * y(x))` is linear in x, so the check is exact up to rounding).
#[test]
fn window_layer_gradients() {
    use fivebar::nn::window::Window;
    for (b, t, c, w) in [(1, 1, 1, 3), (2, 4, 3, 5), (3, 7, 2, 9), (1, 12, 4, 1)] {
        let win = Window { c, w };
        let mut rng = gradcheck::SplitMix(b as u64 * 31 + w as u64);
        let mut x = rng.vec(b * t * c, 1.0);
        let wts = rng.vec(b * t * c * w, 1.0);
        let mut y = vec![0.0; wts.len()];
        let mut dx = vec![0.0; x.len()];
        win.backward(&wts, &mut dx, b, t);
        let coords: Vec<usize> = (0..x.len()).collect();
        let r = gradcheck::check_coords(
            "window.input",
            &dx,
            &coords,
            Tolerance::default(),
            0,
            &mut |i, d| {
                x[i] += d;
                win.forward(&x, &mut y, b, t);
                x[i] -= d;
                (y.iter().zip(&wts).map(|(a, b)| a * b).sum(), 0)
            },
        );
        assert_all(&[r]);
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

type StepBits = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

fn train_step_bits(cfg: &ModelConfig, threads: usize) -> StepBits {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut m = Model::<f32>::new(cfg.clone(), 11);
        let (b, t) = (5, 23);
        let mut rng = gradcheck::SplitMix(4);
        let x: Vec<f32> = rng
            .vec(b * t * cfg.c_in, 1.0)
            .into_iter()
            .map(|v| v as f32)
            .collect();
        let y: Vec<f32> = rng
            .vec(b * t * cfg.out, 1.0)
            .into_iter()
            .map(|v| v as f32)
            .collect();
        let side: Vec<f32> = rng
            .vec(b * t * m.side_channels(), 0.3)
            .into_iter()
            .map(|v| v as f32)
            .collect();
        let mut ws = m.workspace(b, t);
        let out = m
            .forward_with_side(&mut ws, &x, &side, Mode::Train)
            .to_vec();
        let mut d = vec![0.0f32; out.len()];
        assert!(mse_forward(&out, &y) > 0.0);
        mse_backward(&out, &y, &mut d);
        m.zero_grad();
        m.backward(&mut ws, &d);
        (out, m.grads.clone(), ws.dx().to_vec(), m.state.clone())
    })
}

/// Same seed, same bits with 1 and 2 threads (outputs, every gradient, the input
/// gradient, the running statistics), for every model kind.
#[test]
fn training_step_bits_do_not_depend_on_thread_count() {
    let s = Sizes {
        c_in: 5,
        conv: ConvBlock::repeat(2, 7, 5),
        hidden: 6,
        layers: 2,
        bidirectional: true,
        fc: vec![5],
        out: 2,
        window: 9,
    };
    let kinematic = |kind| ModelConfig {
        head: HeadKind::Kinematic,
        kinematic: Some(KinematicParams::default()),
        ..describe(kind, &s)
    };
    for (kind, cfg) in [
        Kind::CnnBiLstm,
        Kind::CnnLstm,
        Kind::BiLstm,
        Kind::Stacked,
        Kind::Cnn,
        Kind::Mlp,
        Kind::Gru,
        Kind::Rnn,
    ]
    .map(|k| (k, describe(k, &s)))
    .into_iter()
    .chain([(Kind::CnnBiLstm, kinematic(Kind::CnnBiLstm))])
    {
        let one = train_step_bits(&cfg, 1);
        let two = train_step_bits(&cfg, 2);
        assert!(one == two, "{kind:?}: 1 and 2 threads differ");
        assert!(one.1.iter().any(|&g| g != 0.0), "{kind:?}: no gradient");
        assert!(
            one.2.iter().any(|&g| g != 0.0),
            "{kind:?}: no input gradient"
        );
    }
}

/// The case that failed on a clean clone with a random proptest seed (a
/// CNN-GRU, B = 2, T = 1 in training mode, so BatchNorm normalises two values):
/// conv1.weight missed by 3.4e-8 at the step 1e-4 (rel 5.3e-6) and by 2.8e-10
/// at 3e-5, 2.2e-12 at 1e-5: truncation, not a wrong gradient. The checker now
/// judges a miss again at a tenth of the step; this case must pass with the
/// default tolerance, and a wrong gradient still fails (`the_check_can_fail`).
#[test]
fn batchnorm_over_two_values_is_judged_at_a_finer_step() {
    let s = Sizes {
        c_in: 6,
        conv: vec![
            ConvBlock {
                filters: 2,
                kernel: 7,
            },
            ConvBlock {
                filters: 5,
                kernel: 1,
            },
        ],
        hidden: 1,
        layers: 2,
        bidirectional: true,
        fc: vec![1, 7],
        out: 1,
        window: 9,
    };
    check_kind(Kind::Gru, &s, 58_959_136_870_433_791, 2, 1, false);
}
