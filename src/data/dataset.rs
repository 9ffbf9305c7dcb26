//! From raw trials to model tensors: resample, build the features, select the
//! feature set, z-score, and cut shuffled mini-batches.
//!
//! Shapes: a set of N sequences is `(N, T, C)` inputs and `(N, T, 2)` targets
//! (X, Y in mm before normalisation), channels-last row-major.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::data::features::{self, FeatureSet, DEFAULT_MA_WINDOW};
use crate::data::normalise::{NormaliseError, Normaliser, StatsFit};
use crate::data::resample::{resample_trial, ResampleError, SEQ_LEN};
use crate::data::store::{DataError, DatasetReader};
use crate::data::trial::{RawTrial, TrialMeta};

/// Number of model outputs: X, Y.
pub const OUTPUTS: usize = 2;

/// How a raw trial becomes a model input. Stored with the model so that a
/// prediction preprocesses exactly as training did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Preprocess {
    /// Samples per sequence after resampling (paper: 256).
    pub seq_len: usize,
    /// Moving-average window, samples **(ours: 9)**.
    pub ma_window: usize,
    /// The input channels (paper Table 2: 2, 4 or 12).
    pub features: FeatureSet,
    /// The sample rate the trials are brought to before resampling, Hz
    /// ([`crate::data::timing::regularise`]): at inference, the rate of the
    /// model's training data (and in training with `[augment]`, the data's);
    /// `None` (training without it) keeps each trial's own rate, its stamps
    /// still put back on their grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// The model's trials' length (last stamp minus first), s: a log within
    /// two samples of it is brought to the same number of samples. `None`
    /// (training): each trial keeps its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
}

impl Default for Preprocess {
    fn default() -> Self {
        Preprocess {
            seq_len: SEQ_LEN,
            ma_window: DEFAULT_MA_WINDOW,
            features: FeatureSet::Twelve,
            rate_hz: None,
            duration_s: None,
        }
    }
}

/// Why trials could not be turned into tensors.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DatasetError {
    #[error("trial {index} (position {position}, trial {trial})")]
    Resample {
        index: usize,
        position: usize,
        trial: usize,
        #[source]
        source: ResampleError,
    },
    #[error("no trials to build sequences from")]
    Empty,
    #[error("trial {index} (position {position}, trial {trial}) has no labels x, y: training needs the reference positions")]
    Unlabelled {
        index: usize,
        position: usize,
        trial: usize,
    },
    #[error(transparent)]
    Normalise(#[from] NormaliseError),
    #[error("batch size {batch} is larger than the {n} sequences available")]
    BatchTooLarge { batch: usize, n: usize },
    #[error("batch size must be at least 1")]
    ZeroBatch,
}

/// Resampled, featurised sequences in physical units (not yet normalised).
#[derive(Clone, Debug, PartialEq)]
pub struct Sequences {
    /// Time steps per sequence, T.
    pub seq_len: usize,
    /// The channels in `inputs`.
    pub features: FeatureSet,
    /// (N, T, C) with C = features.c_in().
    pub inputs: Vec<f64>,
    /// (N, T, 2): X, Y in mm.
    pub targets: Vec<f64>,
    /// (N, T, 2): the relative encoder angles enc1(t) - enc1(0), enc2(t) -
    /// enc2(0) at the link side, rad, resampled like the inputs: the
    /// kinematic head's side input (present whatever the feature set).
    pub dq: Vec<f64>,
    /// (N, T): the resampled time axis of each sequence, s.
    pub time: Vec<f64>,
    /// One per sequence, from its trial.
    pub meta: Vec<TrialMeta>,
}

impl Sequences {
    /// Resamples each trial onto `pre.seq_len` samples and builds `pre.features`.
    pub fn from_trials(trials: &[RawTrial], pre: &Preprocess) -> Result<Self, DatasetError> {
        if trials.is_empty() {
            return Err(DatasetError::Empty);
        }
        let (t, c) = (pre.seq_len, pre.features.c_in());
        let mut inputs = Vec::with_capacity(trials.len() * t * c);
        let mut targets = Vec::with_capacity(trials.len() * t * OUTPUTS);
        let mut time = Vec::with_capacity(trials.len() * t);
        let mut dq = Vec::with_capacity(trials.len() * t * 2);
        for (index, trial) in trials.iter().enumerate() {
            featurise(
                index,
                trial,
                pre,
                &mut inputs,
                &mut targets,
                &mut dq,
                Some(&mut time),
            )?;
        }
        Ok(Sequences {
            seq_len: t,
            features: pre.features,
            inputs,
            targets,
            dq,
            time,
            meta: trials.iter().map(|tr| tr.meta.clone()).collect(),
        })
    }

    /// Number of sequences, N.
    pub fn len(&self) -> usize {
        self.meta.len()
    }

    /// Whether there are no sequences.
    pub fn is_empty(&self) -> bool {
        self.meta.is_empty()
    }

    /// Input channels, C.
    pub fn c_in(&self) -> usize {
        self.features.c_in()
    }

    /// Fits the z-score normaliser on these (training) sequences.
    pub fn fit_normaliser(&self) -> Result<Normaliser, DatasetError> {
        Ok(Normaliser::fit(
            &self.inputs,
            self.c_in(),
            &self.targets,
            OUTPUTS,
        )?)
    }

    /// Applies `norm` and converts to the training type.
    pub fn normalised(&self, norm: &Normaliser) -> Result<Tensors, DatasetError> {
        norm.check(self.c_in(), OUTPUTS)?;
        Ok(Tensors {
            n: self.len(),
            seq_len: self.seq_len,
            c_in: self.c_in(),
            x: norm.inputs.apply(&self.inputs, "inputs")?,
            y: norm.outputs.apply(&self.targets, "targets")?,
            side: self.dq.iter().map(|&v| v as f32).collect(),
        })
    }
}

/// Normalised model tensors.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensors {
    /// Sequences, N.
    pub n: usize,
    /// Time steps, T.
    pub seq_len: usize,
    /// Input channels, C.
    pub c_in: usize,
    /// (N, T, C) z-scored inputs.
    pub x: Vec<f32>,
    /// (N, T, 2) z-scored targets.
    pub y: Vec<f32>,
    /// (N, T, 2) relative encoder angles, rad (not normalised): the kinematic
    /// head's side input.
    pub side: Vec<f32>,
}

impl Tensors {
    /// Copies the sequences `idx` into a batch `x (B, T, C)`, `y (B, T, 2)`,
    /// B = idx.len().
    pub fn gather(&self, idx: &[usize], x: &mut [f32], y: &mut [f32]) {
        let (sx, sy) = (self.seq_len * self.c_in, self.seq_len * OUTPUTS);
        for (b, &i) in idx.iter().enumerate() {
            x[b * sx..(b + 1) * sx].copy_from_slice(&self.x[i * sx..(i + 1) * sx]);
            y[b * sy..(b + 1) * sy].copy_from_slice(&self.y[i * sy..(i + 1) * sy]);
        }
    }

    /// Copies the side inputs of the sequences `idx` into `side (B, T, 2)`.
    pub fn gather_side(&self, idx: &[usize], side: &mut [f32]) {
        let s = self.seq_len * 2;
        for (b, &i) in idx.iter().enumerate() {
            side[b * s..(b + 1) * s].copy_from_slice(&self.side[i * s..(i + 1) * s]);
        }
    }
}

/// Resamples trial `index` and appends its `(T, C)` inputs, `(T, 2)` targets
/// and (if asked) its `T` times: one trial's share of [`Sequences`].
fn featurise(
    index: usize,
    trial: &RawTrial,
    pre: &Preprocess,
    inputs: &mut Vec<f64>,
    targets: &mut Vec<f64>,
    dq: &mut Vec<f64>,
    time: Option<&mut Vec<f64>>,
) -> Result<(), DatasetError> {
    let t = pre.seq_len;
    let trial = crate::data::timing::regularise(trial, pre.rate_hz, pre.duration_s).0;
    let r = resample_trial(&trial, t).map_err(|source| DatasetError::Resample {
        index,
        position: trial.meta.position_index,
        trial: trial.meta.trial_index,
        source,
    })?;
    let all = features::twelve_channels(&r.fx, &r.fy, &r.enc1, &r.enc2, pre.ma_window);
    inputs.extend(features::select(&all, pre.features));
    if let Some(time) = time {
        time.extend_from_slice(&r.time);
    }
    // Unlabelled: NaN targets (predict prints no reference for them).
    for s in 0..t {
        targets.push(r.x.get(s).copied().unwrap_or(f64::NAN));
        targets.push(r.y.get(s).copied().unwrap_or(f64::NAN));
        dq.push(r.enc1[s] - r.enc1[0]);
        dq.push(r.enc2[s] - r.enc2[0]);
    }
    Ok(())
}

/// Raw trials that can be visited in order as often as needed: a slice in
/// memory, or a data-set file read a few trials at a time
/// ([`crate::data::store::DatasetReader`]). Training tensors are built from
/// one with [`fit_normaliser`] and [`tensors`], which hold one trial's
/// features at a time instead of the whole set's.
pub trait TrialSource {
    /// Number of trials.
    fn trial_count(&self) -> usize;

    /// The file the trials are read from, if any (named in errors).
    fn file(&self) -> Option<&Path> {
        None
    }

    /// The simulator profile (TOML text) the trials were made with, if known
    /// (the kinematic head takes its robot from it).
    fn profile_toml(&self) -> Option<&str> {
        None
    }

    /// The simulator profile the trials were made with, if known.
    fn profile_stamp(&self) -> Option<&crate::provenance::ProfileStamp> {
        None
    }

    /// Calls `f(index, trial)` on every trial in order; stops at the first
    /// error, `f`'s or the source's own (a failed read).
    fn for_each_trial(
        &self,
        f: &mut dyn FnMut(usize, &RawTrial) -> Result<(), DatasetError>,
    ) -> Result<(), PrepareError>;
}

/// Trials in memory: a slice, a `Vec`, anything that holds them as a slice.
impl<T: AsRef<[RawTrial]> + ?Sized> TrialSource for T {
    fn trial_count(&self) -> usize {
        self.as_ref().len()
    }

    fn for_each_trial(
        &self,
        f: &mut dyn FnMut(usize, &RawTrial) -> Result<(), DatasetError>,
    ) -> Result<(), PrepareError> {
        for (i, t) in self.as_ref().iter().enumerate() {
            f(i, t).map_err(|source| PrepareError::Dataset { file: None, source })?;
        }
        Ok(())
    }
}

impl TrialSource for DatasetReader {
    fn trial_count(&self) -> usize {
        self.len()
    }

    fn file(&self) -> Option<&Path> {
        Some(self.path())
    }

    fn profile_stamp(&self) -> Option<&crate::provenance::ProfileStamp> {
        DatasetReader::profile_stamp(self)
    }

    fn profile_toml(&self) -> Option<&str> {
        DatasetReader::profile(self)
    }

    fn for_each_trial(
        &self,
        f: &mut dyn FnMut(usize, &RawTrial) -> Result<(), DatasetError>,
    ) -> Result<(), PrepareError> {
        self.for_each(|i, t| {
            f(i, t).map_err(|source| PrepareError::Dataset {
                file: Some(self.path().to_path_buf()),
                source,
            })
        })
    }
}

/// Why training tensors could not be built from a [`TrialSource`].
#[derive(Debug, thiserror::Error)]
pub enum PrepareError {
    /// The trials do not make valid sequences (`file`: where they came from).
    #[error("preprocessing {}", in_file(.file))]
    Dataset {
        file: Option<PathBuf>,
        #[source]
        source: DatasetError,
    },
    /// The trials could not be read.
    #[error(transparent)]
    Read(#[from] DataError),
}

fn in_file(file: &Option<PathBuf>) -> String {
    match file {
        Some(p) => p.display().to_string(),
        None => "the trials".into(),
    }
}

/// Runs `f` on every trial's features (inputs `(T, C)`, targets `(T, 2)`).
fn for_each_sequence<S: TrialSource + ?Sized>(
    source: &S,
    pre: &Preprocess,
    mut f: impl FnMut(&[f64], &[f64], &[f64]),
) -> Result<(), PrepareError> {
    let mut inputs = Vec::new();
    let mut targets = Vec::new();
    let mut dq = Vec::new();
    source.for_each_trial(&mut |index, trial| {
        inputs.clear();
        targets.clear();
        dq.clear();
        if !trial.is_labelled() {
            return Err(DatasetError::Unlabelled {
                index,
                position: trial.meta.position_index,
                trial: trial.meta.trial_index,
            });
        }
        featurise(index, trial, pre, &mut inputs, &mut targets, &mut dq, None)?;
        f(&inputs, &targets, &dq);
        Ok(())
    })
}

/// Fits the z-score normaliser on the sequences `pre` makes of `source`'s
/// trials: the statistics of `Sequences::from_trials(trials, pre)?.fit_normaliser()`
/// bit for bit (the same additions in the same order), from two passes over
/// the trials (one for the means, one for the variances).
pub fn fit_normaliser<S: TrialSource + ?Sized>(
    source: &S,
    pre: &Preprocess,
) -> Result<Normaliser, PrepareError> {
    let named = |e: DatasetError| PrepareError::Dataset {
        file: source.file().map(Path::to_path_buf),
        source: e,
    };
    if source.trial_count() == 0 {
        return Err(named(DatasetError::Empty));
    }
    let mut x = StatsFit::new(pre.features.c_in());
    let mut y = StatsFit::new(OUTPUTS);
    for_each_sequence(source, pre, |i, t, _| {
        x.add_to_mean(i);
        y.add_to_mean(t);
    })?;
    x.end_mean();
    y.end_mean();
    for_each_sequence(source, pre, |i, t, _| {
        x.add_to_var(i);
        y.add_to_var(t);
    })?;
    let inputs = x.finish("inputs").map_err(|e| named(e.into()))?;
    let outputs = y.finish("targets").map_err(|e| named(e.into()))?;
    Ok(Normaliser { inputs, outputs })
}

/// The normalised tensors of the sequences `pre` makes of `source`'s trials:
/// `Sequences::from_trials(trials, pre)?.normalised(norm)` bit for bit, from
/// one pass over the trials, holding only the `f32` result.
pub fn tensors<S: TrialSource + ?Sized>(
    source: &S,
    pre: &Preprocess,
    norm: &Normaliser,
) -> Result<Tensors, PrepareError> {
    let named = |e: DatasetError| PrepareError::Dataset {
        file: source.file().map(Path::to_path_buf),
        source: e,
    };
    let n = source.trial_count();
    if n == 0 {
        return Err(named(DatasetError::Empty));
    }
    let (t, c) = (pre.seq_len, pre.features.c_in());
    norm.check(c, OUTPUTS).map_err(|e| named(e.into()))?;
    let mut x = Vec::with_capacity(n * t * c);
    let mut y = Vec::with_capacity(n * t * OUTPUTS);
    let mut side = Vec::with_capacity(n * t * 2);
    for_each_sequence(source, pre, |i, tg, dq| {
        norm.inputs.apply_to(i, &mut x);
        norm.outputs.apply_to(tg, &mut y);
        side.extend(dq.iter().map(|&v| v as f32));
    })?;
    Ok(Tensors {
        n,
        seq_len: t,
        c_in: c,
        x,
        y,
        side,
    })
}

/// The stream index under the training seed that the per-epoch shuffles use
/// (other streams: model initialisation).
pub const SHUFFLE_STREAM: u64 = 1;

/// The order in which epoch `epoch` visits `n` sequences: a Fisher-Yates
/// shuffle driven by a ChaCha8 generator seeded with
/// `seed::derive(seed, [SHUFFLE_STREAM, epoch])`. Each epoch's order depends
/// only on (seed, epoch), so a resumed run needs no generator state.
#[cfg(feature = "full")]
pub(crate) fn epoch_order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    use rand::seq::SliceRandom;
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(crate::seed::derive(
        seed,
        &[SHUFFLE_STREAM, epoch as u64],
    ));
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut rng);
    order
}

/// Cuts an epoch's order into mini-batches of `batch`. Like MATLAB's
/// `trainNetwork`, the last incomplete batch is dropped (a different sequence
/// is dropped each epoch, since the order is reshuffled); this also keeps one
/// workspace of fixed shape for the whole run.
pub fn batches(
    order: &[usize],
    batch: usize,
) -> Result<std::slice::ChunksExact<'_, usize>, DatasetError> {
    if batch == 0 {
        return Err(DatasetError::ZeroBatch);
    }
    if batch > order.len() {
        return Err(DatasetError::BatchTooLarge {
            batch,
            n: order.len(),
        });
    }
    Ok(order.chunks_exact(batch))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trial whose signals are simple functions of time so the expected
    /// features are known in closed form.
    fn trial(position: usize, n: usize) -> RawTrial {
        let time: Vec<f64> = (0..n).map(|i| i as f64 * 0.001).collect();
        RawTrial {
            meta: TrialMeta {
                position_index: position,
                grid_x_mm: position as f64,
                ..Default::default()
            },
            tau1: vec![0.0; n],
            tau4: vec![0.0; n],
            fx: time.iter().map(|t| 1.0 + t).collect(),
            fy: vec![2.0; n],
            enc1: time.iter().map(|t| 5.0 + 2.0 * t).collect(),
            enc2: vec![-1.0; n],
            x: time.iter().map(|t| 100.0 + position as f64 + t).collect(),
            y: vec![-300.0; n],
            time,
        }
    }

    #[test]
    fn sequences_have_paper_shapes_and_values() {
        let trials = [trial(0, 11), trial(1, 11)];
        let pre = Preprocess {
            seq_len: 6,
            ma_window: 3,
            features: FeatureSet::Four,
            rate_hz: None,
            duration_s: None,
        };
        let s = Sequences::from_trials(&trials, &pre).unwrap();
        assert_eq!((s.len(), s.c_in()), (2, 4));
        assert_eq!(s.inputs.len(), 2 * 6 * 4);
        assert_eq!(s.targets.len(), 2 * 6 * 2);
        // Time axis 0..0.01 s in 5 steps of 0.002 s: Fx = 1 + t, Enc1 increment
        // = 2 * 0.002 = 0.004 after the first sample.
        let row3 = &s.inputs[3 * 4..4 * 4];
        assert!((row3[0] - 1.006).abs() < 1e-12, "{row3:?}");
        assert!((row3[1] - 2.0).abs() < 1e-12);
        assert!((row3[2] - 0.004).abs() < 1e-12);
        assert!(row3[3].abs() < 1e-12);
        assert_eq!(s.inputs[2], 0.0, "first encoder increment is 0");
        // Second sequence's targets: X = 101 + t.
        let t1 = &s.targets[6 * 2..];
        assert!((t1[2 * 2] - 101.004).abs() < 1e-12);
        assert_eq!(t1[2 * 2 + 1], -300.0);
        assert_eq!(s.meta[1].position_index, 1);
    }

    #[test]
    fn normalised_tensors_and_batches() {
        let trials: Vec<RawTrial> = (0..4).map(|p| trial(p, 9)).collect();
        let pre = Preprocess {
            seq_len: 4,
            ma_window: 3,
            features: FeatureSet::Two,
            rate_hz: None,
            duration_s: None,
        };
        let s = Sequences::from_trials(&trials, &pre).unwrap();
        let norm = s.fit_normaliser().unwrap();
        let t = s.normalised(&norm).unwrap();
        // Fy is constant 2 -> centred to 0; X has zero mean after z-scoring.
        assert!(t.x.chunks(2).all(|r| r[1] == 0.0));
        let mean_x: f64 = t.y.chunks(2).map(|r| r[0] as f64).sum::<f64>() / 16.0;
        assert!(mean_x.abs() < 1e-6);
        let mut bx = vec![0.0; 2 * 4 * 2];
        let mut by = vec![0.0; 2 * 4 * 2];
        t.gather(&[3, 0], &mut bx, &mut by);
        assert_eq!(&bx[..8], &t.x[3 * 8..4 * 8]);
        assert_eq!(&by[8..], &t.y[..8]);
        let order = [0, 1, 2, 3, 4, 5, 6];
        let b: Vec<&[usize]> = batches(&order, 3).unwrap().collect();
        assert_eq!(b, vec![&[0, 1, 2][..], &[3, 4, 5][..]]);
        assert_eq!(
            batches(&order, 8).unwrap_err(),
            DatasetError::BatchTooLarge { batch: 8, n: 7 }
        );
    }

    #[cfg(feature = "full")]
    #[test]
    fn shuffles_are_seeded_per_epoch() {
        let a = epoch_order(50, 7, 0);
        assert_eq!(a, epoch_order(50, 7, 0));
        assert_ne!(a, epoch_order(50, 7, 1));
        assert_ne!(a, epoch_order(50, 8, 0));
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
    }

    #[test]
    fn bad_trial_is_named() {
        let mut t = trial(3, 5);
        t.meta.trial_index = 2;
        t.fx.pop();
        let e = Sequences::from_trials(&[trial(0, 5), t], &Preprocess::default()).unwrap_err();
        assert!(
            e.to_string().starts_with("trial 1 (position 3, trial 2)"),
            "{e}"
        );
    }
}
