//! The example robot log (`fixtures/logs/`): a simulated trial written the way a
//! robot's logger and a spreadsheet would (byte-order mark, CRLF, `;`, quoted
//! cells, a comment, its own column names and order, an extra column, time in
//! ms, encoders in degrees, torques at the motor side), no labels. Imported and
//! predicted with the committed reference model exactly as the README shows,
//! it gives the predictions of the original trial, to the rounding of the
//! logger's printed digits.
//!
//! `FIVEBAR_BLESS=1 cargo test --release --test robot_logs` rewrites the fixture.

use fivebar::data::csv::trial_to_csv;
use fivebar::data::store::DatasetKind;
use fivebar::data::trial::RawTrial;
use fivebar::robot::experiment::simulate_positions;
use fivebar::robot::profile::Profile;
use std::path::Path;

mod common;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/fixtures/logs/robot_log_example.csv"
);
const MODEL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/fixtures/reference-full/model_12.safetensors"
);
/// The log options of the README's example.
const LOG_OPTIONS: [&str; 12] = [
    "--columns",
    "time=t_ms,tau1=motor1_torque,tau4=motor4_torque,Fx=force_x,Fy=force_y,enc1=enc1_deg,enc2=enc2_deg",
    "--time-unit",
    "ms",
    "--angle-unit",
    "deg",
    "--torque-side",
    "motor",
    "--gear-ratio",
    "10",
    "--delimiter",
    ";",
];
/// The paper profile's gear ratio (fixtures/profiles/paper.toml).
const GEAR_RATIO: f64 = 10.0;

fn simulated() -> RawTrial {
    simulate_positions(
        &Profile::paper(),
        &[(10.0, -310.0)],
        DatasetKind::Test,
        1,
        2026,
        None,
    )
    .unwrap()
    .trials
    .remove(0)
}

/// The trial as the logger writes it (its digits: 1 us, 1e-6 deg, 1e-5 N m, 1e-4 N).
fn logger_text(t: &RawTrial) -> String {
    let mut s = String::from(
        "\u{feff}# robot logger 3.2 export; fivebar example: a simulated trial (paper profile, \
         test position (10, -310) mm, seed 2026) in a logger's names and units\r\n\
         status;t_ms;force_x;force_y;enc1_deg;enc2_deg;motor1_torque;motor4_torque\r\n",
    );
    for i in 0..t.len() {
        s.push_str(&format!(
            "\"OK\";{:.3};{:.4};{:.4};{:.6};{:.6};{:.5};{:.5}\r\n",
            t.time[i] * 1e3,
            t.fx[i],
            t.fy[i],
            t.enc1[i].to_degrees(),
            t.enc2[i].to_degrees(),
            t.tau1[i] / GEAR_RATIO,
            t.tau4[i] / GEAR_RATIO,
        ));
    }
    s
}

fn fivebar(args: &[&str]) -> String {
    common::stderr(&common::run_ok(&mut common::fivebar(args)))
}

/// (time_s, x_pred_mm, y_pred_mm, x_ref cell) of every row of a predict output.
fn rows(path: &Path) -> Vec<(f64, f64, f64, String)> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                c[4].parse().unwrap(),
                c[5].parse().unwrap(),
                c[6].parse().unwrap(),
                c[7].to_string(),
            )
        })
        .collect()
}

#[test]
fn example_robot_log_imports_and_predicts_like_the_simulated_trial() {
    let trial = simulated();
    let text = logger_text(&trial);
    if std::env::var_os("FIVEBAR_BLESS").is_some() {
        std::fs::write(FIXTURE, &text).unwrap();
    }
    let committed = std::fs::read_to_string(FIXTURE).unwrap();
    assert!(
        committed == text,
        "{FIXTURE} is not the logger's view of the simulated trial (FIVEBAR_BLESS=1 rewrites it)"
    );
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();

    // The README's commands.
    let data = p("robot.safetensors");
    let mut import = vec!["import", FIXTURE, "--out", &data];
    import.extend(LOG_OPTIONS);
    fivebar(&import);
    let from_import = p("from_import.csv");
    fivebar(&[
        "predict",
        "--model",
        MODEL,
        "--input",
        &data,
        "--out",
        &from_import,
    ]);
    let from_log = p("from_log.csv");
    let mut direct = vec![
        "predict", "--model", MODEL, "--input", FIXTURE, "--out", &from_log,
    ];
    direct.extend(LOG_OPTIONS);
    fivebar(&direct);
    // The original trial, in fivebar's own CSV.
    let original = p("original.csv");
    std::fs::write(&original, trial_to_csv(&trial)).unwrap();
    let from_original = p("from_original.csv");
    fivebar(&[
        "predict",
        "--model",
        MODEL,
        "--input",
        &original,
        "--out",
        &from_original,
    ]);

    let (a, b, c) = (
        rows(Path::new(&from_import)),
        rows(Path::new(&from_log)),
        rows(Path::new(&from_original)),
    );
    assert_eq!(a, b, "import + predict and predict on the log differ");
    assert_eq!(a.len(), c.len());
    assert!(!a.is_empty());
    let mut worst = 0.0f64;
    for (r, o) in a.iter().zip(&c) {
        assert!(
            r.3.is_empty(),
            "an unlabelled log printed a reference {:?}",
            r.3
        );
        assert!(
            !o.3.is_empty(),
            "the labelled original printed no reference"
        );
        assert!((r.0 - o.0).abs() <= 1e-6, "time {} vs {}", r.0, o.0);
        worst = worst.max((r.1 - o.1).abs()).max((r.2 - o.2).abs());
    }
    eprintln!("largest prediction difference: {worst:.6} mm");
    // The logger's rounding moves the inputs by < 1e-5 relative; the
    // predictions move by far less than the model's error (~mm).
    assert!(worst <= 0.02, "predictions differ by {worst} mm");
}
