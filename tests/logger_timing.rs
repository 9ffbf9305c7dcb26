//! Logs as real loggers record them, against a committed reference model
//! (`fixtures/reference-full/model_12.safetensors`, trained on 1 kHz simulated
//! trials): jittered time stamps are put back on their grid, a faster log is
//! brought down to the model's rate, and what the preprocessing cannot undo is
//! named in a warning.

mod common;

use common::{fivebar, run_ok, stderr};
use fivebar::data::logger::LoggerEffects;
use fivebar::data::trial::RawTrial;
use fivebar::infer::Predictor;
use fivebar::robot::experiment::simulate_trial;
use fivebar::robot::profile::Profile;
use std::path::Path;

const MODEL: &str = "fixtures/reference-full/model_12.safetensors";

fn trials(profile: &Profile) -> Vec<RawTrial> {
    [(10.0, -310.0), (-170.0, -250.0), (120.0, -380.0)]
        .iter()
        .enumerate()
        .map(|(i, &p)| simulate_trial(profile, i, 0, p, 40 + i as u64).unwrap())
        .collect()
}

fn predict(p: &mut Predictor, trials: &[RawTrial]) -> Vec<f64> {
    p.predict_trials(trials, 8).unwrap().xy
}

/// RMS error of the predictions against the trials' labels, mm.
fn rmse(p: &mut Predictor, trials: &[RawTrial]) -> f64 {
    let out = p.predict_trials(trials, 8).unwrap();
    let d = max_diff(&out.xy, &out.seqs.targets);
    assert!(d.is_finite());
    let ss: f64 = out
        .xy
        .iter()
        .zip(&out.seqs.targets)
        .map(|(a, b)| (a - b) * (a - b))
        .sum();
    (ss / out.xy.len() as f64).sqrt()
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
}

#[test]
fn jittered_stamps_predict_as_the_clean_log_does() {
    let mut p = Predictor::load(Path::new(MODEL)).unwrap();
    let clean = trials(&Profile::paper());
    let want = predict(&mut p, &clean);
    for jitter in [0.05, 0.25] {
        let fx = LoggerEffects {
            jitter,
            ..Default::default()
        };
        let jit: Vec<RawTrial> = clean.iter().map(|t| fx.apply(t, 7)).collect();
        assert_ne!(jit[0].time, clean[0].time);
        let got = predict(&mut p, &jit);
        assert!(
            max_diff(&got, &want) < 1e-6,
            "jitter {jitter}: {} mm",
            max_diff(&got, &want)
        );
        assert!(jit.iter().all(|t| p.timing_warnings(t).is_empty()));
    }
}

#[test]
fn a_faster_log_is_brought_to_the_model_rate() {
    let mut p = Predictor::load(Path::new(MODEL)).unwrap();
    assert_eq!(
        p.preprocess.rate_hz,
        Some(1000.0),
        "a simulated model's legacy rate"
    );
    let clean = trials(&Profile::paper());
    let want = rmse(&mut p, &clean);
    let mut fast = Profile::paper();
    fast.trial.record_rate_hz = 4000.0;
    fast.trial.integration_rate_hz = 20000.0;
    let fast = trials(&fast);
    assert_eq!(fast[0].len(), 600);
    assert!(fast.iter().all(|t| p.timing_warnings(t).is_empty()));
    // The same starts recorded 4x faster (other noise draws): decimated with a
    // low-pass, they score as the 1 kHz trials do; read as recorded, they do not.
    let got = rmse(&mut p, &fast);
    p.preprocess.rate_hz = None;
    let raw = rmse(&mut p, &fast);
    eprintln!("RMSE clean {want:.3} mm, 4 kHz {got:.3} mm, 4 kHz unconverted {raw:.3} mm");
    assert!(got < 1.5 * want, "{got} vs {want} mm");
    assert!(raw > got, "{raw} vs {got} mm");
}

#[test]
fn what_is_not_undone_is_named() {
    let p = Predictor::load(Path::new(MODEL)).unwrap();
    let clean = trials(&Profile::paper());
    assert!(p.timing_warnings(&clean[0]).is_empty());
    let mut slow = Profile::paper();
    slow.trial.record_rate_hz = 500.0;
    let slow = trials(&slow);
    let w = p.timing_warnings(&slow[0]);
    assert!(w.len() == 1 && w[0].contains("500 Hz is below"), "{w:?}");
    let dropped = LoggerEffects {
        drop: 0.05,
        ..Default::default()
    }
    .apply(&clean[1], 3);
    let w = p.timing_warnings(&dropped);
    assert!(w.iter().any(|m| m.contains("missing")), "{w:?}");
    let line = fivebar::data::timing::summary_warning(
        p.timing.as_ref(),
        p.preprocess.rate_hz,
        p.preprocess.duration_s,
        &slow,
        "slow.csv",
    )
    .unwrap();
    assert!(
        line.starts_with("warning: slow.csv: 3 of 3 trials lie outside"),
        "{line}"
    );
}

/// `predict` with a model file from before the record (trained on the built-in
/// paper profile) names a force bias and extra noise, and stays quiet on the
/// clean log.
#[test]
fn predict_names_a_force_bias_and_more_noise() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let data = d.join("data");
    run_ok(&mut fivebar([
        "simulate",
        "--out",
        data.to_str().unwrap(),
        "--seed",
        "5",
        "--train-trials",
        "1",
    ]));
    let test = data.join("test.safetensors");
    let xy = d.join("xy.csv");
    let predict = |input: &Path| {
        let args = ["predict", "--model", MODEL, "--input"];
        let out = run_ok(fivebar(args).arg(input).arg("--out").arg(&xy));
        stderr(&out)
    };
    assert!(!predict(&test).contains("warning: "), "{}", predict(&test));
    for (flag, value, said) in [
        ("--bias-fx", "0.2", "a force bias of about +0.2"),
        ("--noise-rms", "0.035", "Fy noise"),
    ] {
        let out = d.join(format!("{}.safetensors", &flag[2..]));
        run_ok(&mut fivebar([
            "perturb",
            "--data",
            test.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            flag,
            value,
        ]));
        let err = predict(&out);
        assert!(
            err.contains("warning: ") && err.contains(said),
            "{flag}: {err}"
        );
    }
}

/// A model trained with `[augment]` (a cut-down run on a few trials) keeps
/// the ranges in its data record, the checks widen to them, and the run has
/// the same bits twice (the draws are seeded per trial). The record also holds
/// the inputs' ranges.
#[test]
fn a_model_trained_on_loggers_is_checked_against_what_it_saw() {
    use fivebar::data::timing::LoggerRanges;
    use fivebar::train::augment::decimate;
    use fivebar::{train, TrainConfig, TrainOptions};
    let profile = Profile::paper();
    let data: Vec<RawTrial> = (0..8)
        .map(|i| {
            let p = (-100.0 + 25.0 * i as f64, -300.0 - 5.0 * i as f64);
            simulate_trial(&profile, i, 0, p, 90 + i as u64).unwrap()
        })
        .collect();
    let mut cfg = TrainConfig {
        epochs: 1,
        batch_size: 2,
        augment: Some(LoggerRanges::default()),
        ..Default::default()
    };
    cfg.data.seq_len = 32;
    cfg.model.hidden = 4;
    let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("logger_augment");
    let _ = std::fs::remove_dir_all(&root);
    let run = |name: &str| {
        let opts = TrainOptions {
            out_dir: root.join(name),
            resume: false,
            progress: false,
            label: String::new(),
        };
        train(&data, &cfg, &opts).unwrap().model_path
    };
    let (a, b) = (run("a"), run("b"));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let p = Predictor::load(&a).unwrap();
    let record = p.timing.as_ref().expect("a data record");
    assert_eq!(record.augmented, Some(LoggerRanges::default()));
    assert!((p.preprocess.rate_hz.unwrap() - 1000.0).abs() < 1e-6);
    let t = &data[0];
    let says = |t: &RawTrial| p.timing_warnings(t).join("; ");
    assert_eq!(says(t), "");
    // 250 Hz was trained on, 125 Hz was not.
    assert_eq!(says(&decimate(t, 4)), "");
    let slow = says(&decimate(t, 8));
    assert!(
        slow.contains("sample rate 125 Hz is below the slowest the model was trained on (250 Hz)"),
        "{slow}"
    );
    // A bias inside the trained +-0.6 N is not named; one beyond it is.
    let bias = |b: f64| {
        LoggerEffects {
            bias_n: [b, 0.0],
            ..Default::default()
        }
        .apply(t, 1)
    };
    assert_eq!(says(&bias(0.5)), "");
    assert!(
        says(&bias(1.0)).contains("Fx reads"),
        "{}",
        says(&bias(1.0))
    );
    // The inputs' ranges: a torque the model was not trained on is named.
    assert!(record.inputs.is_some());
    let mut strong = t.clone();
    strong.tau1.iter_mut().for_each(|v| *v *= 1.25);
    let w = says(&strong);
    assert!(
        w.starts_with("commanded tau1") && w.contains("not trained on"),
        "{w}"
    );
}
