//! End to end on a tiny simulated experiment: simulate a few positions on two
//! test draws, train the 2-, 4- and 12-input models for a few epochs (the
//! 12-input one on three training seeds), score them with bootstrap
//! intervals, add two reference rows through the hooks, and check the report
//! has every table and figure in order, the intervals hold their estimates,
//! the loss fell, a second run reuses the data and models, and `evaluate`
//! gives the report's numbers on the same draws.

use fivebar::data::store::Dataset;
use fivebar::eval::report::{ReferenceKind, ReferenceRow, ReferenceValues};
use fivebar::eval::{reproduce, table2_rows, Protocol, ReferenceHook, ReferenceInput};
use fivebar::stats::{error_map, SequenceError};
use fivebar::train::config::{Arch, TrainConfig};

/// A reference estimator computed from the test draws alone: the nominal
/// grid point, held for the whole trial. Real numbers from the data, used
/// here only to drive the reference-row hooks.
fn grid_point_errors(draws: &[Dataset]) -> Vec<SequenceError> {
    let mut out = Vec::new();
    for (k, d) in draws.iter().enumerate() {
        for t in &d.trials {
            let m = &t.meta;
            let r = |v: &[f64], g: f64| {
                (v.iter().map(|a| (a - g) * (a - g)).sum::<f64>() / v.len() as f64).sqrt()
            };
            out.push(SequenceError {
                test_draw: k,
                position_index: m.position_index,
                trial_index: m.trial_index,
                grid_x_mm: m.grid_x_mm,
                grid_y_mm: m.grid_y_mm,
                rmse_x_mm: r(&t.x, m.grid_x_mm),
                rmse_y_mm: r(&t.y, m.grid_y_mm),
                steps: t.x.len(),
            });
        }
    }
    out
}

type HookResult = Result<Vec<ReferenceRow>, Box<dyn std::error::Error + Send + Sync>>;

fn grid_point_hook(input: &ReferenceInput<'_>) -> HookResult {
    Ok(vec![ReferenceRow {
        key: "grid-point".into(),
        label: "nominal grid point".into(),
        values: ReferenceValues::Sequences(grid_point_errors(input.test_draws)),
        notes: vec!["holds the nominal start for the whole trial".into()],
    }])
}

/// A per-position "bound" with a map, to drive the floor's figure: the
/// grid-point estimator's own numbers, with a fixed interval.
fn map_hook(input: &ReferenceInput<'_>) -> HookResult {
    let e = grid_point_errors(input.test_draws);
    let p = fivebar::stats::pooled_of(&e);
    Ok(vec![ReferenceRow {
        key: "test-bound".into(),
        label: "test bound".into(),
        values: ReferenceValues::Bound {
            rmse_mm: p,
            ci95_mm: [[p[0] * 0.9, p[0] * 1.1], [p[1] * 0.9, p[1] * 1.1]],
            map: Some(error_map(&e)),
        },
        notes: vec![],
    }])
}

fn tiny_protocol() -> Protocol {
    let mut p = Protocol::full();
    p.mode = fivebar::eval::ProtocolMode::Custom;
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
    p.test_draws = 2;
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
    p.rows = table2_rows(3);
    p.references = vec![
        ReferenceHook {
            name: "grid point",
            run: grid_point_hook,
        },
        ReferenceHook {
            name: "test bound",
            run: map_hook,
        },
    ];
    p.progress = false;
    p
}

fn contains(ci: [f64; 2], v: f64) -> bool {
    ci[0] <= v && v <= ci[1]
}

#[test]
fn tiny_reproduction_has_every_table_and_figure() {
    let dir = tempfile::tempdir().unwrap();
    let p = tiny_protocol();
    let report = reproduce(&p, dir.path()).unwrap();

    assert_eq!(report.run.train_sequences, 20);
    assert_eq!((report.run.test_draws, report.run.test_sequences), (2, 6));
    assert_eq!(
        report.run.test_draw_seeds,
        [
            fivebar::seed::test_draw_seed(11, 0),
            fivebar::seed::test_draw_seed(11, 1)
        ]
    );
    let e = &report.ours_simulator;
    assert_eq!((e.inputs, e.test_draws, e.sequences.len()), (12, 2, 6));
    assert_eq!(
        e.sequences.iter().map(|s| s.test_draw).collect::<Vec<_>>(),
        [0, 0, 0, 1, 1, 1]
    );
    assert_eq!(report.headline_row, "direct-12");
    // Each row on three seeds is followed by its ensemble.
    assert_eq!(
        report
            .rows
            .iter()
            .map(|r| r.key.as_str())
            .collect::<Vec<_>>(),
        [
            "direct-12",
            "direct-12-ensemble",
            "direct-4",
            "direct-2",
            "kinematic-12",
            "kinematic-12-ensemble",
            "kinematic-4"
        ]
    );

    // Every pooled RMSE is finite, positive and inside its interval, and the
    // intervals are not degenerate (6 sequences that differ).
    for row in &report.rows {
        for k in 0..2 {
            let (v, ci) = (row.rmse_mm[k], row.rmse_ci95_mm[k]);
            assert!(v.is_finite() && v > 0.0, "{row:?}");
            assert!(
                contains(ci, v) && ci[0] < ci[1],
                "{} axis {k}: {v} {ci:?}",
                row.key
            );
            for s in &row.seeds {
                assert!(contains(s.rmse_ci95_mm[k], s.rmse_mm[k]), "{s:?}");
            }
        }
        assert_eq!(row.test_sequences, 6);
    }
    // The 12-input row: three seeds, the first the config's, the mean of the
    // three inside their range, each a different model.
    let twelve = &report.rows[0];
    let seeds: Vec<u64> = twelve.seeds.iter().map(|s| s.train_seed).collect();
    assert_eq!(
        seeds,
        (0..3)
            .map(|j| fivebar::seed::training_seed(p.train.seed, j))
            .collect::<Vec<_>>()
    );
    assert_eq!(seeds[0], p.train.seed);
    let range = twelve.seed_range_mm.unwrap();
    for k in 0..2 {
        let mean = twelve.seeds.iter().map(|s| s.rmse_mm[k]).sum::<f64>() / 3.0;
        assert!((twelve.rmse_mm[k] - mean).abs() < 1e-12);
        assert!(range[k][0] < mean && mean < range[k][1], "{range:?}");
    }
    assert!(report.rows[2].seed_range_mm.is_none());
    // An ensemble: the mean of its row's three seeds' predictions, scored as
    // one model. Its pooled RMSE is at most the mean of the members' (the
    // norm of a mean is at most the mean of the norms), and not the paper's
    // model.
    for (row, ens) in [(0, 1), (4, 5)] {
        let (r, m) = (&report.rows[row], &report.rows[ens]);
        assert_eq!(m.key, format!("{}-ensemble", r.key));
        assert_eq!((m.ensemble_of, r.ensemble_of), (Some(3), None));
        assert!(!m.paper_model && m.seeds.len() == 1);
        assert_eq!(m.parameters, 3 * r.parameters);
        for k in 0..2 {
            assert!(m.rmse_mm[k] <= r.rmse_mm[k] * (1.0 + 1e-12), "{m:?} {r:?}");
        }
        let csv = dir
            .path()
            .join("runs")
            .join(&r.key)
            .join("ensemble_test_sequences.csv");
        let lines = std::fs::read_to_string(&csv).unwrap().lines().count();
        assert_eq!(lines, 1 + 6, "{}", csv.display());
    }
    // The headline model is the 12-input row's first seed.
    assert_eq!(e.pooled_rmse_mm, twelve.seeds[0].rmse_mm);
    assert_eq!(e.pooled_rmse_ci95_mm, twelve.seeds[0].rmse_ci95_mm);

    // Table 1 is a monotone share of 6 sequences with intervals around it.
    let t1 = &e.table1;
    assert_eq!(t1.sequences, 6);
    for w in t1.x.windows(2).chain(t1.y.windows(2)) {
        assert!(w[0] <= w[1], "{t1:?}");
    }
    for i in 0..6 {
        assert!((t1.total[i] - (t1.x[i] + t1.y[i]) / 2.0).abs() < 1e-12);
        assert!(contains(t1.x_ci95[i], t1.x[i]) && contains(t1.y_ci95[i], t1.y[i]));
        assert!(contains(t1.total_ci95[i], t1.total[i]));
    }

    // Reference rows: the estimator scored like a model on the same 6
    // sequences; the bound taken as given.
    assert_eq!(report.references.len(), 2);
    let g = &report.references[0];
    assert_eq!(
        (g.kind, g.test_sequences),
        (ReferenceKind::Estimator, Some(6))
    );
    let draws: Vec<Dataset> = (0..2)
        .map(|k| {
            Dataset::read(
                &dir.path()
                    .join("data")
                    .join(fivebar::eval::test_draw_file(k)),
            )
            .unwrap()
        })
        .collect();
    let (sq, n) = draws
        .iter()
        .flat_map(|d| &d.trials)
        .flat_map(|t| t.x.iter().map(move |x| (x - t.meta.grid_x_mm).powi(2)))
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    assert!((g.rmse_mm[0] - (sq / n as f64).sqrt()).abs() < 1e-9 * g.rmse_mm[0]);
    assert!(contains(g.rmse_ci95_mm[0], g.rmse_mm[0]) && contains(g.rmse_ci95_mm[1], g.rmse_mm[1]));
    let b = &report.references[1];
    assert_eq!((b.kind, b.test_sequences), (ReferenceKind::Bound, None));
    assert_eq!(b.rmse_mm, g.rmse_mm);

    // The training loss fell for every model and seed; each seed's run folder
    // has its errors and training time.
    for (key, seeds) in [("direct-12", 3), ("direct-4", 1), ("direct-2", 1)] {
        for j in 0..seeds {
            let run = dir.path().join("runs").join(key).join(format!("seed-{j}"));
            let csv = std::fs::read_to_string(run.join("loss.csv")).unwrap();
            let losses: Vec<f64> = csv
                .lines()
                .skip(1)
                .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
                .collect();
            assert_eq!(losses.len(), 3, "{key} {j}: {csv}");
            assert!(
                losses[2] < losses[0],
                "{key} seed {j}: loss did not fall: {losses:?}"
            );
            let seqs = std::fs::read_to_string(run.join("test_sequences.csv")).unwrap();
            assert_eq!(seqs.lines().count(), 1 + 6, "{seqs}");
            assert!(run.join("train_time.json").exists());
        }
    }
    assert!(report.rows.iter().all(|r| r.seconds_per_epoch().is_some()));

    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    for needle in [
        "## Protocol",
        "## Table 1",
        "## Overall RMSE",
        "## Table 2",
        "## Figures",
        "## Error bars",
        "paper (real robot)",
        "ours (simulator)",
        "| 12 | direct head |",
        "| 4 | direct head |",
        "| 2 | direct head |",
        "| 12 | kinematic head |",
        "| 4 | kinematic head |",
        "3 seeds: X",
        "| 12 | direct head, mean of 3 seeds |",
        "mean of 3 seeds' predictions",
        "| nominal grid point (ours, simulator) |",
        "- nominal grid point: holds the nominal start",
        "| error map of our best configuration | the floor |",
        "2 draws x 3 = 6",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle:?}:\n{md}");
    }
    let at = |h: &str| md.find(h).unwrap();
    assert!(at("## Overall RMSE") < at("## Table 1") && at("## Table 1") < at("## Table 2"));
    assert!(at("## Table 2") < at("## Figures") && at("## Figures") < at("## Protocol"));
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(json["paper_real_robot"]["pooled_rmse_mm"][1], 2.94);
    assert_eq!(json["rows"].as_array().unwrap().len(), 7);
    assert_eq!(json["rows"][1]["ensemble_of"], 3);
    assert_eq!(json["rows"][0]["seeds"].as_array().unwrap().len(), 3);
    assert_eq!(json["run"]["bootstrap"]["replicates"], 10_000);
    for f in [
        "fig6_10_-310.png",
        "fig6_10_-310.svg",
        "fig7_170_-310.png",
        "error_map.png",
        "floor_map.png",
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

    // A second run reuses the data sets, the finished models and the
    // reference rows (a damaged one is recomputed): same numbers.
    let refs = dir.path().join("references");
    assert!(refs.join("grid-point.json").exists());
    std::fs::write(refs.join("test-bound.json"), b"{ truncated").unwrap();
    let again = reproduce(&p, dir.path()).unwrap();
    assert_eq!(again.run.wall_time_s["reference grid point"], 0.0);
    assert!(again.run.wall_time_s["reference test bound"] > 0.0);
    assert_eq!(again.ours_simulator, report.ours_simulator);
    assert_eq!(again.rows, report.rows);
    assert_eq!(again.references, report.references);
    assert_eq!(again.run.wall_time_s["simulate train"], 0.0);
    assert_eq!(again.run.wall_time_s["simulate test 1"], 0.0);
    assert_eq!(again.run.profile_stamp, report.run.profile_stamp);
    assert_eq!(report.run.profile_stamp.name, "paper");

    let model = dir.path().join("runs/direct-12/seed-0/model.safetensors");
    let fivebar = env!("CARGO_BIN_EXE_fivebar");
    let evaluate = |data: &[&std::path::Path]| {
        let mut c = std::process::Command::new(fivebar);
        c.args(["evaluate", "--model"]).arg(&model).arg("--data");
        for d in data {
            c.arg(d);
        }
        c.arg("--out")
            .arg(dir.path().join("eval"))
            .output()
            .unwrap()
    };
    // `evaluate` on the data folder scores both draws and gives the report's numbers.
    let data = dir.path().join("data");
    let out = evaluate(&[&data]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ev: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("eval/evaluation.json")).unwrap())
            .unwrap();
    assert_eq!(ev["sequences"].as_array().unwrap().len(), 6);
    for k in 0..2 {
        assert_eq!(ev["pooled_rmse_mm"][k], e.pooled_rmse_mm[k]);
        assert_eq!(ev["pooled_rmse_ci95_mm"][k][0], e.pooled_rmse_ci95_mm[k][0]);
        assert_eq!(ev["pooled_rmse_ci95_mm"][k][1], e.pooled_rmse_ci95_mm[k][1]);
    }
    let printed = String::from_utf8_lossy(&out.stdout);
    assert!(
        printed.contains(&format!(
            "| ours | {:.2} [{:.2}, {:.2}] |",
            e.pooled_rmse_mm[0], e.pooled_rmse_ci95_mm[0][0], e.pooled_rmse_ci95_mm[0][1]
        )),
        "{printed}"
    );
    // The same draw twice is refused, naming both files.
    let test0 = data.join("test.safetensors");
    let out = evaluate(&[&test0, &test0]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("same simulated test draw"),
        "{err}"
    );

    // A model meeting data of another profile says so, naming both.
    let other = dir.path().join("other");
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
    let out = evaluate(&[&other]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success()
            && err.contains("warning:")
            && err.contains(&report.run.profile_stamp.to_string())
            && err.contains("friction-dominated r1"),
        "{err}"
    );
    let out = evaluate(&[&data]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("warning:"), "same profile, no warning: {err}");

    // `evaluate` with the three seeds' models scores their ensemble: the
    // report's ensemble row. Members that take other inputs are refused.
    let runs = dir.path().join("runs");
    let seeds: Vec<_> = (0..3)
        .map(|j| runs.join(format!("direct-12/seed-{j}/model.safetensors")))
        .collect();
    let ens = |models: &[&std::path::Path]| {
        std::process::Command::new(fivebar)
            .arg("evaluate")
            .arg("--model")
            .args(models)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(dir.path().join("eval-ensemble"))
            .output()
            .unwrap()
    };
    let out = ens(&[&seeds[0], &seeds[1], &seeds[2]]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ev: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("eval-ensemble/evaluation.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(ev["members"], 3);
    for k in 0..2 {
        assert_eq!(ev["pooled_rmse_mm"][k], report.rows[1].rmse_mm[k]);
    }
    let four = runs.join("direct-4/seed-0/model.safetensors");
    let out = ens(&[&seeds[0], &four]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("ensemble member 1"),
        "{err}"
    );

    // Another profile under the same name: new data, and no model is reused.
    let mut heavier = p.clone();
    heavier.profile.payload.mass_kg = 3.2;
    let third = reproduce(&heavier, dir.path()).unwrap();
    assert!(third.run.wall_time_s["simulate train"] > 0.0);
    assert!(third.run.wall_time_s["reference grid point"] > 0.0);
    let retrained = fivebar::train::checkpoint::TrainedModel::load(&model).unwrap();
    assert_eq!(retrained.profile.as_ref(), Some(&third.run.profile_stamp));
    assert_eq!(third.run.profile_stamp.name, "paper");
    assert_ne!(third.run.profile_stamp.hash, report.run.profile_stamp.hash);
}
