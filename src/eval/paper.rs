//! The paper's published numbers (Baek 2026, section 5), measured on the real
//! robot. They are the reference our simulator-based numbers are shown beside,
//! not a target.

/// A Table 1 row set as printed (percent of the 126 test sequences).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PaperTable1 {
    pub x: [f64; 6],
    pub y: [f64; 6],
    pub total: [f64; 6],
}

/// Table 1. Y at 3 mm is printed as 55.50; 70/126 = 55.56 and the Total
/// column ((43.65 + 55.56) / 2 = 49.61) say it is 55.56, so that is stored.
pub(crate) const TABLE1: PaperTable1 = PaperTable1 {
    x: [0.00, 22.22, 43.65, 69.05, 77.78, 86.51],
    y: [13.49, 35.71, 55.56, 73.81, 89.68, 93.65],
    total: [6.75, 28.97, 49.61, 71.43, 83.73, 90.08],
};

/// Overall RMSE pooled over all test steps, (X, Y) mm.
pub(crate) const POOLED_RMSE_MM: (f64, f64) = (3.81, 2.94);

/// Table 2: (inputs, RMSE X mm, RMSE Y mm).
pub(crate) const TABLE2: [(usize, f64, f64); 3] =
    [(2, 5.59, 5.30), (4, 4.28, 3.08), (12, 3.81, 2.94)];

/// The paper's test sequences: one per test-grid position.
pub(crate) const TEST_SEQUENCES: usize = 126;

/// Figures 6-8: the test positions whose traces the paper plots, mm.
pub(crate) const FIGURE_POSITIONS_MM: [(f64, f64); 3] =
    [(10.0, -310.0), (170.0, -310.0), (-170.0, -310.0)];

/// The paper's Table 2 row for `inputs` inputs: (RMSE X, RMSE Y) mm.
pub(crate) fn table2_rmse_mm(inputs: usize) -> Option<[f64; 2]> {
    TABLE2
        .iter()
        .find(|r| r.0 == inputs)
        .map(|&(_, x, y)| [x, y])
}

/// The paper's protocol (section 4): training grid positions x trials at each,
/// epochs, mini-batch.
pub(crate) const TRAIN_POSITIONS: usize = 152;
pub(crate) const TRIALS_PER_POSITION: usize = 50;
pub(crate) const EPOCHS: usize = 100;
pub(crate) const BATCH_SIZE: usize = 6;
/// Trainable parameters of the paper's 12-input network (PyTorch layout).
pub(crate) const PARAMETERS_12: usize = 69_466;
