//! The physics baseline: a maximum-likelihood fit of (x0, y0) with the
//! nuisances (MAP under their profile priors) to one recorded trial, by
//! Gauss-Newton with Levenberg damping on the simulator itself.
//!
//! Cost: sum over readings (y - mu(theta))^2 / R + sum over nuisances
//! (theta - prior mean)^2 / prior variance. Start guess (no truth used): the
//! best of a coarse search over the paper's training grid (152 points, 20 mm
//! apart, nuisances at their prior means), the information a trained network
//! also has (where the robot is used), never the test grid or the label.

use nalgebra::{DMatrix, DVector};

use crate::data::trial::RawTrial;
use crate::floor::crlb::MeanModel;
use crate::floor::model::{signal_vector, TrialModel};
use crate::robot::kinematics;

/// How the fit runs.
#[derive(Clone, Debug, PartialEq)]
pub struct FitOptions {
    /// Candidate starts of the coarse search, mm.
    pub candidates: Vec<(f64, f64)>,
    /// Gauss-Newton iterations at most.
    pub max_iterations: usize,
    /// Relative difference step (see `TrialModel::steps`).
    pub rel_step: f64,
    /// Stop when the start moves less than this, mm.
    pub tolerance_mm: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            candidates: crate::robot::experiment::Grid::Train.positions_mm(),
            max_iterations: 25,
            rel_step: 1e-2,
            tolerance_mm: 1e-6,
        }
    }
}

/// The result of a fit.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// The fitted parameters (theta order of the model).
    pub theta: Vec<f64>,
    /// The coarse-search start it began from, mm.
    pub start_guess_mm: (f64, f64),
    /// Gauss-Newton iterations taken and whether the step tolerance was met.
    pub iterations: usize,
    pub converged: bool,
    /// Final cost (chi-square plus prior terms).
    pub cost: f64,
}

/// Why a fit failed.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("trial has fewer than 2 samples")]
    TooShort,
    #[error("no candidate start of the coarse search could be simulated")]
    NoStart,
}

fn cost(model: &TrialModel, y: &[f64], var: &[f64], theta: &[f64], mu: &[f64]) -> f64 {
    // A model trial shorter than the measured one (stopped earlier) cannot
    // explain the measurement.
    if mu.len() < y.len() {
        return f64::INFINITY;
    }
    let mut c = 0.0;
    for r in 0..y.len() {
        let d = y[r] - mu[r];
        c += d * d / var[r];
    }
    let nominal = model.nominal((0.0, 0.0));
    for (i, pv) in model.prior_var().iter().enumerate() {
        if let Some(v) = pv {
            let d = theta[i] - nominal[i];
            c += d * d / v;
        }
    }
    c
}

/// The measured signal vector of a trial (encoders as read: the model's offsets
/// absorb the counter's fraction at t = 0).
pub fn measured_vector(trial: &RawTrial) -> Vec<f64> {
    signal_vector(&trial.fx, &trial.fy, &trial.enc1, &trial.enc2, [0.0; 2])
}

/// Fits one trial.
pub fn fit_trial(model: &TrialModel, trial: &RawTrial, opts: &FitOptions) -> Result<Fit, FitError> {
    if trial.len() < 2 {
        return Err(FitError::TooShort);
    }
    let y = measured_vector(trial);
    let var = model.noise_var(y.len());
    let eval = |theta: &[f64]| -> f64 {
        match model.mean(theta) {
            Ok(mu) => cost(model, &y, &var, theta, &mu),
            Err(_) => f64::INFINITY,
        }
    };
    // Coarse search.
    let mut best: Option<(f64, (f64, f64))> = None;
    for &c in &opts.candidates {
        let v = eval(&model.nominal(c));
        if v.is_finite() && best.is_none_or(|(b, _)| v < b) {
            best = Some((v, c));
        }
    }
    let (mut c_now, guess) = best.ok_or(FitError::NoStart)?;
    let mut theta = model.nominal(guess);
    let nominal = model.nominal((0.0, 0.0));
    let prior = model.prior_var();
    let steps = model.steps(opts.rel_step);
    let p = theta.len();
    let mut lambda = 1e-3;
    let mut converged = false;
    let mut iterations = 0;
    while iterations < opts.max_iterations {
        iterations += 1;
        let Ok(sens) = model.sensitivities(&theta, &steps) else {
            break;
        };
        let rows = sens.s.nrows().min(y.len());
        let mut h = DMatrix::<f64>::zeros(p, p);
        let mut g = DVector::<f64>::zeros(p);
        for r in 0..rows {
            let w = 1.0 / var[r];
            let res = y[r] - sens.mean[r];
            for a in 0..p {
                let sa = sens.s[(r, a)] * w;
                if sa == 0.0 {
                    continue;
                }
                g[a] += sa * res;
                for b in 0..p {
                    h[(a, b)] += sa * sens.s[(r, b)];
                }
            }
        }
        for a in 0..p {
            if let Some(v) = prior[a] {
                h[(a, a)] += 1.0 / v;
                g[a] -= (theta[a] - nominal[a]) / v;
            }
        }
        // Levenberg-Marquardt: retry with more damping until the cost falls.
        let mut accepted = false;
        for _ in 0..12 {
            let mut hd = h.clone();
            for a in 0..p {
                hd[(a, a)] *= 1.0 + lambda;
            }
            let Some(step) = hd.cholesky().map(|c| c.solve(&g)) else {
                lambda *= 10.0;
                continue;
            };
            let cand: Vec<f64> = (0..p).map(|a| theta[a] + step[a]).collect();
            let c_new = eval(&cand);
            if c_new <= c_now {
                let moved = step[0].abs().max(step[1].abs());
                theta = cand;
                c_now = c_new;
                lambda = (lambda / 10.0).max(1e-9);
                accepted = true;
                if moved < opts.tolerance_mm {
                    converged = true;
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            // No downhill step at any damping: at the minimum to numerical precision.
            converged = true;
        }
        if converged {
            break;
        }
    }
    Ok(Fit {
        theta,
        start_guess_mm: guess,
        iterations,
        converged,
        cost: c_now,
    })
}

/// The baseline's trajectory estimate X(t), Y(t) in mm at the trial's samples:
/// FK(IK(x0_hat) + dq(t)) with dq(t) the trial's measured encoder angles. A
/// sample whose pose cannot be assembled repeats the previous estimate.
pub fn trajectory(model: &TrialModel, fit: &Fit, trial: &RawTrial) -> (Vec<f64>, Vec<f64>) {
    let profile = &model.profile;
    let g = profile.kinematic_geometry();
    let start = (fit.theta[0], fit.theta[1]);
    let mut xs = Vec::with_capacity(trial.len());
    let mut ys = Vec::with_capacity(trial.len());
    let q0 = profile.working_mode().ok().and_then(|m| {
        kinematics::inverse(&g, [start.0 * 1e-3, start.1 * 1e-3], m)
            .ok()
            .map(|j| j.actuated())
    });
    let assembly = profile.assembly_mode().ok();
    let mut last = start;
    for k in 0..trial.len() {
        if let (Some(q0), Some(a)) = (q0, assembly) {
            if let Ok((p, _)) =
                kinematics::forward(&g, q0[0] + trial.enc1[k], q0[1] + trial.enc2[k], a)
            {
                last = (p[0] * 1e3, p[1] * 1e3);
            }
        }
        xs.push(last.0);
        ys.push(last.1);
    }
    (xs, ys)
}
