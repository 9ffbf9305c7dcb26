//! What a training run leaves on disk.
//!
//! - The **trained model** (`model.safetensors`): the network's tensors under
//!   their PyTorch `state_dict` names (so PyTorch loads it as is) and, in the
//!   safetensors metadata, JSON for everything a prediction needs: the
//!   model's description (`model_config`, which loading checks every tensor
//!   against), the normaliser, the preprocessing (sequence length, MA window,
//!   feature set), the training config and the loss history.
//! - The **checkpoint** (`checkpoint.safetensors`, rewritten atomically after
//!   every epoch): the same tensors plus Adam's moments `optimizer.m` and
//!   `optimizer.v` (parameter layout), and in the metadata Adam's step count
//!   and the next epoch. Shuffles are seeded per epoch from the config's seed,
//!   so "the next epoch" is the whole generator position: resuming replays
//!   exactly the batches an uninterrupted run would have seen.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use safetensors::tensor::Dtype;

use crate::data::dataset::{Preprocess, Sequences};
use crate::data::normalise::Normaliser;
use crate::data::timing::DataRecord;
use crate::infer::{parse_meta, InferError};
use crate::nn::weights::{load_model, save_model, WeightsError};
use crate::nn::{Model, Store};
use crate::provenance::ProfileStamp;
use crate::train::config::TrainConfig;

pub use crate::infer::{FORMAT_VERSION, MODEL_FORMAT};
/// `format` metadata value of a checkpoint file.
pub(crate) const CHECKPOINT_FORMAT: &str = "fivebar-checkpoint";

/// Why a model or checkpoint could not be written, read or used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error(transparent)]
    File(#[from] crate::fsio::FileError),
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// A metadata value has no JSON form.
    #[error("metadata `{key}` cannot be written as JSON")]
    Encode {
        key: &'static str,
        #[source]
        source: serde_json::Error,
    },
    /// Includes a missing or malformed metadata key.
    #[error(transparent)]
    Infer(#[from] InferError),
    #[error(transparent)]
    Normalise(#[from] crate::data::normalise::NormaliseError),
    #[error(transparent)]
    Dataset(#[from] crate::data::dataset::DatasetError),
}

/// A trained network with everything needed to use it.
#[derive(Clone, Debug)]
pub struct TrainedModel {
    pub model: Model<f32>,
    pub normaliser: Normaliser,
    pub preprocess: Preprocess,
    pub config: TrainConfig,
    /// Mean training loss per epoch.
    pub losses: Vec<f64>,
    /// The simulator profile of the training data (`None`: imported logs, or a
    /// file written before profiles were recorded).
    pub profile: Option<ProfileStamp>,
    /// What the training data's time stamps showed (`None`: a file written
    /// before it was recorded).
    pub timing: Option<DataRecord>,
}

/// `v` as the JSON of metadata entry `key`.
fn json<T: serde::Serialize>(key: &'static str, v: &T) -> Result<String, CheckpointError> {
    serde_json::to_string(v).map_err(|source| CheckpointError::Encode { key, source })
}

/// Metadata entry `key` of the file `path`, or the error a model file's reader
/// gives for its absence ([`InferError::MissingKey`]).
fn get<'a>(
    meta: &'a BTreeMap<String, String>,
    key: &'static str,
    path: &Path,
) -> Result<&'a str, CheckpointError> {
    Ok(crate::infer::meta_get(meta, key, path)?)
}

impl TrainedModel {
    /// The metadata stored with the weights; an error if a value has no JSON form.
    pub fn metadata(&self, format: &str) -> Result<BTreeMap<String, String>, CheckpointError> {
        let mut m = BTreeMap::new();
        m.insert("format".into(), format.into());
        m.insert("version".into(), FORMAT_VERSION.into());
        // Which fivebar wrote the file (informational; `version` is what loading checks).
        m.insert("crate_version".into(), env!("CARGO_PKG_VERSION").into());
        m.insert(
            "model_config".into(),
            json("model_config", &self.model.cfg)?,
        );
        m.insert("features".into(), self.preprocess.features.to_string());
        m.insert("preprocess".into(), json("preprocess", &self.preprocess)?);
        m.insert("normaliser".into(), json("normaliser", &self.normaliser)?);
        m.insert("train_config".into(), json("train_config", &self.config)?);
        m.insert("loss_history".into(), json("loss_history", &self.losses)?);
        if let Some(p) = &self.profile {
            m.insert("profile_stamp".into(), json("profile_stamp", p)?);
        }
        if let Some(t) = &self.timing {
            m.insert("data_record".into(), json("data_record", t)?);
        }
        m.insert(
            "num_batches_tracked".into(),
            self.model.num_batches_tracked.to_string(),
        );
        Ok(m)
    }

    fn from_parts(
        model: Model<f32>,
        meta: &BTreeMap<String, String>,
        path: &Path,
        format: &str,
    ) -> Result<Self, CheckpointError> {
        // The part every reader of a model shares (format, version,
        // preprocessing, normaliser, and that they fit the network).
        let p = crate::infer::Predictor::from_parts(model, meta, path, format)?;
        let t = TrainedModel {
            model: p.model,
            normaliser: p.normaliser,
            preprocess: p.preprocess,
            config: parse_meta(meta, "train_config", path)?,
            losses: parse_meta(meta, "loss_history", path)?,
            profile: p.profile,
            timing: p.timing,
        };
        Ok(t)
    }

    /// Writes the trained-model file (atomically).
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        save_model(&self.model, &self.metadata(MODEL_FORMAT)?, path)?;
        Ok(())
    }

    /// Reads a trained-model file written by [`TrainedModel::save`].
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let (mut model, meta) = load_model(path)?;
        if let Some(n) = meta.get("num_batches_tracked").and_then(|s| s.parse().ok()) {
            model.num_batches_tracked = n;
        }
        Self::from_parts(model, &meta, path, MODEL_FORMAT)
    }

    /// Predicts X(t), Y(t) in mm for every sequence, `(N, T, 2)`, in batches of
    /// up to `batch` (BatchNorm uses its running statistics).
    pub fn predict(&mut self, seqs: &Sequences, batch: usize) -> Result<Vec<f64>, CheckpointError> {
        Ok(crate::infer::predict_sequences(
            &mut self.model,
            &self.normaliser,
            &self.preprocess,
            seqs,
            batch,
        )?)
    }
}

/// Adam's state between epochs.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimState {
    /// First and second moments, parameter layout.
    pub m: Vec<f32>,
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u64,
}

/// Everything needed to continue a run bit-identically.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    pub trained: TrainedModel,
    pub optim: OptimState,
    /// The first epoch still to run (0-based); also the shuffle generator's position.
    pub next_epoch: usize,
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl Checkpoint {
    /// Serialises the checkpoint.
    pub fn to_bytes(&self) -> Result<Vec<u8>, CheckpointError> {
        let model = &self.trained.model;
        let mut blobs: Vec<(String, Vec<usize>, Vec<u8>)> = model
            .tensor_infos()
            .iter()
            .map(|i| (i.name.clone(), i.shape.clone(), f32_bytes(model.values(i))))
            .collect();
        blobs.push((
            "optimizer.m".into(),
            vec![self.optim.m.len()],
            f32_bytes(&self.optim.m),
        ));
        blobs.push((
            "optimizer.v".into(),
            vec![self.optim.v.len()],
            f32_bytes(&self.optim.v),
        ));
        let mut meta: BTreeMap<String, String> = self
            .trained
            .metadata(CHECKPOINT_FORMAT)?
            .into_iter()
            .collect();
        meta.insert("next_epoch".into(), self.next_epoch.to_string());
        meta.insert("optimizer_t".into(), self.optim.t.to_string());
        let entries: Vec<crate::st::Entry<'_>> = blobs
            .iter()
            .map(|(name, shape, bytes)| crate::st::Entry {
                name,
                dtype: "F32",
                shape: shape.clone(),
                bytes,
            })
            .collect();
        // Deterministic bytes: the same checkpoint always gives the same file.
        Ok(crate::st::serialize(&entries, &meta))
    }

    /// Writes the checkpoint atomically.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let bytes = self.to_bytes().map_err(|e| match e {
            CheckpointError::Format { message, .. } => CheckpointError::Format {
                path: path.to_path_buf(),
                message,
            },
            other => other,
        })?;
        crate::fsio::write_atomic(path, &bytes)?;
        Ok(())
    }

    /// Reads a checkpoint written by [`Checkpoint::save`].
    pub fn load(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let bytes = crate::fsio::read(path)?;
        let fmt = |message: String| CheckpointError::Format {
            path: path.to_path_buf(),
            message,
        };
        let (st, meta) =
            crate::st::parse(&bytes).map_err(|e| fmt(format!("not a safetensors file: {e:?}")))?;
        // The stored description decides the model and must fit the file
        // before anything is allocated; each tensor is then checked against it.
        if !meta.contains_key(crate::nn::weights::CONFIG_KEY) {
            return Err(InferError::MissingKey {
                path: path.to_path_buf(),
                key: "model_config",
            }
            .into());
        }
        let cfg = crate::nn::weights::description(&st, &meta, bytes.len(), path)?;
        let mut model = Model::<f32>::zeroed(cfg).map_err(|e| fmt(e.to_string()))?;
        let read = |name: &str, shape: &[usize]| -> Result<Vec<f32>, CheckpointError> {
            let view = st
                .tensor(name)
                .map_err(|_| fmt(format!("tensor {name} is missing")))?;
            if view.dtype() != Dtype::F32 || view.shape() != shape {
                return Err(fmt(format!(
                    "tensor {name}: {:?} {:?}, expected F32 {shape:?}",
                    view.dtype(),
                    view.shape()
                )));
            }
            Ok(view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect())
        };
        for info in model.tensors() {
            let v = read(&info.name, &info.shape)?;
            let dst = match info.store {
                Store::Param => &mut model.params[info.range.clone()],
                Store::State => &mut model.state[info.range.clone()],
            };
            dst.copy_from_slice(&v);
        }
        let n = model.num_params();
        let optim = OptimState {
            m: read("optimizer.m", &[n])?,
            v: read("optimizer.v", &[n])?,
            t: get(&meta, "optimizer_t", path)?
                .parse()
                .map_err(|_| fmt("optimizer_t is not a number".into()))?,
        };
        model.num_batches_tracked = get(&meta, "num_batches_tracked", path)?
            .parse()
            .map_err(|_| fmt("num_batches_tracked is not a number".into()))?;
        let next_epoch = get(&meta, "next_epoch", path)?
            .parse()
            .map_err(|_| fmt("next_epoch is not a number".into()))?;
        let trained = TrainedModel::from_parts(model, &meta, path, CHECKPOINT_FORMAT)?;
        Ok(Checkpoint {
            trained,
            optim,
            next_epoch,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::features::FeatureSet;
    use crate::nn::ModelConfig;

    fn tiny() -> TrainedModel {
        let cfg = ModelConfig {
            c_in: 2,
            conv: crate::nn::ConvBlock::repeat(1, 3, 3),
            recurrent: Some(crate::nn::Recurrent::bilstm(4)),
            fc: vec![5],
            out: 2,
            ..ModelConfig::default()
        };
        let normaliser =
            Normaliser::fit(&[1.0, 2.0, 3.0, 5.0], 2, &[0.0, 1.0, 2.0, 4.0], 2).unwrap();
        TrainedModel {
            model: Model::new(cfg, 3),
            normaliser,
            preprocess: Preprocess {
                seq_len: 8,
                ma_window: 3,
                features: FeatureSet::Two,
                rate_hz: Some(1000.0),
                duration_s: Some(0.149),
            },
            config: TrainConfig::default(),
            losses: vec![1.0, 0.5],
            profile: Some(ProfileStamp {
                name: "toy".into(),
                revision: 1,
                hash: "00000000deadbeef".into(),
            }),
            timing: crate::data::timing::analyse(&[0.0, 0.001, 0.002])
                .and_then(|t| DataRecord::summarise([&t], &[])),
        }
    }

    #[test]
    fn model_file_round_trips_with_its_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.safetensors");
        let t = tiny();
        t.save(&p).unwrap();
        let back = TrainedModel::load(&p).unwrap();
        assert_eq!(back.model.params, t.model.params);
        assert_eq!(back.normaliser, t.normaliser);
        assert_eq!(back.preprocess, t.preprocess);
        assert_eq!(back.losses, t.losses);
        assert_eq!(back.timing, t.timing);
        assert!(back.timing.is_some());
        let bytes = std::fs::read(&p).unwrap();
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let meta = header.metadata().clone().unwrap();
        assert_eq!(meta["crate_version"], env!("CARGO_PKG_VERSION"));
        for key in [
            "format",
            "version",
            "model_config",
            "features",
            "normaliser",
            "train_config",
        ] {
            assert!(meta.contains_key(key), "model file metadata lacks {key}");
        }
        assert!(matches!(
            Checkpoint::load(&p),
            Err(CheckpointError::Format { .. })
                | Err(CheckpointError::Infer(
                    InferError::BadKey { .. } | InferError::MissingKey { .. }
                ))
        ));
    }

    #[test]
    fn checkpoint_round_trips_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.safetensors");
        let mut t = tiny();
        t.model.num_batches_tracked = 17;
        t.model
            .state
            .iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = i as f32 * 0.25);
        let n = t.model.num_params();
        let c = Checkpoint {
            trained: t,
            optim: OptimState {
                m: (0..n).map(|i| i as f32 * 1e-3).collect(),
                v: vec![0.5; n],
                t: 42,
            },
            next_epoch: 3,
        };
        c.save(&p).unwrap();
        let b = Checkpoint::load(&p).unwrap();
        assert_eq!(b.trained.model.params, c.trained.model.params);
        assert_eq!(b.trained.model.state, c.trained.model.state);
        assert_eq!(b.trained.model.num_batches_tracked, 17);
        assert_eq!(b.optim, c.optim);
        assert_eq!(b.next_epoch, 3);
        let e = TrainedModel::load(&p).unwrap_err().to_string();
        assert!(e.contains("c.safetensors"), "{e}");
    }
}
