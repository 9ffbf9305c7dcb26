//! fivebar: absolute position of a five-bar (2-DOF planar delta) robot from force
//! and relative-encoder time series, after Baek (2026), Sensors 26(2), 470.
//!
//! Legend used throughout: B batch, T time steps, C channels, H hidden units,
//! K kernel width. Tensors are channels-last, `(B, T, C)` row-major slices.
//!
//! # The library in five examples
//!
//! The types a user needs are re-exported here at the root; the modules below
//! hold the rest of each part. The paper as this project reads it is
//! `src/doc/PAPER.md`, the simulator's physics `src/doc/SIMULATOR.md`.
//!
//! **Predict** a trial's absolute path with a trained model file (the inference
//! path: it builds with default features off, as the C interface does):
//! ```
//! use fivebar::{simulate_trial, Predictor, Profile};
//!
//! let model = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/reference-full/model_12.safetensors");
//! let mut predictor = Predictor::load(model.as_ref())?;
//! // A trial as a logger records it (here simulated at the test point (10, -310) mm).
//! let trial = simulate_trial(&Profile::paper(), 0, 0, (10.0, -310.0), 7)?;
//! let mut ws = predictor.workspace(1);
//! let path = predictor.predict_trial(&mut ws, &trial)?;
//! assert_eq!(path.xy.len(), 2 * predictor.seq_len()); // (T, 2): X, Y in mm
//! let (x0, y0) = (path.xy[0], path.xy[1]);
//! assert!((x0 - 10.0).abs() < 20.0 && (y0 + 310.0).abs() < 20.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! **Train** from a config (the paper's hyper-parameters are
//! `TrainConfig::default()`; this one is cut down to run in seconds):
//! ```
//! use fivebar::{simulate_positions, train, DatasetKind, Profile, TrainConfig, TrainOptions};
//!
//! let profile = Profile::paper();
//! let positions = [(30.0, -300.0), (-10.0, -320.0), (50.0, -340.0)];
//! let data = simulate_positions(&profile, &positions, DatasetKind::Train, 2, 1, None)?;
//! let mut cfg = TrainConfig { epochs: 1, batch_size: 2, ..Default::default() };
//! cfg.data.seq_len = 32;
//! cfg.model.hidden = 4;
//! let dir = tempfile::tempdir()?;
//! let opts = TrainOptions {
//!     out_dir: dir.path().to_path_buf(),
//!     resume: false,
//!     progress: false,
//!     label: String::new(),
//! };
//! let run = train(&data.trials, &cfg, &opts)?;
//! assert!(run.model_path.exists()); // a model file `Predictor::load` reads
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! **Kinematics**, exact and closed form (the test vector of `src/doc/SIMULATOR.md`,
//! section "Kinematics"):
//! ```
//! use fivebar::{forward, inverse, jacobian, AssemblyMode, Geometry, WorkingMode};
//!
//! let g = Geometry::paper();
//! let q = inverse(&g, [0.0, -0.30], WorkingMode::ELBOWS_OUT)?;
//! assert!((q.t1 + 2.57723).abs() < 1e-5 && (q.t4 + 0.56437).abs() < 1e-5);
//! let (p, _) = forward(&g, q.t1, q.t4, AssemblyMode::Minus)?;
//! assert!(p[0].abs() < 1e-12 && (p[1] + 0.30).abs() < 1e-12);
//! let j = jacobian(&g, &q)?; // dP/dq, m/rad
//! assert!((j[0][0] - 0.128789).abs() < 1e-6);
//! // A point out of reach is a typed error, never NaN.
//! assert!(inverse(&g, [0.0, -0.60], WorkingMode::ELBOWS_OUT).is_err());
//! # Ok::<(), fivebar::KinematicsError>(())
//! ```
//!
//! **Simulate** one trial of the paper's experiment (equal and opposite
//! torques, friction, the force sensor with its payload, the encoders):
//! ```
//! use fivebar::{simulate_trial, Profile};
//!
//! let profile = Profile::paper();
//! // Position 0, trial 0 of a data set with seed 7, at the grid point (0, -300) mm.
//! let trial = simulate_trial(&profile, 0, 0, (0.0, -300.0), 7)?;
//! assert_eq!(trial.len(), profile.samples_per_trial());
//! // The same seed gives the same trial, bit for bit.
//! assert_eq!(trial, simulate_trial(&profile, 0, 0, (0.0, -300.0), 7)?);
//! # Ok::<(), fivebar::robot::experiment::SimError>(())
//! ```
//!
//! **The floor**: the Cramér-Rao bound on the start position that the simulated
//! sensors allow at one point (local: it assumes the estimate is near the truth):
//! ```
//! use fivebar::floor::{model::TrialModel, position_bound};
//! use fivebar::Profile;
//!
//! let model = TrialModel::new(&Profile::paper());
//! let (var_mm2, readings, _stopped) = position_bound(&model, (0.0, -300.0), 1e-2)?;
//! assert!(readings > 0 && var_mm2.iter().all(|v| v.is_finite() && *v > 0.0));
//! # Ok::<(), fivebar::floor::FloorError>(())
//! ```
//!
//! # The modules
//!
//! - [`robot`]: exact five-bar kinematics, manipulability, dynamics, sensors and
//!   the simulated experiment.
//! - [`data`]: trials (simulated or real CSV logs), resampling, the 12 features,
//!   normalisation, batching.
//! - [`nn`]: the hand-written CNN-BiLSTM engine (explicit forward and backward).
//! - [`infer`]: a trained model file and its predictions, the path `fivebar
//!   predict`, the evaluation and the C interface (`src/capi/`) share.
//! - [`train`](mod@train): Adam, gradient clipping, learning-rate schedule, the trainer.
//! - [`stats`]: per-sequence RMSE, pooled RMSE, Table 1, bootstrap intervals,
//!   the per-position error map (what the estimators, figures and reports share).
//! - [`floor`]: the Cramér-Rao floor and the physics baseline estimator.
//! - [`eval`]: the experiment end to end, the paper's tables, reports.
//! - [`plot`]: every figure.
//!
//! With default features off only the inference path is built (no rayon, CLI,
//! plotting or simulator; of [`robot`] only the kinematics).
//!
//! Errors: an error that wraps another says only what it was doing (and which
//! file) and returns the cause from `source()`; print the whole chain with
//! [`error_chain`] (the CLI does, through anyhow's `{:#}`).

pub use fivebar_kernels as kernels;
pub use fivebar_kernels::Real;

/// The `fivebar` binary's commands. Public only because the binary is a
/// separate crate target and the CLI's own tests parse its arguments; not part
/// of the library's API.
#[cfg(feature = "full")]
#[doc(hidden)]
pub mod cli;
pub mod data;
#[cfg(feature = "full")]
pub mod eval;
#[cfg(feature = "full")]
pub mod floor;
pub(crate) mod fsio;
pub mod infer;
pub mod nn;
pub(crate) mod par;
#[cfg(feature = "full")]
pub mod plot;
pub mod provenance;
pub mod rehome;
pub mod robot;
#[cfg(feature = "full")]
pub mod runlock;
pub mod seed;
pub(crate) mod st;
#[cfg(feature = "full")]
pub mod stats;
#[cfg(feature = "full")]
pub mod train;

pub use data::features::FeatureSet;
pub use data::trial::RawTrial;
pub use fsio::FileError;
pub use infer::{InferError, Predictor, Trajectory};
pub use nn::{Mode, Model, ModelConfig, Workspace};
/// Runs `f` once on every thread of the pool the engine computes on (e.g. to
/// reserve the kernels' scratch before a loop that must not allocate).
pub use par::on_every_thread;
pub use provenance::ProfileStamp;
pub use robot::kinematics::{
    forward, inverse, jacobian, AssemblyMode, Geometry, Joints, KinematicsError, WorkingMode,
};

#[cfg(feature = "full")]
pub use data::store::{Dataset, DatasetKind};
#[cfg(feature = "full")]
pub use eval::{reproduce, Protocol};
#[cfg(feature = "full")]
pub use robot::experiment::{simulate_positions, simulate_trial, Grid};
#[cfg(feature = "full")]
pub use robot::profile::Profile;
#[cfg(feature = "full")]
pub use train::config::TrainConfig;
#[cfg(feature = "full")]
pub use train::trainer::{train, TrainOptions, TrainRun};

/// An error and its causes, joined by `: ` ("x.toml: TOML parse error ...").
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        out.push_str(": ");
        out.push_str(&c.to_string());
        cause = c.source();
    }
    out
}
