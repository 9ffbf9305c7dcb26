//! `fivebar evaluate`: Table 1, pooled RMSE, error map and Figures 6-8 of a
//! trained model on a test set.

use std::path::PathBuf;

use anyhow::{bail, Context};

use crate::data::store::{Dataset, DatasetKind};
use crate::eval;
use crate::eval::report::evaluation_markdown;
use crate::provenance::ProfileStamp;
use crate::stats::Bootstrap;
use crate::train::checkpoint::TrainedModel;

/// Arguments of `fivebar evaluate`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  fivebar evaluate --model runs/paper/model.safetensors --data data --out eval/paper\n  fivebar evaluate --model M.safetensors --data data/test.safetensors data/test_1.safetensors --out eval\n  fivebar evaluate --model runs/a/model.safetensors runs/b/model.safetensors --data data --out eval/ensemble\n\nA folder given to --data stands for its test.safetensors and every test_<k>.safetensors\n(`fivebar simulate --test-draws K` writes them); each file is one test draw. Writes\nevaluation.md, evaluation.json, test_sequences.csv, Figures 6-8 (first draw) and the error\nmap (all draws) as SVG+PNG; every pooled RMSE and Table 1 share has its 95 % bootstrap\ninterval over the test sequences of all draws. A labelled CSV log (with x,y) is one draw too,
read with the CSV log options."
)]
pub struct EvaluateArgs {
    /// Trained model (model.safetensors from `fivebar train`) or a run's
    /// checkpoint.safetensors. Several: their ensemble, the mean of their
    /// predictions scored as one model (they must take the same inputs).
    #[arg(long, required = true, num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// Test draws: data-set files (.safetensors), labelled CSV logs, or folders of `test.safetensors` + `test_<k>.safetensors`.
    #[arg(long, required = true, num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub log: super::logs::LogArgs,
}

/// `evaluation.json`: the scores and what they were computed from.
#[derive(serde::Serialize)]
struct EvaluationFile<'a> {
    /// The model file, or the ensemble's files joined with ", ".
    model: String,
    /// Models whose mean prediction was scored (1: one model).
    members: usize,
    /// The test-draw files, in draw order (`test_draw` in the sequences).
    data: Vec<String>,
    /// Their data-set seeds.
    data_seeds: Vec<u64>,
    /// The simulator profile of the model's training data, if recorded.
    model_profile: Option<&'a ProfileStamp>,
    /// The profile of each test draw, if simulated.
    data_profiles: Vec<Option<&'a ProfileStamp>>,
    bootstrap: Bootstrap,
    #[serde(flatten)]
    evaluation: &'a crate::stats::Evaluation,
}

/// The test-draw files `--data` names: files as given, folders expanded to
/// their test draws.
pub(crate) fn draw_files(data: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for d in data {
        if d.is_dir() {
            let found = eval::test_draw_files(d)?;
            if found.is_empty() {
                bail!(
                    "{}: no test.safetensors or test_<k>.safetensors in this folder",
                    d.display()
                );
            }
            files.extend(found);
        } else {
            files.push(d.clone());
        }
    }
    Ok(files)
}

/// Reads the test draws (data sets, or CSV logs in `fmt`), refusing the same
/// simulated draw twice (its sequences would count double and narrow the
/// intervals) and unlabelled trials (nothing to score against).
pub(crate) fn read_draws(
    files: &[PathBuf],
    fmt: &crate::data::csv::LogFormat,
    command: &str,
) -> anyhow::Result<Vec<Dataset>> {
    let mut draws: Vec<Dataset> = Vec::with_capacity(files.len());
    for (i, f) in files.iter().enumerate() {
        let ds = if super::logs::is_csv(f) {
            Dataset {
                kind: DatasetKind::Imported,
                profile: None,
                profile_stamp: None,
                seed: 0,
                trials: super::logs::read_log(f, fmt)?,
            }
        } else {
            Dataset::read(f).context("reading the test set")?
        };
        super::logs::require_labels(ds.is_labelled(), f, command)?;
        if ds.kind != DatasetKind::Imported {
            if let Some(j) = draws.iter().position(|o| {
                o.kind == ds.kind && o.seed == ds.seed && o.profile_stamp == ds.profile_stamp
            }) {
                bail!(
                    "{} and {} are the same simulated test draw (seed {}, same profile): give each draw once",
                    files[j].display(),
                    files[i].display(),
                    ds.seed
                );
            }
        }
        draws.push(ds);
    }
    Ok(draws)
}

/// Loads a trained model, or the model inside a run's checkpoint (so a run in
/// progress can be evaluated at its last finished epoch).
pub(crate) fn load_model_or_checkpoint(path: &std::path::Path) -> anyhow::Result<TrainedModel> {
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
    let mut models = args
        .model
        .iter()
        .map(|m| load_model_or_checkpoint(m).with_context(|| format!("--model {}", m.display())))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let files = draw_files(&args.data)?;
    let draws = read_draws(&files, &args.log.format()?, "evaluate")?;
    for (model, path) in models.iter().zip(&args.model) {
        // One warning per profile the model meets, not one per draw.
        let mut warned: Vec<Option<&ProfileStamp>> = Vec::new();
        for (ds, f) in draws.iter().zip(&files) {
            if warned.contains(&ds.profile_stamp.as_ref()) {
                continue;
            }
            warned.push(ds.profile_stamp.as_ref());
            super::logs::warn_on_profile_mismatch(
                model.profile.as_ref(),
                path,
                ds.profile_stamp.as_ref(),
                f,
            );
        }
        for (ds, f) in draws.iter().zip(&files) {
            super::logs::warn_on_data(
                model.timing.as_ref(),
                model.profile.as_ref(),
                &model.preprocess,
                &ds.trials,
                f,
            );
        }
    }
    let model_names = args
        .model
        .iter()
        .map(|m| m.display().to_string())
        .collect::<Vec<_>>()
        .join(", ");
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let boot = Bootstrap::default();
    let trials: Vec<&[crate::data::trial::RawTrial]> =
        draws.iter().map(|d| d.trials.as_slice()).collect();
    let names = files
        .iter()
        .map(|f| f.display().to_string())
        .collect::<Vec<_>>();
    let (e, draw0) = if models.len() == 1 {
        eval::score_draws(&mut models[0], &trials, &boot)
    } else {
        eval::score_ensemble(&mut models, &trials, &boot)
    }
    .with_context(|| format!("evaluating {model_names} on {}", names.join(", ")))?;
    let model = &models[0];
    let label = format!("{} inputs", e.inputs);
    let figures = eval::evaluation_figures(&args.out, &draw0, &e, &label)?;
    eval::write_sequence_csv(&args.out.join(eval::SEQUENCES_CSV), &e)?;
    let show =
        |s: Option<&ProfileStamp>| s.map_or_else(|| "none recorded".into(), |s| format!("`{s}`"));
    let mut data_profiles: Vec<String> = draws
        .iter()
        .map(|d| show(d.profile_stamp.as_ref()))
        .collect();
    data_profiles.dedup();
    let md = format!(
        "{}\nTest draws (draw 0 first): {}.\n\nSimulator profile of the model's training data: {}; of the test data: {}.\n",
        evaluation_markdown(
            &e,
            &if models.len() == 1 {
                format!("Evaluation of {model_names}")
            } else {
                format!(
                    "Evaluation of the mean of {} models' predictions: {model_names}",
                    models.len()
                )
            },
            &boot,
        ),
        names
            .iter()
            .zip(&draws)
            .map(|(n, d)| format!("`{n}` (seed {})", d.seed))
            .collect::<Vec<_>>()
            .join(", "),
        show(model.profile.as_ref()),
        data_profiles.join(", "),
    );
    crate::fsio::write_atomic(&args.out.join("evaluation.md"), md.as_bytes())?;
    let file = EvaluationFile {
        model: model_names.clone(),
        members: models.len(),
        data: names,
        data_seeds: draws.iter().map(|d| d.seed).collect(),
        model_profile: model.profile.as_ref(),
        data_profiles: draws.iter().map(|d| d.profile_stamp.as_ref()).collect(),
        bootstrap: boot,
        evaluation: &e,
    };
    let json = serde_json::to_string_pretty(&file).context("serialising the evaluation")?;
    crate::fsio::write_atomic(&args.out.join("evaluation.json"), json.as_bytes())?;
    print!("{md}");
    eprintln!(
        "wrote {} figures and evaluation.md/json to {}",
        figures.len(),
        args.out.display()
    );
    Ok(())
}
