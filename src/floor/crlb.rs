//! The Cramér-Rao core, generic over a mean model: sensitivities by central
//! differences, the Bayesian information J = S' R^-1 S + P and the bound, a
//! block of J^-1. The trial model of the simulator ([`crate::floor::model`])
//! and the linear-Gaussian toy of the tests go through the same code.

use nalgebra::DMatrix;

/// A noise-free mean signal mu(theta) of a parameter vector; the measurement is
/// mu(theta) + e with e ~ N(0, R), R diagonal.
pub trait MeanModel: Sync {
    /// Why the mean cannot be evaluated at some theta.
    type Error;
    /// Number of parameters.
    fn dim(&self) -> usize;
    /// The mean signal at `theta`. Its length may depend on theta (a trial the
    /// watchdog stops is shorter); the differences use the common prefix.
    fn mean(&self, theta: &[f64]) -> Result<Vec<f64>, Self::Error>;
    /// The mean and its sensitivities at `theta` with per-parameter steps
    /// `steps` (central differences unless a model knows better, e.g. for
    /// parameters that enter linearly).
    fn sensitivities(&self, theta: &[f64], steps: &[f64]) -> Result<Sensitivity, Self::Error>
    where
        Self: Sized,
    {
        central_differences(self, theta, steps)
    }
}

/// A mean signal and its Jacobian.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensitivity {
    /// mu(theta), truncated to the rows of `s`.
    pub mean: Vec<f64>,
    /// d mu / d theta, rows = signal samples, columns = parameters.
    pub s: DMatrix<f64>,
}

/// Central differences (mu(theta + h e_i) - mu(theta - h e_i)) / 2h per
/// parameter, over the common prefix of every evaluation.
pub fn central_differences<M: MeanModel + ?Sized>(
    model: &M,
    theta: &[f64],
    steps: &[f64],
) -> Result<Sensitivity, M::Error> {
    let p = theta.len();
    let mean = model.mean(theta)?;
    let mut cols = Vec::with_capacity(p);
    let mut rows = mean.len();
    for (i, &h) in steps.iter().enumerate().take(p) {
        let mut tp = theta.to_vec();
        tp[i] += h;
        let mut tm = theta.to_vec();
        tm[i] -= h;
        let (a, b) = (model.mean(&tp)?, model.mean(&tm)?);
        rows = rows.min(a.len()).min(b.len());
        cols.push(
            a.iter()
                .zip(&b)
                .map(|(u, v)| (u - v) / (2.0 * h))
                .collect::<Vec<f64>>(),
        );
    }
    let s = DMatrix::from_fn(rows, p, |r, c| cols[c][r]);
    Ok(Sensitivity {
        mean: mean[..rows].to_vec(),
        s,
    })
}

/// J = S' R^-1 S + P with R = diag(`noise_var`) (its first rows of S) and P =
/// diag(1 / prior variance) where a parameter has a prior (None: no prior,
/// the parameter is estimated from the signals alone).
pub fn information(s: &DMatrix<f64>, noise_var: &[f64], prior_var: &[Option<f64>]) -> DMatrix<f64> {
    let (m, p) = s.shape();
    let mut j = DMatrix::zeros(p, p);
    for r in 0..m.min(noise_var.len()) {
        let w = 1.0 / noise_var[r];
        for a in 0..p {
            let sa = s[(r, a)] * w;
            if sa == 0.0 {
                continue;
            }
            for b in a..p {
                j[(a, b)] += sa * s[(r, b)];
            }
        }
    }
    for a in 0..p {
        for b in 0..a {
            j[(a, b)] = j[(b, a)];
        }
        if let Some(Some(v)) = prior_var.get(a) {
            j[(a, a)] += 1.0 / v;
        }
    }
    j
}

/// The covariance bound J^-1 (None if J is not positive definite: some
/// combination of parameters is not identifiable).
pub fn inverse(j: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    // Scale to unit diagonal first: the parameters' units differ by orders of
    // magnitude, and the scaled Cholesky is what decides definiteness.
    let p = j.nrows();
    let d: Vec<f64> = (0..p).map(|i| j[(i, i)].max(0.0).sqrt()).collect();
    if d.iter().any(|&v| v == 0.0 || !v.is_finite()) {
        return None;
    }
    let scaled = DMatrix::from_fn(p, p, |a, b| j[(a, b)] / (d[a] * d[b]));
    let inv = scaled.cholesky()?.inverse();
    Some(DMatrix::from_fn(p, p, |a, b| inv[(a, b)] / (d[a] * d[b])))
}

/// The variances of the first `k` parameters from the bound (the diagonal of
/// the leading k x k block of J^-1).
pub fn bound_variances(j: &DMatrix<f64>, k: usize) -> Option<Vec<f64>> {
    let inv = inverse(j)?;
    Some((0..k.min(inv.nrows())).map(|i| inv[(i, i)]).collect())
}
