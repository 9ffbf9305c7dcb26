//! The deployment path on its own: load a trained model file and predict the
//! absolute position X(t), Y(t) of every trial in one CSV log.
//!
//! It uses only what the library builds without default features (the `nn`
//! engine and the `data` preprocessing: no rayon, CLI, plotting, simulator or
//! trainer), so it shows what a controller needs:
//!
//! ```text
//! cargo build --release --example predict_minimal --no-default-features
//! target/release/examples/predict_minimal runs/paper/model.safetensors log.csv > xy.csv
//! ```
//!
//! The model file is the `model.safetensors` that `fivebar train` writes, of
//! any model kind: the network's tensors plus, in the safetensors metadata, its
//! description (`model_config`, from which the network is built), the preprocessing
//! (`preprocess`: sequence length, moving-average window, feature set) and the
//! z-score statistics (`normaliser`) as JSON. Output: CSV
//! `trial,sample,time_s,x_mm,y_mm` on stdout.

use fivebar::data::csv::read_csv_file;
use fivebar::data::dataset::{Preprocess, Sequences, OUTPUTS};
use fivebar::data::normalise::Normaliser;
use fivebar::nn::weights::load_model;
use fivebar::nn::Mode;
use std::collections::BTreeMap;
use std::error::Error;
use std::fmt::Write as _;
use std::path::Path;

/// The model-file metadata value `key`, parsed from JSON.
fn meta<T: serde::de::DeserializeOwned>(
    meta: &BTreeMap<String, String>,
    key: &str,
    path: &Path,
) -> Result<T, Box<dyn Error>> {
    let text = meta.get(key).ok_or_else(|| {
        format!(
            "{}: metadata `{key}` is missing (not a model file from `fivebar train`)",
            path.display()
        )
    })?;
    serde_json::from_str(text)
        .map_err(|e| format!("{}: metadata `{key}`: {e}", path.display()).into())
}

fn run(model_path: &Path, csv_path: &Path) -> Result<String, Box<dyn Error>> {
    let (mut model, md) = load_model(model_path)?;
    if md.get("format").map(String::as_str) != Some("fivebar-model") {
        return Err(format!("{}: not a fivebar model file", model_path.display()).into());
    }
    let pre: Preprocess = meta(&md, "preprocess", model_path)?;
    let norm: Normaliser = meta(&md, "normaliser", model_path)?;
    if pre.features.c_in() != model.cfg.c_in {
        return Err(format!(
            "{}: feature set {} does not match the network's {} inputs",
            model_path.display(),
            pre.features,
            model.cfg.c_in
        )
        .into());
    }
    let trials = read_csv_file(csv_path)?;
    let seqs = Sequences::from_trials(&trials, &pre)
        .map_err(|e| format!("{}: {e}", csv_path.display()))?;
    let x = seqs.normalised(&norm)?.x;
    let (n, t, c) = (seqs.len(), seqs.seq_len, seqs.c_in());
    // One sequence at a time, as a controller would: a workspace for B = 1.
    let mut ws = model.workspace(1, t);
    let mut out = String::from("trial,sample,time_s,x_mm,y_mm\n");
    for i in 0..n {
        let z = model.forward(&mut ws, &x[i * t * c..(i + 1) * t * c], Mode::Eval);
        let xy = norm.outputs.invert(z, "predictions")?;
        for k in 0..t {
            let _ = writeln!(
                out,
                "{i},{k},{:.6},{:.4},{:.4}",
                seqs.time[i * t + k],
                xy[OUTPUTS * k],
                xy[OUTPUTS * k + 1]
            );
        }
    }
    Ok(out)
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: predict_minimal MODEL.safetensors TRIAL.csv > predictions.csv");
        return std::process::ExitCode::from(2);
    }
    match run(Path::new(&args[1]), Path::new(&args[2])) {
        Ok(csv) => {
            print!("{csv}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
