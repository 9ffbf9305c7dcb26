//! One seed rule (src/seed.rs): `fivebar simulate --seed S` and `fivebar
//! reproduce` with data seed S build the same training set and test draws, bit
//! for bit, so a published model can be re-evaluated on its own test draws;
//! reproduce reuses a folder simulate wrote; and zero trials or draws are
//! refused instead of writing empty sets.

use std::path::Path;
use std::process::Command;

use clap::Parser;
use fivebar::cli::{Cli, Command as Sub};
use fivebar::data::features::FeatureSet;
use fivebar::eval::pipeline::{reproduce, test_draw_file, Protocol, RowSpec};
use fivebar::train::config::TrainConfig;

const FIVEBAR: &str = env!("CARGO_BIN_EXE_fivebar");

fn files(draws: usize) -> Vec<String> {
    let mut v = vec!["train.safetensors".to_string()];
    v.extend((0..draws).map(test_draw_file));
    v
}

fn simulate(args: &[&str], out: &Path) -> std::process::Output {
    Command::new(FIVEBAR)
        .arg("simulate")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn simulate_and_reproduce_write_the_same_sets() {
    let dir = tempfile::tempdir().unwrap();
    // The paper's grids with one training trial per position, two test draws,
    // one small training run (the data are what is compared).
    let mut p = Protocol::quick();
    p.mode = fivebar::eval::ProtocolMode::Custom;
    p.trials_per_position = 1;
    p.test_draws = 2;
    p.data_seed = 77;
    p.train = TrainConfig {
        epochs: 1,
        ..Default::default()
    };
    p.rows = vec![RowSpec::paper_model(FeatureSet::Two, 1)];
    p.progress = false;
    let a = dir.path().join("a");
    reproduce(&p, &a).unwrap();

    let b = dir.path().join("b");
    let out = simulate(
        &["--seed", "77", "--train-trials", "1", "--test-draws", "2"],
        &b,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in files(2) {
        let (x, y) = (
            std::fs::read(a.join("data").join(&f)).unwrap(),
            std::fs::read(b.join(&f)).unwrap(),
        );
        assert!(x == y, "{f}: reproduce and simulate differ");
    }
    // The two draws and the training set are different data.
    let t0 = std::fs::read(b.join("test.safetensors")).unwrap();
    let t1 = std::fs::read(b.join("test_1.safetensors")).unwrap();
    assert_ne!(t0, t1);
    let d0 = fivebar::data::store::Dataset::read(&b.join("test.safetensors")).unwrap();
    let d1 = fivebar::data::store::Dataset::read(&b.join("test_1.safetensors")).unwrap();
    assert_eq!(d0.seed, fivebar::seed::test_draw_seed(77, 0));
    assert_eq!(d1.seed, fivebar::seed::test_draw_seed(77, 1));
    assert_eq!(d0.trials.len(), 126);
    assert_ne!(d0.trials[0].fx, d1.trials[0].fx);

    // reproduce on a data/ folder simulate wrote simulates nothing.
    let c = dir.path().join("c");
    std::fs::create_dir_all(c.join("data")).unwrap();
    for f in files(2) {
        std::fs::copy(b.join(&f), c.join("data").join(&f)).unwrap();
    }
    let r = reproduce(&p, &c).unwrap();
    for stage in ["simulate train", "simulate test 0", "simulate test 1"] {
        assert_eq!(r.run.wall_time_s[stage], 0.0, "{stage}");
    }
}

#[test]
fn simulate_and_reproduce_share_their_default_data_seed() {
    let Sub::Simulate(s) = Cli::parse_from(["fivebar", "simulate", "--out", "x"]).command else {
        panic!("not simulate");
    };
    assert_eq!(s.seed, Protocol::full().data_seed);
    assert_eq!(s.seed, fivebar::seed::DEFAULT_DATA_SEED);
    assert_eq!((s.train_trials, s.test_trials, s.test_draws), (50, 1, 1));
}

#[test]
fn zero_trials_or_draws_are_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    for (arg, needle) in [
        ("--train-trials", "empty training set"),
        ("--test-trials", "empty test sets"),
        ("--test-draws", "draw 0 is the test set"),
    ] {
        let out_dir = dir.path().join(arg.trim_start_matches('-'));
        let out = simulate(&[arg, "0"], &out_dir);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{arg} 0 accepted");
        assert!(
            err.contains(&format!("{arg} 0")) && err.contains(needle),
            "{arg}: {err}"
        );
        assert!(!out_dir.join("train.safetensors").exists());
    }
    let out = Command::new(FIVEBAR)
        .args([
            "reproduce",
            "--quick",
            "--no-estimate",
            "--trials",
            "0",
            "--out",
        ])
        .arg(dir.path().join("r"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--trials 0"), "{err}");
    assert!(!dir.path().join("r/data").exists());
}

#[test]
fn test_positions_other_than_the_grid_are_seeded_or_read_from_a_file() {
    use fivebar::data::store::{Dataset, DatasetKind};
    let dir = tempfile::tempdir().unwrap();
    let read = |d: &Path| Dataset::read(&d.join("test.safetensors")).unwrap();
    let uniform = |name: &str, seed: &str| {
        let out = dir.path().join(name);
        let o = simulate(
            &[
                "--seed",
                seed,
                "--train-trials",
                "1",
                "--test-positions",
                "uniform:7",
                "--test-trials",
                "2",
            ],
            &out,
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        read(&out)
    };
    let (a, b, c) = (uniform("a", "5"), uniform("b", "5"), uniform("c", "6"));
    assert_eq!(a.kind, DatasetKind::Test);
    assert_eq!(a.trials.len(), 14);
    let starts = |d: &Dataset| -> Vec<(f64, f64)> {
        d.trials
            .iter()
            .map(|t| (t.meta.grid_x_mm, t.meta.grid_y_mm))
            .collect()
    };
    // The same seed draws the same positions, another seed others.
    assert_eq!(starts(&a), starts(&b));
    assert_ne!(starts(&a), starts(&c));
    for (x, y) in starts(&a) {
        assert!(
            (-170.0..=170.0).contains(&x) && (-370.0..=-250.0).contains(&y),
            "{x}, {y}"
        );
        // Not a test-grid point (those are on multiples of 10 mm).
        assert!((x / 10.0).fract() != 0.0 || (y / 10.0).fract() != 0.0);
    }
    // Two trials per position.
    assert_eq!(a.trials[0].meta.grid_x_mm, a.trials[1].meta.grid_x_mm);

    let csv = dir.path().join("positions.csv");
    std::fs::write(&csv, "x_mm,y_mm\n10,-300\n-55.5,-260.25\n").unwrap();
    let out = dir.path().join("f");
    let o = simulate(
        &[
            "--train-trials",
            "1",
            "--test-positions",
            csv.to_str().unwrap(),
        ],
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(starts(&read(&out)), vec![(10.0, -300.0), (-55.5, -260.25)]);

    for (spec, body, needle) in [
        ("uniform:0", None, "N must be a positive count"),
        ("missing.csv", None, "reading the positions"),
        (
            "bad.csv",
            Some("x_mm,y_mm\n1,nan\n"),
            "y_mm \"nan\" is not a finite number",
        ),
        ("nocol.csv", Some("x,y\n1,2\n"), "no column x_mm"),
    ] {
        let path = dir.path().join(spec);
        if let Some(b) = body {
            std::fs::write(&path, b).unwrap();
        }
        let arg = if spec.starts_with("uniform") {
            spec.to_string()
        } else {
            path.display().to_string()
        };
        let out = dir.path().join(format!("bad-{spec}"));
        let o = simulate(&["--train-trials", "1", "--test-positions", &arg], &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(needle), "{spec}: {err}");
        assert!(
            !out.join("train.safetensors").exists(),
            "{spec}: wrote before refusing"
        );
    }
}
