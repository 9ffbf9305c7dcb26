//! A model's predictions scored: per test draw, over every test draw with
//! intervals, and for an ensemble (the mean of several models' predictions).

use std::path::Path;

use crate::data::dataset::{Preprocess, Sequences};
use crate::data::trial::RawTrial;
use crate::eval::error::PipelineError;
use crate::stats::{self as metrics, Bootstrap, Evaluation};
use crate::train::checkpoint::TrainedModel;

/// Batch size used for inference (any size gives the same predictions).
pub(crate) const EVAL_BATCH: usize = 32;

/// A model's predictions on one test draw, scored.
#[derive(Clone, Debug)]
pub struct Scored {
    pub evaluation: Evaluation,
    /// The test sequences (physical units) the model saw.
    pub sequences: Sequences,
    /// Predictions `(N, T, 2)`, mm.
    pub predictions: Vec<f64>,
}

/// Preprocesses test draw `draw` (`test`) as the model was trained, predicts,
/// and scores.
pub fn score(
    model: &mut TrainedModel,
    test: &[RawTrial],
    draw: usize,
    boot: &Bootstrap,
) -> Result<Scored, PipelineError> {
    let preprocess = model.preprocess.clone();
    score_by(&preprocess, test, draw, boot, &mut |seqs| {
        Ok(model.predict(seqs, EVAL_BATCH)?)
    })
}

/// Predicts `(N, T, 2)` mm for preprocessed test sequences.
type Predictor<'a> = dyn FnMut(&Sequences) -> Result<Vec<f64>, PipelineError> + 'a;

/// [`score`] with any predictor of sequences preprocessed by `preprocess`.
fn score_by(
    preprocess: &Preprocess,
    test: &[RawTrial],
    draw: usize,
    boot: &Bootstrap,
    predict: &mut Predictor<'_>,
) -> Result<Scored, PipelineError> {
    let sequences =
        Sequences::from_trials(test, preprocess).map_err(|source| PipelineError::Dataset {
            context: format!("test draw {draw}"),
            source,
        })?;
    let predictions = predict(&sequences)?;
    let errors = metrics::per_sequence(
        &predictions,
        &sequences.targets,
        sequences.seq_len,
        &sequences.meta,
        draw,
    );
    Ok(Scored {
        evaluation: Evaluation::from_sequences(preprocess.features.c_in(), errors, boot),
        sequences,
        predictions,
    })
}

/// Scores a model on every test draw: the evaluation over all their
/// sequences (draw by draw), with intervals, and draw 0 scored alone (for
/// Figures 6-8; its own evaluation has no intervals).
pub(crate) fn score_draws(
    model: &mut TrainedModel,
    draws: &[&[RawTrial]],
    boot: &Bootstrap,
) -> Result<(Evaluation, Scored), PipelineError> {
    let preprocess = model.preprocess.clone();
    score_draws_by(&preprocess, draws, boot, &mut |seqs| {
        Ok(model.predict(seqs, EVAL_BATCH)?)
    })
}

/// [`score_draws`] for the mean of several models' predictions (an ensemble,
/// e.g. of a row's training seeds), scored as one model. The members must
/// preprocess alike (inputs, sequence length, filter): they are fed the same
/// sequences. Their normalisers may differ (each member applies its own).
pub(crate) fn score_ensemble(
    models: &mut [TrainedModel],
    draws: &[&[RawTrial]],
    boot: &Bootstrap,
) -> Result<(Evaluation, Scored), PipelineError> {
    let Some(first) = models.first() else {
        return Err(PipelineError::Protocol {
            field: "ensemble".into(),
            problem: "has no member".into(),
        });
    };
    let preprocess = first.preprocess.clone();
    if let Some(i) = models.iter().position(|m| m.preprocess != preprocess) {
        return Err(PipelineError::Protocol {
            field: format!("ensemble member {i}"),
            problem: "preprocesses its inputs unlike member 0 (inputs, length or filter)".into(),
        });
    }
    let k = models.len() as f64;
    score_draws_by(&preprocess, draws, boot, &mut |seqs| {
        let mut mean: Vec<f64> = Vec::new();
        for m in models.iter_mut() {
            let p = m.predict(seqs, EVAL_BATCH)?;
            if mean.is_empty() {
                mean = vec![0.0; p.len()];
            }
            for (a, b) in mean.iter_mut().zip(&p) {
                *a += b / k;
            }
        }
        Ok(mean)
    })
}

fn score_draws_by(
    preprocess: &Preprocess,
    draws: &[&[RawTrial]],
    boot: &Bootstrap,
    predict: &mut Predictor<'_>,
) -> Result<(Evaluation, Scored), PipelineError> {
    // Each draw is scored without intervals: only its sequence errors are
    // kept, and the intervals are made once over all draws.
    let once = Bootstrap {
        replicates: 0,
        ..*boot
    };
    let mut all = Vec::new();
    let mut first = None;
    for (k, trials) in draws.iter().enumerate() {
        let s = score_by(preprocess, trials, k, &once, predict)?;
        all.extend(s.evaluation.sequences.iter().cloned());
        if k == 0 {
            first = Some(s);
        }
    }
    let first = first.ok_or_else(|| PipelineError::Protocol {
        field: "test draws".into(),
        problem: "none given".into(),
    })?;
    let inputs = preprocess.features.c_in();
    Ok((Evaluation::from_sequences(inputs, all, boot), first))
}

/// Writes the per-sequence errors as CSV.
pub(crate) fn write_sequence_csv(path: &Path, e: &Evaluation) -> Result<(), PipelineError> {
    let mut s = String::from(
        "position_index,trial_index,grid_x_mm,grid_y_mm,rmse_x_mm,rmse_y_mm,test_draw,steps\n",
    );
    for q in &e.sequences {
        s.push_str(&format!(
            "{},{},{},{},{:.6},{:.6},{},{}\n",
            q.position_index,
            q.trial_index,
            q.grid_x_mm,
            q.grid_y_mm,
            q.rmse_x_mm,
            q.rmse_y_mm,
            q.test_draw,
            q.steps
        ));
    }
    crate::fsio::write_atomic(path, s.as_bytes())?;
    Ok(())
}
