//! The information floor: the Cramér-Rao lower bound on
//! the start position (x0, y0) of one trial from its recorded signals, and the
//! physics baseline that should reach it.
//!
//! What is bounded: the error of any unbiased estimate of the start (x0, y0)
//! from one trial's Fx, Fy, enc1, enc2 (every sample), the nuisances (torque
//! gains, Coulomb scales, force biases, encoder zero offsets) unknown with their
//! profile priors, (x0, y0) with no prior (the network is not told the grid).
//! The networks estimate the whole path X(t), Y(t); with the encoders the path
//! is FK(IK(x0, y0) + dq(t)), so the path error is the start error mapped
//! through the kinematics (to first order the Jacobian product at each t), not
//! bounded per axis by this number, but close to it for the short paths of a
//! trial (30-45 mm). The floor reported is the start's.
//!
//! Method: [`crlb`] (generic), [`model`] (the trial), [`fit`] (Gauss-Newton).

pub mod ambiguity;
pub mod baseline;
pub mod crlb;
pub mod fit;
pub mod identify;
pub mod model;

use rayon::prelude::*;
use serde::Serialize;

use crate::floor::crlb::{bound_variances, information, MeanModel};
use crate::floor::fit::{fit_local, fit_trial, FitOptions};
use crate::floor::model::TrialModel;
use crate::robot::experiment::{simulate_trial, Grid, StartError};
use crate::robot::profile::{Profile, ProfileError};

/// Why the floor could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum FloorError {
    #[error(transparent)]
    Profile(#[from] ProfileError),
    #[error("position ({x_mm} mm, {y_mm} mm): {source}")]
    Start {
        x_mm: f64,
        y_mm: f64,
        source: StartError,
    },
    #[error("position ({x_mm} mm, {y_mm} mm): the information matrix is not positive definite (some parameter cannot be identified from one trial)")]
    Singular { x_mm: f64, y_mm: f64 },
    #[error("no positions to bound")]
    NoPositions,
    #[error(transparent)]
    Sim(#[from] crate::robot::experiment::SimError),
}

/// What to compute.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorOptions {
    /// Positions, mm (default: the paper's test grid).
    pub positions_mm: Vec<(f64, f64)>,
    /// The two relative difference steps (x0, y0 step in mm; nuisances in
    /// prior sigmas). The bound is reported at the first.
    pub rel_steps: [f64; 2],
}

impl Default for FloorOptions {
    fn default() -> Self {
        FloorOptions {
            positions_mm: Grid::Test.positions_mm(),
            rel_steps: [1e-2, 1e-3],
        }
    }
}

/// The bound at one position.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PositionFloor {
    pub x_mm: f64,
    pub y_mm: f64,
    /// sqrt of the bound variance of x0, y0 at the first step, mm.
    pub sigma_mm: [f64; 2],
    /// The same at the second step, mm.
    pub sigma_alt_mm: [f64; 2],
    /// Largest relative difference of the two steps' variances.
    pub step_disagreement: f64,
    /// Readings the bound used (fewer if the watchdog stops the trial).
    pub readings: usize,
    pub stopped: bool,
}

/// The floor over a set of positions.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FloorReport {
    pub profile: String,
    pub profile_revision: u32,
    /// The parameters, in order (x0, y0 without prior, then the nuisances).
    pub parameters: Vec<String>,
    /// Prior sigma per parameter (null: no prior).
    pub prior_sigma: Vec<Option<f64>>,
    /// Reading variances: force N^2 (noise + quantisation), encoder rad^2.
    pub force_var: f64,
    pub encoder_var: f64,
    pub rel_steps: [f64; 2],
    pub positions: Vec<PositionFloor>,
    /// sqrt(mean over positions of the bound variance), per axis, mm, at each step.
    pub pooled_mm: [f64; 2],
    pub pooled_alt_mm: [f64; 2],
    /// Largest relative disagreement of the bound variances between the steps.
    pub max_step_disagreement: f64,
    pub stopped_positions: usize,
}

impl FloorReport {
    /// The per-position bounds as map cells (sigma per axis, mm), for the
    /// floor map and the report's reference row.
    pub(crate) fn map_cells(&self) -> Vec<crate::stats::MapCell> {
        self.positions
            .iter()
            .map(|p| crate::stats::MapCell {
                grid_x_mm: p.x_mm,
                grid_y_mm: p.y_mm,
                rmse_x_mm: p.sigma_mm[0],
                rmse_y_mm: p.sigma_mm[1],
                sequences: 1,
            })
            .collect()
    }
}

/// The bound at one position: variances of (x0, y0) at relative step `rel`
/// and the readings used.
pub fn position_bound(
    model: &TrialModel,
    at_mm: (f64, f64),
    rel: f64,
) -> Result<([f64; 2], usize, bool), FloorError> {
    let theta = model.nominal(at_mm);
    let start = |source| FloorError::Start {
        x_mm: at_mm.0,
        y_mm: at_mm.1,
        source,
    };
    let sens = model
        .sensitivities(&theta, &model.steps(rel))
        .map_err(start)?;
    let nominal_len = model.mean(&theta).map_err(start)?.len();
    let var = model.noise_var(sens.s.nrows());
    let j = information(&sens.s, &var, &model.prior_var());
    let v = bound_variances(&j, 2).ok_or(FloorError::Singular {
        x_mm: at_mm.0,
        y_mm: at_mm.1,
    })?;
    let full = 2 + 4 * (model.profile.samples_per_trial().max(1) - 1);
    Ok(([v[0], v[1]], sens.s.nrows(), nominal_len < full))
}

/// The pooled floor of a profile over `opts.positions_mm` (parallel over
/// positions; the result does not depend on the thread count).
pub fn pooled_floor(profile: &Profile, opts: &FloorOptions) -> Result<FloorReport, FloorError> {
    profile.validate()?;
    if opts.positions_mm.is_empty() {
        return Err(FloorError::NoPositions);
    }
    let model = TrialModel::new(profile);
    let positions: Vec<PositionFloor> = opts
        .positions_mm
        .par_iter()
        .map(|&p| {
            let (a, readings, stopped) = position_bound(&model, p, opts.rel_steps[0])?;
            let (b, _, _) = position_bound(&model, p, opts.rel_steps[1])?;
            let dis = (0..2)
                .map(|i| (a[i] - b[i]).abs() / a[i].max(b[i]))
                .fold(0.0, f64::max);
            Ok(PositionFloor {
                x_mm: p.0,
                y_mm: p.1,
                sigma_mm: [a[0].sqrt(), a[1].sqrt()],
                sigma_alt_mm: [b[0].sqrt(), b[1].sqrt()],
                step_disagreement: dis,
                readings,
                stopped,
            })
        })
        .collect::<Result<_, FloorError>>()?;
    let n = positions.len() as f64;
    let pool = |f: &dyn Fn(&PositionFloor) -> [f64; 2]| {
        let mut s = [0.0; 2];
        for p in &positions {
            let v = f(p);
            s[0] += v[0] * v[0];
            s[1] += v[1] * v[1];
        }
        [(s[0] / n).sqrt(), (s[1] / n).sqrt()]
    };
    let pooled_mm = pool(&|p| p.sigma_mm);
    let pooled_alt_mm = pool(&|p| p.sigma_alt_mm);
    let stamp = profile.stamp();
    Ok(FloorReport {
        profile: stamp.name,
        profile_revision: stamp.revision,
        parameters: model.params.iter().map(|p| p.name().to_string()).collect(),
        prior_sigma: model.prior_sigma.clone(),
        force_var: model.force_var,
        encoder_var: model.encoder_var,
        rel_steps: opts.rel_steps,
        max_step_disagreement: positions
            .iter()
            .map(|p| p.step_disagreement)
            .fold(0.0, f64::max),
        stopped_positions: positions.iter().filter(|p| p.stopped).count(),
        positions,
        pooled_mm,
        pooled_alt_mm,
    })
}

/// The cross-check: the Gauss-Newton estimator's RMSE on the start over noise
/// draws at a few positions, against the bound there.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct CrossCheckRow {
    pub x_mm: f64,
    pub y_mm: f64,
    /// Noise draws fitted (and those whose fit failed, left out).
    pub draws: usize,
    pub failed: usize,
    /// RMSE of x0_hat - x0 (true start), mm, and the mean error (bias).
    pub rmse_mm: [f64; 2],
    pub mean_error_mm: [f64; 2],
    /// The bound (sqrt variance), mm, and RMSE / bound.
    pub bound_mm: [f64; 2],
    pub ratio: [f64; 2],
    /// Fits that met the step tolerance.
    pub converged: usize,
}

/// The five cross-check positions: the test grid's corners and a centre point.
pub(crate) const CROSS_CHECK_POSITIONS_MM: [(f64, f64); 5] = [
    (170.0, -370.0),
    (-170.0, -370.0),
    (170.0, -250.0),
    (-170.0, -250.0),
    (10.0, -310.0),
];

/// Seed of the cross-check's noise draws (trial t at cross-check position i
/// is `simulate_trial(profile, i, t, position, CROSS_CHECK_SEED)`).
pub(crate) const CROSS_CHECK_SEED: u64 = 0x0066_6c6f_6f72;

/// Which estimator a cross-check runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// The physics baseline, [`fit_trial`] (search, no grid knowledge).
    Baseline,
    /// [`fit_local`] from the grid point (knows the grid: checks attainability).
    Local,
}

/// Runs the cross-check: `draws` simulated trials at each of `positions`,
/// each fitted by `estimator` (parallel over trials).
pub(crate) fn cross_check(
    profile: &Profile,
    positions: &[(f64, f64)],
    draws: usize,
    fit: &FitOptions,
    rel_step: f64,
    estimator: Estimator,
) -> Result<Vec<CrossCheckRow>, FloorError> {
    profile.validate()?;
    let model = TrialModel::new(profile);
    let jobs: Vec<(usize, usize)> = (0..positions.len())
        .flat_map(|i| (0..draws).map(move |t| (i, t)))
        .collect();
    let errs: Vec<Option<([f64; 2], bool)>> = jobs
        .par_iter()
        .map(|&(i, t)| {
            let tr = simulate_trial(profile, i, t, positions[i], CROSS_CHECK_SEED)?;
            let f = match estimator {
                Estimator::Baseline => fit_trial(&model, &tr, fit),
                Estimator::Local => fit_local(&model, &tr, positions[i], fit),
            };
            Ok(f.ok().map(|f| {
                (
                    [
                        f.theta[0] - tr.meta.start_x_mm,
                        f.theta[1] - tr.meta.start_y_mm,
                    ],
                    f.converged,
                )
            }))
        })
        .collect::<Result<_, FloorError>>()?;
    let mut rows = Vec::new();
    for (i, &p) in positions.iter().enumerate() {
        let (v, _, _) = position_bound(&model, p, rel_step)?;
        let mine: Vec<&Option<([f64; 2], bool)>> = jobs
            .iter()
            .zip(&errs)
            .filter(|((pi, _), _)| *pi == i)
            .map(|(_, e)| e)
            .collect();
        let ok: Vec<([f64; 2], bool)> = mine.iter().filter_map(|e| **e).collect();
        let k = ok.len().max(1) as f64;
        let mut ss = [0.0; 2];
        let mut m = [0.0; 2];
        for (e, _) in &ok {
            for a in 0..2 {
                ss[a] += e[a] * e[a];
                m[a] += e[a];
            }
        }
        let rmse = [(ss[0] / k).sqrt(), (ss[1] / k).sqrt()];
        let bound = [v[0].sqrt(), v[1].sqrt()];
        rows.push(CrossCheckRow {
            x_mm: p.0,
            y_mm: p.1,
            draws: ok.len(),
            failed: mine.len() - ok.len(),
            rmse_mm: rmse,
            mean_error_mm: [m[0] / k, m[1] / k],
            bound_mm: bound,
            ratio: [rmse[0] / bound[0], rmse[1] / bound[1]],
            converged: ok.iter().filter(|e| e.1).count(),
        });
    }
    Ok(rows)
}
