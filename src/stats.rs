//! The paper's accuracy measures (`src/doc/PAPER.md` section 7 "The results to
//! reproduce") and their error bars.
//!
//! - Per test sequence: RMSE_x = sqrt(mean_t (X_pred(t) - X(t))^2), same for Y, mm.
//! - Table 1: the share of sequences with RMSE strictly below 1, 2, ..., 6 mm,
//!   for X and for Y, and "Total" = (share_X + share_Y) / 2. The paper's Total
//!   row is exactly that mean (e.g. 2 mm: (22.22 + 35.71) / 2 = 28.97), not the
//!   share of sequences under the threshold in both axes.
//! - Pooled RMSE: one RMSE per axis over every step of every sequence,
//!   sqrt(sum_i n_i RMSE_i^2 / sum_i n_i) for sequences of n_i steps.
//!
//! Error bars ([`Bootstrap`]): a 95 % percentile bootstrap over whole test
//! sequences. A resample draws N of the N sequences with replacement; the
//! statistic (a pooled RMSE, a share of Table 1, a mean over training seeds) is
//! recomputed on it, and the interval is the 2.5 % and 97.5 % quantiles of
//! B = 10,000 resamples. Whole sequences, because the steps of one sequence are
//! strongly correlated: resampling steps would pretend there were 256 times
//! more independent data. Percentile rather than BCa: every statistic here is
//! a smooth function of sequence means over N >= 126 sequences, where BCa's
//! bias and skew corrections are small next to the interval; the percentile
//! interval maps through monotone transformations (the interval of the RMSE is
//! the square root of the MSE's), and it needs no jackknife of the seed means.
//! B = 10,000: the Monte-Carlo error of a 2.5 % quantile is about
//! sqrt(0.025 * 0.975 / B) / phi(1.96) = 0.027 bootstrap standard deviations,
//! 1.4 % of the interval's half width, about the 0.01 mm the report prints.
//! Measured on `fixtures/reference-full-r1/model_12.safetensors` (profile revision 1) scored on five
//! test draws of its profile (`friction-dominated.toml`; 630
//! sequences), with a numpy replica of this resampling: the end points vary
//! by 0.012 mm between generator seeds at a half width of 0.86 mm (B = 2,000:
//! 0.024-0.032 mm). On the same model the interval matches the draw-to-draw
//! noise it stands for: the five single-draw pooled RMSE spread with an sd of
//! 1.25 / 1.39 mm (X / Y) against a bootstrap sd of 0.92 / 1.51 mm per draw,
//! and every draw's interval holds the five-draw value.
//!
//! The generator is seeded ([`Bootstrap::seed`]), so every interval is the same
//! on every run, and the resamples depend only on N: statistics over the same
//! sequences in the same order (the seeds of one row, two rows, a reference
//! estimator) are resampled with the same draws, i.e. paired.
//!
//! The resampling is i.i.d. over all the sequences of all test draws, not
//! stratified by test position: the interval answers "another test set of as
//! many sequences from the same grid", position choice included, which is a
//! little wider than "the same positions, new trials".

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::data::trial::TrialMeta;

/// Table 1's thresholds, mm.
pub(crate) const THRESHOLDS_MM: [f64; 6] = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];

/// Coverage of every interval in a report.
pub const LEVEL: f64 = 0.95;

/// The RMSE of one sequence and where it came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceError {
    /// The test draw the sequence belongs to (0: the paper's test set).
    pub test_draw: usize,
    pub position_index: usize,
    pub trial_index: usize,
    /// Nominal grid point, mm.
    pub grid_x_mm: f64,
    pub grid_y_mm: f64,
    pub rmse_x_mm: f64,
    pub rmse_y_mm: f64,
    /// Time steps the RMSE is over: the sequence's weight in a pooled RMSE.
    pub steps: usize,
}

impl SequenceError {
    /// The error of one sequence of test draw `test_draw` from its
    /// predictions and targets, both `(T, 2)` interleaved (X, Y) in mm, e.g.
    /// an estimator's on a raw trial.
    pub fn new(test_draw: usize, meta: &TrialMeta, pred: &[f64], target: &[f64]) -> SequenceError {
        SequenceError {
            test_draw,
            position_index: meta.position_index,
            trial_index: meta.trial_index,
            grid_x_mm: meta.grid_x_mm,
            grid_y_mm: meta.grid_y_mm,
            rmse_x_mm: rmse(
                pred.iter().step_by(2).copied(),
                target.iter().step_by(2).copied(),
            ),
            rmse_y_mm: rmse(
                pred.iter().skip(1).step_by(2).copied(),
                target.iter().skip(1).step_by(2).copied(),
            ),
            steps: pred.len().min(target.len()) / 2,
        }
    }

    /// Sum of squared errors over the sequence's steps, [X, Y], mm^2.
    fn sum_sq(&self) -> [f64; 2] {
        let n = self.steps as f64;
        [
            self.rmse_x_mm * self.rmse_x_mm * n,
            self.rmse_y_mm * self.rmse_y_mm * n,
        ]
    }
}

/// sqrt(mean (a - b)^2) over paired samples; 0 for empty input.
pub(crate) fn rmse(a: impl IntoIterator<Item = f64>, b: impl IntoIterator<Item = f64>) -> f64 {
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

/// Per-sequence RMSE in X and Y from predictions and targets `(N, T, 2)` in mm,
/// of sequences from test draw `test_draw`.
pub(crate) fn per_sequence(
    pred: &[f64],
    target: &[f64],
    seq_len: usize,
    meta: &[TrialMeta],
    test_draw: usize,
) -> Vec<SequenceError> {
    let step = seq_len * 2;
    pred.chunks_exact(step)
        .zip(target.chunks_exact(step))
        .zip(meta)
        .map(|((p, t), m)| SequenceError::new(test_draw, m, p, t))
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

/// The pooled RMSE [X, Y] of sequences drawn `counts[i]` times each (all once:
/// the pooled RMSE of the set), mm; 0 when no step is drawn.
fn pooled_weighted(errors: &[SequenceError], counts: Option<&[u32]>) -> [f64; 2] {
    let (mut s, mut n) = ([0.0f64; 2], 0.0f64);
    for (i, e) in errors.iter().enumerate() {
        let c = counts.map_or(1.0, |c| c[i] as f64);
        let q = e.sum_sq();
        s[0] += c * q[0];
        s[1] += c * q[1];
        n += c * e.steps as f64;
    }
    if n == 0.0 {
        [0.0; 2]
    } else {
        [(s[0] / n).sqrt(), (s[1] / n).sqrt()]
    }
}

/// The pooled RMSE [X, Y] of a set of per-sequence errors, mm.
pub fn pooled_of(errors: &[SequenceError]) -> [f64; 2] {
    pooled_weighted(errors, None)
}

/// The percentile bootstrap over whole test sequences (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bootstrap {
    /// Resamples, B.
    pub replicates: usize,
    /// Seed of the resampling generator (ChaCha8).
    pub seed: u64,
}

impl Default for Bootstrap {
    fn default() -> Self {
        Bootstrap {
            replicates: 10_000,
            seed: 0x626f_6f74, // "boot"
        }
    }
}

impl Bootstrap {
    /// Percentile intervals ([`LEVEL`]) of `m` statistics of `n` sequences.
    /// `stat(counts, out)` writes the `m` statistics of one resample into
    /// `out`, where `counts[i]` is how often sequence i was drawn (the counts
    /// sum to n). Returns [lo, hi] per statistic. With no sequences or no
    /// replicates, each interval is the statistic of the sample itself at
    /// both ends (no interval).
    pub fn intervals(
        &self,
        n: usize,
        m: usize,
        mut stat: impl FnMut(&[u32], &mut [f64]),
    ) -> Vec<[f64; 2]> {
        if n == 0 || self.replicates == 0 {
            let mut out = vec![0.0; m];
            stat(&vec![1; n], &mut out);
            return out.into_iter().map(|v| [v, v]).collect();
        }
        let b = self.replicates;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut counts = vec![0u32; n];
        // (m, B): statistic-major so each statistic's replicates sort in place.
        let mut values = vec![0.0; m * b];
        let mut out = vec![0.0; m];
        for r in 0..b {
            counts.fill(0);
            for _ in 0..n {
                // Multiply-shift maps a uniform u64 onto 0..n (bias < n / 2^64).
                let i = ((rng.next_u64() as u128 * n as u128) >> 64) as usize;
                counts[i] += 1;
            }
            stat(&counts, &mut out);
            for (j, v) in out.iter().enumerate() {
                values[j * b + r] = *v;
            }
        }
        values
            .chunks_exact_mut(b)
            .map(|col| {
                col.sort_by(f64::total_cmp);
                let tail = (1.0 - LEVEL) / 2.0;
                [quantile(col, tail), quantile(col, 1.0 - tail)]
            })
            .collect()
    }

    /// The pooled RMSE [X, Y] of `errors` and its interval per axis
    /// [[X lo, X hi], [Y lo, Y hi]], mm.
    pub fn pooled(&self, errors: &[SequenceError]) -> ([f64; 2], [[f64; 2]; 2]) {
        let ci = self.intervals(errors.len(), 2, |c, out| {
            out.copy_from_slice(&pooled_weighted(errors, Some(c)))
        });
        (pooled_of(errors), [ci[0], ci[1]])
    }

    /// The mean over training seeds of the pooled RMSE, [X, Y] mm, and its
    /// interval: each seed's errors are over the same sequences in the same
    /// order, and one resample draws the same sequences for every seed. Empty
    /// when the seeds' sequences differ in number.
    pub(crate) fn seed_mean(
        &self,
        seeds: &[&[SequenceError]],
    ) -> Option<([f64; 2], [[f64; 2]; 2])> {
        let n = seeds.first()?.len();
        if seeds.iter().any(|s| s.len() != n) {
            return None;
        }
        let k = seeds.len() as f64;
        let mean = |counts: Option<&[u32]>| {
            let mut m = [0.0; 2];
            for s in seeds {
                let p = pooled_weighted(s, counts);
                m[0] += p[0] / k;
                m[1] += p[1] / k;
            }
            m
        };
        let ci = self.intervals(n, 2, |c, out| out.copy_from_slice(&mean(Some(c))));
        Some((mean(None), [ci[0], ci[1]]))
    }
}

/// Linear-interpolation quantile (Hyndman-Fan type 7) of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Table 1: percentages of sequences with RMSE below each threshold, each
/// with its bootstrap interval.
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
    /// 95 % intervals of each share, [lo, hi] %.
    pub x_ci95: Vec<[f64; 2]>,
    pub y_ci95: Vec<[f64; 2]>,
    pub total_ci95: Vec<[f64; 2]>,
    /// Number of sequences the shares are of.
    pub sequences: usize,
}

/// How many of Table 1's thresholds a per-sequence RMSE is not below: the
/// sequence counts as below threshold t for every t >= this index.
fn first_threshold_above(rmse: f64) -> usize {
    if rmse.is_nan() {
        return THRESHOLDS_MM.len();
    }
    THRESHOLDS_MM.iter().filter(|&&th| rmse >= th).count()
}

impl Table1 {
    /// Counts, per threshold, the sequences strictly below it, and bootstraps
    /// the shares.
    pub(crate) fn from_errors(errors: &[SequenceError], boot: &Bootstrap) -> Table1 {
        let nt = THRESHOLDS_MM.len();
        let bins: Vec<[usize; 2]> = errors
            .iter()
            .map(|e| {
                [
                    first_threshold_above(e.rmse_x_mm),
                    first_threshold_above(e.rmse_y_mm),
                ]
            })
            .collect();
        // Shares [X (6), Y (6), Total (6)] of sequences drawn counts[i] times.
        let shares = |counts: Option<&[u32]>, out: &mut [f64]| {
            let mut hist = [[0.0f64; THRESHOLDS_MM.len() + 1]; 2];
            let mut n = 0.0;
            for (i, b) in bins.iter().enumerate() {
                let c = counts.map_or(1.0, |c| c[i] as f64);
                hist[0][b[0]] += c;
                hist[1][b[1]] += c;
                n += c;
            }
            for axis in 0..2 {
                let mut below = 0.0;
                for t in 0..nt {
                    below += hist[axis][t];
                    out[axis * nt + t] = if n == 0.0 { 0.0 } else { 100.0 * below / n };
                }
            }
            for t in 0..nt {
                out[2 * nt + t] = (out[t] + out[nt + t]) / 2.0;
            }
        };
        let mut point = vec![0.0; 3 * nt];
        shares(None, &mut point);
        let ci = boot.intervals(errors.len(), 3 * nt, |c, out| shares(Some(c), out));
        Table1 {
            thresholds_mm: THRESHOLDS_MM.to_vec(),
            x: point[..nt].to_vec(),
            y: point[nt..2 * nt].to_vec(),
            total: point[2 * nt..].to_vec(),
            x_ci95: ci[..nt].to_vec(),
            y_ci95: ci[nt..2 * nt].to_vec(),
            total_ci95: ci[2 * nt..].to_vec(),
            sequences: errors.len(),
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

/// Mean per-sequence RMSE per grid position (one sequence per test draw on the
/// paper's test grid), ordered by position index.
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

/// Everything the paper reports about one model on its test sequences (one
/// or several test draws), with error bars.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Number of model inputs (2, 4 or 12).
    pub inputs: usize,
    /// Test draws the sequences come from.
    pub test_draws: usize,
    /// Per-sequence RMSE, draw by draw.
    pub sequences: Vec<SequenceError>,
    /// Table 1.
    pub table1: Table1,
    /// RMSE pooled over all test steps, [X, Y] mm.
    pub pooled_rmse_mm: [f64; 2],
    /// Its 95 % bootstrap interval, [[X lo, X hi], [Y lo, Y hi]] mm.
    pub pooled_rmse_ci95_mm: [[f64; 2]; 2],
    /// Mean per-sequence RMSE per test position.
    pub map: Vec<MapCell>,
}

impl Evaluation {
    /// Scores per-sequence errors (of any number of test draws).
    pub(crate) fn from_sequences(
        inputs: usize,
        sequences: Vec<SequenceError>,
        boot: &Bootstrap,
    ) -> Evaluation {
        let (pooled_rmse_mm, pooled_rmse_ci95_mm) = boot.pooled(&sequences);
        let mut draws: Vec<usize> = sequences.iter().map(|e| e.test_draw).collect();
        draws.sort_unstable();
        draws.dedup();
        Evaluation {
            inputs,
            test_draws: draws.len(),
            table1: Table1::from_errors(&sequences, boot),
            map: error_map(&sequences),
            pooled_rmse_mm,
            pooled_rmse_ci95_mm,
            sequences,
        }
    }

    /// Scores predictions against targets, both `(N, T, 2)` in mm, of one
    /// test draw (draw 0).
    pub fn from_predictions(
        inputs: usize,
        pred: &[f64],
        target: &[f64],
        seq_len: usize,
        meta: &[TrialMeta],
        boot: &Bootstrap,
    ) -> Evaluation {
        Evaluation::from_sequences(inputs, per_sequence(pred, target, seq_len, meta, 0), boot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(x: f64, y: f64) -> SequenceError {
        SequenceError {
            test_draw: 0,
            position_index: 0,
            trial_index: 0,
            grid_x_mm: 0.0,
            grid_y_mm: 0.0,
            rmse_x_mm: x,
            rmse_y_mm: y,
            steps: 256,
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
        let e = per_sequence(&pred, &target, 2, &meta, 3);
        assert!((e[0].rmse_x_mm - 1.0).abs() < 1e-12);
        assert!((e[0].rmse_y_mm - 2f64.sqrt()).abs() < 1e-12);
        assert!((e[1].rmse_x_mm - 3.0).abs() < 1e-12);
        assert_eq!(e[1].rmse_y_mm, 0.0);
        assert_eq!((e[0].position_index, e[0].grid_x_mm), (4, 10.0));
        assert_eq!((e[1].test_draw, e[1].steps), (3, 2));
        // Pooled: X sqrt((1 + 1 + 9 + 9) / 4) = sqrt(5); Y sqrt(4 / 4) = 1.
        let (px, py) = pooled(&pred, &target);
        assert!((px - 5f64.sqrt()).abs() < 1e-12);
        assert!((py - 1.0).abs() < 1e-12);
        // The same from the per-sequence errors.
        let q = pooled_of(&e);
        assert!((q[0] - px).abs() < 1e-12 && (q[1] - py).abs() < 1e-12);
        // Unequal lengths weigh by steps: errors 1 mm over 1 step, 3 mm over 3 steps.
        let mut a = err(1.0, 0.0);
        a.steps = 1;
        let mut b = err(3.0, 0.0);
        b.steps = 3;
        assert!((pooled_of(&[a, b])[0] - (28.0f64 / 4.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn table1_counts_strictly_below_and_total_is_the_mean_of_the_shares() {
        // X: 0.5, 1.0, 2.5, 7 ; Y: 5.5, 0.2, 0.2, 3.0.
        let e = [err(0.5, 5.5), err(1.0, 0.2), err(2.5, 0.2), err(7.0, 3.0)];
        let t = Table1::from_errors(&e, &Bootstrap::default());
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
        // Every interval holds its share and stays within 0..100.
        for (v, ci) in [
            (&t.x, &t.x_ci95),
            (&t.y, &t.y_ci95),
            (&t.total, &t.total_ci95),
        ] {
            for (v, ci) in v.iter().zip(ci.iter()) {
                assert!(0.0 <= ci[0] && ci[0] <= *v && *v <= ci[1] && ci[1] <= 100.0);
            }
        }
        // X < 1 mm: 1 of 4 -> a resample has 0..4 of them; the interval is wide.
        assert!(
            t.x_ci95[0][0] == 0.0 && t.x_ci95[0][1] >= 75.0,
            "{:?}",
            t.x_ci95
        );
        // X < 6 mm and 4 .. 6: the 7 mm sequence decides.
        assert_eq!(t.x_ci95[5], t.x_ci95[3]);
        // A NaN error is below no threshold.
        let n = Table1::from_errors(&[err(f64::NAN, 0.5)], &Bootstrap::default());
        assert_eq!((n.x[5], n.y[0]), (0.0, 100.0));
    }

    /// Deterministic pseudo-random numbers in [0, 1) for test data.
    fn uniform(seed: u64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| (crate::seed::derive(seed, &[i as u64]) >> 11) as f64 / (1u64 << 53) as f64)
            .collect()
    }

    #[test]
    fn bootstrap_is_deterministic_and_holds_constant_data_at_its_value() {
        let e: Vec<SequenceError> = uniform(1, 50)
            .iter()
            .map(|u| err(5.0 + 10.0 * u, 2.0))
            .collect();
        let b = Bootstrap::default();
        let (p, ci) = b.pooled(&e);
        assert_eq!(b.pooled(&e), (p, ci));
        assert!(ci[0][0] < p[0] && p[0] < ci[0][1], "{p:?} {ci:?}");
        // Y is 2 mm everywhere: every resample has RMSE 2.
        assert!((ci[1][0] - 2.0).abs() < 1e-12 && (ci[1][1] - 2.0).abs() < 1e-12);
        // Another seed moves the end points by Monte-Carlo noise only.
        let other = Bootstrap {
            seed: 99,
            ..Default::default()
        };
        let (_, ci2) = other.pooled(&e);
        let half = (ci[0][1] - ci[0][0]) / 2.0;
        for k in 0..2 {
            assert!((ci2[0][k] - ci[0][k]).abs() < 0.1 * half, "{ci:?} {ci2:?}");
        }
        // No sequences: the empty statistic at both ends.
        assert_eq!(b.pooled(&[]), ([0.0; 2], [[0.0; 2]; 2]));
    }

    #[test]
    fn pooled_interval_matches_the_delta_method_on_many_sequences() {
        // n sequences of equal length: pooled RMSE = sqrt(mean m_i), m_i = RMSE_i^2.
        // Delta method: sd(sqrt(mean m)) = sd(m) / (2 sqrt(mean m) sqrt(n)), so the
        // 95 % interval is about +-1.96 of that.
        let n = 600;
        let e: Vec<SequenceError> = uniform(7, n)
            .iter()
            .map(|u| err(1.0 + 30.0 * u * u, 1.0))
            .collect();
        let m: Vec<f64> = e.iter().map(|e| e.rmse_x_mm * e.rmse_x_mm).collect();
        let mean = m.iter().sum::<f64>() / n as f64;
        let var = m.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1) as f64;
        let sd = var.sqrt() / (2.0 * mean.sqrt() * (n as f64).sqrt());
        let (p, ci) = Bootstrap::default().pooled(&e);
        assert!((p[0] - mean.sqrt()).abs() < 1e-9);
        let width = ci[0][1] - ci[0][0];
        assert!(
            (width / (2.0 * 1.96 * sd) - 1.0).abs() < 0.08,
            "width {width}, delta method {}",
            2.0 * 1.96 * sd
        );
    }

    #[test]
    fn percentile_interval_covers_the_true_rmse_about_95_percent_of_the_time() {
        // Sequences whose squared error is exponential with mean 100 (RMSE 10):
        // draw 300 test sets of 126, bootstrap each, count how often the
        // interval holds 10.
        let b = Bootstrap {
            replicates: 1000,
            seed: 5,
        };
        let sets = 300;
        let mut covered = 0;
        for s in 0..sets {
            let e: Vec<SequenceError> = uniform(1000 + s, 126)
                .iter()
                .map(|u| err((-100.0 * (1.0 - u).ln()).sqrt(), 0.0))
                .collect();
            let (_, ci) = b.pooled(&e);
            if ci[0][0] <= 10.0 && 10.0 <= ci[0][1] {
                covered += 1;
            }
        }
        let rate = covered as f64 / sets as f64;
        // Binomial sd at 95 % over 300 sets: 1.3 %; the percentile interval
        // under-covers a little on skewed data.
        assert!((0.89..=0.99).contains(&rate), "coverage {rate}");
    }

    #[test]
    fn seed_mean_pairs_the_seeds_resamples() {
        let e: Vec<SequenceError> = uniform(3, 80)
            .iter()
            .map(|u| err(2.0 + 8.0 * u, 3.0 + u))
            .collect();
        let b = Bootstrap::default();
        // Two identical seeds: the mean and its interval are the one seed's.
        let (m, ci) = b.seed_mean(&[&e, &e]).unwrap();
        let (p, pci) = b.pooled(&e);
        for k in 0..2 {
            assert!((m[k] - p[k]).abs() < 1e-12);
            assert!((ci[k][0] - pci[k][0]).abs() < 1e-12 && (ci[k][1] - pci[k][1]).abs() < 1e-12);
        }
        // A seed 1 mm worse everywhere: the mean interval is the average of the
        // two seeds' intervals only because the resamples are paired.
        let worse: Vec<SequenceError> = e
            .iter()
            .map(|s| err(s.rmse_x_mm + 1.0, s.rmse_y_mm))
            .collect();
        let (m, ci) = b.seed_mean(&[&e, &worse]).unwrap();
        let (w, wci) = b.pooled(&worse);
        assert!((m[0] - (p[0] + w[0]) / 2.0).abs() < 1e-12);
        assert!(ci[0][0] <= m[0] && m[0] <= ci[0][1]);
        assert!(ci[0][0] > pci[0][0] && ci[0][1] < wci[0][1]);
        assert!(b.seed_mean(&[&e, &e[1..]]).is_none());
        assert!(b.seed_mean(&[]).is_none());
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
