//! The C interface end to end: `examples/c/predict.c`, built with
//! the system C compiler against `libfivebar_capi.a`, prints what `fivebar
//! predict` writes for the committed reference model, to the printed digits;
//! under valgrind it reads and writes nothing invalid and leaks nothing.
//!
//! The expected numbers are computed now, by `fivebar predict` on a CSV log of
//! freshly simulated trials, so the test holds whatever model is committed.
//! The static library is built by a nested `cargo build -p fivebar-capi`
//! (alone, so without default features: the library C users get). Without
//! `cc` or `valgrind` a test says on stderr that it skipped; with
//! `FIVEBAR_REQUIRE_C_TOOLS=1` (CI) a missing tool is a failure instead.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use fivebar::data::csv::trials_to_csv;
use fivebar::data::store::DatasetKind;
use fivebar::robot::experiment::simulate_positions;
use fivebar::robot::profile::Profile;

mod common;
use common::run_ok as run;

const MODEL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/fixtures/reference-full/model_12.safetensors"
);

/// The C examples, the logs they are run on, and `fivebar predict`'s output.
struct Setup {
    exe: PathBuf,
    /// `examples/c/rehome.c`.
    rehome_exe: PathBuf,
    /// Three trials (one CSV with a `trial` column) and the first alone.
    log3: PathBuf,
    log1: PathBuf,
    /// `fivebar predict --input log3` as `trial,sample,time_s,x_mm,y_mm` lines.
    expected3: Vec<String>,
}

fn have(tool: &str) -> bool {
    let found = Command::new(tool).arg("--version").output().is_ok();
    if !found {
        assert!(
            std::env::var_os("FIVEBAR_REQUIRE_C_TOOLS").is_none(),
            "`{tool}` is not installed but FIVEBAR_REQUIRE_C_TOOLS is set"
        );
        // Past the test harness's capture (which hides eprintln! of a passing test).
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED: `{tool}` is not installed; the C interface tests did not run"
        );
    }
    found
}

/// The target directory of this build's profile (`target/release` or
/// `target/debug`): this test runs from its `deps/`.
fn profile_dir() -> (PathBuf, bool) {
    let exe = std::env::current_exe().expect("the test's own path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("tests run from <target>/<profile>/deps")
        .to_path_buf();
    let release = dir.file_name().is_some_and(|n| n == "release");
    (dir, release)
}

fn setup() -> Option<&'static Setup> {
    static SETUP: OnceLock<Option<Setup>> = OnceLock::new();
    SETUP
        .get_or_init(|| {
            if !have("cc") {
                return None;
            }
            let (dir, release) = profile_dir();
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let mut build = Command::new(cargo);
            build.args(["build", "--quiet", "-p", "fivebar-capi", "--manifest-path"]);
            build.arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"));
            if release {
                build.arg("--release");
            }
            run(&mut build);
            let lib = dir.join("libfivebar_capi.a");
            assert!(lib.exists(), "{} was not built", lib.display());
            let tmp = Path::new(env!("CARGO_TARGET_TMPDIR")).join("c_api");
            std::fs::create_dir_all(&tmp).unwrap();
            let exe = tmp.join("predict_c");
            let rehome_exe = tmp.join("rehome_c");
            let root = Path::new(env!("CARGO_MANIFEST_DIR"));
            for (src, out) in [("predict.c", &exe), ("rehome.c", &rehome_exe)] {
                run(Command::new("cc")
                    .args([
                        "-std=c99",
                        "-O2",
                        "-g",
                        "-Wall",
                        "-Wextra",
                        "-pedantic",
                        "-Werror",
                    ])
                    .arg("-I")
                    .arg(root.join("src/capi/include"))
                    .arg(root.join("examples/c").join(src))
                    .arg(&lib)
                    .args(["-lpthread", "-ldl", "-lm", "-Wl,--gc-sections", "-o"])
                    .arg(out));
            }

            // Test-grid points, one per corner region, seed fixed: trials that
            // move and one that may not (the paper profile's stiction).
            let ds = simulate_positions(
                &Profile::paper(),
                &[(-150.0, -330.0), (10.0, -250.0), (130.0, -370.0)],
                DatasetKind::Test,
                1,
                14,
                None,
            )
            .expect("simulating the log");
            let (log3, log1) = (tmp.join("log3.csv"), tmp.join("log1.csv"));
            std::fs::write(&log3, trials_to_csv(&ds.trials)).unwrap();
            std::fs::write(&log1, trials_to_csv(&ds.trials[..1])).unwrap();
            let cli_out = tmp.join("cli.csv");
            run(common::fivebar(["predict", "--model", MODEL, "--input"])
                .arg(&log3)
                .arg("--out")
                .arg(&cli_out));
            // fivebar predict: sequence,position_index,trial_index,sample,
            // time_s,x_pred_mm,y_pred_mm,x_ref_mm,y_ref_mm.
            let text = std::fs::read_to_string(&cli_out).unwrap();
            let expected3 = text
                .lines()
                .skip(1)
                .map(|l| {
                    let c: Vec<&str> = l.split(',').collect();
                    [c[0], c[3], c[4], c[5], c[6]].join(",")
                })
                .collect();
            Some(Setup {
                exe,
                rehome_exe,
                log3,
                log1,
                expected3,
            })
        })
        .as_ref()
}

fn predict_c(s: &Setup, log: &Path) -> Vec<String> {
    let out = run(Command::new(&s.exe).arg(MODEL).arg(log));
    let text = String::from_utf8(out.stdout).expect("UTF-8 output");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("trial,sample,time_s,x_mm,y_mm"));
    lines.map(str::to_string).collect()
}

fn numbers(line: &str) -> Vec<f64> {
    line.split(',').map(|c| c.parse().unwrap()).collect()
}

#[test]
fn c_example_reproduces_fivebar_predict_to_the_printed_digits() {
    let Some(s) = setup() else { return };
    let got = predict_c(s, &s.log3);
    assert_eq!(s.expected3.len(), 3 * 256);
    assert_eq!(got.len(), s.expected3.len());
    for (k, (g, e)) in got.iter().zip(&s.expected3).enumerate() {
        assert_eq!(g, e, "line {k}: C example vs fivebar predict");
    }
    // Not a degenerate answer: the predicted X varies over the set.
    let xs: Vec<f64> = got.iter().map(|l| numbers(l)[3]).collect();
    let spread =
        xs.iter().cloned().fold(f64::MIN, f64::max) - xs.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 10.0, "predicted X spans only {spread} mm");
}

#[test]
fn c_example_warns_of_a_log_outside_the_training_data() {
    let Some(s) = setup() else { return };
    let clean = run(Command::new(&s.exe).arg(MODEL).arg(&s.log1));
    assert!(
        !String::from_utf8_lossy(&clean.stderr).contains("warning"),
        "{}",
        String::from_utf8_lossy(&clean.stderr)
    );
    // The same trial as a 500 Hz logger records it.
    let text = std::fs::read_to_string(&s.log1).unwrap();
    let mut lines = text.lines();
    let mut slow = format!("{}\n", lines.next().unwrap());
    for l in lines.step_by(2) {
        slow.push_str(l);
        slow.push('\n');
    }
    let log = s.log1.with_file_name("log1_500hz.csv");
    std::fs::write(&log, slow).unwrap();
    let out = run(Command::new(&s.exe).arg(MODEL).arg(&log));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("trial 0: sample rate 500 Hz is below the model's 1000 Hz"),
        "{err}"
    );
}

#[test]
fn c_example_is_clean_under_valgrind() {
    let Some(s) = setup() else { return };
    if !have("valgrind") {
        return;
    }
    let out = Command::new("valgrind")
        .args([
            "--error-exitcode=99",
            "--leak-check=full",
            "--errors-for-leak-kinds=definite,indirect",
            "--show-leak-kinds=definite,indirect",
        ])
        .arg(&s.exe)
        .arg(MODEL)
        .arg(&s.log1)
        .output()
        .expect("valgrind runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "valgrind found problems:\n{err}");
    assert!(err.contains("ERROR SUMMARY: 0 errors"), "{err}");
    // Valgrind's CPU has no AVX-512, so the kernels may take their AVX2 path;
    // it chains the same multiply-adds (the printed digits were identical
    // when this was written), so a printed digit is a generous bound.
    let text = String::from_utf8(out.stdout).unwrap();
    let got: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(got.len(), 256);
    for (g, e) in got.iter().zip(&s.expected3) {
        let (g, e) = (numbers(g), numbers(e));
        assert_eq!(g[..3], e[..3]);
        for c in 3..5 {
            assert!(
                (g[c] - e[c]).abs() <= 1.5e-4,
                "one printed digit: {g:?} vs {e:?}"
            );
        }
    }
}

/// The reference ensemble and its committed calibration (`fixtures/rehome/`).
fn ensemble() -> (PathBuf, Vec<PathBuf>) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let runs = root.join("fixtures/reference-full/runs/cnn-bigru-kinematic-12");
    (
        root.join("fixtures/rehome/calibration.json"),
        (0..3)
            .map(|k| runs.join(format!("seed-{k}/model.safetensors")))
            .collect(),
    )
}

/// `key: values` lines of the C example as (key, text).
fn keyed(text: &str) -> Vec<(String, String)> {
    text.lines()
        .filter_map(|l| l.split_once(": "))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

#[test]
fn c_rehome_gives_fivebar_rehome_s_answer_and_verdict() {
    let Some(s) = setup() else { return };
    let (cal, models) = ensemble();
    // Two trials at one start (the paper profile's start error aside: each
    // trial's own draw), and the same start with a heavier payload.
    let dir = s.log1.parent().unwrap();
    let mut heavy = Profile::paper();
    heavy.payload.mass_kg = 3.2;
    for (profile, name, verdict, code) in [
        (Profile::paper(), "rehome_ok.csv", "ok", 0),
        (heavy, "rehome_heavy.csv", "unreliable", 3),
    ] {
        let ds = simulate_positions(&profile, &[(10.0, -310.0)], DatasetKind::Test, 2, 21, None)
            .expect("simulating the log");
        let log = dir.join(name);
        std::fs::write(&log, trials_to_csv(&ds.trials)).unwrap();
        let c = Command::new(&s.rehome_exe)
            .arg(&cal)
            .arg(&log)
            .args(&models)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&c.stdout).into_owned();
        assert_eq!(
            c.status.code(),
            Some(code),
            "{text}{}",
            String::from_utf8_lossy(&c.stderr)
        );
        let got = keyed(&text);
        let get = |k: &str| {
            &got.iter()
                .find(|(a, _)| a == k)
                .unwrap_or_else(|| panic!("{k}: {text}"))
                .1
        };
        assert_eq!(get("verdict"), verdict);
        assert_eq!(get("trials"), "2");
        assert_eq!(get("models"), "3");
        // The CLI on the same two trials, as two logs.
        let (a, b) = (dir.join(format!("a_{name}")), dir.join(format!("b_{name}")));
        std::fs::write(&a, trials_to_csv(&ds.trials[..1])).unwrap();
        std::fs::write(&b, trials_to_csv(&ds.trials[1..])).unwrap();
        let cli = common::fivebar(["rehome", "--json", "--calibration"])
            .arg(&cal)
            .arg("--model")
            .args(&models)
            .arg("--input")
            .arg(&a)
            .arg(&b)
            .output()
            .unwrap();
        assert_eq!(cli.status.code(), Some(code));
        let j: serde_json::Value = serde_json::from_slice(&cli.stdout).unwrap();
        assert_eq!(j["verdict"], verdict);
        let pair = |v: &serde_json::Value, d: usize| {
            format!(
                "{:.d$},{:.d$}",
                v[0].as_f64().unwrap(),
                v[1].as_f64().unwrap()
            )
        };
        assert_eq!(get("start_mm"), &pair(&j["start_mm"], 4));
        assert_eq!(get("ellipse_mm"), &pair(&j["region"]["ellipse_mm"], 4));
        assert_eq!(
            get("half_width_mm"),
            &pair(&j["region"]["half_width_mm"], 4)
        );
        assert_eq!(get("theta_rad"), &pair(&j["theta_rad"], 6));
        assert_eq!(
            get("encoder_offsets_rad"),
            &pair(&j["encoder_offsets_rad"][0], 6)
        );
        let reasons = get("reasons");
        if code == 0 {
            assert_eq!(reasons, "0");
            // Near the truth, inside the stated region.
            let start: Vec<f64> = get("start_mm")
                .split(',')
                .map(|v| v.parse().unwrap())
                .collect();
            let e = [start[0] - ds.trials[0].x[0], start[1] - ds.trials[0].y[0]];
            assert!(e[0].hypot(e[1]) < 5.0, "{e:?}");
        } else {
            assert!(
                reasons.contains("force per joint acceleration"),
                "{reasons}"
            );
            // The unreliable path (every output and the reasons written)
            // reads and writes nothing invalid and leaks nothing.
            if have("valgrind") {
                let v = Command::new("valgrind")
                    .args([
                        "--error-exitcode=99",
                        "--leak-check=full",
                        "--errors-for-leak-kinds=definite,indirect",
                    ])
                    .arg(&s.rehome_exe)
                    .arg(&cal)
                    .arg(&log)
                    .args(&models)
                    .output()
                    .unwrap();
                let err = String::from_utf8_lossy(&v.stderr);
                assert_eq!(v.status.code(), Some(3), "valgrind found problems:\n{err}");
                assert!(err.contains("ERROR SUMMARY: 0 errors"), "{err}");
            }
        }
    }
}
