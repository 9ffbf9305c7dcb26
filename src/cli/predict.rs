//! `fivebar predict`: absolute positions for every sequence of a data set.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;

use crate::infer::{InferError, Predictions, Predictor, DEFAULT_BATCH};

/// Arguments of `fivebar predict`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar predict --model runs/paper/model.safetensors --input data/test.safetensors --out predictions.csv\n  fivebar predict --model runs/paper/model.safetensors --input robot_log.csv --out predictions.csv"
)]
pub struct PredictArgs {
    /// Trained model (model.safetensors from `fivebar train`).
    #[arg(long)]
    pub model: PathBuf,
    /// A data set (.safetensors) or a CSV log (columns time,tau1,tau4,Fx,Fy,enc1,enc2 and,
    /// optionally, the labels x,y; see the CSV log options).
    #[arg(long)]
    pub input: PathBuf,
    /// Output CSV: one row per sequence and resampled step.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub log: super::logs::LogArgs,
}

/// Runs `fivebar predict`.
pub fn run(args: PredictArgs) -> anyhow::Result<()> {
    let fmt = args.log.format()?;
    let mut model = Predictor::load(&args.model).context("loading the model")?;
    let trials = super::logs::read_trials(&args.input, &fmt)?;
    super::logs::warn_on_profile_mismatch(
        model.profile.as_ref(),
        &args.model,
        super::logs::input_profile(&args.input).as_ref(),
        &args.input,
    );
    super::logs::warn_on_data(
        model.timing.as_ref(),
        model.profile.as_ref(),
        &model.preprocess,
        &trials,
        &args.input,
    );
    let Predictions { seqs, xy: pred } = match model.predict_trials(&trials, DEFAULT_BATCH) {
        Ok(p) => p,
        Err(e @ InferError::Dataset(_)) => {
            return Err(
                anyhow::Error::new(e).context(format!("preprocessing {}", args.input.display()))
            )
        }
        Err(e) => return Err(anyhow::Error::new(e).context("predicting")),
    };
    let t = seqs.seq_len;
    let mut s = String::from(
        "sequence,position_index,trial_index,sample,time_s,x_pred_mm,y_pred_mm,x_ref_mm,y_ref_mm\n",
    );
    // An unlabelled log has no reference: its x_ref, y_ref cells are empty.
    let reference = |v: f64| {
        if v.is_finite() {
            format!("{v:.4}")
        } else {
            String::new()
        }
    };
    for (i, m) in seqs.meta.iter().enumerate() {
        for k in 0..t {
            let j = i * t + k;
            let _ = writeln!(
                s,
                "{i},{},{},{k},{:.6},{:.4},{:.4},{},{}",
                m.position_index,
                m.trial_index,
                seqs.time[j],
                pred[2 * j],
                pred[2 * j + 1],
                reference(seqs.targets[2 * j]),
                reference(seqs.targets[2 * j + 1])
            );
        }
    }
    crate::fsio::write_atomic(&args.out, s.as_bytes())?;
    eprintln!(
        "wrote {} sequences x {t} steps to {}",
        seqs.len(),
        args.out.display()
    );
    Ok(())
}
