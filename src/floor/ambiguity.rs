//! What the local bound does not say (**ours**): the ripple's aliases, the
//! bound beside them, and the chance of locking onto one.
//!
//! The Cramér-Rao bound is local: the curvature of the likelihood at the true
//! start. The torque ripple (a function of the absolute joint angles, 80
//! periods per link turn, about 14 mm apart at the end-effector) pins the
//! angles modulo one period, so the likelihood has a local peak near every
//! alias q0 + (i, k) P. Three numbers say what that means for one position:
//!
//! - **The gap at each alias**: the noise-free cost (chi-square units, the
//!   nuisances refitted by Gauss-Newton from the alias) of the best start near
//!   it. It is the squared Mahalanobis distance between the signals of the
//!   truth and of that start: noise makes the alias win with probability
//!   Q(sqrt(gap) / 2).
//! - **The Hammersley-Chapman-Robbins bound** at the alias offsets (with the
//!   CRB as the limit of small offsets): var >= max(CRB, h^2 / (exp(gap) - 1))
//!   over the test points h = refitted start - truth. It bounds every unbiased
//!   estimator with the aliases in view; HCR, not Ziv-Zakai, because it needs
//!   no prior over the start and uses the same test points as the gaps.
//! - **The capture radius**: Gauss-Newton on the noise-free trial from starts
//!   at distance r in 8 directions (nuisances at their prior means) returns
//!   to the truth for r up to this. A search from an estimate whose error is
//!   Gaussian with sigma0 per axis locks onto a wrong peak with probability
//!   about the Rayleigh weight of the radii where it did not return
//!   ([`PositionAmbiguity::p_lock`]).

use rayon::prelude::*;
use serde::Serialize;

use crate::floor::fit::{fit_local, FitOptions};
use crate::floor::model::TrialModel;
use crate::floor::{position_bound, FloorError};
use crate::robot::kinematics;

/// What to compute.
#[derive(Clone, Debug, PartialEq)]
pub struct AmbiguityOptions {
    /// Aliases (i, k) in ripple periods of theta1, theta4.
    pub aliases: Vec<[i32; 2]>,
    /// Start distances of the capture test, mm, ascending.
    pub radii_mm: Vec<f64>,
    /// Directions per distance.
    pub directions: usize,
    /// A fit within this of the truth has returned, mm.
    pub returned_mm: f64,
    /// Gauss-Newton iterations at most.
    pub max_iterations: usize,
    /// Start-estimate accuracies (sigma per axis, mm) to give the lock
    /// probability for.
    pub sigma0_mm: Vec<f64>,
}

impl Default for AmbiguityOptions {
    fn default() -> Self {
        let mut aliases = Vec::new();
        for i in -2..=2 {
            for k in -2..=2 {
                if (i, k) != (0, 0) && i32::abs(i) + i32::abs(k) <= 2 {
                    aliases.push([i, k]);
                }
            }
        }
        AmbiguityOptions {
            aliases,
            radii_mm: vec![0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0],
            directions: 8,
            returned_mm: 0.01,
            max_iterations: 40,
            sigma0_mm: vec![0.5, 1.0, 2.0, 3.0, 5.0],
        }
    }
}

/// One alias of the true start.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AliasGap {
    /// (i, k): theta1 + i P, theta4 + k P.
    pub periods: [i32; 2],
    /// The alias start (FK of the shifted angles), mm.
    pub alias_mm: [f64; 2],
    /// The best start near it (Gauss-Newton from the alias), mm.
    pub refit_mm: [f64; 2],
    /// Its distance from the truth, mm.
    pub offset_mm: f64,
    /// The noise-free cost there (chi-square units).
    pub gap: f64,
    /// Whether the fit met its tolerance.
    pub converged: bool,
}

/// The capture test at one distance.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CaptureRow {
    pub radius_mm: f64,
    pub starts: usize,
    /// Fits that came back to the truth.
    pub returned: usize,
}

/// The ambiguity at one position.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PositionAmbiguity {
    pub x_mm: f64,
    pub y_mm: f64,
    /// The local bound (sqrt of the CRB variance), mm.
    pub crb_mm: [f64; 2],
    pub aliases: Vec<AliasGap>,
    /// The smallest gap of any alias.
    pub smallest_gap: f64,
    /// Q(sqrt(smallest gap) / 2): the chance noise makes the best alias win.
    pub p_noise_flip: f64,
    /// HCR at the alias offsets with the CRB: sqrt of the bound variance, mm.
    pub hcr_mm: [f64; 2],
    pub capture: Vec<CaptureRow>,
    /// The largest tested distance up to which every start returned, mm (0
    /// if already the first did not).
    pub capture_radius_mm: f64,
    /// (sigma0 mm, probability of locking onto a wrong peak).
    pub p_lock: Vec<[f64; 2]>,
}

/// The upper tail of the standard normal, Q(z) (erfc through its continued
/// fraction for large z, series otherwise; 1e-7 relative).
pub fn q_function(z: f64) -> f64 {
    if z < 0.0 {
        return 1.0 - q_function(-z);
    }
    // Abramowitz-Stegun 7.1.26 is 1e-7 absolute: fine near 0, not in the
    // tail; the Laplace continued fraction is accurate for z > 3.
    if z > 3.0 {
        let mut f = 0.0;
        for k in (1..=40).rev() {
            f = k as f64 / (z + f);
        }
        return (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt() / (z + f);
    }
    let x = z / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    0.5 * poly * (-x * x).exp()
}

/// The lock probability for a start error N(0, sigma0^2) per axis, from the
/// capture test: the Rayleigh weight of each ring (R_{i-1}, R_i] times the
/// share of starts at R_i that did not return, and all of the weight beyond
/// the last tested radius.
pub fn lock_probability(capture: &[CaptureRow], sigma0_mm: f64) -> f64 {
    let tail = |r: f64| (-r * r / (2.0 * sigma0_mm * sigma0_mm)).exp();
    let mut p = 0.0;
    let mut inner = 0.0;
    for c in capture {
        let fail = 1.0 - c.returned as f64 / c.starts.max(1) as f64;
        p += fail * (tail(inner) - tail(c.radius_mm));
        inner = c.radius_mm;
    }
    p + tail(inner)
}

/// The ambiguity at `at_mm` (see the module docs).
pub fn position_ambiguity(
    model: &TrialModel,
    at_mm: (f64, f64),
    opts: &AmbiguityOptions,
    rel_step: f64,
) -> Result<PositionAmbiguity, FloorError> {
    let start_err = |source| FloorError::Start {
        x_mm: at_mm.0,
        y_mm: at_mm.1,
        source,
    };
    let (crb, _, _) = position_bound(model, at_mm, rel_step)?;
    let truth = model.nominal(at_mm);
    let trial = model.trial(&truth).map_err(start_err)?;
    let fit_opts = FitOptions {
        max_iterations: opts.max_iterations,
        ..FitOptions::default()
    };
    let p = &model.profile;
    let g = p.kinematic_geometry();
    let (wm, am) = (p.working_mode()?, p.assembly_mode()?);
    let wave = p.drive.ripple_periods_per_rev * p.drive.gear_ratio;
    let q0 = kinematics::inverse(&g, [at_mm.0 * 1e-3, at_mm.1 * 1e-3], wm)
        .map_err(|e| start_err(crate::robot::experiment::StartError::Kinematics(e)))?
        .actuated();
    let fit_from = |s: (f64, f64)| fit_local(model, &trial, s, &fit_opts).ok();
    // The aliases (none without a ripple).
    let aliases: Vec<AliasGap> = if wave > 0.0 && p.drive.ripple_fraction != 0.0 {
        let period = 2.0 * std::f64::consts::PI / wave;
        opts.aliases
            .par_iter()
            .filter_map(|&[i, k]| {
                let (a, _) = kinematics::forward(
                    &g,
                    q0[0] + f64::from(i) * period,
                    q0[1] + f64::from(k) * period,
                    am,
                )
                .ok()?;
                let a = [a[0] * 1e3, a[1] * 1e3];
                let f = fit_from((a[0], a[1]))?;
                Some(AliasGap {
                    periods: [i, k],
                    alias_mm: a,
                    refit_mm: [f.theta[0], f.theta[1]],
                    offset_mm: (f.theta[0] - at_mm.0).hypot(f.theta[1] - at_mm.1),
                    gap: f.cost,
                    converged: f.converged,
                })
            })
            .collect()
    } else {
        Vec::new()
    };
    // HCR over the refitted aliases (a refit that came back to the truth is
    // not a test point of its own).
    let mut hcr = crb;
    for a in aliases.iter().filter(|a| a.offset_mm > opts.returned_mm) {
        let chi2 = a.gap.exp_m1();
        for (c, h) in hcr.iter_mut().enumerate() {
            let d = a.refit_mm[c] - [at_mm.0, at_mm.1][c];
            if chi2.is_finite() && chi2 > 0.0 {
                *h = h.max(d * d / chi2);
            }
        }
    }
    let smallest_gap = aliases
        .iter()
        .filter(|a| a.offset_mm > opts.returned_mm)
        .map(|a| a.gap)
        .fold(f64::INFINITY, f64::min);
    // The capture test.
    let jobs: Vec<(usize, usize)> = (0..opts.radii_mm.len())
        .flat_map(|r| (0..opts.directions).map(move |d| (r, d)))
        .collect();
    let back: Vec<bool> = jobs
        .par_iter()
        .map(|&(r, d)| {
            let phi = 2.0 * std::f64::consts::PI * d as f64 / opts.directions as f64;
            let s = (
                at_mm.0 + opts.radii_mm[r] * phi.cos(),
                at_mm.1 + opts.radii_mm[r] * phi.sin(),
            );
            fit_from(s).is_some_and(|f| {
                (f.theta[0] - at_mm.0).hypot(f.theta[1] - at_mm.1) <= opts.returned_mm
            })
        })
        .collect();
    let capture: Vec<CaptureRow> = opts
        .radii_mm
        .iter()
        .enumerate()
        .map(|(r, &radius_mm)| CaptureRow {
            radius_mm,
            starts: opts.directions,
            returned: jobs
                .iter()
                .zip(&back)
                .filter(|((ri, _), b)| *ri == r && **b)
                .count(),
        })
        .collect();
    let capture_radius_mm = capture
        .iter()
        .take_while(|c| c.returned == c.starts)
        .last()
        .map_or(0.0, |c| c.radius_mm);
    Ok(PositionAmbiguity {
        x_mm: at_mm.0,
        y_mm: at_mm.1,
        crb_mm: [crb[0].sqrt(), crb[1].sqrt()],
        p_noise_flip: if smallest_gap.is_finite() {
            q_function(smallest_gap.sqrt() / 2.0)
        } else {
            0.0
        },
        smallest_gap,
        aliases,
        hcr_mm: [hcr[0].sqrt(), hcr[1].sqrt()],
        p_lock: opts
            .sigma0_mm
            .iter()
            .map(|&s| [s, lock_probability(&capture, s)])
            .collect(),
        capture,
        capture_radius_mm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn q_is_the_normal_tail() {
        assert!((q_function(0.0) - 0.5).abs() < 1e-7);
        assert!((q_function(1.0) - 0.158_655_253_9).abs() < 1e-7);
        assert!((q_function(-1.0) - 0.841_344_746_1).abs() < 1e-7);
        assert!((q_function(3.5) / 2.326_290_790e-4 - 1.0).abs() < 1e-6);
        assert!((q_function(10.0) / 7.619_853_024e-24 - 1.0).abs() < 1e-6);
    }

    #[test]
    fn the_lock_probability_is_the_rayleigh_weight_of_the_lost_starts() {
        let row = |r: f64, back: usize| CaptureRow {
            radius_mm: r,
            starts: 4,
            returned: back,
        };
        // Every start up to 3 mm returns, none beyond: P = exp(-9 / 2 s^2).
        let c = [row(1.0, 4), row(3.0, 4)];
        for s in [0.5, 1.0, 2.0] {
            let p = lock_probability(&c, s);
            assert!((p - (-4.5 / (s * s)).exp()).abs() < 1e-12, "{s}: {p}");
        }
        // Half lost in the ring (1, 3]: half its weight more.
        let c = [row(1.0, 4), row(3.0, 2)];
        let w = (-0.5f64).exp() - (-4.5f64).exp();
        assert!((lock_probability(&c, 1.0) - (0.5 * w + (-4.5f64).exp())).abs() < 1e-12);
        // None returns: certain.
        assert!((lock_probability(&[row(1.0, 0)], 1.0) - 1.0).abs() < 1e-12);
    }
}
