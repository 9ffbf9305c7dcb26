//! Evaluation: RMSE, the paper's tables, reports and figures.
