//! A row's model for one seed: the finished one in its run folder if it was
//! trained with the same config on data of the same profile, else trained
//! (resuming a matching checkpoint).

use std::path::Path;

use crate::data::dataset::TrialSource;
use crate::eval::error::PipelineError;
use crate::eval::names::TRAIN_TIME_FILE;
use crate::train::checkpoint::TrainedModel;
use crate::train::config::TrainConfig;
use crate::train::trainer::{self, TrainOptions, CHECKPOINT_FILE, MODEL_FILE};

/// `train_time.json`: wall time per epoch of the epochs trained in the last
/// invocation that trained any.
#[derive(serde::Serialize, serde::Deserialize)]
struct TrainTime {
    seconds_per_epoch: f64,
    epochs_timed: usize,
}

fn read_train_time(dir: &Path) -> Option<f64> {
    let bytes = std::fs::read(dir.join(TRAIN_TIME_FILE)).ok()?;
    let t: TrainTime = serde_json::from_slice(&bytes).ok()?;
    t.seconds_per_epoch
        .is_finite()
        .then_some(t.seconds_per_epoch)
}

/// Trains `cfg` in `dir`, reusing a finished model trained with the same
/// config on data of the same profile, or resuming a checkpoint made with it.
/// `train` may be a data-set file read a few trials at a time
/// ([`crate::data::store::DatasetReader`]). Returns the model and its seconds per epoch (as
/// recorded when it was trained; none if never recorded).
pub fn train_or_reuse<S: TrialSource + ?Sized>(
    train: &S,
    cfg: &TrainConfig,
    dir: &Path,
    progress: bool,
    label: &str,
) -> Result<(TrainedModel, Option<f64>), PipelineError> {
    let model_path = dir.join(MODEL_FILE);
    if model_path.exists() {
        if let Ok(m) = TrainedModel::load(&model_path) {
            if m.config == *cfg
                && m.losses.len() == cfg.epochs
                && m.profile.as_ref() == train.profile_stamp()
            {
                return Ok((m, read_train_time(dir)));
            }
        }
    }
    let resume_from = if dir.join(CHECKPOINT_FILE).exists() {
        crate::train::checkpoint::Checkpoint::load(&dir.join(CHECKPOINT_FILE))
            .ok()
            .filter(|c| {
                let mut same = c.trained.config.clone();
                same.epochs = cfg.epochs;
                same == *cfg
                    && c.next_epoch <= cfg.epochs
                    && c.trained.profile.as_ref() == train.profile_stamp()
            })
            .map(|c| c.next_epoch)
    } else {
        None
    };
    let opts = TrainOptions {
        out_dir: dir.to_path_buf(),
        resume: resume_from.is_some(),
        progress,
        label: label.to_string(),
    };
    let run = trainer::train(train, cfg, &opts).map_err(|source| PipelineError::Train {
        row: label.to_string(),
        source: Box::new(source),
    })?;
    let epochs_timed = cfg.epochs - resume_from.unwrap_or(0);
    let mut seconds_per_epoch = read_train_time(dir);
    if epochs_timed > 0 {
        let t = TrainTime {
            seconds_per_epoch: run.seconds / epochs_timed as f64,
            epochs_timed,
        };
        let json = serde_json::to_string_pretty(&t).map_err(|source| PipelineError::Json {
            what: TRAIN_TIME_FILE,
            source,
        })?;
        crate::fsio::write_atomic(&dir.join(TRAIN_TIME_FILE), json.as_bytes())?;
        seconds_per_epoch = Some(t.seconds_per_epoch);
    }
    Ok((run.trained, seconds_per_epoch))
}
