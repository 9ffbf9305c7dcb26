//! fivebar: absolute position of a five-bar (2-DOF planar delta) robot from force
//! and relative-encoder time series, after Baek (2026), Sensors 26(2), 470.
//!
//! Legend used throughout: B batch, T time steps, C channels, H hidden units,
//! K kernel width. Tensors are channels-last, `(B, T, C)` row-major slices.
//!
//! - [`robot`]: exact five-bar kinematics, manipulability, dynamics, sensors and
//!   the simulated experiment.
//! - [`data`]: trials (simulated or real CSV logs), resampling, the 12 features,
//!   normalisation, batching.
//! - [`nn`]: the hand-written CNN-BiLSTM engine (explicit forward and backward).
//! - [`infer`]: a trained model file and its predictions, the path `fivebar
//!   predict`, the evaluation and the C interface (`src/capi/`) share.
//! - [`train`]: Adam, gradient clipping, learning-rate schedule, the trainer.
//! - [`stats`]: per-sequence RMSE, pooled RMSE, Table 1, bootstrap intervals,
//!   the per-position error map (what the estimators, figures and reports share).
//! - [`floor`]: the Cramér-Rao floor and the physics baseline estimator.
//! - [`eval`]: the experiment end to end, the paper's tables, reports.
//!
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

#[cfg(feature = "full")]
pub mod cli;
pub mod data;
#[cfg(feature = "full")]
pub mod eval;
#[cfg(feature = "full")]
pub mod floor;
pub mod fsio;
pub mod infer;
pub mod nn;
pub mod par;
#[cfg(feature = "full")]
pub mod plot;
pub mod provenance;
pub mod robot;
#[cfg(feature = "full")]
pub mod runlock;
pub mod seed;
pub mod st;
#[cfg(feature = "full")]
pub mod stats;
#[cfg(feature = "full")]
pub mod train;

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
