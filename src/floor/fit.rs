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
    /// Ripple aliases the full Gauss-Newton starts from (the best by cost).
    pub alias_starts: usize,
    /// Alias search half-width in quarter ripple periods per joint.
    pub alias_range: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            candidates: crate::robot::experiment::Grid::Train.positions_mm(),
            max_iterations: 15,
            rel_step: 1e-2,
            tolerance_mm: 1e-5,
            alias_starts: 2,
            alias_range: 4,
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
pub(crate) fn measured_vector(trial: &RawTrial) -> Vec<f64> {
    signal_vector(&trial.fx, &trial.fy, &trial.enc1, &trial.enc2, [0.0; 2])
}

/// Gauss-Newton with Levenberg damping from `theta`: (theta, cost, iterations,
/// converged).
fn gauss_newton(
    model: &TrialModel,
    y: &[f64],
    var: &[f64],
    mut theta: Vec<f64>,
    opts: &FitOptions,
    max_iterations: usize,
) -> (Vec<f64>, f64, usize, bool) {
    let eval = |theta: &[f64]| -> f64 {
        match model.mean(theta) {
            Ok(mu) => cost(model, y, var, theta, &mu),
            Err(_) => f64::INFINITY,
        }
    };
    let mut c_now = eval(&theta);
    let nominal = model.nominal((0.0, 0.0));
    let prior = model.prior_var();
    let steps = model.steps(opts.rel_step);
    let p = theta.len();
    let mut lambda = 1e-3;
    let mut converged = false;
    let mut iterations = 0;
    while iterations < max_iterations && c_now.is_finite() {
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
    (theta, c_now, iterations, converged)
}

/// The local fit: Gauss-Newton on the full model from `start_mm` with the
/// nuisances at their prior means (no search). Started at the grid point, it
/// knows the grid: it checks whether the bound is attainable near the truth,
/// it is not the baseline.
pub fn fit_local(
    model: &TrialModel,
    trial: &RawTrial,
    start_mm: (f64, f64),
    opts: &FitOptions,
) -> Result<Fit, FitError> {
    if trial.len() < 2 {
        return Err(FitError::TooShort);
    }
    let y = measured_vector(trial);
    let var = model.noise_var(y.len());
    let (theta, cost, iterations, converged) = gauss_newton(
        model,
        &y,
        &var,
        model.nominal(start_mm),
        opts,
        opts.max_iterations,
    );
    if !cost.is_finite() {
        return Err(FitError::NoStart);
    }
    Ok(Fit {
        theta,
        start_guess_mm: start_mm,
        iterations,
        converged,
        cost,
    })
}

/// Fits one trial, in three stages. The torque ripple (a function of the
/// absolute joint angles, 80 periods per link revolution, ~14 mm apart at the
/// end-effector) makes the likelihood periodic in the start: a start one ripple
/// period off in a joint fits almost as well, and Gauss-Newton from 10 mm away
/// lands in the wrong period. So: (1) coarse search and Gauss-Newton on the
/// profile without ripple (a smooth cost; its minimum is near the truth);
/// (2) from that start, the aliases q0 + (i, j) P/4, |i|, |j| <= `alias_range` (P the ripple
/// period in each joint angle) scored with the full model; (3) Gauss-Newton on
/// the full model from the best `alias_starts`, the lowest cost wins.
pub fn fit_trial(model: &TrialModel, trial: &RawTrial, opts: &FitOptions) -> Result<Fit, FitError> {
    if trial.len() < 2 {
        return Err(FitError::TooShort);
    }
    let y = measured_vector(trial);
    let var = model.noise_var(y.len());
    // The smooth model: no ripple, nuisances held at their prior means (free,
    // they would wander: the ripple's misfit swamps their priors).
    let mut smooth_profile = model.profile.clone();
    smooth_profile.drive.ripple_fraction = 0.0;
    smooth_profile.drive.torque_gain_sigma = 0.0;
    smooth_profile.friction.coulomb_sigma = 0.0;
    smooth_profile.force_sensor.bias_sigma_n = 0.0;
    let smooth = TrialModel::new(&smooth_profile);
    let eval = |m: &TrialModel, theta: &[f64]| -> f64 {
        match m.mean(theta) {
            Ok(mu) => cost(m, &y, &var, theta, &mu),
            Err(_) => f64::INFINITY,
        }
    };
    // (1) Coarse search and the smooth fit.
    let mut best: Option<(f64, (f64, f64))> = None;
    for &c in &opts.candidates {
        let v = eval(&smooth, &smooth.nominal(c));
        if v.is_finite() && best.is_none_or(|(b, _)| v < b) {
            best = Some((v, c));
        }
    }
    let (_, guess) = best.ok_or(FitError::NoStart)?;
    let (theta_smooth, _, it_s, _) = gauss_newton(
        &smooth,
        &y,
        &var,
        smooth.nominal(guess),
        opts,
        opts.max_iterations,
    );
    let theta_s = model.nominal((theta_smooth[0], theta_smooth[1]));
    let has_ripple = model.profile.drive.ripple_fraction != 0.0
        && model.profile.drive.rated_motor_torque_nm != 0.0;
    // (2) The ripple aliases around the smooth fit.
    let mut starts: Vec<(f64, Vec<f64>)> = vec![(eval(model, &theta_s), theta_s.clone())];
    let g = model.profile.kinematic_geometry();
    let wave = model.profile.drive.ripple_periods_per_rev * model.profile.drive.gear_ratio;
    if let (true, Ok(wm), Ok(am)) = (
        has_ripple && wave > 0.0,
        model.profile.working_mode(),
        model.profile.assembly_mode(),
    ) {
        if let Ok(j0) = kinematics::inverse(&g, [theta_s[0] * 1e-3, theta_s[1] * 1e-3], wm) {
            let q0 = j0.actuated();
            let period = 2.0 * std::f64::consts::PI / wave;
            let r = opts.alias_range as i32;
            for i in -r..=r {
                for k in -r..=r {
                    if i == 0 && k == 0 {
                        continue;
                    }
                    let q = [
                        q0[0] + i as f64 * period / 4.0,
                        q0[1] + k as f64 * period / 4.0,
                    ];
                    if let Ok((p, _)) = kinematics::forward(&g, q[0], q[1], am) {
                        let mut t = theta_s.clone();
                        t[0] = p[0] * 1e3;
                        t[1] = p[1] * 1e3;
                        starts.push((eval(model, &t), t));
                    }
                }
            }
        }
    }
    starts.retain(|s| s.0.is_finite());
    starts.sort_by(|a, b| a.0.total_cmp(&b.0));
    // (3) The full fit from the best three.
    let mut out: Option<Fit> = None;
    for (_, t) in starts.into_iter().take(opts.alias_starts) {
        let (theta, c, it, conv) = gauss_newton(model, &y, &var, t, opts, opts.max_iterations);
        if out.as_ref().is_none_or(|f| c < f.cost) {
            out = Some(Fit {
                theta,
                start_guess_mm: guess,
                iterations: it_s + it,
                converged: conv,
                cost: c,
            });
        }
    }
    out.ok_or(FitError::NoStart)
}

/// The baseline's trajectory estimate X(t), Y(t) in mm at the trial's samples:
/// FK(IK(x0_hat) + dq(t)) with dq(t) the trial's measured encoder angles. A
/// sample whose pose cannot be assembled repeats the previous estimate.
pub(crate) fn trajectory(model: &TrialModel, fit: &Fit, trial: &RawTrial) -> (Vec<f64>, Vec<f64>) {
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
