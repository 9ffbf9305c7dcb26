//! Bad input everywhere: every command, given a malformed file or
//! argument, exits non-zero, names the input and the problem on stderr, and never
//! panics.
//!
//! The valid base files (a tiny simulated training and test set, a CSV trial, a
//! profile, a training config, a model trained for one epoch) are made at the
//! start; each case then breaks one thing. The table lists, per case, the command
//! line and the substrings stderr must contain (the input's name and the problem);
//! no part of the message may be said twice.

use fivebar::data::csv::trial_to_csv;
use fivebar::data::features::FeatureSet;
use fivebar::data::store::{Dataset, DatasetKind};
use fivebar::robot::experiment::simulate_positions;
use fivebar::robot::profile::Profile;
use fivebar::train::checkpoint::TrainedModel;
use std::path::{Path, PathBuf};
use std::process::Output;

mod common;

const PAPER_TOML: &str = include_str!("../fixtures/profiles/paper.toml");

/// The training config of the base model: one epoch of a very small network.
const TINY_CONFIG: &str = "epochs = 1\nbatch_size = 2\n[data]\nseq_len = 32\n\
[model]\nconv_layers = 1\nfilters = 4\nkernel = 3\nhidden = 4\nfc = 4\n";

fn fivebar(args: &[String]) -> Output {
    common::fivebar(args)
        .output()
        .expect("the fivebar binary runs")
}

/// A safetensors file with its JSON header edited by `f` (offsets untouched).
fn edit_header(bytes: &[u8], f: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    f(&mut header);
    let mut head = serde_json::to_vec(&header).unwrap();
    // Padded with spaces to a multiple of 8 bytes, as safetensors writes it.
    head.resize(head.len().next_multiple_of(8), b' ');
    [
        &(head.len() as u64).to_le_bytes()[..],
        &head,
        &bytes[8 + n..],
    ]
    .concat()
}

/// Sets one string of the `__metadata__` map.
fn set_meta(bytes: &[u8], key: &str, value: &str) -> Vec<u8> {
    edit_header(bytes, |h| {
        h["__metadata__"][key] = serde_json::Value::String(value.to_string());
    })
}

struct Files {
    _dir: tempfile::TempDir,
    root: PathBuf,
}

impl Files {
    fn p(&self, name: &str) -> String {
        self.root.join(name).display().to_string()
    }
    fn write(&self, name: &str, bytes: impl AsRef<[u8]>) -> String {
        std::fs::write(self.root.join(name), bytes).unwrap();
        self.p(name)
    }
    fn read(&self, name: &str) -> Vec<u8> {
        std::fs::read(self.root.join(name)).unwrap()
    }
}

fn setup() -> Files {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let files = Files { _dir: dir, root };
    let profile = Profile::paper();
    let train = simulate_positions(
        &profile,
        &[(30.0, -300.0), (-10.0, -320.0)],
        DatasetKind::Train,
        2,
        5,
        None,
    )
    .unwrap();
    train
        .write(Path::new(&files.p("train.safetensors")))
        .unwrap();
    let test =
        simulate_positions(&profile, &[(10.0, -310.0)], DatasetKind::Test, 2, 6, None).unwrap();
    test.write(Path::new(&files.p("test.safetensors"))).unwrap();
    files.write("trial.csv", trial_to_csv(&test.trials[0]));
    files.write("tiny.toml", TINY_CONFIG);
    let out = fivebar(&[
        "train".into(),
        "--data".into(),
        files.p("train.safetensors"),
        "--out".into(),
        files.p("run"),
        "--config".into(),
        files.p("tiny.toml"),
    ]);
    assert!(
        out.status.success(),
        "training the base model failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    files
}

struct Case {
    name: &'static str,
    args: Vec<String>,
    /// Substrings stderr must contain (input name, problem).
    expect: Vec<String>,
}

fn case(name: &'static str, args: &[&str], expect: &[&str]) -> Case {
    Case {
        name,
        args: args.iter().map(|s| s.to_string()).collect(),
        expect: expect.iter().map(|s| s.to_string()).collect(),
    }
}

/// Replaces the first `from` in `text`, insisting it is there.
fn replace(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "base text lacks {from:?}");
    text.replacen(from, to, 1)
}

/// A run folder the test itself holds locked while the cases run.
const LOCKED_RUN: &str = "locked_run";

/// `csv` (fivebar's own, labelled) without its metadata comment and labels: a
/// robot's log.
fn unlabelled_csv(csv: &str) -> String {
    csv.lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            format!("{}\n", cells[..7].join(","))
        })
        .collect()
}

fn cases(f: &Files) -> Vec<Case> {
    let mut v = Vec::new();
    let csv = String::from_utf8(f.read("trial.csv")).unwrap();
    let train_bytes = f.read("train.safetensors");
    let model_bytes = f.read("run/model.safetensors");
    let out_csv = f.p("out.csv");
    let out_dir = f.p("out");
    let run2 = f.p("run2");

    // Profiles (simulate --profile).
    let sim = |file: &str| {
        vec![
            "simulate",
            "--profile",
            file,
            "--out",
            &out_dir,
            "--train-trials",
            "1",
            "--test-trials",
            "1",
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>()
    };
    let mut push = |name: &'static str, args: Vec<String>, expect: &[&str]| {
        v.push(Case {
            name,
            args,
            expect: expect.iter().map(|s| s.to_string()).collect(),
        })
    };
    let missing = f.p("missing.toml");
    push(
        "profile: missing file",
        sim(&missing),
        &["missing.toml", "No such file"],
    );
    let p = f.write("empty.toml", "");
    push(
        "profile: empty file",
        sim(&p),
        &["empty.toml", "missing field"],
    );
    for (name, file, from, to, expect) in [
        (
            "profile: unknown key",
            "unknown_key.toml",
            "mass_kg = 1.6",
            "mass_kg = 1.6\nmas_kg = 2.0",
            &["unknown_key.toml", "mas_kg"][..],
        ),
        (
            "profile: negative length",
            "negative_length.toml",
            "l2_m = 0.28",
            "l2_m = -0.28",
            &["negative_length.toml", "geometry.l2_m", "positive"],
        ),
        (
            "profile: zero mass",
            "zero_mass.toml",
            "platform_mass_kg = 0.6",
            "platform_mass_kg = 0.0",
            &["zero_mass.toml", "bodies.platform_mass_kg"],
        ),
        (
            "profile: wrong value type",
            "string_value.toml",
            "gear_ratio = 10.0",
            "gear_ratio = \"ten\"",
            &["string_value.toml", "gear_ratio"],
        ),
    ] {
        let p = f.write(file, replace(PAPER_TOML, from, to));
        push(name, sim(&p), expect);
    }
    let p = f.write("binary.toml", [0xffu8, 0xfe, 0x00, 0x41]);
    push("profile: not UTF-8", sim(&p), &["binary.toml", "UTF-8"]);

    // CSV trials (import).
    let import = |file: &str| -> Vec<String> {
        vec![
            "import".into(),
            file.into(),
            "--out".into(),
            f.p("imported.safetensors"),
        ]
    };
    push(
        "csv: missing file",
        import(&f.p("missing.csv")),
        &["missing.csv", "No such file"],
    );
    let p = f.write("empty.csv", "");
    push("csv: empty file", import(&p), &["empty.csv", "empty file"]);
    let p = f.write(
        "no_fy.csv",
        replace(&csv, "time,tau1,tau4,Fx,Fy,", "time,tau1,tau4,Fx,Fz,"),
    );
    push(
        "csv: missing column",
        import(&p),
        &["no_fy.csv", "missing column \"Fy\""],
    );
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    // lines[0] is the metadata comment, lines[1] the header, data from lines[2].
    // One cell of one line replaced: (line, column, text).
    for (name, file, row, col, value, expect) in [
        (
            "csv: non-numeric cell",
            "non_numeric.csv",
            5,
            3,
            "125x",
            &["non_numeric.csv:6", "\"Fx\"", "125x", "not a number"][..],
        ),
        (
            "csv: NaN cell",
            "nan.csv",
            7,
            4,
            "NaN",
            &["nan.csv:8", "\"Fy\"", "not finite"],
        ),
        (
            "csv: infinite cell",
            "inf.csv",
            9,
            6,
            "inf",
            &["inf.csv:10", "\"enc2\"", "not finite"],
        ),
    ] {
        let mut bad = lines.clone();
        let mut cells: Vec<String> = bad[row].split(',').map(String::from).collect();
        cells[col] = value.into();
        bad[row] = cells.join(",");
        let p = f.write(file, bad.join("\n"));
        push(name, import(&p), expect);
    }
    let mut bad = lines.clone();
    let t2: Vec<String> = bad[3].split(',').map(String::from).collect();
    let mut cells: Vec<String> = bad[4].split(',').map(String::from).collect();
    cells[0] = t2[0].clone();
    bad[4] = cells.join(",");
    let p = f.write("time.csv", bad.join("\n"));
    push(
        "csv: non-increasing time",
        import(&p),
        &["time.csv:5", "does not increase"],
    );
    let mut bad = lines.clone();
    bad[6].push_str(",1.0");
    let p = f.write("wide_row.csv", bad.join("\n"));
    push(
        "csv: wrong number of cells",
        import(&p),
        &["wide_row.csv:7", "10 cells, the header has 9"],
    );
    lines[0] = "# fivebar-meta {\"position_index\": -3}".into();
    let p = f.write("bad_meta.csv", lines.join("\n"));
    push(
        "csv: malformed metadata comment",
        import(&p),
        &["bad_meta.csv:1", "fivebar-meta"],
    );

    // Robot logs: names, units, labels.
    let with = |mut args: Vec<String>, extra: &[&str]| {
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    };
    let plain = unlabelled_csv(&csv);
    let log = f.write("log.csv", &plain);
    push(
        "logs: unknown --columns key",
        with(import(&log), &["--columns", "Fz=force_z"]),
        &["--columns", "unknown column \"Fz\"", "Fx"],
    );
    push(
        "logs: --columns item without =",
        with(import(&log), &["--columns", "Fx"]),
        &["--columns", "\"Fx\" is not NAME=COLUMN"],
    );
    push(
        "logs: mapped column not in the file",
        with(import(&log), &["--columns", "Fx=force_x"]),
        &[
            "log.csv:1",
            "missing column \"force_x\"",
            "--columns Fx=force_x",
        ],
    );
    push(
        "logs: bad unit",
        with(import(&log), &["--angle-unit", "grad"]),
        &["--angle-unit", "grad"],
    );
    push(
        "logs: counts without counts per revolution",
        with(import(&log), &["--angle-unit", "counts"]),
        &["--counts-per-rev"],
    );
    push(
        "logs: motor torque without gear ratio",
        with(import(&log), &["--torque-side", "motor"]),
        &["--gear-ratio"],
    );
    push(
        "logs: bad gear ratio",
        with(import(&log), &["--torque-side", "motor", "--gear-ratio=-3"]),
        &["--gear-ratio", "-3", "positive"],
    );
    push(
        "logs: bad delimiter",
        with(import(&log), &["--delimiter", "|"]),
        &["--delimiter", "\"|\" is not a separator"],
    );
    let mut semi: Vec<String> = plain.lines().map(|l| l.replace(',', ";")).collect();
    let mut cells: Vec<String> = semi[4].split(';').map(String::from).collect();
    cells[5] = "\"0,25\"".into();
    semi[4] = cells.join(";");
    let p = f.write("semicolon_bad.csv", semi.join("\r\n"));
    push(
        "logs: non-numeric cell (;, CRLF, quoted) named by line and column",
        import(&p),
        &[
            "semicolon_bad.csv:5",
            "column 6 \"enc1\"",
            "\"0,25\" is not a number",
        ],
    );
    let p = f.write("half_labelled.csv", replace(&csv, "enc2,x,y", "enc2,x,z"));
    push(
        "logs: x without y",
        import(&p),
        &["half_labelled.csv:2", "\"x\" without \"y\""],
    );
    push(
        "logs: labelled and unlabelled logs in one import",
        vec![
            "import".into(),
            f.p("trial.csv"),
            log.clone(),
            "--out".into(),
            f.p("mixed.safetensors"),
        ],
        &["log.csv has no labels", "trial.csv has labels", "separate"],
    );
    push(
        "logs: evaluate on an unlabelled log",
        vec![
            "evaluate".into(),
            "--model".into(),
            f.p("run/model.safetensors"),
            "--data".into(),
            log.clone(),
            "--out".into(),
            out_dir.clone(),
        ],
        &["log.csv", "no labels", "evaluate"],
    );
    let unlabelled = f.p("unlabelled.safetensors");
    let mut ds = Dataset::read(Path::new(&f.p("train.safetensors"))).unwrap();
    ds.kind = DatasetKind::Imported;
    for t in &mut ds.trials {
        t.x.clear();
        t.y.clear();
    }
    ds.write(Path::new(&unlabelled)).unwrap();
    push(
        "logs: train on an unlabelled data set",
        vec![
            "train".into(),
            "--data".into(),
            unlabelled.clone(),
            "--out".into(),
            f.p("run_unlabelled"),
            "--config".into(),
            f.p("tiny.toml"),
        ],
        &["unlabelled.safetensors", "no labels", "train"],
    );
    push(
        "logs: evaluate on an unlabelled data set",
        vec![
            "evaluate".into(),
            "--model".into(),
            f.p("run/model.safetensors"),
            "--data".into(),
            unlabelled.clone(),
            "--out".into(),
            out_dir.clone(),
        ],
        &["unlabelled.safetensors", "no labels", "evaluate"],
    );

    // Run folders.
    let train_into = |out: &str| -> Vec<String> {
        vec![
            "train".into(),
            "--data".into(),
            f.p("train.safetensors"),
            "--out".into(),
            out.into(),
            "--config".into(),
            f.p("tiny.toml"),
        ]
    };
    push(
        "run folder: train into a finished run",
        train_into(&f.p("run")),
        &[
            "run: holds a run",
            "model.safetensors",
            "--resume",
            "--overwrite",
        ],
    );
    push(
        "run folder: --resume with --overwrite",
        with(train_into(&f.p("run")), &["--resume", "--overwrite"]),
        &["--resume", "--overwrite", "cannot be used with"],
    );
    let pid = format!("pid {}", std::process::id());
    push(
        "run folder: locked by another writer",
        train_into(&f.p(LOCKED_RUN)),
        &[LOCKED_RUN, "another process is writing", &pid],
    );

    // Data-set files (export-csv, train).
    let export = |file: &str| -> Vec<String> {
        vec![
            "export-csv".into(),
            "--data".into(),
            file.into(),
            "--out".into(),
            out_dir.clone(),
        ]
    };
    push(
        "data set: missing file",
        export(&f.p("missing.safetensors")),
        &["missing.safetensors", "No such file"],
    );
    let p = f.write("empty.safetensors", "");
    push(
        "data set: empty file",
        export(&p),
        &["empty.safetensors", "not a safetensors file"],
    );
    let p = f.write(
        "truncated.safetensors",
        &train_bytes[..train_bytes.len() / 2],
    );
    push(
        "data set: truncated",
        export(&p),
        &["truncated.safetensors", "not a safetensors file"],
    );
    let mut flipped = train_bytes.clone();
    flipped[8] ^= 0x01; // the header's opening '{' becomes 'z'
    let p = f.write("flipped.safetensors", flipped);
    push(
        "data set: bit flip in the header",
        export(&p),
        &["flipped.safetensors", "not a safetensors file"],
    );
    let mut huge = train_bytes.clone();
    huge[..8].copy_from_slice(&(u64::MAX - 7).to_le_bytes());
    let p = f.write("huge_header.safetensors", huge);
    push(
        "data set: huge declared header length",
        export(&p),
        &["huge_header.safetensors", "not a safetensors file"],
    );
    let p = f.write(
        "wrong_dtype.safetensors",
        edit_header(&train_bytes, |h| h["Fx"]["dtype"] = "I64".into()),
    );
    push(
        "data set: wrong dtype",
        export(&p),
        &["wrong_dtype.safetensors", "\"Fx\"", "F64"],
    );
    let p = f.write("newer.safetensors", set_meta(&train_bytes, "version", "2"));
    push(
        "data set: newer format version",
        export(&p),
        &["newer.safetensors", "unsupported version 2"],
    );
    let p = f.write(
        "bad_kind.safetensors",
        set_meta(&train_bytes, "kind", "validation"),
    );
    push(
        "data set: unknown kind",
        export(&p),
        &["bad_kind.safetensors", "unknown kind"],
    );
    push(
        "data set: a model file given as a data set",
        export(&f.p("run/model.safetensors")),
        &["model.safetensors", "fivebar-model", "fivebar-dataset"],
    );
    let train_args = |data: &str, extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = vec![
            "train".into(),
            "--data".into(),
            data.into(),
            "--out".into(),
            run2.clone(),
        ];
        if !extra.contains(&"--config") {
            a.extend(["--config".into(), f.p("tiny.toml")]);
        }
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let mut ds = Dataset::read(Path::new(&f.p("train.safetensors"))).unwrap();
    ds.trials[1].fx[17] = f64::NAN;
    ds.write(Path::new(&f.p("nan.safetensors"))).unwrap();
    push(
        "data set: NaN sample",
        train_args(&f.p("nan.safetensors"), &[]),
        &[
            "nan.safetensors",
            "trial 1",
            "Fx",
            "sample 17",
            "non-finite",
        ],
    );
    let mut ds = Dataset::read(Path::new(&f.p("train.safetensors"))).unwrap();
    ds.trials[2].enc1[40] = f64::INFINITY;
    ds.write(Path::new(&f.p("inf.safetensors"))).unwrap();
    push(
        "data set: infinite sample",
        train_args(&f.p("inf.safetensors"), &[]),
        &[
            "inf.safetensors",
            "trial 2",
            "enc1",
            "sample 40",
            "non-finite",
        ],
    );
    let mut ds = Dataset::read(Path::new(&f.p("train.safetensors"))).unwrap();
    ds.trials.clear();
    ds.write(Path::new(&f.p("no_trials.safetensors"))).unwrap();
    push(
        "data set: no trials",
        train_args(&f.p("no_trials.safetensors"), &[]),
        &["no_trials.safetensors", "no trials"],
    );
    let mut ds = Dataset::read(Path::new(&f.p("train.safetensors"))).unwrap();
    let t = &mut ds.trials[0];
    for s in t.signals_mut() {
        s.truncate(1);
    }
    ds.write(Path::new(&f.p("short.safetensors"))).unwrap();
    push(
        "data set: a one-sample trial",
        train_args(&f.p("short.safetensors"), &[]),
        &["short.safetensors", "trial 0", "at least 2 samples"],
    );
    push(
        "train: directory without train.safetensors",
        train_args(&f.p("run"), &[]),
        &["train.safetensors", "No such file"],
    );

    // Training configs: (case, file, its text, what stderr must say), each
    // given to `train --config`.
    let broken_configs: [(&'static str, &str, &str, &[&str]); 5] = [
        (
            "config: unknown key",
            "typo.toml",
            "epoch = 3\n",
            &["typo.toml", "epoch"],
        ),
        (
            "config: zero batch size",
            "zero_batch.toml",
            "batch_size = 0\n",
            &["zero_batch.toml", "batch_size", "at least 1"],
        ),
        (
            "config: even kernel",
            "even_kernel.toml",
            "[model]\nkernel = 4\n",
            &["even_kernel.toml", "model.kernel", "odd"],
        ),
        (
            "config: impossible feature set",
            "features.toml",
            "[data]\nfeatures = 5\n",
            &["features.toml", "2, 4 or 12"],
        ),
        (
            "config: negative learning rate",
            "lr.toml",
            "[optim]\nlearning_rate = -1.0\n",
            &["lr.toml", "optim.learning_rate", "positive"],
        ),
    ];
    for (name, file, text, expect) in broken_configs {
        let p = f.write(file, text);
        push(
            name,
            train_args(&f.p("train.safetensors"), &["--config", &p]),
            expect,
        );
    }
    push(
        "train: --features 5",
        train_args(&f.p("train.safetensors"), &["--features", "5"]),
        &["--features", "2, 4 or 12"],
    );
    push(
        "train: --resume without a checkpoint",
        train_args(&f.p("train.safetensors"), &["--resume"]),
        &["checkpoint.safetensors", "nothing to resume"],
    );
    let p = f.write("big_batch.toml", "batch_size = 64\n[data]\nseq_len = 32\n");
    push(
        "train: batch larger than the data set",
        train_args(&f.p("train.safetensors"), &["--config", &p]),
        &["batch size 64", "4 sequences"],
    );

    // Model files (predict, evaluate).
    let predict = |model: &str, input: &str| -> Vec<String> {
        vec![
            "predict".into(),
            "--model".into(),
            model.into(),
            "--input".into(),
            input.into(),
            "--out".into(),
            out_csv.clone(),
        ]
    };
    let test = f.p("test.safetensors");
    push(
        "model: missing file",
        predict(&f.p("missing_model.safetensors"), &test),
        &["missing_model.safetensors", "No such file"],
    );
    let mut huge = model_bytes.clone();
    huge[..8].copy_from_slice(&(u64::MAX - 7).to_le_bytes());
    // (case, file, its bytes, what stderr must say), each given to `predict`.
    let broken_models: Vec<(&'static str, &str, Vec<u8>, &[&str])> = vec![
        (
            "model: truncated",
            "model_trunc.safetensors",
            model_bytes[..model_bytes.len() - 5].to_vec(),
            &["model_trunc.safetensors", "not a safetensors file"],
        ),
        (
            "model: huge declared header length",
            "model_huge.safetensors",
            huge,
            &["model_huge.safetensors", "not a safetensors file"],
        ),
        (
            "model: wrong dtype",
            "model_dtype.safetensors",
            edit_header(&model_bytes, |h| h["conv1.weight"]["dtype"] = "I32".into()),
            &["model_dtype.safetensors", "conv1.weight", "dtype I32"],
        ),
        (
            "model: wrong shape",
            "model_shape.safetensors",
            edit_header(&model_bytes, |h| {
                h["fc1.bias"]["shape"] = serde_json::json!([2, 2]);
            }),
            &["model_shape.safetensors", "fc1.bias", "shape"],
        ),
        (
            "model: a tensor renamed",
            "model_extra.safetensors",
            edit_header(&model_bytes, |h| {
                let fc = h["fc2.bias"].clone();
                h.as_object_mut().unwrap().remove("fc2.bias");
                h["head.bias"] = fc;
            }),
            &["model_extra.safetensors", "fc2.bias", "missing"],
        ),
        (
            "model: newer format version",
            "model_newer.safetensors",
            set_meta(&model_bytes, "version", "2"),
            &["model_newer.safetensors", "version", "2"],
        ),
        (
            "model: malformed normaliser",
            "model_norm.safetensors",
            set_meta(&model_bytes, "normaliser", "{\"inputs\": 3}"),
            &["model_norm.safetensors", "normaliser"],
        ),
    ];
    for (name, file, bytes, expect) in broken_models {
        let p = f.write(file, bytes);
        push(name, predict(&p, &test), expect);
    }
    push(
        "model: a data set given as the model",
        predict(&test, &test),
        &["test.safetensors", "conv1.weight", "missing"],
    );
    push(
        "model: the checkpoint given as the model",
        predict(&f.p("run/checkpoint.safetensors"), &test),
        &["checkpoint.safetensors", "num_batches_tracked", "missing"],
    );
    push(
        "model: a foreign safetensors file (PyTorch fixture with extra tensors)",
        predict(
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/fixtures/pytorch/paper.safetensors"
            ),
            &test,
        ),
        &["paper.safetensors", "not part of the model's state_dict"],
    );
    let mut tm = TrainedModel::load(Path::new(&f.p("run/model.safetensors"))).unwrap();
    tm.preprocess.features = FeatureSet::Four;
    tm.save(Path::new(&f.p("model_features.safetensors")))
        .unwrap();
    push(
        "model: feature set does not match the network",
        predict(&f.p("model_features.safetensors"), &test),
        &["model_features.safetensors", "feature set 4", "12 inputs"],
    );
    let mut tm = TrainedModel::load(Path::new(&f.p("run/model.safetensors"))).unwrap();
    tm.normaliser.inputs.mean.pop();
    tm.normaliser.inputs.std.pop();
    tm.save(Path::new(&f.p("model_channels.safetensors")))
        .unwrap();
    push(
        "model: normaliser with the wrong channel count",
        predict(&f.p("model_channels.safetensors"), &test),
        &["model_channels.safetensors", "11 channels", "12"],
    );
    push(
        "predict: CSV input with NaN",
        predict(&f.p("run/model.safetensors"), &f.p("nan.csv")),
        &["nan.csv:8", "not finite"],
    );
    push(
        "predict: data set input with NaN",
        predict(&f.p("run/model.safetensors"), &f.p("nan.safetensors")),
        &["nan.safetensors", "sample 17", "non-finite"],
    );
    push(
        "evaluate: truncated model",
        vec![
            "evaluate".into(),
            "--model".into(),
            f.p("model_trunc.safetensors"),
            "--data".into(),
            test.clone(),
            "--out".into(),
            out_dir.clone(),
        ],
        &["model_trunc.safetensors", "not a safetensors file"],
    );
    push(
        "evaluate: truncated test set",
        vec![
            "evaluate".into(),
            "--model".into(),
            f.p("run/model.safetensors"),
            "--data".into(),
            f.p("truncated.safetensors"),
            "--out".into(),
            out_dir.clone(),
        ],
        &["truncated.safetensors", "not a safetensors file"],
    );

    // Kinematics: poses and geometry from the command line.
    v.push(case(
        "kinematics: unreachable point",
        &["kinematics", "ik", "--x", "1.0", "--y", "-1.0"],
        &["(1, -1)", "out of reach"],
    ));
    v.push(case(
        "kinematics: NaN coordinate",
        &["kinematics", "ik", "--x", "NaN", "--y", "-0.3"],
        &["x", "must be finite"],
    ));
    v.push(case(
        "kinematics: motor angles with no assembly",
        &[
            "kinematics",
            "fk",
            "--theta1",
            "3.14159",
            "--theta4",
            "0",
            "--links",
            "0.18,0.05,0.05,0.18,0.14,0.06",
        ],
        &["theta1 = 3.14159", "no assembly"],
    ));
    v.push(case(
        "kinematics: singular pose",
        &[
            "kinematics",
            "fk",
            "--theta1",
            "3.141592653589793",
            "--theta4",
            "0",
            "--links",
            "0.18,0.22,0.22,0.18,0.14,0.06",
        ],
        &["Jacobian at (0,", "singular pose", "parallel"],
    ));
    v.push(case(
        "kinematics: five link lengths",
        &[
            "kinematics",
            "ik",
            "--x",
            "0",
            "--y",
            "-0.3",
            "--links",
            "0.18,0.28,0.28,0.18,0.14",
        ],
        &["--links", "six lengths", "got 5"],
    ));
    v.push(case(
        "kinematics: negative link length",
        &[
            "kinematics",
            "ik",
            "--x",
            "0",
            "--y",
            "-0.3",
            "--links",
            "0.18,-0.28,0.28,0.18,0.14,0.06",
        ],
        &["--links", "L2 = -0.28", "positive"],
    ));
    v.push(case(
        "kinematics: profile with zero mass",
        &[
            "kinematics",
            "ik",
            "--x",
            "0",
            "--y",
            "-0.3",
            "--profile",
            &f.p("zero_mass.toml"),
        ],
        &["zero_mass.toml", "bodies.platform_mass_kg"],
    ));
    v.push(case(
        "kinematics: unknown working mode",
        &[
            "kinematics",
            "ik",
            "--x",
            "0",
            "--y",
            "-0.3",
            "--working-mode=up",
        ],
        &["--working-mode", "up"],
    ));
    // Re-homing: calibrations that are missing, foreign or for other models,
    // limits that are not distances, too little validation data.
    let model = f.p("run/model.safetensors");
    let not_json = f.write("cal_garbage.json", "not json");
    let other = f.write(
        "cal_other.json",
        r#"{"format":"fivebar-rehome-calibration","version":1,"level":0.95,"models":[{"name":"x","fingerprint":"0000000000000000"}],"measure":"constant","floor_mm":[1.0,1.0],"quantiles":[{"k":1,"groups":100,"axis":[2.0,2.0],"point":2.5}],"validation":{"files":[],"positions":0,"trials":0,"selection_positions":0,"profile":null},"candidates":[]}"#,
    );
    v.push(case(
        "rehome: calibration file missing",
        &[
            "rehome",
            "--model",
            &model,
            "--input",
            &f.p("trial.csv"),
            "--calibration",
            &f.p("nope.json"),
        ],
        &["nope.json", "reading it"],
    ));
    v.push(case(
        "rehome: calibration not JSON",
        &[
            "rehome",
            "--model",
            &model,
            "--input",
            &f.p("trial.csv"),
            "--calibration",
            &not_json,
        ],
        &["cal_garbage.json", "not a calibration file"],
    ));
    v.push(case(
        "rehome: calibration for other models",
        &[
            "rehome",
            "--model",
            &model,
            "--input",
            &f.p("trial.csv"),
            "--calibration",
            &other,
        ],
        &[
            "cal_other.json",
            "made for other models",
            "model.safetensors",
        ],
    ));
    v.push(case(
        "rehome: limit not a distance",
        &[
            "rehome",
            "--model",
            &model,
            "--input",
            &f.p("trial.csv"),
            "--max-region-mm=0",
        ],
        &["--max-region-mm 0", "positive"],
    ));
    v.push(case(
        "calibrate: too few validation positions",
        &[
            "calibrate",
            "--model",
            &model,
            "--data",
            &f.p("test.safetensors"),
            "--out",
            &f.p("cal.json"),
        ],
        &["calibrating", "1 validation positions", "at least 80"],
    ));
    v.push(case(
        "coverage: calibration for other models",
        &[
            "coverage",
            "--model",
            &model,
            "--calibration",
            &other,
            "--data",
            &f.p("test.safetensors"),
            "--out",
            &f.p("cov"),
        ],
        &["cal_other.json", "made for other models"],
    ));
    // The physics side: nothing to refine or identify from.
    let unlabelled = f.write(
        "unlabelled.csv",
        unlabelled_csv(&std::fs::read_to_string(f.p("trial.csv")).unwrap()),
    );
    v.push(case(
        "hybrid: --every 0",
        &[
            "hybrid",
            "--model",
            &model,
            "--data",
            &f.p("test.safetensors"),
            "--every",
            "0",
            "--out",
            &f.p("hy"),
        ],
        &["--every 0"],
    ));
    v.push(case(
        "hybrid: a log without labels",
        &[
            "hybrid",
            "--model",
            &model,
            "--data",
            &unlabelled,
            "--out",
            &f.p("hy"),
        ],
        &["unlabelled.csv", "no labels"],
    ));
    v.push(case(
        "identify: --every 0",
        &[
            "identify",
            "--data",
            &f.p("train.safetensors"),
            "--every",
            "0",
            "--out",
            &f.p("id"),
        ],
        &["--every 0"],
    ));
    v.push(case(
        "identify: a model file as data",
        &["identify", "--data", &model, "--out", &f.p("id")],
        &["model.safetensors", "reading the data set"],
    ));
    v
}

/// A `: `-separated part of the `error:` line said twice ("x.toml: x.toml: ..."
/// when a context and its cause both name the file).
fn repeated_segment(stderr: &str) -> Option<String> {
    let line = stderr.lines().find(|l| l.starts_with("error: "))?;
    let parts: Vec<&str> = line["error: ".len()..].split(": ").collect();
    parts
        .iter()
        .enumerate()
        .find(|(i, p)| parts[..*i].contains(p))
        .map(|(_, p)| p.to_string())
}

#[test]
fn every_malformed_input_is_refused_clearly() {
    let files = setup();
    let _held = fivebar::runlock::RunLock::acquire(&files.root.join(LOCKED_RUN)).unwrap();
    let cases = cases(&files);
    assert!(cases.len() >= 90, "only {} cases", cases.len());
    let mut failures = Vec::new();
    for c in &cases {
        let out = fivebar(&c.args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        let mut problems = Vec::new();
        if out.status.success() {
            problems.push("exited 0".to_string());
        }
        if stderr.contains("panicked") {
            problems.push("panicked".to_string());
        }
        for e in &c.expect {
            if !stderr.contains(e.as_str()) {
                problems.push(format!("stderr lacks {e:?}"));
            }
        }
        if let Some(seg) = repeated_segment(&stderr) {
            problems.push(format!("the message says {seg:?} twice"));
        }
        if !problems.is_empty() {
            failures.push(format!(
                "{}: {}\n  args: {:?}\n  stderr: {}",
                c.name,
                problems.join(", "),
                c.args,
                stderr.trim()
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
    eprintln!("{} malformed inputs refused clearly", cases.len());
}

/// Logs as loggers and spreadsheets write them are read, and read as the
/// same trial: byte-order mark, CRLF, quoted cells, columns in another order,
/// extra columns, comment and blank lines, `;` and tab separators, other
/// names and units through the log options; logs without labels too.
#[test]
fn spreadsheet_and_logger_dialects_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let profile = Profile::paper();
    let test =
        simulate_positions(&profile, &[(10.0, -310.0)], DatasetKind::Test, 1, 6, None).unwrap();
    let want = &test.trials[0];
    let base = trial_to_csv(want);
    let body: Vec<String> = base
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(String::from)
        .collect();
    let join = |lines: &[String], end: &str| {
        lines
            .iter()
            .map(|l| format!("{l}{end}"))
            .collect::<String>()
    };
    // Columns reversed, with an extra quoted text column in the middle.
    let reordered: Vec<String> = body
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let mut c: Vec<String> = l.split(',').map(String::from).collect();
            c.reverse();
            c.insert(
                4,
                if i == 0 {
                    "note".into()
                } else {
                    "\"a, b\"".into()
                },
            );
            c.join(",")
        })
        .collect();
    // Every cell as `" cell "`.
    let quoted: Vec<String> = body
        .iter()
        .map(|l| format!("\" {} \"", l.replace(',', " \",\" ")))
        .collect();
    let variants: Vec<(&str, String, Vec<&str>)> = vec![
        ("bom.csv", format!("\u{feff}{}", join(&body, "\n")), vec![]),
        ("crlf.csv", join(&body, "\r\n"), vec![]),
        ("quoted.csv", join(&quoted, "\n"), vec![]),
        ("reordered_extra.csv", join(&reordered, "\n"), vec![]),
        (
            "comments.csv",
            format!("# logger 1.0\n\n{}# end of log\n", join(&body, "\n")),
            vec![],
        ),
        ("semicolon.csv", join(&body, "\n").replace(',', ";"), vec![]),
        (
            "tab.csv",
            join(&body, "\n").replace(',', "\t"),
            vec!["--delimiter", "tab"],
        ),
        (
            "everything.csv",
            format!(
                "\u{feff}# exported\r\n{}",
                join(&reordered, "\r\n")
                    .replace(',', ";")
                    .replace("\"a; b\"", "\"a, b\"")
            ),
            vec![],
        ),
        (
            "renamed.csv",
            join(&body, "\n")
                .replacen("Fx", "force_x", 1)
                .replacen("enc1", "motor1_rad", 1),
            vec!["--columns", "Fx=force_x,enc1=motor1_rad"],
        ),
    ];
    for (name, text, extra) in &variants {
        let path = root.join(name);
        std::fs::write(&path, text).unwrap();
        let out_path = root.join(format!("{name}.safetensors"));
        common::run_ok(
            common::fivebar(["import"])
                .arg(&path)
                .arg("--out")
                .arg(&out_path)
                .args(extra),
        );
        let ds = Dataset::read(&out_path).unwrap();
        assert_eq!(ds.trials.len(), 1, "{name}");
        assert!(
            ds.trials[0].signals() == want.signals(),
            "{name}: the trial changed"
        );
    }
    // Unlabelled: imported and marked, predicted without reference cells.
    let log = root.join("unlabelled.csv");
    std::fs::write(&log, unlabelled_csv(&base)).unwrap();
    let data = root.join("unlabelled.safetensors");
    common::run_ok(
        common::fivebar(["import"])
            .arg(&log)
            .arg("--out")
            .arg(&data),
    );
    let ds = Dataset::read(&data).unwrap();
    assert!(!ds.is_labelled());
    assert_eq!(ds.trials[0].fx, want.fx);
    assert!(ds.trials[0].x.is_empty());
}
