//! The payload x torque sweep on a tiny grid: every job runs, shards cover the
//! jobs and give the same results as one run, a finished job is kept, merge
//! refuses while a result is missing (naming it), and the table, JSON and
//! heat maps come out with a row per condition.

use std::path::Path;

use fivebar::eval::sweep::{self, Job, SweepSpec};
use fivebar::train::config::{Arch, TrainConfig};

fn floor_stub(
    p: &fivebar::robot::profile::Profile,
) -> Result<[f64; 2], Box<dyn std::error::Error + Send + Sync>> {
    // Not a floor: a number that depends on the condition, to check it is
    // carried into its row and refreshed on resume.
    Ok([p.payload.mass_kg, p.drive.command_torque_nm])
}

fn tiny(payloads: Vec<f64>, torques: Vec<f64>) -> SweepSpec {
    let mut s = SweepSpec::quick(payloads, torques);
    s.train_positions = vec![(30.0, -300.0), (-10.0, -320.0), (150.0, -320.0)];
    s.test_positions = vec![(10.0, -310.0), (-30.0, -330.0)];
    s.trials_per_position = 2;
    s.data_seed = 5;
    let mut t = TrainConfig {
        epochs: 2,
        batch_size: 3,
        ..Default::default()
    };
    t.data.seq_len = 32;
    t.model = Arch {
        conv: fivebar::nn::ConvBlock::repeat(1, 4, 3),
        hidden: 4,
        fc: vec![4],
        ..Arch::default()
    };
    s.train = t;
    s.progress = false;
    s.bootstrap.replicates = 200;
    // The floor is tested in tests/floor.rs; here a stub stands in for it.
    s.floor = None;
    s
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap()
}

#[test]
fn shards_resume_and_merge() {
    let spec = tiny(vec![1.6, 3.2], vec![2.0]);
    let all = sweep::jobs(&spec);
    assert_eq!(all, [Job::Condition(0), Job::Condition(1), Job::Mixed]);

    // Slices of two shards into one folder.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path();
    sweep::run(&spec, out, &sweep::shard(&all, 1, 2)).unwrap();
    let e = sweep::merge(&spec, out).unwrap_err().to_string();
    assert!(
        e.contains("payload-1.6kg_torque-2nm") && e.contains("mixed") && !e.contains("3.2kg"),
        "{e}"
    );
    sweep::run(&spec, out, &sweep::shard(&all, 0, 2)).unwrap();
    let r = sweep::merge(&spec, out).unwrap();
    assert_eq!(r.conditions.len(), 2);
    assert_eq!(r.mixed.scores.len(), 2);
    // The base condition's own model is the default model; the other is not.
    assert!(r.conditions[0].own_is_default);
    assert_eq!(r.conditions[0].own_model, r.conditions[0].default_model);
    assert!(!r.conditions[1].own_is_default);
    assert_ne!(r.conditions[1].own_model, r.conditions[1].default_model);
    for c in &r.conditions {
        for s in [&c.default_model, &c.own_model] {
            assert_eq!(s.sequences, 2);
            for a in 0..2 {
                assert!(s.rmse_mm[a].is_finite() && s.rmse_mm[a] > 0.0);
                assert!(
                    s.rmse_ci95_mm[a][0] <= s.rmse_mm[a] && s.rmse_mm[a] <= s.rmse_ci95_mm[a][1]
                );
            }
        }
        assert!(c.floor_mm.is_none());
        assert_eq!(c.train_sequences, 6);
    }
    assert_eq!(r.mixed.pooled.sequences, 4);
    assert_eq!(r.mixed.train_sequences, 6);
    let md = read(&out.join("sweep.md"));
    assert!(
        md.contains("| 3.2 | 2 |") && md.contains("(= default)"),
        "{md}"
    );
    assert!(out.join("figures/sweep_rmse.png").exists());
    assert!(out.join("figures/sweep_rmse.svg").exists());
    let json: serde_json::Value = serde_json::from_str(&read(&out.join("sweep.json"))).unwrap();
    assert_eq!(json["conditions"].as_array().unwrap().len(), 2);

    // One run of every job in a fresh folder gives the same numbers.
    let dir2 = tempfile::tempdir().unwrap();
    sweep::run(&spec, dir2.path(), &all).unwrap();
    let r2 = sweep::merge(&spec, dir2.path()).unwrap();
    for (a, b) in r2.conditions.iter().zip(&r.conditions) {
        assert_eq!(
            (
                a.condition,
                &a.default_model,
                &a.own_model,
                a.own_final_train_loss
            ),
            (
                b.condition,
                &b.default_model,
                &b.own_model,
                b.own_final_train_loss
            )
        );
    }
    assert_eq!(r2.mixed.scores, r.mixed.scores);

    // A finished job is kept (its result file is not rewritten) and a floor
    // added later fills the column without retraining.
    let path = out.join("conditions/payload-3.2kg_torque-2nm/result.json");
    let before = read(&path);
    sweep::run(&spec, out, &all).unwrap();
    assert_eq!(read(&path), before);
    let mut with_floor = spec.clone();
    with_floor.floor = Some(floor_stub);
    sweep::run(&with_floor, out, &all).unwrap();
    let r3 = sweep::merge(&with_floor, out).unwrap();
    assert_eq!(r3.conditions[1].floor_mm, Some([3.2, 2.0]));
    assert_eq!(r3.conditions[1].own_model, r.conditions[1].own_model);
    assert!(read(&out.join("sweep.md")).contains("| 3.20000 | 2.00000 |"));
}

#[test]
fn a_changed_spec_is_not_taken_for_a_finished_one() {
    let spec = tiny(vec![3.2], vec![2.5]);
    let dir = tempfile::tempdir().unwrap();
    sweep::run(&spec, dir.path(), &sweep::jobs(&spec)).unwrap();
    sweep::merge(&spec, dir.path()).unwrap();
    let mut other = spec.clone();
    other.train.epochs = 3;
    let e = sweep::merge(&other, dir.path()).unwrap_err().to_string();
    assert!(e.contains("2 job(s) have no result"), "{e}");
}
