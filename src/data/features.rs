//! The paper's input channels (`src/doc/PAPER.md` section 4 "Input and output") and the
//! ablation subsets.
//!
//! From a resampled trial (T samples) we build 12 channels, in this order:
//! `Fx, Fy, MA(Fx), MA(Fy), CUM(Fx), CUM(Fy), DIFF(Fx), DIFF(Fy), Enc1, Enc2,
//! Enc1cum, Enc2cum`, with
//! - MA: centred moving average over `ma_window` samples **(ours: default 9)**;
//!   near the ends the window shrinks to the samples that exist (no padding);
//! - CUM: the running sum of the samples, CUM(t) = sum_{s<=t} F(s) (no dt
//!   factor: the z-score removes any constant scale);
//! - DIFF: DIFF(0) = 0, DIFF(t) = F(t) - F(t-1);
//! - Enc_i: the per-sample encoder increment theta(t) - theta(t-1), 0 at t = 0;
//! - Enc_i cum: theta(t) - theta(0), the running sum of the increments.
//!
//! No channel carries the absolute angle: the encoders are relative.

use serde::{Deserialize, Serialize};

/// The names of the 12 channels, in model-input order.
pub const CHANNELS: [&str; 12] = [
    "Fx", "Fy", "MA(Fx)", "MA(Fy)", "CUM(Fx)", "CUM(Fy)", "DIFF(Fx)", "DIFF(Fy)", "Enc1", "Enc2",
    "Enc1cum", "Enc2cum",
];

/// The default moving-average window, samples **(ours)**.
pub(crate) const DEFAULT_MA_WINDOW: usize = 9;

/// Which inputs the model sees (paper Table 2). Stored in files as the number
/// of channels: 2, 4 or 12.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "usize", into = "usize")]
pub enum FeatureSet {
    /// Fx, Fy.
    Two,
    /// Fx, Fy, Enc1, Enc2.
    Four,
    /// All 12 channels.
    Twelve,
}

/// A feature-set size that is not 2, 4 or 12.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("feature set must have 2, 4 or 12 inputs, got {inputs}")]
pub struct FeatureSetError {
    pub inputs: usize,
}

impl TryFrom<usize> for FeatureSet {
    type Error = FeatureSetError;
    fn try_from(inputs: usize) -> Result<Self, Self::Error> {
        match inputs {
            2 => Ok(FeatureSet::Two),
            4 => Ok(FeatureSet::Four),
            12 => Ok(FeatureSet::Twelve),
            _ => Err(FeatureSetError { inputs }),
        }
    }
}

impl From<FeatureSet> for usize {
    fn from(f: FeatureSet) -> usize {
        f.c_in()
    }
}

impl std::str::FromStr for FeatureSet {
    type Err = FeatureSetError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let inputs = s
            .trim()
            .parse::<usize>()
            .map_err(|_| FeatureSetError { inputs: 0 })?;
        FeatureSet::try_from(inputs)
    }
}

impl std::fmt::Display for FeatureSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.c_in())
    }
}

impl FeatureSet {
    /// All three, in the order of Table 2.
    pub const ALL: [FeatureSet; 3] = [FeatureSet::Two, FeatureSet::Four, FeatureSet::Twelve];

    /// Indices into [`CHANNELS`] of the selected channels, in order.
    pub fn indices(self) -> &'static [usize] {
        match self {
            FeatureSet::Two => &[0, 1],
            FeatureSet::Four => &[0, 1, 8, 9],
            FeatureSet::Twelve => &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
        }
    }

    /// Number of model inputs.
    pub fn c_in(self) -> usize {
        self.indices().len()
    }

    /// The channel names, in order.
    pub fn names(self) -> Vec<&'static str> {
        self.indices().iter().map(|&i| CHANNELS[i]).collect()
    }
}

/// Centred moving average over `window` samples; at the ends the window
/// shrinks to the samples inside the signal. An even window w uses w/2 samples
/// on each side (so it spans w + 1), i.e. the half-width is `window / 2`.
pub(crate) fn moving_average(x: &[f64], window: usize) -> Vec<f64> {
    let n = x.len();
    let half = window / 2;
    // Prefix sums make every window O(1): sum[a..=b] = p[b+1] - p[a].
    let mut p = Vec::with_capacity(n + 1);
    p.push(0.0);
    for &v in x {
        p.push(p[p.len() - 1] + v);
    }
    (0..n)
        .map(|i| {
            let a = i.saturating_sub(half);
            let b = (i + half).min(n - 1);
            (p[b + 1] - p[a]) / (b + 1 - a) as f64
        })
        .collect()
}

/// Running sum: out(t) = sum_{s <= t} x(s).
pub(crate) fn cumulative_sum(x: &[f64]) -> Vec<f64> {
    let mut acc = 0.0;
    x.iter()
        .map(|v| {
            acc += v;
            acc
        })
        .collect()
}

/// First difference with out(0) = 0: out(t) = x(t) - x(t-1).
pub(crate) fn first_difference(x: &[f64]) -> Vec<f64> {
    (0..x.len())
        .map(|t| if t == 0 { 0.0 } else { x[t] - x[t - 1] })
        .collect()
}

/// Relative to the first sample: out(t) = x(t) - x(0).
pub(crate) fn relative_to_start(x: &[f64]) -> Vec<f64> {
    let x0 = x.first().copied().unwrap_or(0.0);
    x.iter().map(|v| v - x0).collect()
}

/// The 12 channels of one sequence as a `(T, 12)` row-major buffer, from the
/// resampled force and encoder signals (all of length T).
pub(crate) fn twelve_channels(
    fx: &[f64],
    fy: &[f64],
    enc1: &[f64],
    enc2: &[f64],
    ma_window: usize,
) -> Vec<f64> {
    let t = fx.len();
    let cols: [Vec<f64>; 12] = [
        fx.to_vec(),
        fy.to_vec(),
        moving_average(fx, ma_window),
        moving_average(fy, ma_window),
        cumulative_sum(fx),
        cumulative_sum(fy),
        first_difference(fx),
        first_difference(fy),
        first_difference(enc1),
        first_difference(enc2),
        relative_to_start(enc1),
        relative_to_start(enc2),
    ];
    let mut out = vec![0.0; t * 12];
    for (c, col) in cols.iter().enumerate() {
        for (s, &v) in col.iter().enumerate() {
            out[s * 12 + c] = v;
        }
    }
    out
}

/// Keeps the channels of `set` from a `(T, 12)` buffer: returns `(T, set.c_in())`.
pub(crate) fn select(all: &[f64], set: FeatureSet) -> Vec<f64> {
    let idx = set.indices();
    all.chunks_exact(12)
        .flat_map(|row| idx.iter().map(move |&i| row[i]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-12, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn moving_average_centred_with_shrinking_edges() {
        let x = [1.0, 2.0, 3.0, 4.0, 10.0];
        // Window 3: [1,2]/2, [1,2,3]/3, [2,3,4]/3, [3,4,10]/3, [4,10]/2.
        close(&moving_average(&x, 3), &[1.5, 2.0, 3.0, 17.0 / 3.0, 7.0]);
        // Window 9 on 5 samples: half 4, so sample i averages 0..=min(i+4,4).
        close(&moving_average(&x, 9), &[4.0; 5]);
        close(&moving_average(&x, 1), &x);
    }

    #[test]
    fn cumulative_difference_and_relative_by_hand() {
        let x = [2.0, -1.0, 4.0, 4.5];
        close(&cumulative_sum(&x), &[2.0, 1.0, 5.0, 9.5]);
        close(&first_difference(&x), &[0.0, -3.0, 5.0, 0.5]);
        close(&relative_to_start(&x), &[0.0, -3.0, 2.0, 2.5]);
        // The running sum of the increments is the angle relative to the start.
        close(
            &cumulative_sum(&first_difference(&x)),
            &relative_to_start(&x),
        );
    }

    #[test]
    fn twelve_channels_in_paper_order() {
        let fx = [1.0, 3.0, 2.0];
        let fy = [0.0, -1.0, -4.0];
        let e1 = [10.0, 10.5, 11.5];
        let e2 = [-2.0, -2.0, -1.0];
        let out = twelve_channels(&fx, &fy, &e1, &e2, 3);
        #[rustfmt::skip]
        let want = [
            // Fx Fy  MAx  MAy    CUMx CUMy DIFFx DIFFy Enc1 Enc2 E1cum E2cum
            1.0, 0.0, 2.0, -0.5,  1.0,  0.0,  0.0,  0.0, 0.0, 0.0, 0.0, 0.0,
            3.0,-1.0, 2.0, -5.0/3.0, 4.0, -1.0, 2.0, -1.0, 0.5, 0.0, 0.5, 0.0,
            2.0,-4.0, 2.5, -2.5,  6.0, -5.0, -1.0, -3.0, 1.0, 1.0, 1.5, 1.0,
        ];
        close(&out, &want);
        close(
            &select(&out, FeatureSet::Two),
            &[1.0, 0.0, 3.0, -1.0, 2.0, -4.0],
        );
        close(
            &select(&out, FeatureSet::Four),
            &[1.0, 0.0, 0.0, 0.0, 3.0, -1.0, 0.5, 0.0, 2.0, -4.0, 1.0, 1.0],
        );
        close(&select(&out, FeatureSet::Twelve), &out);
    }

    #[test]
    fn feature_set_round_trips_as_a_number() {
        assert_eq!(FeatureSet::Four.names(), vec!["Fx", "Fy", "Enc1", "Enc2"]);
        assert_eq!(serde_json::to_string(&FeatureSet::Twelve).unwrap(), "12");
        assert_eq!(
            serde_json::from_str::<FeatureSet>("2").unwrap(),
            FeatureSet::Two
        );
        assert!(serde_json::from_str::<FeatureSet>("3").is_err());
        assert_eq!("4".parse::<FeatureSet>().unwrap(), FeatureSet::Four);
        assert_eq!(
            FeatureSetError { inputs: 5 }.to_string(),
            "feature set must have 2, 4 or 12 inputs, got 5"
        );
    }
}
