//! The training loop: the paper's protocol (`src/doc/PAPER.md` section 6 "Training")
//! over the hand-written engine.
//!
//! Per epoch e: learning rate from the piecewise schedule, the order of the
//! training sequences from `epoch_order(seed, e)`, then for each full
//! mini-batch of 6: forward (`Mode::Train`: BatchNorm batch statistics), MSE
//! on the z-scored targets, backward, per-tensor gradient clipping to norm 1,
//! one Adam step. After each epoch the mean batch loss is appended to
//! `loss.csv` / `loss.json` and a checkpoint is written, so a run can stop at
//! any time and `--resume` from its last finished epoch.

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::data::dataset::{self, batches, epoch_order, Preprocess, Tensors, TrialSource, OUTPUTS};
use crate::data::inputs::{InputFacts, InputRanges};
use crate::data::normalise::Normaliser;
use crate::data::timing::{analyse, regularise, DataRecord, ForceFacts};
use crate::nn::config::HeadData;
use crate::nn::{mse_backward, mse_forward, Mode, Model, ModelConfig};
use crate::runlock::RunLock;
use crate::train::adam::Adam;
use crate::train::augment::Augmented;
use crate::train::checkpoint::{Checkpoint, CheckpointError, OptimState, TrainedModel};
use crate::train::clip::{clip, ClipMethod};
use crate::train::config::{ClipMode, Shuffle, TrainConfig};
use crate::train::schedule::Piecewise;

/// The stream index under the training seed for the model's initial weights
/// (the shuffles use [`crate::data::dataset::SHUFFLE_STREAM`]).
pub(crate) const INIT_STREAM: u64 = 0;

/// File names inside a run folder.
pub(crate) const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
pub(crate) const MODEL_FILE: &str = "model.safetensors";
pub(crate) const LOSS_CSV: &str = "loss.csv";
pub(crate) const LOSS_JSON: &str = "loss.json";

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Dataset(#[from] crate::data::dataset::DatasetError),
    #[error(transparent)]
    File(#[from] crate::fsio::FileError),
    #[error("{dir}: cannot create the run folder")]
    RunDir {
        dir: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("the training config's model cannot be built")]
    Model(#[from] crate::nn::ConfigError),
    #[error(transparent)]
    Lock(#[from] crate::runlock::LockError),
    #[error(transparent)]
    Prepare(#[from] dataset::PrepareError),
    #[error("the loss became non-finite at epoch {epoch}, step {step}: training stopped; the checkpoint of the last finished epoch is kept (lower the learning rate, or check the data)")]
    Diverged { epoch: usize, step: usize },
    #[error("the kinematic head's robot")]
    Robot(#[source] crate::robot::profile::ProfileError),
    #[error("{path}: nothing to resume from (no checkpoint)")]
    NoCheckpoint { path: PathBuf },
    #[error("{path}: the checkpoint was made with a different config (only `epochs` may change on resume)")]
    ConfigChanged { path: PathBuf },
    #[error("{path}: the training config has no TOML form")]
    ConfigToml {
        path: PathBuf,
        #[source]
        source: toml::ser::Error,
    },
    #[error("{path}: the checkpoint was trained on data of simulator profile {checkpoint}, these data are {data}")]
    ProfileChanged {
        path: PathBuf,
        checkpoint: String,
        data: String,
    },
}

/// Where and how to train.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Run folder: checkpoint, loss history, final model.
    pub out_dir: PathBuf,
    /// Continue from `out_dir/checkpoint.safetensors`.
    pub resume: bool,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Shown before the progress bar (e.g. "12 inputs").
    pub label: String,
}

/// A finished run.
#[derive(Clone, Debug)]
pub struct TrainRun {
    pub trained: TrainedModel,
    /// Wall time of this invocation (not counting epochs done before a resume), s.
    pub seconds: f64,
    /// The final model file.
    pub model_path: PathBuf,
}

/// The engine's model description for a config ([`crate::nn::config::Arch::for_data`]).
/// A kinematic head takes the fitted target scale from `normaliser` and its
/// robot (link lengths, working and assembly modes) from the data's simulator
/// profile `profile_toml` (the paper profile's when the data carry none, e.g.
/// imported logs).
pub fn model_config(
    cfg: &TrainConfig,
    normaliser: Option<&Normaliser>,
    profile_toml: Option<&str>,
) -> Result<ModelConfig, TrainError> {
    let data = HeadData {
        target_scale: normaliser.map(|n| {
            let s = &n.outputs;
            ([s.mean[0], s.mean[1]], [s.std[0], s.std[1]])
        }),
        profile_toml,
    };
    cfg.model
        .for_data(cfg.data.features.c_in(), OUTPUTS, &data)
        .map_err(TrainError::Robot)
}

fn clip_method(cfg: &TrainConfig) -> ClipMethod {
    let threshold = cfg.optim.gradient_threshold;
    match cfg.optim.clip {
        ClipMode::PerTensor => ClipMethod::PerTensorL2 { threshold },
        ClipMode::Global => ClipMethod::GlobalL2 { threshold },
        ClipMode::None => ClipMethod::None,
    }
}

fn schedule(cfg: &TrainConfig) -> Piecewise {
    Piecewise {
        initial: cfg.optim.learning_rate,
        drop_factor: cfg.optim.lr_drop_factor,
        drop_period: cfg.optim.lr_drop_period,
    }
}

/// The visiting order of epoch `epoch` under the config's shuffle policy.
pub(crate) fn order_for(cfg: &TrainConfig, n: usize, epoch: usize) -> Vec<usize> {
    match cfg.shuffle {
        Shuffle::EveryEpoch => epoch_order(n, cfg.seed, epoch),
        Shuffle::Once => epoch_order(n, cfg.seed, 0),
        Shuffle::Never => (0..n).collect(),
    }
}

/// The engine plus Adam: one mini-batch step at a time.
struct Stepper {
    model: Model<f32>,
    adam: Adam<f32>,
    ws: crate::nn::Workspace<f32>,
    infos: Vec<crate::nn::TensorInfo>,
    clip: ClipMethod,
    bx: Vec<f32>,
    by: Vec<f32>,
    /// (B, T, side channels) the head's side input (empty for the direct head).
    bside: Vec<f32>,
    dout: Vec<f32>,
}

impl Stepper {
    fn new(model: Model<f32>, cfg: &TrainConfig, optim: Option<OptimState>, t: usize) -> Stepper {
        let b = cfg.batch_size;
        let n = model.num_params();
        let mut adam = Adam::new(n, cfg.optim.learning_rate);
        adam.beta1 = cfg.optim.beta1;
        adam.beta2 = cfg.optim.beta2;
        adam.eps = cfg.optim.epsilon;
        if let Some(o) = optim {
            adam.m = o.m;
            adam.v = o.v;
            adam.t = o.t;
        }
        let c = model.cfg.c_in;
        // Per-thread GEMM scratch, so that the first step on each thread does
        // not allocate it (every step allocates nothing: tests/alloc_free.rs).
        crate::par::on_every_thread(crate::kernels::reserve_scratch);
        Stepper {
            ws: model.workspace(b, t),
            infos: model.tensors(),
            clip: clip_method(cfg),
            bx: vec![0.0; b * t * c],
            by: vec![0.0; b * t * OUTPUTS],
            bside: vec![0.0; b * t * model.side_channels()],
            dout: vec![0.0; b * t * OUTPUTS],
            model,
            adam,
        }
    }

    /// One optimisation step on the batch already in `bx`, `by`; returns the loss.
    fn step(&mut self, lr: f64) -> f32 {
        self.model.zero_grad();
        let out = self
            .model
            .forward_with_side(&mut self.ws, &self.bx, &self.bside, Mode::Train);
        let loss = mse_forward(out, &self.by);
        mse_backward(out, &self.by, &mut self.dout);
        self.model.backward(&mut self.ws, &self.dout);
        clip(&mut self.model.grads, &self.infos, self.clip);
        self.adam.lr = lr;
        self.adam.step(&mut self.model.params, &self.model.grads);
        loss
    }

    fn optim_state(&self) -> OptimState {
        OptimState {
            m: self.adam.m.clone(),
            v: self.adam.v.clone(),
            t: self.adam.t,
        }
    }
}

fn write_losses(dir: &Path, cfg: &TrainConfig, losses: &[f64]) -> Result<(), TrainError> {
    let sched = schedule(cfg);
    let mut csv = String::from("epoch,loss,learning_rate\n");
    for (e, l) in losses.iter().enumerate() {
        csv.push_str(&format!("{},{l:.9e},{:e}\n", e + 1, sched.lr(e)));
    }
    crate::fsio::write_atomic(&dir.join(LOSS_CSV), csv.as_bytes())?;
    let json = serde_json::json!({ "loss_per_epoch": losses, "loss": "mean MSE over the epoch's mini-batches, z-scored targets" });
    crate::fsio::write_atomic(&dir.join(LOSS_JSON), json.to_string().as_bytes())?;
    Ok(())
}

fn progress_bar(opts: &TrainOptions, total: u64) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(
        Some(total),
        if opts.progress {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        },
    );
    if let Ok(style) = ProgressStyle::with_template(
        "{prefix} epoch {msg} [{bar:30}] {pos}/{len} steps, {elapsed} elapsed, ETA {eta}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(opts.label.clone());
    bar
}

/// Trains on the sequences `cfg.data` makes of the trials `train` following
/// `cfg`, writing the run folder described in the module docs. Returns the
/// trained model.
///
/// The normalised tensors are built from `train` without holding its `f64`
/// features ([`dataset::fit_normaliser`], [`dataset::tensors`]), so `train`
/// can be a data-set file read a few trials at a time. Bad data are reported
/// before the run folder is created.
///
/// The run folder is locked ([`RunLock`]) while it is written: a second
/// writer of the same folder is refused with the holder's pid.
pub fn train<S: TrialSource + ?Sized>(
    train: &S,
    cfg: &TrainConfig,
    opts: &TrainOptions,
) -> Result<TrainRun, TrainError> {
    train_inner(train, cfg, opts, None)
}

/// [`train`] by a caller that already holds the run folder's lock (taken
/// before it looked into the folder).
pub(crate) fn train_locked<S: TrialSource + ?Sized>(
    train: &S,
    cfg: &TrainConfig,
    opts: &TrainOptions,
    lock: &RunLock,
) -> Result<TrainRun, TrainError> {
    train_inner(train, cfg, opts, Some(lock))
}

/// What the training trials' time stamps and force channels show
/// ([`DataRecord`]).
fn data_record<S: TrialSource + ?Sized>(train: &S) -> Result<Option<DataRecord>, TrainError> {
    let mut timings = Vec::with_capacity(train.trial_count());
    let mut force = Vec::with_capacity(train.trial_count());
    let mut inputs = Vec::with_capacity(train.trial_count());
    train.for_each_trial(&mut |_, t| {
        timings.extend(analyse(&t.time));
        force.extend(ForceFacts::of(&regularise(t, None, None).0));
        inputs.extend(InputFacts::of(t));
        Ok(())
    })?;
    Ok(DataRecord::summarise(&timings, &force).map(|d| DataRecord {
        inputs: InputRanges::summarise(&inputs),
        ..d
    }))
}

/// The preprocessing the training tensors are built with, and the data record.
/// Without augmentation: the config's (each trial at its own rate). With it:
/// every trial is brought to the data's rate and length as a log is at
/// inference, and the record carries the ranges the checks widen to.
fn prepared<S: TrialSource + ?Sized>(
    train: &S,
    cfg: &TrainConfig,
) -> Result<(Preprocess, Option<DataRecord>), TrainError> {
    let mut timing = data_record(train)?;
    let mut pre = cfg.data.clone();
    if let Some(ranges) = &cfg.augment {
        if let Some(t) = timing.as_mut() {
            t.augmented = Some(ranges.clone());
            pre.rate_hz = Some(t.rate_hz);
            pre.duration_s = Some(t.duration_s[1]);
        }
    }
    Ok((pre, timing))
}

/// `train` with the config's logger variations drawn per trial, the added
/// noise scaled from the data's own (the median of its two axes'; 0.02 N when
/// the record has no force channels).
fn augmented<'a, S: TrialSource + ?Sized>(
    train: &'a S,
    cfg: &'a TrainConfig,
    timing: &Option<DataRecord>,
) -> Augmented<'a, S> {
    let noise_n = timing
        .as_ref()
        .and_then(|t| t.force.as_ref())
        .map_or(0.02, |f| 0.5 * (f.noise_median_n[0] + f.noise_median_n[1]));
    Augmented {
        inner: train,
        ranges: cfg.augment.as_ref().expect("called with [augment] only"),
        noise_n,
        seed: cfg.seed,
    }
}

fn train_inner<S: TrialSource + ?Sized>(
    train: &S,
    cfg: &TrainConfig,
    opts: &TrainOptions,
    held: Option<&RunLock>,
) -> Result<TrainRun, TrainError> {
    let started = Instant::now();
    let ckpt_path = opts.out_dir.join(CHECKPOINT_FILE);
    let (trained, optim, start) = if opts.resume {
        if !ckpt_path.exists() {
            return Err(TrainError::NoCheckpoint { path: ckpt_path });
        }
        let c = Checkpoint::load(&ckpt_path)?;
        let mut same = c.trained.config.clone();
        same.epochs = cfg.epochs;
        if same != *cfg {
            return Err(TrainError::ConfigChanged { path: ckpt_path });
        }
        if c.trained.profile.as_ref() != train.profile_stamp() {
            let show = |s: Option<&crate::provenance::ProfileStamp>| {
                s.map_or_else(|| "unknown".to_string(), |s| s.to_string())
            };
            return Err(TrainError::ProfileChanged {
                path: ckpt_path,
                checkpoint: show(c.trained.profile.as_ref()),
                data: show(train.profile_stamp()),
            });
        }
        let mut trained = c.trained;
        trained.config = cfg.clone();
        (trained, Some(c.optim), c.next_epoch)
    } else {
        let (pre, timing) = prepared(train, cfg)?;
        let normaliser = match &cfg.augment {
            Some(_) => dataset::fit_normaliser(&augmented(train, cfg, &timing), &pre)?,
            None => dataset::fit_normaliser(train, &pre)?,
        };
        let model = Model::<f32>::try_new(
            model_config(cfg, Some(&normaliser), train.profile_toml())?,
            crate::seed::derive(cfg.seed, &[INIT_STREAM]),
        )?;
        (
            TrainedModel {
                model,
                normaliser,
                // A log is brought to the training data's rate before it is
                // resampled (`data::timing`).
                preprocess: Preprocess {
                    rate_hz: timing.as_ref().map(|t| t.rate_hz),
                    duration_s: timing.as_ref().map(|t| t.duration_s[1]),
                    ..cfg.data.clone()
                },
                config: cfg.clone(),
                losses: Vec::new(),
                profile: train.profile_stamp().cloned(),
                timing,
            },
            None,
            0,
        )
    };
    let tensors: Tensors = match &cfg.augment {
        // The model's preprocessing is the one `prepared` gave (the data's
        // rate and length), also on resume.
        Some(_) => dataset::tensors(
            &augmented(train, cfg, &trained.timing),
            &trained.preprocess,
            &trained.normaliser,
        )?,
        None => dataset::tensors(train, &cfg.data, &trained.normaliser)?,
    };
    std::fs::create_dir_all(&opts.out_dir).map_err(|source| TrainError::RunDir {
        dir: opts.out_dir.clone(),
        source,
    })?;
    let _own_lock = match held {
        Some(_) => None,
        None => Some(RunLock::acquire(&opts.out_dir)?),
    };
    let TrainedModel {
        model,
        normaliser,
        preprocess,
        config,
        mut losses,
        profile,
        timing,
    } = trained;
    losses.truncate(start);
    let mut s = Stepper::new(model, cfg, optim, cfg.data.seq_len);
    let n = tensors.n;
    let per_epoch = batches(&(0..n).collect::<Vec<_>>(), cfg.batch_size)?.len();
    let sched = schedule(cfg);
    let bar = progress_bar(opts, (cfg.epochs.saturating_sub(start) * per_epoch) as u64);
    for epoch in start..cfg.epochs {
        let lr = sched.lr(epoch);
        let order = order_for(cfg, n, epoch);
        let mut sum = 0.0f64;
        let mut count = 0usize;
        for (step, idx) in batches(&order, cfg.batch_size)?.enumerate() {
            tensors.gather(idx, &mut s.bx, &mut s.by);
            if !s.bside.is_empty() {
                tensors.gather_side(idx, &mut s.bside);
            }
            let loss = s.step(lr);
            if !loss.is_finite() {
                return Err(TrainError::Diverged {
                    epoch: epoch + 1,
                    step: step + 1,
                });
            }
            sum += loss as f64;
            count += 1;
            bar.inc(1);
            if step % 16 == 0 {
                bar.set_message(format!(
                    "{}/{} loss {:.4}",
                    epoch + 1,
                    cfg.epochs,
                    sum / count as f64
                ));
            }
        }
        losses.push(sum / count.max(1) as f64);
        bar.set_message(format!(
            "{}/{} loss {:.4}",
            epoch + 1,
            cfg.epochs,
            losses[losses.len() - 1]
        ));
        write_losses(&opts.out_dir, cfg, &losses)?;
        let optim = s.optim_state();
        let ck = Checkpoint {
            trained: TrainedModel {
                model: s.model.clone(),
                normaliser: normaliser.clone(),
                preprocess: preprocess.clone(),
                config: config.clone(),
                losses: losses.clone(),
                profile: profile.clone(),
                timing: timing.clone(),
            },
            optim,
            next_epoch: epoch + 1,
        };
        ck.save(&ckpt_path)?;
    }
    bar.finish_and_clear();
    let trained = TrainedModel {
        model: s.model,
        normaliser,
        preprocess,
        config,
        losses,
        profile,
        timing,
    };
    let model_path = opts.out_dir.join(MODEL_FILE);
    trained.save(&model_path)?;
    let config_path = opts.out_dir.join("config.toml");
    let toml = trained
        .config
        .to_toml()
        .map_err(|source| TrainError::ConfigToml {
            path: config_path.clone(),
            source,
        })?;
    crate::fsio::write_atomic(&config_path, toml.as_bytes())?;
    Ok(TrainRun {
        trained,
        seconds: started.elapsed().as_secs_f64(),
        model_path,
    })
}

/// Seconds per training step of `cfg`'s model at batch `cfg.batch_size` and
/// `cfg.data.seq_len` steps, measured on `steps` steps of synthetic data after
/// one warm-up step (for the up-front estimate of a long run).
pub(crate) fn time_per_step(cfg: &TrainConfig, steps: usize) -> Result<f64, TrainError> {
    let model = Model::<f32>::try_new(model_config(cfg, None, None)?, 1)?;
    let mut s = Stepper::new(model, cfg, None, cfg.data.seq_len);
    for (i, v) in s.bx.iter_mut().enumerate() {
        *v = ((i as f32) * 0.37).sin();
    }
    for (i, v) in s.by.iter_mut().enumerate() {
        *v = ((i as f32) * 0.11).cos();
    }
    s.step(1e-4);
    let t0 = Instant::now();
    for _ in 0..steps.max(1) {
        s.step(1e-4);
    }
    Ok(t0.elapsed().as_secs_f64() / steps.max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::dataset::Preprocess;
    use crate::data::features::FeatureSet;
    use crate::data::trial::{RawTrial, TrialMeta};
    use crate::train::config::Arch;

    /// Trials whose force level encodes the start position, so a model can learn.
    fn trials(n: usize) -> Vec<RawTrial> {
        (0..n)
            .map(|i| {
                let x0 = -100.0 + 25.0 * i as f64;
                let len = 60;
                let time: Vec<f64> = (0..len).map(|k| k as f64 * 0.001).collect();
                let s: Vec<f64> = time.iter().map(|t| t / 0.06).collect();
                RawTrial {
                    meta: TrialMeta {
                        position_index: i,
                        grid_x_mm: x0,
                        grid_y_mm: -300.0,
                        ..Default::default()
                    },
                    tau1: vec![-0.9; len],
                    tau4: vec![0.9; len],
                    fx: s.iter().map(|u| 0.02 * x0 * (1.0 - u)).collect(),
                    fy: s.iter().map(|u| 1.0 + u).collect(),
                    enc1: s.iter().map(|u| 0.1 * u).collect(),
                    enc2: s.iter().map(|u| -0.1 * u).collect(),
                    x: s.iter().map(|u| x0 + 5.0 * u).collect(),
                    y: s.iter().map(|u| -300.0 + 20.0 * u).collect(),
                    time,
                }
            })
            .collect()
    }

    fn cfg(epochs: usize) -> TrainConfig {
        TrainConfig {
            epochs,
            batch_size: 2,
            data: Preprocess {
                seq_len: 16,
                ma_window: 3,
                features: FeatureSet::Twelve,
                rate_hz: None,
                duration_s: None,
            },
            augment: None,
            model: Arch {
                conv: crate::nn::ConvBlock::repeat(1, 4, 3),
                hidden: 6,
                fc: vec![6],
                ..Arch::default()
            },
            optim: crate::train::config::Optim {
                learning_rate: 3e-3,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    fn opts(dir: &Path, resume: bool) -> TrainOptions {
        TrainOptions {
            out_dir: dir.to_path_buf(),
            resume,
            progress: false,
            label: String::new(),
        }
    }

    #[test]
    fn loss_falls_and_run_folder_is_complete() {
        let mut c = cfg(12);
        c.optim.learning_rate = 1e-2;
        let dir = tempfile::tempdir().unwrap();
        let run = train(&trials(8), &c, &opts(dir.path(), false)).unwrap();
        let l = &run.trained.losses;
        assert_eq!(l.len(), 12);
        assert!(l[11] < 0.6 * l[0], "{l:?}");
        for f in [
            CHECKPOINT_FILE,
            MODEL_FILE,
            LOSS_CSV,
            LOSS_JSON,
            "config.toml",
        ] {
            assert!(dir.path().join(f).exists(), "{f}");
        }
        let csv = std::fs::read_to_string(dir.path().join(LOSS_CSV)).unwrap();
        assert_eq!(csv.lines().count(), 13);
        assert!(csv.starts_with("epoch,loss,learning_rate\n1,"));
        let back = TrainedModel::load(&run.model_path).unwrap();
        assert_eq!(back.model.params, run.trained.model.params);
    }

    #[test]
    fn resume_continues_bit_identically() {
        let data = trials(6);
        let a = tempfile::tempdir().unwrap();
        let straight = train(&data, &cfg(3), &opts(a.path(), false)).unwrap();
        let b = tempfile::tempdir().unwrap();
        train(&data, &cfg(1), &opts(b.path(), false)).unwrap();
        let resumed = train(&data, &cfg(3), &opts(b.path(), true)).unwrap();
        assert_eq!(resumed.trained.model.params, straight.trained.model.params);
        assert_eq!(resumed.trained.model.state, straight.trained.model.state);
        assert_eq!(resumed.trained.losses, straight.trained.losses);
        let mut other = cfg(3);
        other.optim.learning_rate = 1e-3;
        assert!(matches!(
            train(&data, &other, &opts(b.path(), true)),
            Err(TrainError::ConfigChanged { .. })
        ));
        let empty = tempfile::tempdir().unwrap();
        assert!(matches!(
            train(&data, &cfg(1), &opts(empty.path(), true)),
            Err(TrainError::NoCheckpoint { .. })
        ));
    }

    #[test]
    fn shuffle_policies() {
        let mut c = cfg(1);
        assert_ne!(order_for(&c, 20, 0), order_for(&c, 20, 1));
        c.shuffle = Shuffle::Once;
        assert_eq!(order_for(&c, 20, 0), order_for(&c, 20, 5));
        c.shuffle = Shuffle::Never;
        assert_eq!(order_for(&c, 4, 3), vec![0, 1, 2, 3]);
    }
}
