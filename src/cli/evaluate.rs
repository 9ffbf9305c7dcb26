//! `fivebar evaluate`: Table 1, pooled RMSE, error map and Figures 6-8 of a
//! trained model on a test set.

use std::path::PathBuf;

use anyhow::Context;

use crate::eval::pipeline;
use crate::eval::report::evaluation_markdown;
use crate::train::checkpoint::TrainedModel;

/// Arguments of `fivebar evaluate`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar evaluate --model runs/paper/model.safetensors --data data --out eval/paper\n  (writes evaluation.md, evaluation.json, test_sequences.csv, fig6-8 and error_map as SVG+PNG)"
)]
pub struct EvaluateArgs {
    /// Trained model (model.safetensors from `fivebar train`).
    #[arg(long)]
    pub model: PathBuf,
    /// Test data set (.safetensors), or a folder holding test.safetensors.
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `fivebar evaluate`.
pub fn run(args: EvaluateArgs) -> anyhow::Result<()> {
    let mut model = TrainedModel::load(&args.model)
        .with_context(|| format!("loading model {}", args.model.display()))?;
    let ds = super::train::read_dataset(&args.data, "test.safetensors")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let scored = pipeline::score(&mut model, &ds.trials)
        .with_context(|| format!("evaluating on {}", args.data.display()))?;
    let e = &scored.evaluation;
    let label = format!("{} inputs", e.inputs);
    let files = pipeline::evaluation_figures(&args.out, &scored, &label)?;
    pipeline::write_sequence_csv(&args.out.join("test_sequences.csv"), e)?;
    let md = evaluation_markdown(
        e,
        &format!(
            "Evaluation of {} on {}",
            args.model.display(),
            args.data.display()
        ),
    );
    crate::fsio::write_atomic(&args.out.join("evaluation.md"), md.as_bytes())?;
    let json = serde_json::to_string_pretty(e).context("serialising the evaluation")?;
    crate::fsio::write_atomic(&args.out.join("evaluation.json"), json.as_bytes())?;
    print!("{md}");
    eprintln!(
        "wrote {} figures and evaluation.md/json to {}",
        files.len(),
        args.out.display()
    );
    Ok(())
}
