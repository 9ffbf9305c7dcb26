//! The simulated experiment and its files: reproducibility (a trial alone equals
//! its copy in a set; 1 and 2 threads give the same bits), the watchdog, the
//! safetensors data set and the CSV round trip with typed errors.

use fivebar::data::csv::{parse_csv, trial_to_csv, trials_to_csv, CsvError};
use fivebar::data::store::{Dataset, DatasetKind};
use fivebar::robot::experiment::{
    simulate_dataset, simulate_positions, simulate_trial, summarize, Grid,
};
use fivebar::robot::profile::Profile;
use std::path::Path;

/// The paper profile with short trials, to keep the tests fast.
fn short() -> Profile {
    let mut p = Profile::paper();
    p.trial.duration_s = 0.04;
    p
}

const POSITIONS: [(f64, f64); 3] = [(0.0, -300.0), (-100.0, -260.0), (160.0, -360.0)];

#[test]
fn a_trial_regenerated_alone_equals_its_copy_in_the_set() {
    let p = short();
    let ds = simulate_positions(&p, &POSITIONS, DatasetKind::Train, 2, 11, None).unwrap();
    assert_eq!(ds.trials.len(), 6);
    assert_eq!(ds.trials[0].len(), 40);
    let alone = simulate_trial(&p, 2, 1, POSITIONS[2], 11).unwrap();
    assert!(
        ds.trials[5] == alone,
        "trial regenerated alone differs from its copy in the set"
    );
    assert_eq!((alone.meta.position_index, alone.meta.trial_index), (2, 1));
    // Different trials at one position differ (their own random draws).
    assert_ne!(ds.trials[0].fx, ds.trials[1].fx);
    assert!(
        (ds.trials[0].meta.start_x_mm - 0.0).abs() < 0.5 && ds.trials[0].meta.start_x_mm != 0.0
    );
}

#[test]
fn the_same_bits_with_one_and_two_threads() {
    let p = short();
    let run = |n: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| simulate_positions(&p, &POSITIONS, DatasetKind::Test, 3, 5, None).unwrap())
    };
    let (a, b) = (run(1), run(2));
    assert!(a == b, "data sets differ between 1 and 2 threads");
    assert!(
        a.to_bytes().unwrap() == b.to_bytes().unwrap(),
        "files differ between 1 and 2 threads"
    );
}

#[test]
fn grids_progress_and_summary() {
    let mut p = short();
    p.trial.duration_s = 0.002;
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let progress = |_d: usize, total: usize| {
        assert_eq!(total, 126);
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    };
    let ds = simulate_dataset(&p, Grid::Test, 1, 3, Some(&progress)).unwrap();
    assert_eq!(ds.kind, DatasetKind::Test);
    assert_eq!(ds.trials.len(), 126);
    assert_eq!(calls.into_inner(), 126);
    assert_eq!(summarize(&ds).trials, 126);
    let back = Profile::from_toml_str(ds.profile.as_deref().unwrap(), "metadata").unwrap();
    assert_eq!(back, p);
}

#[test]
fn the_watchdog_stops_trials_near_singularities() {
    // A start inside the margin (here: a margin no pose satisfies) stops at once.
    let mut p = short();
    p.watchdog.min_parallel_sin = 0.9999;
    let t = simulate_trial(&p, 0, 0, (60.0, -300.0), 1).unwrap();
    assert!(
        t.meta.stopped && t.is_empty(),
        "stopped {} with {} samples",
        t.meta.stopped,
        t.len()
    );
    // A strong torque drives the robot into the margin during the trial: the trial
    // is cut there, with the samples so far.
    let mut p = Profile::paper();
    p.drive.command_torque_nm = 30.0;
    let t = simulate_trial(&p, 0, 0, (0.0, -300.0), 1).unwrap();
    assert!(t.meta.stopped, "expected a stop");
    let n = p.samples_per_trial();
    assert!(t.len() > 10 && t.len() < n, "{} samples", t.len());
    // A normal trial runs to the end.
    let t = simulate_trial(&Profile::paper(), 0, 0, (-100.0, -300.0), 1).unwrap();
    assert!(!t.meta.stopped && t.len() == n);
}

#[test]
fn dataset_file_round_trip() {
    let ds = simulate_positions(&short(), &POSITIONS[..2], DatasetKind::Train, 1, 8, None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("train.safetensors");
    ds.write(&path).unwrap();
    assert!(
        Dataset::read(&path).unwrap() == ds,
        "data set changed on the way through the file"
    );
    std::fs::write(&path, b"not a data set").unwrap();
    let e = Dataset::read(&path).unwrap_err().to_string();
    assert!(e.contains("train.safetensors"), "{e}");
}

#[test]
fn csv_export_import_round_trip() {
    let ds = simulate_positions(&short(), &POSITIONS, DatasetKind::Train, 1, 2, None).unwrap();
    let f = Path::new("t.csv");
    let one = parse_csv(&trial_to_csv(&ds.trials[1]), f).unwrap();
    assert!(
        one == vec![ds.trials[1].clone()],
        "single-trial CSV round trip changed the trial"
    );
    let all = parse_csv(&trials_to_csv(&ds.trials), f).unwrap();
    assert!(
        all == ds.trials,
        "multi-trial CSV round trip changed the trials"
    );
    // Without metadata comments (a real robot log), the start is the first sample.
    let text: String = trial_to_csv(&ds.trials[0])
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| format!("{l}\n"))
        .collect();
    let t = &parse_csv(&text, f).unwrap()[0];
    assert_eq!(t.fx, ds.trials[0].fx);
    assert_eq!(t.meta.start_x_mm, ds.trials[0].x[0]);
}

#[test]
fn malformed_csv_names_file_line_and_column() {
    let f = Path::new("logs/run7.csv");
    let header = "time,tau1,tau4,Fx,Fy,enc1,enc2,x,y";
    let ok_row = "0,-0.9,0.9,0.1,0.2,0,0,10,-300";
    let e = parse_csv("time,tau1,tau4,Fx,enc1,enc2,x,y\n0,0,0,0,0,0,0,0\n", f).unwrap_err();
    assert!(
        matches!(&e, CsvError::MissingColumn { line: 1, column, .. } if column == "Fy"),
        "{e}"
    );
    assert!(e.to_string().contains("logs/run7.csv"));
    // The header, a good row and then `row`: line 3 is the bad one.
    let bad_row = |row: &str| parse_csv(&format!("{header}\n{ok_row}\n{row}\n"), f).unwrap_err();
    let e = bad_row("0.001,-0.9,0.9,abc,0.2,0,0,10,-300");
    assert!(
        matches!(&e, CsvError::NotNumeric { line: 3, column, .. } if column == "Fx"),
        "{e}"
    );
    let e = bad_row("0,-0.9,0.9,0.1,0.2,0,0,10,-300");
    assert!(
        matches!(&e, CsvError::TimeNotIncreasing { line: 3, column, .. } if column == "time"),
        "{e}"
    );
    let e = bad_row("0.001,-0.9,0.9,0.1,0.2,NaN,0,10,-300");
    assert!(
        matches!(&e, CsvError::NonFinite { line: 3, column, .. } if column == "enc1"),
        "{e}"
    );
    let e = bad_row("0.001,-0.9");
    assert!(
        matches!(
            &e,
            CsvError::RowLength {
                line: 3,
                got: 2,
                ..
            }
        ),
        "{e}"
    );
    let msg = e.to_string();
    assert!(msg.starts_with("logs/run7.csv:3"), "{msg}");
}

#[test]
fn substeps_only_in_the_stiff_region_change_nothing_measurable() {
    // Substeps everywhere versus only while a joint is near rest: same end position
    // to far below the encoder and label resolution.
    let p = Profile::paper();
    let mut always = p.clone();
    always.trial.substep_below_speed_rad_s = f64::INFINITY;
    for (pos, k) in [
        ((-100.0, -300.0), 0),
        ((0.0, -300.0), 0),
        ((160.0, -360.0), 1),
    ] {
        let a = simulate_trial(&p, 0, k, pos, 3).unwrap();
        let b = simulate_trial(&always, 0, k, pos, 3).unwrap();
        let l = a.len() - 1;
        let d = (a.x[l] - b.x[l]).hypot(a.y[l] - b.y[l]);
        assert!(d < 1e-4, "{pos:?}: end positions differ by {d} mm");
    }
}

#[test]
fn a_bad_profile_file_is_an_error_naming_the_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("heavy.toml");
    let text = fivebar::robot::profile::PAPER_TOML
        .replace("distal_mass_kg = 0.5", "distal_mass_kg = -0.5");
    std::fs::write(&path, text).unwrap();
    let e = fivebar::error_chain(&Profile::from_toml_file(&path).unwrap_err());
    assert!(
        e.contains("heavy.toml") && e.contains("bodies.distal_mass_kg"),
        "{e}"
    );
    let e = Profile::from_toml_file(&dir.path().join("missing.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.toml"), "{e}");
}

#[test]
fn cli_export_csv_import_and_plot_round_trip() {
    let ds = simulate_positions(&short(), &POSITIONS, DatasetKind::Test, 1, 4, None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("test.safetensors");
    ds.write(&data).unwrap();
    let bin = env!("CARGO_BIN_EXE_fivebar");
    let run = |args: &[&std::ffi::OsStr]| {
        let out = std::process::Command::new(bin).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let csv_dir = dir.path().join("csv");
    let back = dir.path().join("back.safetensors");
    let png = dir.path().join("trials.png");
    run(&[
        "export-csv".as_ref(),
        "--data".as_ref(),
        data.as_os_str(),
        "--out".as_ref(),
        csv_dir.as_os_str(),
    ]);
    assert_eq!(std::fs::read_dir(&csv_dir).unwrap().count(), 3);
    run(&[
        "import".as_ref(),
        csv_dir.as_os_str(),
        "--out".as_ref(),
        back.as_os_str(),
    ]);
    let imported = Dataset::read(&back).unwrap();
    assert_eq!(imported.kind, DatasetKind::Imported);
    assert!(
        imported.trials == ds.trials,
        "CLI export/import changed the trials"
    );
    run(&[
        "plot-trials".as_ref(),
        "--data".as_ref(),
        data.as_os_str(),
        "--out".as_ref(),
        png.as_os_str(),
    ]);
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
    // A malformed CSV makes `import` fail with the file and line in the message.
    let bad = dir.path().join("bad.csv");
    std::fs::write(
        &bad,
        "time,tau1,tau4,Fx,Fy,enc1,enc2,x,y\n0,0,0,0,0,0,0,0,0\n0,0,0,0,0,0,0,0,0\n",
    )
    .unwrap();
    let out = std::process::Command::new(bin)
        .args([
            "import".as_ref(),
            bad.as_os_str(),
            "--out".as_ref(),
            back.as_os_str(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("bad.csv:3"), "{err}");
}

/// Every profile shipped under `fixtures/profiles/` reads and validates under a
/// name of its own; revision 1 (`friction-dominated`) differs from the paper
/// profile in the torque and the duration only (`src/doc/SIMULATOR.md` section
/// "Revisions"), and the
/// friction study differs from revision 1 in its stiction ratio only.
#[test]
fn shipped_profiles_are_valid_and_differ_where_documented() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/profiles");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let p = Profile::from_toml_file(&path)
                .unwrap_or_else(|e| panic!("{}", fivebar::error_chain(&e)));
            names.push(p.name);
        }
    }
    names.sort();
    let n = names.len();
    names.dedup();
    assert!(n >= 3 && names.len() == n, "{names:?}");
    let paper = Profile::paper();
    let r1 = Profile::from_toml_file(&dir.join("friction-dominated.toml")).unwrap();
    assert_eq!((r1.name.as_str(), r1.revision), ("friction-dominated", 1));
    assert_eq!(
        (r1.drive.command_torque_nm, r1.trial.duration_s),
        (0.9, 0.5)
    );
    let mut as_r1 = paper.clone();
    as_r1.drive.command_torque_nm = 0.9;
    as_r1.trial.duration_s = 0.5;
    assert_eq!(as_r1.stamp().hash, r1.stamp().hash);
    let study = Profile::from_toml_file(&dir.join("stiction-equals-coulomb.toml")).unwrap();
    assert_eq!(study.friction.stiction_ratio, 1.0);
    let mut as_study = r1.clone();
    as_study.friction.stiction_ratio = 1.0;
    assert_eq!(as_study.stamp().hash, study.stamp().hash);
    assert_ne!(study.stamp().hash, r1.stamp().hash);
}
