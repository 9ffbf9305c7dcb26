//! Evaluation: RMSE, the paper's tables, reports and figures.

pub mod metrics;
pub mod paper;
pub mod pipeline;
pub mod report;
pub mod sweep;
