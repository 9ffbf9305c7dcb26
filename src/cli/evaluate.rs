//! `fivebar evaluate`: Table 1, pooled RMSE, error map and Figures 6-8 of a
//! trained model on a test set.

use std::path::PathBuf;

use anyhow::Context;

use crate::eval::pipeline;
use crate::eval::report::evaluation_markdown;
use crate::provenance::ProfileStamp;
use crate::train::checkpoint::TrainedModel;

/// Arguments of `fivebar evaluate`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar evaluate --model runs/paper/model.safetensors --data data --out eval/paper\n  (writes evaluation.md, evaluation.json, test_sequences.csv, fig6-8 and error_map as SVG+PNG)"
)]
pub struct EvaluateArgs {
    /// Trained model (model.safetensors from `fivebar train`) or a run's checkpoint.safetensors.
    #[arg(long)]
    pub model: PathBuf,
    /// Test data set (.safetensors), or a folder holding test.safetensors.
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// `evaluation.json`: the scores and what they were computed from.
#[derive(serde::Serialize)]
struct EvaluationFile<'a> {
    model: String,
    data: String,
    /// The simulator profile of the model's training data, if recorded.
    model_profile: Option<&'a ProfileStamp>,
    /// The profile of the test data, if simulated.
    data_profile: Option<&'a ProfileStamp>,
    #[serde(flatten)]
    evaluation: &'a crate::eval::metrics::Evaluation,
}

/// Loads a trained model, or the model inside a run's checkpoint (so a run in
/// progress can be evaluated at its last finished epoch).
pub fn load_model_or_checkpoint(path: &std::path::Path) -> anyhow::Result<TrainedModel> {
    match TrainedModel::load(path) {
        Ok(m) => Ok(m),
        Err(model_err) => match crate::train::checkpoint::Checkpoint::load(path) {
            Ok(c) => Ok(c.trained),
            Err(_) => Err(model_err).context("loading the model"),
        },
    }
}

/// Runs `fivebar evaluate`.
pub fn run(args: EvaluateArgs) -> anyhow::Result<()> {
    let mut model = load_model_or_checkpoint(&args.model)?;
    let ds = super::train::read_dataset(&args.data, "test.safetensors")?;
    super::reproduce::warn_on_profile_mismatch(
        model.profile.as_ref(),
        &args.model,
        ds.profile_stamp.as_ref(),
        &super::train::data_file(&args.data, "test.safetensors"),
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let scored = pipeline::score(&mut model, &ds.trials)
        .with_context(|| format!("evaluating on {}", args.data.display()))?;
    let e = &scored.evaluation;
    let label = format!("{} inputs", e.inputs);
    let files = pipeline::evaluation_figures(&args.out, &scored, &label)?;
    pipeline::write_sequence_csv(&args.out.join("test_sequences.csv"), e)?;
    let show =
        |s: Option<&ProfileStamp>| s.map_or_else(|| "none recorded".into(), |s| format!("`{s}`"));
    let md = format!(
        "{}\nSimulator profile of the model's training data: {}; of the test data: {}.\n",
        evaluation_markdown(
            e,
            &format!(
                "Evaluation of {} on {}",
                args.model.display(),
                args.data.display()
            ),
        ),
        show(model.profile.as_ref()),
        show(ds.profile_stamp.as_ref()),
    );
    crate::fsio::write_atomic(&args.out.join("evaluation.md"), md.as_bytes())?;
    let file = EvaluationFile {
        model: args.model.display().to_string(),
        data: args.data.display().to_string(),
        model_profile: model.profile.as_ref(),
        data_profile: ds.profile_stamp.as_ref(),
        evaluation: e,
    };
    let json = serde_json::to_string_pretty(&file).context("serialising the evaluation")?;
    crate::fsio::write_atomic(&args.out.join("evaluation.json"), json.as_bytes())?;
    print!("{md}");
    eprintln!(
        "wrote {} figures and evaluation.md/json to {}",
        files.len(),
        args.out.display()
    );
    Ok(())
}
