//! `fivebar train`: train the CNN-BiLSTM on a data set with the paper's protocol.

use std::path::PathBuf;

use anyhow::{bail, Context};

use super::flags::TrainingFlags;
use crate::data::features::FeatureSet;
use crate::data::store::DatasetReader;
use crate::train::trainer::{self, TrainOptions};

/// Arguments of `fivebar train`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar simulate --out data\n  fivebar train --data data --out runs/paper\n  fivebar train --data data/train.safetensors --out runs/paper --resume\n  fivebar train --data data --out runs/four --config fixtures/train.toml --features 4"
)]
pub struct TrainArgs {
    /// Training data set (.safetensors), or a folder holding train.safetensors.
    #[arg(long)]
    pub data: PathBuf,
    /// Run folder: checkpoint.safetensors (every epoch), loss.csv/json/png/svg, model.safetensors.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue from the run folder's last checkpoint (bit-identical to an uninterrupted run).
    #[arg(long, conflicts_with = "overwrite")]
    pub resume: bool,
    /// Start over in a run folder that holds a run (its model, checkpoint and losses are removed).
    #[arg(long)]
    pub overwrite: bool,
    /// Override the config's input channels: 2, 4 or 12.
    #[arg(long)]
    pub features: Option<FeatureSet>,
    #[command(flatten)]
    pub training: TrainingFlags,
}

/// `path`, or `path/<default_name>` when `path` is a folder.
pub(crate) fn data_file(path: &std::path::Path, default_name: &str) -> PathBuf {
    if path.is_dir() {
        path.join(default_name)
    } else {
        path.to_path_buf()
    }
}

/// Reads a data set file, or `dir/<default_name>` when given a folder.
pub fn read_dataset(
    path: &std::path::Path,
    default_name: &str,
) -> anyhow::Result<crate::data::store::Dataset> {
    let file = data_file(path, default_name);
    crate::data::store::Dataset::read(&file).context("reading the data set")
}

/// Opens a data set file (or `dir/<default_name>`) to be read a few trials at
/// a time, checking its header.
pub(crate) fn open_dataset(
    path: &std::path::Path,
    default_name: &str,
) -> anyhow::Result<DatasetReader> {
    let file = data_file(path, default_name);
    DatasetReader::open(&file).context("reading the data set")
}

/// Refuses a fresh run in a folder that holds one (unless `overwrite`, which
/// removes its files); `resume` continues it.
pub(crate) fn prepare_run_folder(
    out: &std::path::Path,
    resume: bool,
    overwrite: bool,
) -> anyhow::Result<()> {
    let held: Vec<&str> = [trainer::MODEL_FILE, trainer::CHECKPOINT_FILE]
        .into_iter()
        .filter(|f| out.join(f).exists())
        .collect();
    if held.is_empty() || resume {
        return Ok(());
    }
    if !overwrite {
        bail!(
            "{}: holds a run ({}): --resume continues it, --overwrite starts over",
            out.display(),
            held.join(", ")
        );
    }
    for f in [
        trainer::MODEL_FILE,
        trainer::CHECKPOINT_FILE,
        trainer::LOSS_CSV,
        trainer::LOSS_JSON,
        "loss.png",
        "loss.svg",
        "config.toml",
    ] {
        let p = out.join(f);
        match std::fs::remove_file(&p) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("removing {}", p.display())),
        }
    }
    eprintln!("--overwrite: removed the run in {}", out.display());
    Ok(())
}

/// Runs `fivebar train`.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let mut cfg = args.training.config()?;
    if let Some(f) = args.features {
        cfg.data.features = f;
    }
    cfg.validate("command line")
        .context("checking the training config")?;
    // The trials are streamed from the file into the training tensors: the
    // paper's training set (275 MB) is never held whole, in bytes or features.
    let data = open_dataset(&args.data, "train.safetensors")?;
    super::logs::require_labels(data.is_labelled(), data.path(), "train")?;
    // Held until the loss curve is drawn: a second `train --out` the same
    // folder is refused with this process's pid.
    let lock = crate::runlock::RunLock::acquire(&args.out)?;
    prepare_run_folder(&args.out, args.resume, args.overwrite)?;
    let steps = data.len() / cfg.batch_size;
    eprintln!(
        "training {} inputs on {} sequences: {} epochs x {} steps of {} (seed {})",
        cfg.data.features,
        data.len(),
        cfg.epochs,
        steps,
        cfg.batch_size,
        cfg.seed
    );
    let opts = TrainOptions {
        out_dir: args.out.clone(),
        resume: args.resume,
        progress: true,
        label: format!("{} inputs", cfg.data.features),
    };
    let run = trainer::train_locked(&data, &cfg, &opts, &lock)
        .with_context(|| format!("training into {}", args.out.display()))?;
    let series = vec![(
        format!("{} inputs", cfg.data.features),
        run.trained.losses.clone(),
    )];
    crate::plot::eval::loss_curve(&args.out.join("loss"), "Training loss per epoch", &series)
        .context("plotting the loss curve")?;
    let last = run.trained.losses.last().copied().unwrap_or(f64::NAN);
    eprintln!(
        "done in {:.1} s: final loss {last:.5}; model {}",
        run.seconds,
        run.model_path.display()
    );
    Ok(())
}
