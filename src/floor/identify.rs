//! Identifying a robot's physical parameters from labelled trials (**ours**).
//!
//! A physics estimator needs the robot's model, and a real robot's masses,
//! inertias, link lengths and torque ripple are known only to tolerances.
//! With labelled trials (the start known) they can be fitted: every trial's
//! signals depend on the global parameters g and on its own nuisances n_i
//! (torque gains, Coulomb scales, force biases, encoder offsets: the trial
//! model's, [`TrialModel`]); the cost is the sum over trials of the
//! chi-square misfit plus the nuisances' priors plus a prior on g at the
//! nominal value with the tolerance as its standard deviation. Gauss-Newton
//! (Levenberg-Marquardt) on (g, n_1..n_N) jointly, the normal equations
//! reduced to g by the Schur complement of the per-trial blocks. Sensitivities
//! by central differences of the simulator (the trial model's for n_i).

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::Serialize;

use crate::data::trial::RawTrial;
use crate::floor::crlb::MeanModel;
use crate::floor::fit::measured_vector;
use crate::floor::model::TrialModel;
use crate::robot::profile::Profile;

/// A physical parameter of the profile that identification fits.
#[derive(Clone, Copy)]
pub struct PhysParam {
    pub name: &'static str,
    /// Prior standard deviation (the tolerance), in the parameter's unit.
    pub sigma: fn(&Profile) -> f64,
    pub get: fn(&Profile) -> f64,
    pub set: fn(&mut Profile, f64),
}

macro_rules! param {
    ($name:literal, $($field:ident).+, $sigma:expr) => {
        PhysParam {
            name: $name,
            sigma: $sigma,
            get: |p| p.$($field).+,
            set: |p, v| p.$($field).+ = v,
        }
    };
}

/// The parameters fitted: masses and inertias (tolerance 5 %), link lengths
/// (0.2 mm), the torque ripple's amplitude (30 %). Friction is not among
/// them: the trial model fits each trial's Coulomb scales.
pub fn physical_params() -> Vec<PhysParam> {
    vec![
        param!("proximal_mass_kg", bodies.proximal_mass_kg, |p| 0.05
            * p.bodies.proximal_mass_kg),
        param!(
            "proximal_inertia_kg_m2",
            bodies.proximal_inertia_kg_m2,
            |p| 0.05 * p.bodies.proximal_inertia_kg_m2
        ),
        param!("distal_mass_kg", bodies.distal_mass_kg, |p| 0.05
            * p.bodies.distal_mass_kg),
        param!(
            "distal_inertia_kg_m2",
            bodies.distal_inertia_kg_m2,
            |p| 0.05 * p.bodies.distal_inertia_kg_m2
        ),
        param!("platform_mass_kg", bodies.platform_mass_kg, |p| 0.05
            * p.bodies.platform_mass_kg),
        param!("l1_m", geometry.l1_m, |_| 2e-4),
        param!("l2_m", geometry.l2_m, |_| 2e-4),
        param!("l3_m", geometry.l3_m, |_| 2e-4),
        param!("l4_m", geometry.l4_m, |_| 2e-4),
        param!("l5_m", geometry.l5_m, |_| 2e-4),
        param!("l6_m", geometry.l6_m, |_| 2e-4),
        param!("ripple_fraction", drive.ripple_fraction, |p| 0.3
            * p.drive.ripple_fraction),
    ]
}

/// One identified parameter.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Identified {
    pub name: String,
    pub nominal: f64,
    pub identified: f64,
    /// Its standard deviation from the inverse of the reduced (damped) normal
    /// matrix of the last accepted step.
    pub sigma: f64,
    /// The true value, when known (a simulated robot).
    pub truth: Option<f64>,
}

/// The result of an identification.
#[derive(Clone, Debug, Serialize)]
pub struct Identification {
    pub trials: usize,
    pub iterations: usize,
    pub cost_start: f64,
    pub cost: f64,
    pub params: Vec<Identified>,
    #[serde(skip)]
    pub profile: Profile,
}

fn with(base: &Profile, params: &[PhysParam], g: &[f64]) -> Profile {
    let mut p = base.clone();
    for (k, v) in params.iter().zip(g) {
        (k.set)(&mut p, *v);
    }
    p
}

/// Per trial: its misfit and the blocks of the normal equations.
struct Block {
    /// Over n (the nuisances, x0 and y0 excluded) and g.
    hnn: DMatrix<f64>,
    hng: DMatrix<f64>,
    hgg: DMatrix<f64>,
    bn: DVector<f64>,
    bg: DVector<f64>,
}

/// The nuisances of a trial's theta (everything after x0, y0).
const FIXED: usize = 2;

fn trial_cost(model: &TrialModel, y: &[f64], var: &[f64], theta: &[f64]) -> f64 {
    let Ok(mu) = model.mean(theta) else {
        return f64::INFINITY;
    };
    if mu.len() < y.len() {
        return f64::INFINITY;
    }
    let mut c: f64 = y
        .iter()
        .zip(&mu)
        .zip(var)
        .map(|((a, b), v)| (a - b) * (a - b) / v)
        .sum();
    let nominal = model.nominal((0.0, 0.0));
    for (i, pv) in model.prior_sigma.iter().enumerate() {
        if let Some(s) = pv {
            c += ((theta[i] - nominal[i]) / s).powi(2);
        }
    }
    c
}

/// The global parameters' difference steps at one iteration and the trial
/// models at g +- each step (built once per iteration, shared by the trials).
struct Globals<'a> {
    steps: &'a [f64],
    plus_minus: &'a [(TrialModel, TrialModel)],
}

impl<'a> Globals<'a> {
    /// The models at g +- steps of `params` over `base`.
    fn models(
        base: &Profile,
        params: &[PhysParam],
        g: &[f64],
        steps: &[f64],
    ) -> Vec<(TrialModel, TrialModel)> {
        (0..g.len())
            .map(|k| {
                let mut gp = g.to_vec();
                let mut gm = g.to_vec();
                gp[k] += steps[k];
                gm[k] -= steps[k];
                (
                    TrialModel::new(&with(base, params, &gp)),
                    TrialModel::new(&with(base, params, &gm)),
                )
            })
            .collect()
    }
}

/// The blocks of one trial at (g, theta).
fn block(
    gl: &Globals<'_>,
    model: &TrialModel,
    y: &[f64],
    var: &[f64],
    theta: &[f64],
) -> Option<Block> {
    let Globals {
        steps: steps_g,
        plus_minus,
    } = *gl;
    let sens = model.sensitivities(theta, &model.steps(1e-2)).ok()?;
    let rows = y.len().min(sens.s.nrows());
    let nn = theta.len() - FIXED;
    let ng = plus_minus.len();
    // d mu / d g by central differences.
    let mut sg = DMatrix::<f64>::zeros(rows, ng);
    for (k, (plus, minus)) in plus_minus.iter().enumerate() {
        let mp = plus.mean(theta).ok()?;
        let mm = minus.mean(theta).ok()?;
        if mp.len() < rows || mm.len() < rows {
            return None;
        }
        for r in 0..rows {
            sg[(r, k)] = (mp[r] - mm[r]) / (2.0 * steps_g[k]);
        }
    }
    let mut b = Block {
        hnn: DMatrix::zeros(nn, nn),
        hng: DMatrix::zeros(nn, ng),
        hgg: DMatrix::zeros(ng, ng),
        bn: DVector::zeros(nn),
        bg: DVector::zeros(ng),
    };
    for r in 0..rows {
        let w = 1.0 / var[r];
        let res = y[r] - sens.mean[r];
        for a in 0..nn {
            let sa = sens.s[(r, FIXED + a)] * w;
            if sa == 0.0 {
                continue;
            }
            b.bn[a] += sa * res;
            for c in 0..nn {
                b.hnn[(a, c)] += sa * sens.s[(r, FIXED + c)];
            }
            for k in 0..ng {
                b.hng[(a, k)] += sa * sg[(r, k)];
            }
        }
        for k in 0..ng {
            let sk = sg[(r, k)] * w;
            b.bg[k] += sk * res;
            for l in 0..ng {
                b.hgg[(k, l)] += sk * sg[(r, l)];
            }
        }
    }
    let nominal = model.nominal((0.0, 0.0));
    for a in 0..nn {
        if let Some(s) = model.prior_sigma[FIXED + a] {
            b.hnn[(a, a)] += 1.0 / (s * s);
            b.bn[a] -= (theta[FIXED + a] - nominal[FIXED + a]) / (s * s);
        }
    }
    Some(b)
}

/// Identifies the physical parameters of `base` from labelled `trials` (their
/// start: `x[0]`, `y[0]`); `truth`: the true profile, for the table, if known.
pub fn identify(
    base: &Profile,
    trials: &[RawTrial],
    truth: Option<&Profile>,
    max_iterations: usize,
) -> Result<Identification, String> {
    let params = physical_params();
    let nominal: Vec<f64> = params.iter().map(|p| (p.get)(base)).collect();
    let sigma: Vec<f64> = params.iter().map(|p| (p.sigma)(base)).collect();
    let steps_g: Vec<f64> = sigma.iter().map(|s| 0.01 * s).collect();
    let data: Vec<(Vec<f64>, (f64, f64))> = trials
        .iter()
        .filter(|t| t.is_labelled() && t.len() >= 2)
        .map(|t| (measured_vector(t), (t.x[0], t.y[0])))
        .collect();
    if data.is_empty() {
        return Err("no labelled trials to identify from".into());
    }
    let model0 = TrialModel::new(base);
    let var = |len: usize| model0.noise_var(len);
    let mut g = nominal.clone();
    let mut thetas: Vec<Vec<f64>> = data.iter().map(|(_, s)| model0.nominal(*s)).collect();
    let prior_g = |g: &[f64]| -> f64 {
        g.iter()
            .zip(&nominal)
            .zip(&sigma)
            .map(|((v, n), s)| ((v - n) / s).powi(2))
            .sum()
    };
    let total = |g: &[f64], thetas: &[Vec<f64>]| -> f64 {
        let m = TrialModel::new(&with(base, &params, g));
        data.par_iter()
            .zip(thetas)
            .map(|((y, _), th)| trial_cost(&m, y, &var(y.len()), th))
            .sum::<f64>()
            + prior_g(g)
    };
    let cost_start = total(&g, &thetas);
    let mut cost = cost_start;
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let ng = g.len();
    let mut reduced_inv = DMatrix::<f64>::identity(ng, ng);
    while iterations < max_iterations {
        iterations += 1;
        let model = TrialModel::new(&with(base, &params, &g));
        let plus_minus = Globals::models(base, &params, &g, &steps_g);
        let gl = Globals {
            steps: &steps_g,
            plus_minus: &plus_minus,
        };
        let blocks: Vec<Option<Block>> = data
            .par_iter()
            .zip(&thetas)
            .map(|((y, _), th)| block(&gl, &model, y, &var(y.len()), th))
            .collect();
        if blocks.iter().any(Option::is_none) {
            return Err("a trial could not be simulated at the current parameters".into());
        }
        let blocks: Vec<Block> = blocks.into_iter().flatten().collect();
        let mut accepted = false;
        for _ in 0..10 {
            // Reduced system: (Hgg - sum Hgn Hnn^-1 Hng + P) dg = bg - sum Hgn Hnn^-1 bn - P (g - g0).
            let mut a = DMatrix::<f64>::zeros(ng, ng);
            let mut r = DVector::<f64>::zeros(ng);
            let mut solves = Vec::with_capacity(blocks.len());
            for b in &blocks {
                let mut hnn = b.hnn.clone();
                for i in 0..hnn.nrows() {
                    hnn[(i, i)] *= 1.0 + lambda;
                }
                let Some(ch) = hnn.cholesky() else {
                    return Err("a trial's nuisances are not identifiable".into());
                };
                let x_ng = ch.solve(&b.hng);
                let x_bn = ch.solve(&b.bn);
                a += &b.hgg - b.hng.transpose() * &x_ng;
                r += &b.bg - b.hng.transpose() * &x_bn;
                solves.push((x_ng, x_bn));
            }
            for k in 0..ng {
                a[(k, k)] += 1.0 / (sigma[k] * sigma[k]);
                r[k] -= (g[k] - nominal[k]) / (sigma[k] * sigma[k]);
                a[(k, k)] *= 1.0 + lambda;
            }
            let Some(ch) = a.clone().cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let dg = ch.solve(&r);
            let g_new: Vec<f64> = (0..ng).map(|k| g[k] + dg[k]).collect();
            let thetas_new: Vec<Vec<f64>> = thetas
                .iter()
                .zip(&solves)
                .map(|(th, (x_ng, x_bn))| {
                    let dn = x_bn - x_ng * &dg;
                    let mut t = th.clone();
                    for (i, d) in dn.iter().enumerate() {
                        t[FIXED + i] += d;
                    }
                    t
                })
                .collect();
            let c_new = total(&g_new, &thetas_new);
            if c_new < cost {
                let gain = (cost - c_new) / cost.max(1e-300);
                g = g_new;
                thetas = thetas_new;
                cost = c_new;
                lambda = (lambda / 10.0).max(1e-9);
                accepted = true;
                reduced_inv = ch.inverse();
                if gain < 1e-9 {
                    iterations = max_iterations;
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    let profile = with(base, &params, &g);
    Ok(Identification {
        trials: data.len(),
        iterations,
        cost_start,
        cost,
        params: params
            .iter()
            .enumerate()
            .map(|(k, p)| Identified {
                name: p.name.into(),
                nominal: nominal[k],
                identified: g[k],
                sigma: reduced_inv[(k, k)].max(0.0).sqrt(),
                truth: truth.map(|t| (p.get)(t)),
            })
            .collect(),
        profile,
    })
}
