//! Training: optimiser, gradient clipping, learning-rate schedule, the trainer.

pub mod checkpoint;
pub mod config;
