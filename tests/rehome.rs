//! Re-homing on simulated trials: small kinematic-head models (two seeds, an
//! ensemble) and a small direct-head model are trained on a block of
//! simulated positions, then restore the reference of trials at other
//! positions from their logs without labels; the ensemble's region is
//! calibrated on validation positions and covers held-out ones; the verdict
//! names a payload or torque the models were not trained on.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use fivebar::cli::rehome::read_one_trial;
use fivebar::data::csv::trial_to_csv;
use fivebar::data::csv::LogFormat;
use fivebar::data::dataset::Preprocess;
use fivebar::data::features::FeatureSet;
use fivebar::data::store::DatasetKind;
use fivebar::data::trial::RawTrial;
use fivebar::nn::HeadKind;
use fivebar::rehome::{self, LabelledStart, Limits, Member, ValidationInfo, Verdict};
use fivebar::robot::experiment::Grid;
use fivebar::robot::experiment::{simulate_positions, simulate_trial};
use fivebar::robot::kinematics::{self, wrap_angle, AssemblyMode, WorkingMode};
use fivebar::robot::profile::Profile;
use fivebar::train::config::{Arch, TrainConfig};
use fivebar::train::trainer::{train, TrainOptions};

fn small_config(head: HeadKind, seed: u64) -> TrainConfig {
    let mut c = TrainConfig {
        epochs: 30,
        batch_size: 4,
        seed,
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

/// The trained model files: two kinematic-head seeds and one direct head.
struct Models {
    _dir: tempfile::TempDir,
    kinematic: Vec<PathBuf>,
    direct: PathBuf,
}

/// A 5 x 2 block of the train grid (x within +-40 mm, y -320..-300 mm).
fn block() -> Vec<(f64, f64)> {
    Grid::Train
        .positions_mm()
        .into_iter()
        .filter(|&(x, y)| x.abs() <= 40.0 && (-320.0..=-300.0).contains(&y))
        .collect()
}

fn models() -> &'static Models {
    static MODELS: OnceLock<Models> = OnceLock::new();
    MODELS.get_or_init(|| {
        let positions = block();
        assert_eq!(positions.len(), 10);
        let ds = simulate_positions(
            &Profile::paper(),
            &positions,
            DatasetKind::Train,
            4,
            5,
            None,
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let fit = |head: HeadKind, seed: u64| {
            let opts = TrainOptions {
                out_dir: dir.path().join(format!("{}-{seed}", head.name())),
                resume: false,
                progress: false,
                label: String::new(),
            };
            train(&ds.trials, &small_config(head, seed), &opts)
                .unwrap()
                .model_path
        };
        Models {
            kinematic: vec![fit(HeadKind::Kinematic, 1), fit(HeadKind::Kinematic, 2)],
            direct: fit(HeadKind::Direct, 1),
            _dir: dir,
        }
    })
}

fn member(p: &Path) -> Member {
    Member::load(p).unwrap()
}

#[test]
fn rehoming_a_simulated_trial() {
    let m = models();
    let profile = Profile::paper();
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
    for (head, file) in [
        (HeadKind::Kinematic, &m.kinematic[0]),
        (HeadKind::Direct, &m.direct),
    ] {
        let mut ms = [member(file)];
        assert_eq!(ms[0].predictor.model.cfg.head, head);
        let r = rehome::rehome(
            &mut ms,
            std::slice::from_ref(&log),
            None,
            None,
            Limits::default(),
        )
        .unwrap();
        assert!(r.head.starts_with(head.name()), "{}", r.head);
        // Without a calibration nobody knows the error: unreliable, said why.
        assert_eq!(r.verdict, Verdict::Unreliable);
        assert!(r.region.is_none());
        assert!(
            r.reasons.len() == 1 && r.reasons[0].starts_with("no calibration"),
            "{:?}",
            r.reasons
        );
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
            assert!(wrap_angle(enc0 + r.encoder_offsets_rad[0][c] - r.theta_rad[c]).abs() < 1e-12);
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
            r.spread_mm
        );
        assert!(
            err[0] < 25.0 && err[1] < 25.0,
            "{head:?}: {r:?} vs {truth:?}"
        );
        assert!(r.spread_mm.iter().all(|s| s.is_finite() && *s >= 0.0));
    }
}

/// Labelled starts of `trials` simulated at `positions` (`k` trials each).
fn labelled(
    members: &mut [Member],
    positions: &[(f64, f64)],
    k: usize,
    seed: u64,
) -> Vec<LabelledStart> {
    let ds = simulate_positions(
        &Profile::paper(),
        positions,
        DatasetKind::Test,
        k,
        seed,
        None,
    )
    .unwrap();
    ds.trials
        .iter()
        .enumerate()
        .map(|(i, t)| LabelledStart {
            position: t.meta.position_index,
            truth_mm: [t.x[0], t.y[0]],
            start: rehome::trial_start(members, t, i).unwrap(),
        })
        .collect()
}

/// `n` positions spread over the block (a fixed low-discrepancy pattern).
fn inside_block(n: usize, shift: f64) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let u = ((i as f64 + shift) * 0.618_033_988_749_895).fract();
            let v = (i as f64 + 0.5) / n as f64;
            (-40.0 + 80.0 * u, -320.0 + 20.0 * v)
        })
        .collect()
}

#[test]
fn an_ensembles_region_calibrated_on_validation_positions_covers_held_out_ones() {
    let m = models();
    let mut ms: Vec<Member> = m.kinematic.iter().map(|p| member(p)).collect();
    let val = labelled(&mut ms, &inside_block(90, 0.3), 2, 41);
    let info = ValidationInfo {
        files: vec!["(simulated)".into()],
        positions: 90,
        trials: val.len(),
        selection_positions: 0,
        profile: None,
    };
    let cal = rehome::calibrate(&ms, &val, info, None).unwrap();
    assert_eq!(cal.validation.selection_positions, 45);
    assert_eq!(cal.models.len(), 2);
    assert_eq!(cal.quantiles[0].k, 1);
    assert_eq!(cal.quantiles[0].groups, 90);
    // The file reads back as written, and refuses other models.
    let text = serde_json::to_string(&cal).unwrap();
    let back = rehome::Calibration::from_json(&text, "cal.json").unwrap();
    assert_eq!(back, cal);
    let e = back
        .check_members(&[member(&m.direct)], "cal.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("cal.json") && e.contains("other models"), "{e}");
    let broken = text.replace("\"version\":1", "\"version\":99");
    assert!(rehome::Calibration::from_json(&broken, "cal.json").is_err());

    // Held-out positions: the point region covers about 95 % of them (120
    // trials: a binomial 95 % range is about 90-99 %; 80 % allows for the
    // calibration's own sampling error on 90 trials).
    let test = labelled(&mut ms, &inside_block(120, 0.7), 1, 43);
    let refs: Vec<&LabelledStart> = test.iter().collect();
    let mut inside = 0;
    let mut radius = 0.0;
    for t in &refs {
        let r = rehome::assess(
            &ms,
            &[&t.start],
            Some(&cal),
            None,
            Limits { max_region_mm: 1e3 },
        )
        .unwrap();
        let g = r.region.unwrap();
        let e = [r.start_mm[0] - t.truth_mm[0], r.start_mm[1] - t.truth_mm[1]];
        inside += ((e[0] / g.ellipse_mm[0]).hypot(e[1] / g.ellipse_mm[1]) <= 1.0) as usize;
        radius += g.ellipse_mm[0].max(g.ellipse_mm[1]);
        assert_eq!(r.verdict, Verdict::Ok, "{:?}", r.reasons);
    }
    let coverage = inside as f64 / refs.len() as f64;
    eprintln!(
        "coverage {coverage:.3}, mean radius {:.2} mm, measure {}",
        radius / refs.len() as f64,
        cal.measure
    );
    assert!((0.8..=1.0).contains(&coverage), "coverage {coverage}");
    // A region of zero size covers nothing: the check above can fail.
    let mut zero = cal.clone();
    zero.quantiles[0].point = 1e-9;
    let covered = refs
        .iter()
        .filter(|t| {
            let r = rehome::assess(&ms, &[&t.start], Some(&zero), None, Limits::default()).unwrap();
            let g = r.region.unwrap();
            let e = [r.start_mm[0] - t.truth_mm[0], r.start_mm[1] - t.truth_mm[1]];
            (e[0] / g.ellipse_mm[0]).hypot(e[1] / g.ellipse_mm[1]) <= 1.0
        })
        .count();
    assert_eq!(covered, 0);

    // A tight limit makes the same answer unreliable, with the reason.
    let r = rehome::assess(
        &ms,
        &[&test[0].start],
        Some(&cal),
        None,
        Limits {
            max_region_mm: 1e-3,
        },
    )
    .unwrap();
    assert_eq!(r.verdict, Verdict::Unreliable);
    assert!(r.region_too_wide);
    assert!(
        r.reasons[0].contains("beyond the limit of 0.00 mm"),
        "{:?}",
        r.reasons
    );
}

#[test]
fn a_payload_or_torque_the_models_were_not_trained_on_is_unreliable() {
    let m = models();
    let mut ms: Vec<Member> = m.kinematic.iter().map(|p| member(p)).collect();
    let mut heavy = Profile::paper();
    heavy.payload.mass_kg = 3.2;
    let mut strong = Profile::paper();
    strong.drive.command_torque_nm = 2.5;
    for (profile, says) in [
        (Profile::paper(), None),
        (heavy, Some("force per joint acceleration")),
        (strong, Some("commanded tau1 -2.500 N m")),
    ] {
        let trial = simulate_trial(&profile, 0, 0, (10.0, -310.0), 7).unwrap();
        let r = rehome::rehome(&mut ms, &[trial], None, None, Limits::default()).unwrap();
        let data: Vec<&String> = r
            .reasons
            .iter()
            .filter(|s| !s.starts_with("no calibration"))
            .collect();
        match says {
            None => assert!(data.is_empty(), "{data:?}"),
            Some(s) => assert!(data.iter().any(|r| r.contains(s)), "{s}: {data:?}"),
        }
    }
}
