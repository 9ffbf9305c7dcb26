//! The deployment path on its own: load a trained model file and predict the
//! absolute position X(t), Y(t) of every trial in one CSV log.
//!
//! It uses only what the library builds without default features (the
//! [`fivebar::infer`] path over the `nn` engine and the `data` preprocessing:
//! no rayon, CLI, plotting, simulator or trainer), so it shows what a
//! controller needs:
//!
//! ```text
//! cargo build --release --example predict_minimal --no-default-features --features logs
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
use fivebar::data::dataset::OUTPUTS;
use fivebar::infer::Predictor;
use std::error::Error;
use std::fmt::Write as _;
use std::path::Path;

fn run(model_path: &Path, csv_path: &Path) -> Result<String, Box<dyn Error>> {
    let mut model = Predictor::load(model_path)?;
    let trials = read_csv_file(csv_path)?;
    // One trial at a time, as a controller would: a workspace for B = 1.
    let mut ws = model.workspace(1);
    let mut out = String::from("trial,sample,time_s,x_mm,y_mm\n");
    for (i, trial) in trials.iter().enumerate() {
        let path = model.predict_trial(&mut ws, trial).map_err(|e| {
            let cause = fivebar::error_chain(&e);
            format!("{}: trial {i}: {cause}", csv_path.display())
        })?;
        for (k, t) in path.time.iter().enumerate() {
            let _ = writeln!(
                out,
                "{i},{k},{t:.6},{:.4},{:.4}",
                path.xy[OUTPUTS * k],
                path.xy[OUTPUTS * k + 1]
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
            eprintln!("error: {}", fivebar::error_chain(e.as_ref()));
            std::process::ExitCode::FAILURE
        }
    }
}
