//! `fivebar rehome` on a simulated trial: a small kinematic-head model and a
//! small direct-head model are trained on a few simulated positions, then
//! restore the reference of a trial at another position from its log without
//! labels.

use fivebar::cli::rehome::{read_one_trial, rehome};
use fivebar::data::csv::trial_to_csv;
use fivebar::data::csv::LogFormat;
use fivebar::data::dataset::Preprocess;
use fivebar::data::features::FeatureSet;
use fivebar::data::trial::RawTrial;
use fivebar::infer::Predictor;
use fivebar::nn::HeadKind;
use fivebar::robot::experiment::Grid;
use fivebar::robot::experiment::{simulate_positions, simulate_trial};
use fivebar::robot::kinematics::{self, wrap_angle, AssemblyMode, WorkingMode};
use fivebar::robot::profile::Profile;
use fivebar::train::config::{Arch, TrainConfig};
use fivebar::train::trainer::{train, TrainOptions};
use std::path::Path;

fn small_config(head: HeadKind) -> TrainConfig {
    let mut c = TrainConfig {
        epochs: 30,
        batch_size: 4,
        ..Default::default()
    };
    c.data = Preprocess {
        seq_len: 48,
        features: FeatureSet::Twelve,
        ..Preprocess::default()
    };
    c.model = Arch {
        conv: fivebar::nn::ConvBlock::repeat(1, 6, 3),
        hidden: 8,
        fc: vec![8],
        head,
        ..Arch::default()
    };
    c.optim.learning_rate = 1e-2;
    c
}

/// The log of a trial as a robot that lost its reference writes it: no x, y.
fn unlabelled_csv(t: &RawTrial) -> String {
    let text = trial_to_csv(t);
    let mut out = String::new();
    for line in text.lines() {
        if line.starts_with('#') {
            continue;
        }
        let cells: Vec<&str> = line.split(',').collect();
        out.push_str(&cells[..7].join(","));
        out.push('\n');
    }
    out
}

fn model(dir: &Path, head: HeadKind, trials: &[RawTrial]) -> Predictor {
    let opts = TrainOptions {
        out_dir: dir.join(head.name()),
        resume: false,
        progress: false,
        label: String::new(),
    };
    let run = train(trials, &small_config(head), &opts).unwrap();
    Predictor::load(&run.model_path).unwrap()
}

#[test]
fn rehoming_a_simulated_trial() {
    let profile = Profile::paper();
    // A 5 x 2 block of the train grid, 4 trials each.
    let positions: Vec<(f64, f64)> = Grid::Train
        .positions_mm()
        .into_iter()
        .filter(|&(x, y)| x.abs() <= 40.0 && (-320.0..=-300.0).contains(&y))
        .collect();
    assert_eq!(positions.len(), 10);
    let ds = simulate_positions(
        &profile,
        &positions,
        fivebar::data::store::DatasetKind::Train,
        4,
        5,
        None,
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    // A test position inside the block, not on the grid.
    let trial = simulate_trial(&profile, 0, 0, (10.0, -310.0), 99).unwrap();
    let path = dir.path().join("lost.csv");
    std::fs::write(&path, unlabelled_csv(&trial)).unwrap();
    let log = read_one_trial(&path, &LogFormat::default()).unwrap();
    assert_eq!(
        (log.enc1.clone(), log.fx.clone()),
        (trial.enc1.clone(), trial.fx.clone())
    );
    assert!(!log.is_labelled(), "labels are absent");

    let g = profile.kinematic_geometry();
    let truth = [trial.meta.start_x_mm, trial.meta.start_y_mm];
    let q_true = kinematics::inverse(
        &g,
        [truth[0] * 1e-3, truth[1] * 1e-3],
        WorkingMode::ELBOWS_OUT,
    )
    .unwrap();
    for head in [HeadKind::Kinematic, HeadKind::Direct] {
        let mut p = model(dir.path(), head, &ds.trials);
        assert_eq!(p.model.cfg.head, head);
        let r = rehome(&mut p, &log).unwrap();
        assert_eq!(r.head, head.name());
        // The angles are the start's IK and the start their FK.
        let q = kinematics::inverse(
            &g,
            [r.start_mm[0] * 1e-3, r.start_mm[1] * 1e-3],
            WorkingMode::ELBOWS_OUT,
        )
        .unwrap();
        assert!(wrap_angle(q.t1 - r.theta_rad[0]).abs() < 1e-9, "{r:?}");
        assert!(wrap_angle(q.t4 - r.theta_rad[1]).abs() < 1e-9, "{r:?}");
        let (pf, _) =
            kinematics::forward(&g, r.theta_rad[0], r.theta_rad[1], AssemblyMode::Minus).unwrap();
        assert!((pf[0] * 1e3 - r.start_mm[0]).abs() < 1e-6);
        // Offsets restore the absolute angles from the readings.
        for c in 0..2 {
            let enc0 = [log.enc1[0], log.enc2[0]][c];
            assert!(wrap_angle(enc0 + r.encoder_offsets_rad[c] - r.theta_rad[c]).abs() < 1e-12);
        }
        // A trained model lands near the true start: within 25 mm on a block
        // 80 x 20 mm wide (an untrained or broken one is off by the block).
        let err = [
            (r.start_mm[0] - truth[0]).abs(),
            (r.start_mm[1] - truth[1]).abs(),
        ];
        let derr = [
            wrap_angle(r.theta_rad[0] - q_true.t1).abs(),
            wrap_angle(r.theta_rad[1] - q_true.t4).abs(),
        ];
        eprintln!(
            "{}: start {:?} mm vs true {truth:?}, error {err:?} mm, angle error {derr:?} rad, spread {:?}",
            head.name(),
            r.start_mm,
            r.uncertainty
        );
        assert!(
            err[0] < 25.0 && err[1] < 25.0,
            "{head:?}: {r:?} vs {truth:?}"
        );
        assert!(r
            .uncertainty
            .start_mm
            .iter()
            .all(|s| s.is_finite() && *s >= 0.0));
    }
}

#[test]
fn logs_it_cannot_use_are_refused_with_a_reason() {
    let dir = tempfile::tempdir().unwrap();
    let two = dir.path().join("two.csv");
    std::fs::write(
        &two,
        "trial,time,tau1,tau4,Fx,Fy,enc1,enc2\n0,0,0,0,0,0,0,0\n0,1,0,0,0,0,0,0\n1,0,0,0,0,0,0,0\n",
    )
    .unwrap();
    let e = format!(
        "{:#}",
        read_one_trial(&two, &LogFormat::default()).unwrap_err()
    );
    assert!(e.contains("2 trials"), "{e}");
    let short = dir.path().join("a.csv");
    std::fs::write(&short, "time,tau1,tau4,Fx,Fy,enc1\n0,0,0,0,0,0\n").unwrap();
    let e = format!(
        "{:#}",
        read_one_trial(&short, &LogFormat::default()).unwrap_err()
    );
    assert!(e.contains("a.csv") && e.contains("enc2"), "{e}");
}
