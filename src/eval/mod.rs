//! Evaluation: the paper's experiment end to end (`src/doc/PAPER.md` sections 3-7),
//! its tables, reports and figures.
//!
//! [`reproduce()`] simulates (or reuses) the training set and the test draws,
//! trains every row of the protocol on its training seeds (or reuses the
//! finished models), scores each on every test draw with bootstrap intervals,
//! adds the reference rows, draws the figures and writes the report. The CLI
//! commands `evaluate`, `ablate` and `reproduce` are thin wrappers around it.
//!
//! Data ([`data_sets`]): `data/train.safetensors` (seed rule:
//! `seed::train_set_seed`) and one file per test draw, `data/test.safetensors`
//! (draw 0, the paper's test set) and `data/test_<k>.safetensors` (draw k >= 1,
//! `seed::test_draw_seed`): exactly the files `fivebar simulate --seed S
//! --test-draws K` writes.
//!
//! Rows ([`rows`], [`RowSpec`]): a label, the changes a row makes to the
//! protocol's training config (whatever that config contains), its input set
//! and its number of training seeds. Seed j of row `key` trains in
//! `runs/<key>/seed-<j>/`; a finished model there made with the same config on
//! data of the same profile is reused, a checkpoint resumed
//! ([`train_or_reuse()`]).
//!
//! Reference rows ([`references`], [`ReferenceHook`]): functions that get the
//! profile and the test draws and return per-sequence errors of an estimator
//! (the physics baseline) or a bound with its interval (the floor);
//! [`default_references`] lists those a protocol runs.
//!
//! One step per file: [`names`] (file names), [`score`](mod@score), [`figures`],
//! [`train_or_reuse`](mod@train_or_reuse), [`rows`], [`runs`], [`references`], [`protocol`],
//! [`data_sets`], [`reproduce`](mod@reproduce); [`report`] writes the report,
//! [`sweep`] runs the robustness study. The statistics are [`crate::stats`]
//! (also reachable as [`metrics`]).

pub mod data_sets;
pub mod error;
pub mod estimators;
pub mod figures;
pub mod names;
pub mod paper;
pub mod pipeline;
pub mod protocol;
pub mod references;
pub mod report;
pub mod reproduce;
pub mod rows;
pub mod runs;
pub mod score;
pub mod sweep;
pub mod train_or_reuse;

pub use crate::stats as metrics;

pub use data_sets::simulated_set;
pub use error::PipelineError;
pub use estimators::{default_references, quick_references};
pub use figures::evaluation_figures;
pub use names::*;
pub use protocol::*;
pub use references::*;
pub use reproduce::reproduce;
pub use rows::*;
pub(crate) use runs::*;
pub use score::*;
pub use train_or_reuse::train_or_reuse;
