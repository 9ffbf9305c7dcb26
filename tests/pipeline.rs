//! End to end on a tiny simulated experiment: simulate a few positions, train
//! the 2-, 4- and 12-input models for a few epochs, evaluate, and check the
//! report has every table and figure, the loss fell, and a second run reuses
//! the data and models.

use fivebar::data::features::FeatureSet;
use fivebar::eval::pipeline::{reproduce, Protocol};
use fivebar::train::config::{Arch, TrainConfig};

fn tiny_protocol() -> Protocol {
    let mut p = Protocol::full();
    p.mode = "test".into();
    p.train_positions = vec![
        (30.0, -300.0),
        (-10.0, -320.0),
        (150.0, -320.0),
        (-150.0, -300.0),
        (50.0, -340.0),
    ];
    // Includes the paper's Figure 6 and 7 positions.
    p.test_positions = vec![(10.0, -310.0), (170.0, -310.0), (-30.0, -330.0)];
    p.trials_per_position = 4;
    p.data_seed = 11;
    let mut t = TrainConfig {
        epochs: 3,
        batch_size: 4,
        ..Default::default()
    };
    t.data.seq_len = 64;
    t.model = Arch {
        conv: fivebar::nn::ConvBlock::repeat(1, 6, 3),
        hidden: 8,
        fc: vec![8],
        ..Arch::default()
    };
    t.optim.learning_rate = 1e-2;
    p.train = t;
    p.feature_sets = FeatureSet::ALL.to_vec();
    p.progress = false;
    p
}

#[test]
fn tiny_reproduction_has_every_table_and_figure() {
    let dir = tempfile::tempdir().unwrap();
    let p = tiny_protocol();
    let report = reproduce(&p, dir.path()).unwrap();

    assert_eq!(report.run.train_sequences, 20);
    assert_eq!(report.run.test_sequences, 3);
    assert_eq!(report.ours_simulator.inputs, 12);
    assert_eq!(report.ours_simulator.sequences.len(), 3);
    assert_eq!(
        report
            .ours_table2
            .iter()
            .map(|r| r.inputs)
            .collect::<Vec<_>>(),
        vec![12, 4, 2]
    );
    for row in &report.ours_table2 {
        assert!(row.rmse_x_mm.is_finite() && row.rmse_x_mm > 0.0, "{row:?}");
        assert!(row.rmse_y_mm.is_finite() && row.rmse_y_mm > 0.0, "{row:?}");
    }
    // Table 1 is a monotone share of 3 sequences.
    let t1 = &report.ours_simulator.table1;
    assert_eq!(t1.sequences, 3);
    for w in t1.x.windows(2).chain(t1.y.windows(2)) {
        assert!(w[0] <= w[1], "{t1:?}");
    }
    for i in 0..6 {
        assert!((t1.total[i] - (t1.x[i] + t1.y[i]) / 2.0).abs() < 1e-12);
    }

    // The training loss fell for every model.
    for set in ["12", "4", "2"] {
        let csv =
            std::fs::read_to_string(dir.path().join("runs").join(set).join("loss.csv")).unwrap();
        let losses: Vec<f64> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
            .collect();
        assert_eq!(losses.len(), 3, "{set}: {csv}");
        assert!(
            losses[2] < losses[0],
            "{set} inputs: loss did not fall: {losses:?}"
        );
    }

    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    for needle in [
        "## Protocol",
        "## Table 1",
        "## Overall RMSE",
        "## Table 2",
        "## Figures",
        "paper (real robot)",
        "ours (simulator)",
        "| 12 |",
        "| 4 |",
        "| 2 |",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle:?}:\n{md}");
    }
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(json["paper_real_robot"]["pooled_rmse_mm"][1], 2.94);
    assert_eq!(json["ours_table2"].as_array().unwrap().len(), 3);
    for f in [
        "fig6_10_-310.png",
        "fig6_10_-310.svg",
        "fig7_170_-310.png",
        "error_map.png",
        "loss.png",
        "loss.svg",
    ] {
        assert!(
            dir.path().join("figures").join(f).exists(),
            "missing figure {f}"
        );
    }
    assert!(
        md.contains("(-170, -310)"),
        "the missing Figure 8 position is noted"
    );

    // A second run reuses the data sets and the finished models: same numbers.
    let again = reproduce(&p, dir.path()).unwrap();
    assert_eq!(
        again.ours_simulator.sequences,
        report.ours_simulator.sequences
    );
    assert_eq!(again.ours_simulator.table1, report.ours_simulator.table1);
    for k in 0..2 {
        let (a, b) = (
            again.ours_simulator.pooled_rmse_mm[k],
            report.ours_simulator.pooled_rmse_mm[k],
        );
        assert!((a - b).abs() <= 1e-9 * b, "{a} vs {b}");
    }
    assert_eq!(again.run.wall_time_s["simulate train"], 0.0);
    assert_eq!(again.run.profile_stamp, report.run.profile_stamp);
    assert_eq!(report.run.profile_stamp.name, "paper");

    // A model meeting data of another profile says so, naming both.
    let model = dir.path().join("runs/12/model.safetensors");
    let other = dir.path().join("other");
    let fivebar = env!("CARGO_BIN_EXE_fivebar");
    let profile = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/profiles/friction-dominated.toml"
    );
    let out = std::process::Command::new(fivebar)
        .args([
            "simulate",
            "--profile",
            profile,
            "--train-trials",
            "1",
            "--test-trials",
            "1",
            "--out",
        ])
        .arg(&other)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let eval = |data: &std::path::Path| {
        let out = std::process::Command::new(fivebar)
            .args(["evaluate", "--model"])
            .arg(&model)
            .arg("--data")
            .arg(data)
            .arg("--out")
            .arg(dir.path().join("eval"))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = eval(&other);
    assert!(
        err.contains("warning:")
            && err.contains(&report.run.profile_stamp.to_string())
            && err.contains("friction-dominated r1"),
        "{err}"
    );
    let err = eval(&dir.path().join("data"));
    assert!(!err.contains("warning:"), "same profile, no warning: {err}");

    // Another profile under the same name: new data, and no model is reused.
    let mut heavier = p.clone();
    heavier.profile.payload.mass_kg = 3.2;
    let third = reproduce(&heavier, dir.path()).unwrap();
    assert!(third.run.wall_time_s["simulate train"] > 0.0);
    let retrained = fivebar::train::checkpoint::TrainedModel::load(&model).unwrap();
    assert_eq!(retrained.profile.as_ref(), Some(&third.run.profile_stamp));
    assert_eq!(third.run.profile_stamp.name, "paper");
    assert_ne!(third.run.profile_stamp.hash, report.run.profile_stamp.hash);
}
