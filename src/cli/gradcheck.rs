//! `fivebar gradcheck`: the finite-difference checks of every layer and of the
//! whole model, in f64 on the same generic code training runs in f32.

use crate::nn::gradcheck::{self, CheckResult, Tolerance};
use crate::nn::{Mode, ModelConfig};
use anyhow::bail;

/// Arguments of `fivebar gradcheck`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar gradcheck --seed 7 --max-coords 32\n\n\
Prints one row per layer and per model kind (max absolute error, max relative error,\n\
pass/fail) and exits non-zero if any check fails."
)]
pub struct GradcheckArgs {
    /// Seed of the random parameters, inputs and loss weights.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// At most this many coordinates per tensor (random ones when larger).
    #[arg(long, default_value_t = 24)]
    pub max_coords: usize,
    /// Relative tolerance.
    #[arg(long, default_value_t = 1e-6)]
    pub rel: f64,
    /// Absolute floor of the tolerance.
    #[arg(long, default_value_t = 1e-8)]
    pub abs: f64,
    /// Central-difference step h (extrapolated from h and h/2; retried at
    /// h/10 and h/100 next to a ReLU kink).
    #[arg(long, default_value_t = 1e-4)]
    pub step: f64,
}

/// Runs every check and prints the table.
pub fn run(args: GradcheckArgs) -> anyhow::Result<()> {
    let tol = Tolerance {
        step: args.step,
        rel: args.rel,
        abs: args.abs,
    };
    let (s, mc) = (args.seed, args.max_coords);
    let small = ModelConfig {
        conv: crate::nn::ConvBlock::repeat(2, 8, 5),
        recurrent: Some(crate::nn::Recurrent::bilstm(7)),
        fc: vec![9],
        ..ModelConfig::default()
    };
    let mut rows: Vec<CheckResult> = Vec::new();
    let mut add = |name: &str, parts: Vec<CheckResult>| {
        rows.push(CheckResult::summary(name, &parts));
    };
    for (name, parts) in [
        (
            "Linear (n 37, 13 -> 9)",
            gradcheck::check_linear(s, 37, 13, 9, mc, tol),
        ),
        (
            "Conv1D (B 3, T 21, 7 -> 5, K 5)",
            gradcheck::check_conv1d(s, 3, 21, 7, 5, 5, mc, tol),
        ),
        (
            "BatchNorm1d train (n 60, C 6)",
            gradcheck::check_batchnorm(s, 60, 6, true, mc, tol),
        ),
        (
            "BatchNorm1d eval (n 60, C 6)",
            gradcheck::check_batchnorm(s, 60, 6, false, mc, tol),
        ),
        ("ReLU (n 50)", gradcheck::check_relu(s, 50, tol)),
    ] {
        add(name, parts);
    }
    // Each recurrent layer one-way and bidirectional, at the same sizes.
    type RecurrentCheck =
        fn(u64, usize, usize, usize, usize, bool, usize, Tolerance) -> Vec<CheckResult>;
    let layers: [(&str, RecurrentCheck); 3] = [
        ("LSTM", gradcheck::check_lstm),
        ("GRU", gradcheck::check_gru),
        ("RNN", gradcheck::check_rnn),
    ];
    for (kind, check) in layers {
        add(
            &format!("{kind} forward (B 2, T 13, 5 -> 6)"),
            check(s, 2, 13, 5, 6, false, mc, tol),
        );
        add(
            &format!("Bi{kind} (B 2, T 13, 5 -> 2x6)"),
            check(s, 2, 13, 5, 6, true, mc, tol),
        );
    }
    let model = |cfg, b, t, mode| gradcheck::check_model(s, cfg, b, t, mode, mc, tol);
    for (name, parts) in [
        ("MSE loss (n 40)", gradcheck::check_mse(s, 40, tol)),
        (
            "Kinematic head (B 3, T 17)",
            gradcheck::check_kinematic_head(s, 3, 17, 1.0, mc, tol),
        ),
        (
            "Kinematic head, outside (B 3, T 17)",
            gradcheck::check_kinematic_head(s, 3, 17, 8.0, mc, tol),
        ),
        (
            "Model train (B 3, T 19)",
            model(small.clone(), 3, 19, Mode::Train)?,
        ),
        (
            "Model eval (B 3, T 19)",
            model(small.clone(), 3, 19, Mode::Eval)?,
        ),
        (
            "Paper model train (B 2, T 12)",
            model(ModelConfig::default(), 2, 12, Mode::Train)?,
        ),
    ] {
        add(name, parts);
    }
    // The other model kinds (`Arch::preset`, Table 3), whole, at small sizes.
    use crate::nn::RecurrentKind::{Gru, Lstm, Rnn};
    let rec = |kind, bidirectional, layers| {
        Some(crate::nn::Recurrent {
            kind,
            bidirectional,
            layers,
            hidden: 5,
        })
    };
    let lstm = |bidirectional, layers| rec(Lstm, bidirectional, layers);
    let kinds = [
        (
            "CNN-LSTM one-way (B 2, T 11)",
            ModelConfig {
                recurrent: lstm(false, 1),
                ..small.clone()
            },
        ),
        (
            "BiLSTM, no conv (B 2, T 11)",
            ModelConfig {
                conv: vec![],
                ..small.clone()
            },
        ),
        (
            "CNN-BiLSTM 2 layers (B 2, T 11)",
            ModelConfig {
                recurrent: lstm(true, 2),
                ..small.clone()
            },
        ),
        (
            "CNN, no recurrence (B 2, T 11)",
            ModelConfig {
                recurrent: None,
                ..small.clone()
            },
        ),
        (
            "CNN-BiGRU (B 2, T 11)",
            ModelConfig {
                recurrent: rec(Gru, true, 1),
                ..small.clone()
            },
        ),
        (
            "CNN-RNN 2 layers (B 2, T 11)",
            ModelConfig {
                recurrent: rec(Rnn, false, 2),
                ..small.clone()
            },
        ),
        (
            "CNN-BiLSTM, kinematic (B 2, T 11)",
            ModelConfig {
                head: crate::nn::HeadKind::Kinematic,
                kinematic: Some(crate::nn::KinematicParams::default()),
                ..small.clone()
            },
        ),
        (
            "MLP, window 5 (B 2, T 11)",
            ModelConfig {
                window: 5,
                conv: vec![],
                recurrent: None,
                fc: vec![9, 7],
                ..small.clone()
            },
        ),
    ];
    for (name, cfg) in kinds {
        add(name, model(cfg, 2, 11, Mode::Train)?);
    }
    println!(
        "{:<34} {:>8} {:>8} {:>12} {:>12}  result",
        "check", "coords", "skipped", "max abs", "max rel"
    );
    for r in &rows {
        println!(
            "{:<34} {:>8} {:>8} {:>12.3e} {:>12.3e}  {}",
            r.name,
            r.checked,
            r.skipped,
            r.max_abs,
            r.max_rel,
            if r.pass { "pass" } else { "FAIL" }
        );
    }
    let failed: Vec<&str> = rows
        .iter()
        .filter(|r| !r.pass)
        .map(|r| r.name.as_str())
        .collect();
    if !failed.is_empty() {
        bail!(
            "{} gradient check(s) failed: {}",
            failed.len(),
            failed.join(", ")
        );
    }
    println!(
        "all {} checks passed (|analytic - fd| <= {:e} * max(|analytic|, |fd|) + {:e})",
        rows.len(),
        tol.rel,
        tol.abs
    );
    Ok(())
}
