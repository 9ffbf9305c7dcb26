//! The paper's accuracy measures (PAPER.md section 6).
//!
//! - Per test sequence: RMSE_x = sqrt(mean_t (X_pred(t) - X(t))^2), same for Y, mm.
//! - Table 1: the share of sequences with RMSE strictly below 1, 2, ..., 6 mm,
//!   for X and for Y, and "Total" = (share_X + share_Y) / 2. The paper's Total
//!   row is exactly that mean (e.g. 2 mm: (22.22 + 35.71) / 2 = 28.97), not the
//!   share of sequences under the threshold in both axes.
//! - Pooled RMSE: one RMSE per axis over every step of every sequence.

use serde::{Deserialize, Serialize};

use crate::data::trial::TrialMeta;

/// Table 1's thresholds, mm.
pub const THRESHOLDS_MM: [f64; 6] = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];

/// The RMSE of one sequence and where it started.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceError {
    pub position_index: usize,
    pub trial_index: usize,
    /// Nominal grid point, mm.
    pub grid_x_mm: f64,
    pub grid_y_mm: f64,
    pub rmse_x_mm: f64,
    pub rmse_y_mm: f64,
}

/// sqrt(mean (a - b)^2) over paired samples; 0 for empty input.
pub fn rmse(a: impl IntoIterator<Item = f64>, b: impl IntoIterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for (x, y) in a.into_iter().zip(b) {
        s += (x - y) * (x - y);
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        (s / n as f64).sqrt()
    }
}

/// Per-sequence RMSE in X and Y from predictions and targets `(N, T, 2)` in mm.
pub fn per_sequence(
    pred: &[f64],
    target: &[f64],
    seq_len: usize,
    meta: &[TrialMeta],
) -> Vec<SequenceError> {
    let step = seq_len * 2;
    pred.chunks_exact(step)
        .zip(target.chunks_exact(step))
        .zip(meta)
        .map(|((p, t), m)| SequenceError {
            position_index: m.position_index,
            trial_index: m.trial_index,
            grid_x_mm: m.grid_x_mm,
            grid_y_mm: m.grid_y_mm,
            rmse_x_mm: rmse(p.iter().step_by(2).copied(), t.iter().step_by(2).copied()),
            rmse_y_mm: rmse(
                p.iter().skip(1).step_by(2).copied(),
                t.iter().skip(1).step_by(2).copied(),
            ),
        })
        .collect()
}

/// RMSE per axis pooled over all steps of all sequences, (X, Y) mm.
pub fn pooled(pred: &[f64], target: &[f64]) -> (f64, f64) {
    (
        rmse(
            pred.iter().step_by(2).copied(),
            target.iter().step_by(2).copied(),
        ),
        rmse(
            pred.iter().skip(1).step_by(2).copied(),
            target.iter().skip(1).step_by(2).copied(),
        ),
    )
}

/// Table 1: percentages of sequences with RMSE below each threshold.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1 {
    /// mm.
    pub thresholds_mm: Vec<f64>,
    /// %, X axis.
    pub x: Vec<f64>,
    /// %, Y axis.
    pub y: Vec<f64>,
    /// %, the paper's Total = (X + Y) / 2.
    pub total: Vec<f64>,
    /// Number of sequences the shares are of.
    pub sequences: usize,
}

impl Table1 {
    /// Counts, per threshold, the sequences strictly below it.
    pub fn from_errors(errors: &[SequenceError]) -> Table1 {
        let n = errors.len();
        let share = |f: &dyn Fn(&SequenceError) -> f64, th: f64| {
            if n == 0 {
                0.0
            } else {
                100.0 * errors.iter().filter(|e| f(e) < th).count() as f64 / n as f64
            }
        };
        let x: Vec<f64> = THRESHOLDS_MM
            .iter()
            .map(|&th| share(&|e| e.rmse_x_mm, th))
            .collect();
        let y: Vec<f64> = THRESHOLDS_MM
            .iter()
            .map(|&th| share(&|e| e.rmse_y_mm, th))
            .collect();
        let total = x.iter().zip(&y).map(|(a, b)| (a + b) / 2.0).collect();
        Table1 {
            thresholds_mm: THRESHOLDS_MM.to_vec(),
            x,
            y,
            total,
            sequences: n,
        }
    }
}

/// One cell of the error map: the mean per-sequence RMSE at a grid point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapCell {
    pub grid_x_mm: f64,
    pub grid_y_mm: f64,
    pub rmse_x_mm: f64,
    pub rmse_y_mm: f64,
    /// Sequences averaged at this point.
    pub sequences: usize,
}

/// Mean per-sequence RMSE per grid position (one sequence each on the paper's
/// test grid), ordered by position index.
pub fn error_map(errors: &[SequenceError]) -> Vec<MapCell> {
    let mut cells: std::collections::BTreeMap<usize, MapCell> = Default::default();
    for e in errors {
        let c = cells.entry(e.position_index).or_insert(MapCell {
            grid_x_mm: e.grid_x_mm,
            grid_y_mm: e.grid_y_mm,
            rmse_x_mm: 0.0,
            rmse_y_mm: 0.0,
            sequences: 0,
        });
        c.rmse_x_mm += e.rmse_x_mm;
        c.rmse_y_mm += e.rmse_y_mm;
        c.sequences += 1;
    }
    cells
        .into_values()
        .map(|mut c| {
            c.rmse_x_mm /= c.sequences as f64;
            c.rmse_y_mm /= c.sequences as f64;
            c
        })
        .collect()
}

/// Everything the paper reports about one model on one test set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Number of model inputs (2, 4 or 12).
    pub inputs: usize,
    /// Per-sequence RMSE.
    pub sequences: Vec<SequenceError>,
    /// Table 1.
    pub table1: Table1,
    /// RMSE pooled over all test steps, [X, Y] mm.
    pub pooled_rmse_mm: [f64; 2],
    /// Mean per-sequence RMSE per test position.
    pub map: Vec<MapCell>,
}

impl Evaluation {
    /// Scores predictions against targets, both `(N, T, 2)` in mm.
    pub fn from_predictions(
        inputs: usize,
        pred: &[f64],
        target: &[f64],
        seq_len: usize,
        meta: &[TrialMeta],
    ) -> Evaluation {
        let sequences = per_sequence(pred, target, seq_len, meta);
        let (px, py) = pooled(pred, target);
        Evaluation {
            inputs,
            table1: Table1::from_errors(&sequences),
            map: error_map(&sequences),
            pooled_rmse_mm: [px, py],
            sequences,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(x: f64, y: f64) -> SequenceError {
        SequenceError {
            position_index: 0,
            trial_index: 0,
            grid_x_mm: 0.0,
            grid_y_mm: 0.0,
            rmse_x_mm: x,
            rmse_y_mm: y,
        }
    }

    #[test]
    fn rmse_by_hand() {
        // Errors 3 and 4 -> sqrt((9 + 16) / 2) = sqrt(12.5).
        assert!((rmse([1.0, 2.0], [4.0, -2.0]) - 12.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(rmse([], []), 0.0);
    }

    #[test]
    fn per_sequence_and_pooled_by_hand() {
        // Two sequences of T = 2, interleaved (X, Y).
        // Seq 0: X errors 1, 1 -> 1; Y errors 0, 2 -> sqrt(2).
        // Seq 1: X errors 3, 3 -> 3; Y errors 0, 0 -> 0.
        let target = [0.0; 8];
        let pred = [1.0, 0.0, -1.0, 2.0, 3.0, 0.0, 3.0, 0.0];
        let meta = [
            TrialMeta {
                position_index: 4,
                grid_x_mm: 10.0,
                grid_y_mm: -310.0,
                ..Default::default()
            },
            TrialMeta::default(),
        ];
        let e = per_sequence(&pred, &target, 2, &meta);
        assert!((e[0].rmse_x_mm - 1.0).abs() < 1e-12);
        assert!((e[0].rmse_y_mm - 2f64.sqrt()).abs() < 1e-12);
        assert!((e[1].rmse_x_mm - 3.0).abs() < 1e-12);
        assert_eq!(e[1].rmse_y_mm, 0.0);
        assert_eq!((e[0].position_index, e[0].grid_x_mm), (4, 10.0));
        // Pooled: X sqrt((1 + 1 + 9 + 9) / 4) = sqrt(5); Y sqrt(4 / 4) = 1.
        let (px, py) = pooled(&pred, &target);
        assert!((px - 5f64.sqrt()).abs() < 1e-12);
        assert!((py - 1.0).abs() < 1e-12);
    }

    #[test]
    fn table1_counts_strictly_below_and_total_is_the_mean_of_the_shares() {
        // X: 0.5, 1.0, 2.5, 7 ; Y: 5.5, 0.2, 0.2, 3.0.
        let e = [err(0.5, 5.5), err(1.0, 0.2), err(2.5, 0.2), err(7.0, 3.0)];
        let t = Table1::from_errors(&e);
        // X < 1: {0.5} = 25 %; < 2: {0.5, 1.0} = 50; < 3: 75; < 4..6: 75.
        assert_eq!(t.x, vec![25.0, 50.0, 75.0, 75.0, 75.0, 75.0]);
        // Y < 1: 50; < 2: 50; < 3: 50 (3.0 not below 3); < 4: 75; < 5: 75; < 6: 100.
        assert_eq!(t.y, vec![50.0, 50.0, 50.0, 75.0, 75.0, 100.0]);
        assert_eq!(t.total, vec![37.5, 50.0, 62.5, 75.0, 75.0, 87.5]);
        // The paper's rule, not "both below": at 1 mm no sequence is below in both axes.
        assert_eq!(
            e.iter()
                .filter(|e| e.rmse_x_mm < 1.0 && e.rmse_y_mm < 1.0)
                .count(),
            0
        );
        assert_eq!(t.sequences, 4);
    }

    #[test]
    fn paper_total_row_is_the_mean_of_its_x_and_y_rows() {
        let p = crate::eval::paper::TABLE1;
        for i in 0..6 {
            assert!(
                ((p.x[i] + p.y[i]) / 2.0 - p.total[i]).abs() < 0.006,
                "threshold {}",
                i + 1
            );
        }
    }

    #[test]
    fn error_map_averages_per_position() {
        let mut a = err(1.0, 2.0);
        a.position_index = 1;
        a.grid_x_mm = 30.0;
        let mut b = a.clone();
        b.rmse_x_mm = 3.0;
        let m = error_map(&[a, b, err(5.0, 5.0)]);
        assert_eq!(m.len(), 2);
        assert_eq!((m[0].rmse_x_mm, m[0].sequences), (5.0, 1));
        assert_eq!(
            (
                m[1].grid_x_mm,
                m[1].rmse_x_mm,
                m[1].rmse_y_mm,
                m[1].sequences
            ),
            (30.0, 2.0, 2.0, 2)
        );
    }
}
