//! The physics baseline and the floor as reference rows of a report
//! ([`crate::eval::references::ReferenceHook`]): the baseline (the estimator is
//! [`crate::floor::baseline`]) scored on the test sequences exactly like a
//! model (its X(t), Y(t) resampled to the models' sequence length,
//! per-sequence RMSE against the same labels), the floor as a bound with its
//! per-position map.

use rayon::prelude::*;

use crate::data::resample::resample_trial;
use crate::data::trial::RawTrial;
use crate::eval::references::{ReferenceHook, ReferenceInput};
use crate::eval::report::{ReferenceRow, ReferenceValues};
use crate::floor::baseline::baseline_path;
use crate::floor::fit::FitOptions;
use crate::floor::model::TrialModel;
use crate::floor::{pooled_floor, FloorOptions};
use crate::stats::SequenceError;

type HookResult = Result<Vec<ReferenceRow>, Box<dyn std::error::Error + Send + Sync>>;

/// The reference rows every protocol runs: the physics baseline (per-trial
/// Gauss-Newton estimates on every test draw, scored as
/// `ReferenceValues::Sequences`) and the Cramér-Rao floor
/// (`ReferenceValues::Bound` with its per-position map); see `crate::floor`.
pub fn default_references() -> Vec<ReferenceHook> {
    vec![
        ReferenceHook {
            name: "physics baseline",
            run: physics_baseline,
        },
        ReferenceHook {
            name: "floor",
            run: floor,
        },
    ]
}

/// The quick protocol's reference rows: the physics baseline on every 6th
/// sequence of test draw 0 only (its label says so), the floor as in
/// [`default_references`].
pub fn quick_references() -> Vec<ReferenceHook> {
    vec![
        ReferenceHook {
            // Not the full protocol's name: the rows are cached by name.
            name: "physics baseline, draw 0 subset",
            run: physics_baseline_draw0,
        },
        ReferenceHook {
            name: "floor",
            run: floor,
        },
    ]
}

/// Why the baseline could not score a sequence.
#[derive(Debug, thiserror::Error)]
#[error("test draw {draw}, position {position}, trial {trial}: {reason}")]
pub struct BaselineError {
    pub draw: usize,
    pub position: usize,
    pub trial: usize,
    pub reason: String,
}

/// The baseline's error on one trial of test draw `draw`, on `seq_len` samples.
pub(crate) fn score_trial(
    model: &TrialModel,
    trial: &RawTrial,
    draw: usize,
    seq_len: usize,
    fit: &FitOptions,
) -> Result<SequenceError, BaselineError> {
    let err = |reason: String| BaselineError {
        draw,
        position: trial.meta.position_index,
        trial: trial.meta.trial_index,
        reason,
    };
    let pred = baseline_path(model, trial, fit).map_err(|e| err(e.to_string()))?;
    let rp = resample_trial(&pred, seq_len).map_err(|e| err(e.to_string()))?;
    let rt = resample_trial(trial, seq_len).map_err(|e| err(e.to_string()))?;
    let inter = |x: &[f64], y: &[f64]| -> Vec<f64> {
        x.iter().zip(y).flat_map(|(&a, &b)| [a, b]).collect()
    };
    Ok(SequenceError::new(
        draw,
        &trial.meta,
        &inter(&rp.x, &rp.y),
        &inter(&rt.x, &rt.y),
    ))
}

/// The baseline row over the first `draws` test draws (all if None), every
/// `stride`-th sequence of each (1: all).
pub(crate) fn baseline_rows(
    input: &ReferenceInput<'_>,
    draws: Option<usize>,
    stride: usize,
) -> HookResult {
    let stride = stride.max(1);
    let model = TrialModel::new(input.profile);
    let fit = FitOptions::default();
    let k = draws
        .unwrap_or(input.test_draws.len())
        .min(input.test_draws.len());
    let jobs: Vec<(usize, &RawTrial)> = input.test_draws[..k]
        .iter()
        .enumerate()
        .flat_map(|(d, ds)| ds.trials.iter().step_by(stride).map(move |t| (d, t)))
        .collect();
    let total: usize = input.test_draws.iter().map(|d| d.trials.len()).sum();
    let errors: Vec<SequenceError> = jobs
        .par_iter()
        .map(|&(d, t)| score_trial(&model, t, d, input.seq_len, &fit))
        .collect::<Result<_, BaselineError>>()?;
    let label = if jobs.len() < total {
        format!(
            "physics baseline (Gauss-Newton fit on the simulator), quick: {} of the {} test sequences (draw 0, every {}th)",
            jobs.len(),
            total,
            stride
        )
    } else {
        "physics baseline (Gauss-Newton fit on the simulator)".to_string()
    };
    Ok(vec![ReferenceRow {
        key: "physics-baseline".into(),
        label,
        values: ReferenceValues::Sequences(errors),
        notes: vec![
            "maximum-likelihood fit of the start (x0, y0) with the per-trial nuisances (MAP, profile priors) \
             by Gauss-Newton / Levenberg on the noise-free simulator, started from the best point of the \
             training grid (no test-grid or label information); X(t), Y(t) = FK(IK(x0, y0) + measured encoder angles)"
                .into(),
        ],
    }])
}

/// Reference hook: the baseline on every test draw.
pub(crate) fn physics_baseline(input: &ReferenceInput<'_>) -> HookResult {
    baseline_rows(input, None, 1)
}

/// Sequences of test draw 0 the quick protocol's baseline skips between fits.
pub(crate) const QUICK_STRIDE: usize = 6;

/// Reference hook: the baseline on every [`QUICK_STRIDE`]-th sequence of test
/// draw 0 only (the quick protocol's time budget; its label says so).
pub(crate) fn physics_baseline_draw0(input: &ReferenceInput<'_>) -> HookResult {
    baseline_rows(input, Some(1), QUICK_STRIDE)
}

/// Reference hook: the Cramér-Rao floor on the start over the test positions.
pub fn floor(input: &ReferenceInput<'_>) -> HookResult {
    let positions: Vec<(f64, f64)> = match input.test_draws.first() {
        Some(d) if !d.trials.is_empty() => d
            .trials
            .iter()
            .map(|t| (t.meta.grid_x_mm, t.meta.grid_y_mm))
            .collect(),
        _ => crate::robot::experiment::Grid::Test.positions_mm(),
    };
    let opts = FloorOptions {
        positions_mm: positions,
        ..FloorOptions::default()
    };
    let mut rows = vec![floor_row(
        &pooled_floor(input.profile, &opts)?,
        "floor",
        "Cramér-Rao floor on the start (x0, y0)",
        "",
    )];
    if input.profile.drive.ripple_fraction != 0.0 {
        let mut smooth = input.profile.clone();
        smooth.drive.ripple_fraction = 0.0;
        rows.push(floor_row(
            &pooled_floor(&smooth, &opts)?,
            "floor-ripple-free",
            "Cramér-Rao floor without the torque ripple",
            "; the profile with drive.ripple_fraction = 0: the configuration-dependent dynamics alone, \
             the floor of a reader that does not use the ripple's phase (the networks do not); the floor \
             above is the ripple's, a local bound that pins the start modulo one ripple period \
             (`fivebar floor --ambiguity`)",
        ));
    }
    Ok(rows)
}

/// The reference row of a floor report.
fn floor_row(r: &crate::floor::FloorReport, key: &str, label: &str, note: &str) -> ReferenceRow {
    let lo = [
        r.pooled_mm[0].min(r.pooled_alt_mm[0]),
        r.pooled_mm[1].min(r.pooled_alt_mm[1]),
    ];
    let hi = [
        r.pooled_mm[0].max(r.pooled_alt_mm[0]),
        r.pooled_mm[1].max(r.pooled_alt_mm[1]),
    ];
    let map = r.map_cells();
    ReferenceRow {
        key: key.into(),
        label: label.into(),
        values: ReferenceValues::Bound {
            rmse_mm: r.pooled_mm,
            ci95_mm: [[lo[0], hi[0]], [lo[1], hi[1]]],
            map: Some(map),
        },
        notes: vec![format!(
            "sqrt(mean over the {} test positions of the bound variance) from one trial's Fx, Fy, enc1, enc2, \
             nuisances with their profile priors, no prior on the start; interval = the two difference steps \
             ({:e}, {:e}), largest disagreement of a position's variance {:.2e}; bounds the start, the path \
             error is the start error through the kinematics{note}",
            r.positions.len(),
            r.rel_steps[0],
            r.rel_steps[1],
            r.max_step_disagreement
        )],
    }
}
