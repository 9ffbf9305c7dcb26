//! The evaluation pipeline's items in one namespace, as the CLI and the tests
//! name them (`eval::pipeline::reproduce`, `eval::pipeline::Protocol`, ...);
//! each is defined in its own file of [`crate::eval`].

pub use super::data_sets::simulated_set;
pub use super::error::PipelineError;
pub use super::estimators::{default_references, quick_references};
pub use super::figures::evaluation_figures;
pub use super::names::*;
pub use super::protocol::*;
pub use super::references::*;
pub use super::reproduce::reproduce;
pub use super::rows::*;
pub use super::score::*;
pub use super::train_or_reuse::train_or_reuse;
