//! Resampling a trial onto the model's common time axis.
//!
//! The paper feeds every motion cycle to the network as 256 samples. We read
//! that as **(ours)**: a uniform time axis from the trial's first to its last
//! recorded time stamp (both ends included), each signal linearly interpolated
//! between the two recorded samples around each new time. Linear interpolation
//! keeps every value inside the range of its neighbours (no overshoot), so the
//! labels stay physically possible positions; the paper does not say which
//! interpolation it used.

use crate::data::trial::RawTrial;

/// The paper's sequence length.
pub(crate) const SEQ_LEN: usize = 256;

/// Why a signal could not be resampled.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ResampleError {
    #[error("a trial needs at least 2 samples to resample, got {len}")]
    TooShort { len: usize },
    #[error("signal `{signal}` has {len} samples but the time axis has {time_len}")]
    LengthMismatch {
        signal: &'static str,
        len: usize,
        time_len: usize,
    },
    #[error("time must increase strictly: sample {index} is at {t} s after {prev} s")]
    NotIncreasing { index: usize, prev: f64, t: f64 },
    #[error("signal `{signal}` has a non-finite value at sample {index}")]
    NotFinite { signal: &'static str, index: usize },
    #[error("cannot resample onto {n} samples (need at least 2)")]
    BadTarget { n: usize },
}

/// The uniform time axis of `n` samples from `t0` to `t1` inclusive:
/// t_k = t0 + k (t1 - t0) / (n - 1).
pub(crate) fn uniform_axis(t0: f64, t1: f64, n: usize) -> Vec<f64> {
    let step = (t1 - t0) / (n.saturating_sub(1).max(1)) as f64;
    (0..n)
        .map(|k| if k + 1 == n { t1 } else { t0 + k as f64 * step })
        .collect()
}

/// Linear interpolation of the samples `(time, values)` at the increasing times
/// `at` (which must lie within `time`'s span; values outside are clamped to the
/// end samples). `time` must be strictly increasing (checked by the caller).
pub(crate) fn interpolate(time: &[f64], values: &[f64], at: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(at.len());
    let mut j = 0;
    let last = time.len() - 1;
    for &t in at {
        // `at` increases, so the bracketing interval only moves forward.
        while j + 1 < last && time[j + 1] < t {
            j += 1;
        }
        let (t_a, t_b) = (time[j], time[j + 1]);
        let w = ((t - t_a) / (t_b - t_a)).clamp(0.0, 1.0);
        out.push(values[j] + w * (values[j + 1] - values[j]));
    }
    out
}

/// A trial on the common axis: every signal has the same `n` samples.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Resampled {
    /// The new time axis, s.
    pub time: Vec<f64>,
    /// Force sensor, N.
    pub fx: Vec<f64>,
    pub fy: Vec<f64>,
    /// Relative encoders, rad.
    pub enc1: Vec<f64>,
    pub enc2: Vec<f64>,
    /// Labels, mm (empty for an unlabelled trial).
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// Resamples the signals the pipeline uses onto `n` uniform samples over the
/// trial's span. Checks the trial's shape first.
pub(crate) fn resample_trial(trial: &RawTrial, n: usize) -> Result<Resampled, ResampleError> {
    if n < 2 {
        return Err(ResampleError::BadTarget { n });
    }
    let time = &trial.time;
    if time.len() < 2 {
        return Err(ResampleError::TooShort { len: time.len() });
    }
    let named: [(&'static str, &[f64]); 7] = [
        ("time", &trial.time),
        ("Fx", &trial.fx),
        ("Fy", &trial.fy),
        ("enc1", &trial.enc1),
        ("enc2", &trial.enc2),
        ("x", &trial.x),
        ("y", &trial.y),
    ];
    let labelled = trial.is_labelled();
    for (signal, v) in named {
        if v.is_empty() && !labelled && (signal == "x" || signal == "y") {
            continue;
        }
        if v.len() != time.len() {
            return Err(ResampleError::LengthMismatch {
                signal,
                len: v.len(),
                time_len: time.len(),
            });
        }
        if let Some(index) = v.iter().position(|a| !a.is_finite()) {
            return Err(ResampleError::NotFinite { signal, index });
        }
    }
    for index in 1..time.len() {
        if time[index] <= time[index - 1] {
            return Err(ResampleError::NotIncreasing {
                index,
                prev: time[index - 1],
                t: time[index],
            });
        }
    }
    let axis = uniform_axis(time[0], time[time.len() - 1], n);
    let f = |v: &[f64]| interpolate(time, v, &axis);
    Ok(Resampled {
        fx: f(&trial.fx),
        fy: f(&trial.fy),
        enc1: f(&trial.enc1),
        enc2: f(&trial.enc2),
        x: if labelled { f(&trial.x) } else { Vec::new() },
        y: if labelled { f(&trial.y) } else { Vec::new() },
        time: axis,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(time: Vec<f64>, v: Vec<f64>) -> RawTrial {
        RawTrial {
            tau1: v.clone(),
            tau4: v.clone(),
            fx: v.clone(),
            fy: v.iter().map(|a| 2.0 * a).collect(),
            enc1: v.clone(),
            enc2: v.clone(),
            x: v.clone(),
            y: v,
            time,
            ..Default::default()
        }
    }

    #[test]
    fn uniform_axis_includes_both_ends() {
        let a = uniform_axis(0.0, 1.0, 5);
        assert_eq!(a, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
    }

    #[test]
    fn linear_interpolation_by_hand() {
        // Samples at t = 0, 1, 3 with values 0, 10, 30 (slope 10 everywhere)
        // except the last: value 50, so slope 20 on [1, 3].
        let time = [0.0, 1.0, 3.0];
        let v = [0.0, 10.0, 50.0];
        // Axis over [0, 3] with 4 points: 0, 1, 2, 3 -> 0, 10, 30, 50.
        let out = interpolate(&time, &v, &uniform_axis(0.0, 3.0, 4));
        let want = [0.0, 10.0, 30.0, 50.0];
        for (a, b) in out.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{out:?}");
        }
        // Axis with 7 points, step 0.5: 0, 5, 10, 20, 30, 40, 50.
        let out = interpolate(&time, &v, &uniform_axis(0.0, 3.0, 7));
        let want = [0.0, 5.0, 10.0, 20.0, 30.0, 40.0, 50.0];
        for (a, b) in out.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{out:?}");
        }
    }

    #[test]
    fn resample_trial_keeps_ends_and_checks_input() {
        let t = trial(vec![0.0, 0.001, 0.002, 0.003], vec![1.0, 2.0, 4.0, 8.0]);
        let r = resample_trial(&t, 3).unwrap();
        assert_eq!(r.time, vec![0.0, 0.0015, 0.003]);
        assert!((r.fx[1] - 3.0).abs() < 1e-12);
        assert!((r.fy[1] - 6.0).abs() < 1e-12);
        assert_eq!(r.fx[2], 8.0);
        let mut bad = t.clone();
        bad.time[2] = 0.001;
        assert!(matches!(
            resample_trial(&bad, 3),
            Err(ResampleError::NotIncreasing { index: 2, .. })
        ));
        let mut bad = t.clone();
        bad.fy.pop();
        assert!(matches!(
            resample_trial(&bad, 3),
            Err(ResampleError::LengthMismatch { signal: "Fy", .. })
        ));
        let mut bad = t.clone();
        bad.x[1] = f64::NAN;
        assert!(matches!(
            resample_trial(&bad, 3),
            Err(ResampleError::NotFinite {
                signal: "x",
                index: 1
            })
        ));
        assert!(matches!(
            resample_trial(&t, 1),
            Err(ResampleError::BadTarget { n: 1 })
        ));
    }
}
