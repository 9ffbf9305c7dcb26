//! The physics baseline: per trial, the maximum-likelihood start (x0, y0) with
//! the per-trial nuisances (MAP, profile priors) by Gauss-Newton / Levenberg on
//! the noise-free simulator ([`crate::floor::fit`]), and the path it implies,
//! X(t), Y(t) = FK(IK(x0, y0) + measured encoder angles). Its scoring as a
//! report row is `eval::estimators`.

use crate::data::trial::RawTrial;
use crate::floor::fit::{fit_trial, trajectory, FitError, FitOptions};
use crate::floor::model::TrialModel;

/// `trial` with its x, y replaced by the baseline's estimate of the path.
pub(crate) fn baseline_path(
    model: &TrialModel,
    trial: &RawTrial,
    fit: &FitOptions,
) -> Result<RawTrial, FitError> {
    let f = fit_trial(model, trial, fit)?;
    let (xs, ys) = trajectory(model, &f, trial);
    let mut pred = trial.clone();
    pred.x = xs;
    pred.y = ys;
    Ok(pred)
}
