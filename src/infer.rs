//! Inference: a trained model file, the preprocessing stored with it, and the
//! predicted X(t), Y(t). This is the one code path of `fivebar predict`, of the
//! evaluation, of `examples/predict_minimal.rs` and of the C interface
//! (`src/capi/`); it builds without default features.
//!
//! A model file (`model.safetensors` from `fivebar train`) holds the network's
//! tensors and, in the safetensors metadata, `format` = [`MODEL_FORMAT`],
//! `version` = [`FORMAT_VERSION`], and as JSON the preprocessing (`preprocess`:
//! sequence length T, moving-average window, feature set) and the z-score
//! statistics (`normaliser`); a file from this build also records its training
//! data's rate and length in `preprocess` and what the data showed in
//! `data_record` ([`DataRecord`]). A prediction
//! preprocesses a raw trial as training did ([`Sequences::from_trials`]: the log
//! on the model's uniform grid at its rate, `data::timing`; resampled onto T
//! uniform steps; the features), z-scores the inputs, runs the network in evaluation mode
//! (BatchNorm uses its running statistics) and maps the outputs back to mm.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::data::dataset::{DatasetError, Preprocess, Sequences, OUTPUTS};
use crate::data::features::FeatureSet;
use crate::data::normalise::{NormaliseError, Normaliser};
use crate::data::timing::DataRecord;
use crate::data::trial::RawTrial;
use crate::nn::weights::{load_model, model_from_bytes, WeightsError};
use crate::nn::{Mode, Model, Workspace};
use crate::provenance::ProfileStamp;

/// `format` metadata value of a trained-model file.
pub const MODEL_FORMAT: &str = "fivebar-model";
/// Version of the model (and checkpoint) file layout this build reads.
pub const FORMAT_VERSION: &str = "1";
/// The columns of one raw sample given to [`trial_from_samples`], in order: the
/// CSV columns of a trial without the labels (s, N m, N m, N, N, rad, rad).
pub const SAMPLE_COLUMNS: [&str; 7] = ["time", "tau1", "tau4", "Fx", "Fy", "enc1", "enc2"];
/// The batch size of a prediction over many trials when the caller has no
/// reason to pick another (`fivebar predict`). Every batch size gives the same
/// predictions; this one bounds the workspace to 32 sequences.
pub const DEFAULT_BATCH: usize = 32;
/// The longest sequence a model file may ask for (the paper's is 256). The
/// length sizes every buffer of a prediction, and a damaged or crafted file
/// must not make loading it allocate without bound.
pub(crate) const MAX_SEQ_LEN: usize = 1 << 16;

/// Why a model file could not be used or a prediction not be made.
#[derive(Debug, thiserror::Error)]
pub enum InferError {
    /// The weights could not be read (file, safetensors, tensors).
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// A metadata key the model file must have is absent.
    #[error("{path}: metadata `{key}` is missing")]
    MissingKey { path: PathBuf, key: &'static str },
    /// A metadata value is malformed or unsupported.
    #[error("{path}: metadata `{key}`: {message}")]
    BadKey {
        path: PathBuf,
        key: &'static str,
        message: String,
    },
    /// The metadata do not fit the network.
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// Sequences with another channel count than the network's.
    #[error("model expects {expected} input channels, the data have {got}")]
    Inputs { expected: usize, got: usize },
    /// Sequences resampled onto another length than the model's.
    #[error("data were preprocessed for {got} steps, the model for {expected}")]
    SeqLen { expected: usize, got: usize },
    /// A workspace allocated for another sequence length.
    #[error("workspace is for sequences of {got} steps, the model's have {expected}")]
    Workspace { expected: usize, got: usize },
    /// A flat sample buffer that is not whole rows of [`SAMPLE_COLUMNS`].
    #[error("{len} values are not whole samples of {columns} columns (time, tau1, tau4, Fx, Fy, enc1, enc2)")]
    SampleShape { len: usize, columns: usize },
    /// Fewer samples than resampling needs.
    #[error("a trial needs at least 2 samples, got {samples}")]
    TooFewSamples { samples: usize },
    /// NaN or infinity in a raw sample.
    #[error("sample {sample}, column `{column}`: {value} is not finite")]
    NotFinite {
        sample: usize,
        column: &'static str,
        value: f64,
    },
    /// Time stamps that do not increase.
    #[error("sample {sample}: time {value} s does not increase after {previous} s")]
    TimeNotIncreasing {
        sample: usize,
        previous: f64,
        value: f64,
    },
    /// A finite input so far outside the training data that its z-score
    /// overflows f32 (the network would saturate and answer a constant).
    #[error("sequence {sequence}, step {step}, input {channel}: {value:e} is too far outside the training data (its z-score overflows f32)")]
    InputOutOfRange {
        sequence: usize,
        step: usize,
        channel: &'static str,
        value: f64,
    },
    /// The network produced NaN or infinity.
    #[error("sequence {sequence}, step {step}: the predicted position is not finite")]
    NonFinitePrediction { sequence: usize, step: usize },
    /// Preprocessing failed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The normaliser does not fit the data.
    #[error(transparent)]
    Normalise(#[from] NormaliseError),
}

/// The predicted path of one trial.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// (T): the resampled time axis, s.
    pub time: Vec<f64>,
    /// (T, 2): X, Y, mm.
    pub xy: Vec<f64>,
}

/// The predicted paths of many trials, with the sequences they were predicted
/// from (their time axes, reference labels and trial metadata).
#[derive(Clone, Debug)]
pub struct Predictions {
    /// The trials as preprocessed for the model.
    pub seqs: Sequences,
    /// (N, T, 2): X, Y, mm, for every sequence of `seqs`.
    pub xy: Vec<f64>,
}

/// A trained network with the preprocessing and normaliser it was trained with:
/// everything a prediction needs, nothing of training.
#[derive(Clone, Debug)]
pub struct Predictor {
    pub model: Model<f32>,
    pub normaliser: Normaliser,
    pub preprocess: Preprocess,
    /// The simulator profile of the training data (`None`: imported logs, or a
    /// file written before profiles were recorded).
    pub profile: Option<ProfileStamp>,
    /// What the training data's time stamps showed (`None`: a file written
    /// before it was recorded).
    pub timing: Option<DataRecord>,
}

/// Metadata entry `key` of the file `path`.
pub(crate) fn meta_get<'a>(
    meta: &'a BTreeMap<String, String>,
    key: &'static str,
    path: &Path,
) -> Result<&'a str, InferError> {
    meta.get(key)
        .map(String::as_str)
        .ok_or_else(|| InferError::MissingKey {
            path: path.to_path_buf(),
            key,
        })
}

/// The metadata value `key`, parsed from JSON.
pub(crate) fn parse_meta<T: serde::de::DeserializeOwned>(
    meta: &BTreeMap<String, String>,
    key: &'static str,
    path: &Path,
) -> Result<T, InferError> {
    serde_json::from_str(meta_get(meta, key, path)?).map_err(|e| InferError::BadKey {
        path: path.to_path_buf(),
        key,
        message: e.to_string(),
    })
}

/// The record rate of every simulator profile fivebar has shipped, Hz: the
/// training rate of a model file from simulated data that predates the stored
/// rate.
pub const LEGACY_SIMULATED_RATE_HZ: f64 = 1000.0;

impl Predictor {
    /// Reads a model file (`model.safetensors` from `fivebar train`).
    pub fn load(path: &Path) -> Result<Self, InferError> {
        let (model, meta) = load_model(path)?;
        Self::from_parts(model, &meta, path, MODEL_FORMAT)
    }

    /// Parses a model file's bytes (`name` only names it in errors).
    pub fn from_bytes(bytes: &[u8], name: &Path) -> Result<Self, InferError> {
        let (model, meta) = model_from_bytes(bytes, name)?;
        Self::from_parts(model, &meta, name, MODEL_FORMAT)
    }

    /// Checks the metadata of a file whose `format` must be `format` (a model
    /// file or a checkpoint) and pairs the network with its preprocessing and
    /// normaliser, which must fit it.
    pub(crate) fn from_parts(
        model: Model<f32>,
        meta: &BTreeMap<String, String>,
        path: &Path,
        format: &str,
    ) -> Result<Self, InferError> {
        let found = meta_get(meta, "format", path)?;
        if found != format {
            return Err(InferError::BadKey {
                path: path.to_path_buf(),
                key: "format",
                message: format!("expected {format}, found {found}"),
            });
        }
        let version = meta_get(meta, "version", path)?;
        if version != FORMAT_VERSION {
            return Err(InferError::BadKey {
                path: path.to_path_buf(),
                key: "version",
                message: format!(
                    "format version {version} is not supported (this build reads version {FORMAT_VERSION})"
                ),
            });
        }
        let mut p = Predictor {
            normaliser: parse_meta(meta, "normaliser", path)?,
            preprocess: parse_meta(meta, "preprocess", path)?,
            profile: match meta.get("profile_stamp") {
                Some(_) => Some(parse_meta(meta, "profile_stamp", path)?),
                None => None,
            },
            timing: match meta.get("data_record") {
                Some(_) => Some(parse_meta(meta, "data_record", path)?),
                None => None,
            },
            model,
        };
        if p.preprocess.rate_hz.is_none() {
            // A file written before the training data's rate was stored. One
            // trained on simulated data (it carries the profile's stamp) was
            // trained at the 1 kHz every shipped profile records at; of one
            // trained on imported logs the rate is not known, and its inputs are
            // kept at their own rate.
            p.preprocess.rate_hz = match (&p.timing, &p.profile) {
                (Some(t), _) => Some(t.rate_hz),
                (None, Some(_)) => Some(LEGACY_SIMULATED_RATE_HZ),
                (None, None) => None,
            };
        }
        if p.preprocess.duration_s.is_none() {
            p.preprocess.duration_s = p.timing.as_ref().map(|t| t.duration_s[1]);
        }
        if let Some(rate) = p.preprocess.rate_hz {
            if !(rate.is_finite() && rate > 0.0) {
                return Err(InferError::BadKey {
                    path: path.to_path_buf(),
                    key: "preprocess",
                    message: format!("rate_hz {rate} is not a positive rate"),
                });
            }
        }
        let t = p.preprocess.seq_len;
        if !(2..=MAX_SEQ_LEN).contains(&t) {
            return Err(InferError::BadKey {
                path: path.to_path_buf(),
                key: "preprocess",
                message: format!("seq_len {t} is outside 2..={MAX_SEQ_LEN}"),
            });
        }
        if p.preprocess.features.c_in() != p.model.cfg.c_in {
            return Err(InferError::Format {
                path: path.to_path_buf(),
                message: format!(
                    "feature set {} does not match the model's {} inputs",
                    p.preprocess.features, p.model.cfg.c_in
                ),
            });
        }
        p.normaliser
            .check(p.model.cfg.c_in, p.model.cfg.out)
            .map_err(|e| InferError::Format {
                path: path.to_path_buf(),
                message: format!("the stored normaliser does not fit the model: {e}"),
            })?;
        Ok(p)
    }

    /// Where `trial` lies outside what the model was trained on, one sentence
    /// each: its time stamps (rate, regularity, dropped samples, length) and,
    /// where the file records them, its force channels (at-rest reading, noise);
    /// empty when inside, or when neither the trial's stamps nor the model's
    /// rate can be read. A model file without the training data's record is
    /// compared by its rate alone ([`crate::data::timing::warnings`]).
    pub fn timing_warnings(&self, trial: &RawTrial) -> Vec<String> {
        crate::data::timing::warnings(
            self.timing.as_ref(),
            self.preprocess.rate_hz,
            self.preprocess.duration_s,
            trial,
        )
    }

    /// The model's input channels.
    pub fn features(&self) -> FeatureSet {
        self.preprocess.features
    }

    /// Steps per predicted trial, T.
    pub fn seq_len(&self) -> usize {
        self.preprocess.seq_len
    }

    /// A workspace for batches of up to `batch` trials (at least 1).
    pub fn workspace(&self, batch: usize) -> Workspace<f32> {
        self.model.workspace(batch.max(1), self.preprocess.seq_len)
    }

    /// Predicts X(t), Y(t) in mm for every sequence, `(N, T, 2)`, in batches of
    /// up to `batch`.
    pub fn predict(&mut self, seqs: &Sequences, batch: usize) -> Result<Vec<f64>, InferError> {
        predict_sequences(
            &mut self.model,
            &self.normaliser,
            &self.preprocess,
            seqs,
            batch,
        )
    }

    /// Preprocesses raw trials as training did and predicts every one's path,
    /// in batches of up to `batch` ([`DEFAULT_BATCH`] unless the caller has a
    /// reason). A preprocessing failure is [`InferError::Dataset`].
    pub fn predict_trials(
        &mut self,
        trials: &[RawTrial],
        batch: usize,
    ) -> Result<Predictions, InferError> {
        let seqs = Sequences::from_trials(trials, &self.preprocess)?;
        let xy = self.predict(&seqs, batch)?;
        Ok(Predictions { seqs, xy })
    }

    /// Preprocesses one raw trial and predicts its path, one sequence in `ws`
    /// (from [`Predictor::workspace`]; a controller keeps one for B = 1).
    pub fn predict_trial(
        &mut self,
        ws: &mut Workspace<f32>,
        trial: &RawTrial,
    ) -> Result<Trajectory, InferError> {
        let seqs = Sequences::from_trials(std::slice::from_ref(trial), &self.preprocess)?;
        let xy = predict_into(
            &mut self.model,
            &self.normaliser,
            &self.preprocess,
            &seqs,
            ws,
        )?;
        Ok(Trajectory {
            time: seqs.time,
            xy,
        })
    }

    /// [`Predictor::predict_trial`] of the row-major samples `(N, 7)` in
    /// [`SAMPLE_COLUMNS`] order (checked by [`trial_from_samples`]).
    pub fn predict_samples(
        &mut self,
        ws: &mut Workspace<f32>,
        samples: &[f64],
    ) -> Result<Trajectory, InferError> {
        let trial = trial_from_samples(samples)?;
        self.predict_trial(ws, &trial)
    }
}

/// A raw trial from row-major samples `(N, 7)` in [`SAMPLE_COLUMNS`] order.
/// Checks what the CSV reader checks of a log: whole rows, at least 2 of them,
/// every value finite, time strictly increasing. The labels x, y are unknown
/// at prediction time and set to 0 (they do not enter the features).
pub fn trial_from_samples(samples: &[f64]) -> Result<RawTrial, InferError> {
    let columns = SAMPLE_COLUMNS.len();
    if !samples.len().is_multiple_of(columns) {
        return Err(InferError::SampleShape {
            len: samples.len(),
            columns,
        });
    }
    let n = samples.len() / columns;
    if n < 2 {
        return Err(InferError::TooFewSamples { samples: n });
    }
    let mut trial = RawTrial::default();
    for (sample, row) in samples.chunks_exact(columns).enumerate() {
        if let Some(c) = row.iter().position(|v| !v.is_finite()) {
            return Err(InferError::NotFinite {
                sample,
                column: SAMPLE_COLUMNS[c],
                value: row[c],
            });
        }
        if let Some(&previous) = trial.time.last() {
            if row[0] <= previous {
                return Err(InferError::TimeNotIncreasing {
                    sample,
                    previous,
                    value: row[0],
                });
            }
        }
        let signals = trial.signals_mut();
        for (sig, &v) in signals.into_iter().zip(row) {
            sig.push(v);
        }
    }
    trial.x = vec![0.0; n];
    trial.y = vec![0.0; n];
    Ok(trial)
}

/// Predicts X(t), Y(t) in mm, `(N, T, 2)`, for every sequence of `seqs`, in
/// batches of up to `batch` (the model's own loop; [`Predictor::predict`] and
/// the trainer's model both call it).
pub(crate) fn predict_sequences(
    model: &mut Model<f32>,
    normaliser: &Normaliser,
    preprocess: &Preprocess,
    seqs: &Sequences,
    batch: usize,
) -> Result<Vec<f64>, InferError> {
    let mut ws = model.workspace(batch.clamp(1, seqs.len().max(1)), seqs.seq_len);
    predict_into(model, normaliser, preprocess, seqs, &mut ws)
}

/// [`predict_sequences`] in batches of `ws.b` sequences, reusing `ws` (a
/// shorter last batch gets its own workspace).
pub(crate) fn predict_into(
    model: &mut Model<f32>,
    normaliser: &Normaliser,
    preprocess: &Preprocess,
    seqs: &Sequences,
    ws: &mut Workspace<f32>,
) -> Result<Vec<f64>, InferError> {
    let (n, t, c) = (seqs.len(), seqs.seq_len, seqs.c_in());
    if c != model.cfg.c_in {
        return Err(InferError::Inputs {
            expected: model.cfg.c_in,
            got: c,
        });
    }
    if t != preprocess.seq_len {
        return Err(InferError::SeqLen {
            expected: preprocess.seq_len,
            got: t,
        });
    }
    if ws.t != t {
        return Err(InferError::Workspace {
            expected: t,
            got: ws.t,
        });
    }
    normaliser.check(c, OUTPUTS)?;
    let x = normaliser.inputs.apply(&seqs.inputs, "inputs")?;
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        let (row, channel) = (i / c, i % c);
        return Err(InferError::InputOutOfRange {
            sequence: row / t,
            step: row % t,
            channel: seqs.features.names()[channel],
            value: seqs.inputs[i],
        });
    }
    // The head's side input: the relative encoder angles for the kinematic
    // head (rad, not normalised), nothing for the direct one.
    let sc = model.side_channels();
    let side: Vec<f32> = if sc == 0 {
        Vec::new()
    } else {
        seqs.dq.iter().map(|&v| v as f32).collect()
    };
    let mut z: Vec<f32> = Vec::with_capacity(n * t * OUTPUTS);
    let mut start = 0;
    while start < n {
        let b = ws.b.min(n - start);
        let xb = &x[start * t * c..(start + b) * t * c];
        let sb = &side[start * t * sc..(start + b) * t * sc];
        if b == ws.b {
            z.extend_from_slice(model.forward_with_side(ws, xb, sb, Mode::Eval));
        } else {
            let mut tail = model.workspace(b, t);
            z.extend_from_slice(model.forward_with_side(&mut tail, xb, sb, Mode::Eval));
        }
        start += b;
    }
    let xy = normaliser.outputs.invert(&z, "predictions")?;
    if let Some(i) = xy.iter().position(|v| !v.is_finite()) {
        let step = i / OUTPUTS;
        return Err(InferError::NonFinitePrediction {
            sequence: step / t,
            step: step % t,
        });
    }
    Ok(xy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::weights::model_to_bytes;
    use crate::nn::ModelConfig;

    fn predictor(seq_len: usize) -> Predictor {
        let cfg = ModelConfig {
            c_in: 12,
            conv: crate::nn::ConvBlock::repeat(2, 4, 3),
            recurrent: Some(crate::nn::Recurrent::bilstm(5)),
            fc: vec![6],
            ..ModelConfig::default()
        };
        let mut model = Model::<f32>::zeroed(cfg).unwrap();
        for (i, v) in model.params.iter_mut().enumerate() {
            *v = (i as f32 * 0.37).sin() * 0.5;
        }
        for (i, v) in model.state.iter_mut().enumerate() {
            *v = 0.5 + (i % 3) as f32 * 0.25;
        }
        let rows = 40;
        let xs: Vec<f64> = (0..rows * 12).map(|i| (i as f64 * 0.11).cos()).collect();
        let ys: Vec<f64> = (0..rows * 2).map(|i| i as f64 - 3.0).collect();
        Predictor {
            model,
            normaliser: Normaliser::fit(&xs, 12, &ys, 2).unwrap(),
            preprocess: Preprocess {
                seq_len,
                ..Preprocess::default()
            },
            profile: None,
            timing: None,
        }
    }

    fn samples(n: usize, phase: f64) -> Vec<f64> {
        (0..n)
            .flat_map(|i| {
                let t = i as f64 * 1e-3;
                [
                    t,
                    0.9,
                    -0.9,
                    (t * 40.0 + phase).sin(),
                    (t * 25.0).cos() - phase,
                    0.1 * t + phase,
                    -0.2 * t * t,
                ]
            })
            .collect()
    }

    fn metadata(p: &Predictor) -> BTreeMap<String, String> {
        [
            ("format", MODEL_FORMAT.to_string()),
            ("version", FORMAT_VERSION.to_string()),
            ("preprocess", serde_json::to_string(&p.preprocess).unwrap()),
            ("normaliser", serde_json::to_string(&p.normaliser).unwrap()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    #[test]
    fn any_batch_size_and_one_trial_at_a_time_give_the_same_bits() {
        let mut p = predictor(16);
        let trials: Vec<RawTrial> = (0..5)
            .map(|k| trial_from_samples(&samples(30 + 7 * k, k as f64 * 0.3)).unwrap())
            .collect();
        let seqs = Sequences::from_trials(&trials, &p.preprocess).unwrap();
        let all = p.predict(&seqs, 5).unwrap();
        assert_eq!(all.len(), 5 * 16 * 2);
        assert!(
            all.iter().any(|v| v.abs() > 1e-3),
            "a constant prediction proves nothing"
        );
        for batch in [1, 2, 3, 32] {
            assert_eq!(p.predict(&seqs, batch).unwrap(), all, "batch {batch}");
        }
        let mut ws = p.workspace(1);
        for (k, trial) in trials.iter().enumerate() {
            let one = p.predict_trial(&mut ws, trial).unwrap();
            assert_eq!(one.xy, all[k * 32..(k + 1) * 32]);
            assert_eq!(one.time, seqs.time[k * 16..(k + 1) * 16]);
        }
    }

    #[test]
    fn model_bytes_round_trip_and_bad_metadata_is_named() {
        let p = predictor(16);
        let meta = metadata(&p);
        let bytes = model_to_bytes(&p.model, &meta).unwrap();
        let back = Predictor::from_bytes(&bytes, Path::new("m.safetensors")).unwrap();
        assert_eq!(back.model.params, p.model.params);
        assert_eq!(back.normaliser, p.normaliser);
        assert_eq!(back.preprocess, p.preprocess);
        // The metadata with `key` set to `value` (removed for `None`), read as `name`.
        let with = |key: &str, value: Option<&str>, name: &str| {
            let mut m = meta.clone();
            match value {
                Some(v) => m.insert(key.into(), v.into()),
                None => m.remove(key),
            };
            Predictor::from_bytes(&model_to_bytes(&p.model, &m).unwrap(), Path::new(name))
                .unwrap_err()
        };
        // (key, value, file name, what the message must say)
        let named = [
            ("version", "2", "v.st", ["v.st", "version 2"]),
            (
                "preprocess",
                "{\"seq_len\": 100000000000}",
                "t.st",
                ["t.st", "seq_len 100000000000"],
            ),
            (
                "preprocess",
                "{\"features\": 4}",
                "f.st",
                ["feature set 4", "12 inputs"],
            ),
        ];
        for (key, value, name, says) in named {
            let e = with(key, Some(value), name).to_string();
            assert!(says.iter().all(|w| e.contains(w)), "{e}");
        }
        let e = with("normaliser", None, "n.st");
        assert!(
            matches!(
                e,
                InferError::MissingKey {
                    key: "normaliser",
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn bad_samples_are_refused_with_their_position() {
        let good = samples(10, 0.0);
        assert!(matches!(
            trial_from_samples(&good[..good.len() - 1]),
            Err(InferError::SampleShape {
                len: 69,
                columns: 7
            })
        ));
        assert!(matches!(
            trial_from_samples(&good[..7]),
            Err(InferError::TooFewSamples { samples: 1 })
        ));
        for col in 0..7 {
            let mut s = good.clone();
            s[4 * 7 + col] = f64::NAN;
            match trial_from_samples(&s) {
                Err(InferError::NotFinite {
                    sample: 4, column, ..
                }) => {
                    assert_eq!(column, SAMPLE_COLUMNS[col])
                }
                other => panic!("column {col}: {other:?}"),
            }
        }
        let mut s = good.clone();
        s[3 * 7] = s[2 * 7];
        assert!(matches!(
            trial_from_samples(&s),
            Err(InferError::TimeNotIncreasing { sample: 3, .. })
        ));
        let t = trial_from_samples(&good).unwrap();
        assert_eq!(t.len(), 10);
        assert_eq!(t.fy[2], good[2 * 7 + 4]);
        assert_eq!(t.enc2[9], good[9 * 7 + 6]);
    }

    #[test]
    fn inputs_beyond_f32_and_non_finite_outputs_are_errors_not_guesses() {
        let mut p = predictor(16);
        let mut s = samples(20, 0.0);
        s[5 * 7 + 3] = 1e300;
        let mut ws = p.workspace(1);
        let e = p.predict_samples(&mut ws, &s).unwrap_err();
        assert!(
            matches!(e, InferError::InputOutOfRange { sequence: 0, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("e299 is too far outside"), "{e}");
        let s = samples(20, 0.0);
        assert!(p.predict_samples(&mut ws, &s).is_ok());
        *p.model.params.last_mut().unwrap() = f32::NAN;
        let e = p.predict_samples(&mut ws, &s).unwrap_err();
        assert!(
            matches!(
                e,
                InferError::NonFinitePrediction {
                    sequence: 0,
                    step: 0
                }
            ),
            "{e}"
        );
    }
}
