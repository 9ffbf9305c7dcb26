//! Training: optimiser, gradient clipping, learning-rate schedule, the trainer.

pub mod adam;
pub mod augment;
pub mod checkpoint;
pub mod clip;
pub mod config;
pub mod schedule;
pub mod trainer;

pub use adam::Adam;
pub use clip::{clip, ClipMethod};
pub use schedule::Piecewise;
