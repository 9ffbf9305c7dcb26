//! Training and scoring the rows: every row on each of its seeds, and the
//! ensemble of a row's seeds.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::data::dataset::TrialSource;
use crate::data::trial::RawTrial;
use crate::eval::error::PipelineError;
use crate::eval::names::{ENSEMBLE_SEQUENCES_CSV, SEQUENCES_CSV};
use crate::eval::report::{RowResult, SeedResult};
use crate::eval::rows::RowSpec;
use crate::eval::score::{score_draws, score_ensemble, write_sequence_csv, Scored};
use crate::eval::train_or_reuse::train_or_reuse;
use crate::stats::{self as metrics, Bootstrap, Evaluation};
use crate::train::checkpoint::TrainedModel;
use crate::train::config::TrainConfig;
use crate::train::trainer::MODEL_FILE;

/// One training seed of a row, trained and scored.
#[derive(Clone, Debug)]
pub(crate) struct SeedRun {
    pub train_seed: u64,
    /// The run folder, relative to the output folder.
    pub run_dir: PathBuf,
    pub losses: Vec<f64>,
    pub parameters: usize,
    pub seconds_per_epoch: Option<f64>,
    /// On every test draw.
    pub evaluation: Evaluation,
    /// Test draw 0 alone, with the predictions (for Figures 6-8).
    pub draw0: Scored,
}

/// A row with its seeds.
#[derive(Clone, Debug)]
pub(crate) struct RowRun {
    pub spec: RowSpec,
    pub seeds: Vec<SeedRun>,
    /// An ensemble row ([`ensemble_runs`]): its one seed is the mean of this
    /// many training seeds' predictions.
    pub ensemble_of: Option<usize>,
}

impl RowRun {
    /// The row as the report shows it.
    pub fn result(&self, boot: &Bootstrap) -> RowResult {
        let seeds: Vec<SeedResult> = self
            .seeds
            .iter()
            .map(|s| SeedResult {
                train_seed: s.train_seed,
                run_dir: s.run_dir.display().to_string(),
                rmse_mm: s.evaluation.pooled_rmse_mm,
                rmse_ci95_mm: s.evaluation.pooled_rmse_ci95_mm,
                final_train_loss: s.losses.last().copied(),
                seconds_per_epoch: s.seconds_per_epoch,
            })
            .collect();
        let errors: Vec<&[metrics::SequenceError]> = self
            .seeds
            .iter()
            .map(|s| s.evaluation.sequences.as_slice())
            .collect();
        let mut r = RowResult::from_seeds(
            &self.spec.key,
            &self.spec.model,
            self.spec.features.c_in(),
            &self.spec.tables,
            self.spec.paper_model,
            self.seeds.first().map_or(0, |s| s.parameters),
            seeds,
            &errors,
            boot,
        );
        r.ensemble_of = self.ensemble_of;
        r
    }
}

/// The key suffix of an ensemble row: `direct-12-ensemble`.
pub(crate) const ENSEMBLE_SUFFIX: &str = "-ensemble";

/// `runs` with, after every row trained on more than one seed, its ensemble:
/// the mean of its seeds' predictions scored as one model, a row
/// `<key>-ensemble` in the same tables (never the paper's model: the paper
/// trains one network). The members are read back from their run folders in
/// `out`. Averaging K members' predictions removes the part of each seed's
/// error the others do not share; what is left is the configuration's own.
pub(crate) fn ensemble_runs(
    runs: Vec<RowRun>,
    draws: &[&[RawTrial]],
    out: &Path,
    boot: &Bootstrap,
    times: &mut BTreeMap<String, f64>,
) -> Result<Vec<RowRun>, PipelineError> {
    let mut all = Vec::with_capacity(runs.len());
    for run in runs {
        let k = run.seeds.len();
        if k < 2 || run.ensemble_of.is_some() {
            all.push(run);
            continue;
        }
        let t0 = Instant::now();
        let mut models = run
            .seeds
            .iter()
            .map(|s| TrainedModel::load(&out.join(&s.run_dir).join(MODEL_FILE)))
            .collect::<Result<Vec<_>, _>>()?;
        let (evaluation, draw0) = score_ensemble(&mut models, draws, boot)?;
        let folder = PathBuf::from("runs").join(&run.spec.key);
        write_sequence_csv(&out.join(&folder).join(ENSEMBLE_SEQUENCES_CSV), &evaluation)?;
        let mut spec = run.spec.clone();
        spec.key = format!("{}{ENSEMBLE_SUFFIX}", run.spec.key);
        spec.model = format!("{}, mean of {k} seeds", run.spec.model);
        spec.seeds = 1;
        spec.paper_model = false;
        let seconds: Vec<f64> = run
            .seeds
            .iter()
            .filter_map(|s| s.seconds_per_epoch)
            .collect();
        let member = SeedRun {
            train_seed: run.seeds[0].train_seed,
            run_dir: folder,
            losses: Vec::new(),
            parameters: run.seeds.iter().map(|s| s.parameters).sum(),
            // Training the ensemble costs its members' epochs.
            seconds_per_epoch: (seconds.len() == k).then(|| seconds.iter().sum()),
            evaluation,
            draw0,
        };
        times.insert(format!("evaluate {}", spec.key), t0.elapsed().as_secs_f64());
        all.push(run);
        all.push(RowRun {
            spec,
            seeds: vec![member],
            ensemble_of: Some(k),
        });
    }
    Ok(all)
}

/// Trains (or reuses) every row on each of its seeds in `out/runs/<key>/seed-<j>/`
/// and scores each on every test draw. Every row's first seed is trained
/// before any row's second, so an interrupted run has a whole Table 2 first.
/// Each seed's per-sequence errors go to its run folder.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_rows<S: TrialSource + ?Sized>(
    train: &S,
    draws: &[&[RawTrial]],
    base: &TrainConfig,
    rows: &[RowSpec],
    out: &Path,
    boot: &Bootstrap,
    progress: bool,
    times: &mut BTreeMap<String, f64>,
) -> Result<Vec<RowRun>, PipelineError> {
    let mut runs: Vec<RowRun> = rows
        .iter()
        .map(|r| RowRun {
            spec: r.clone(),
            seeds: Vec::new(),
            ensemble_of: None,
        })
        .collect();
    let most = rows.iter().map(|r| r.seeds).max().unwrap_or(0);
    for j in 0..most {
        for run in runs.iter_mut().filter(|r| j < r.spec.seeds) {
            let spec = &run.spec;
            let cfg = spec.config(base, j);
            let rel = spec.run_dir(j);
            let dir = out.join(&rel);
            let stage = format!("{} seed {j}", spec.key);
            let label = if spec.seeds > 1 {
                format!("{} (seed {}/{})", spec.label(), j + 1, spec.seeds)
            } else {
                spec.label()
            };
            let t0 = Instant::now();
            let (mut model, seconds_per_epoch) =
                train_or_reuse(train, &cfg, &dir, progress, &label)?;
            times.insert(format!("train {stage}"), t0.elapsed().as_secs_f64());
            let t0 = Instant::now();
            let (evaluation, draw0) = score_draws(&mut model, draws, boot)?;
            write_sequence_csv(&dir.join(SEQUENCES_CSV), &evaluation)?;
            times.insert(format!("evaluate {stage}"), t0.elapsed().as_secs_f64());
            run.seeds.push(SeedRun {
                train_seed: cfg.seed,
                run_dir: rel,
                parameters: model.model.num_params(),
                losses: model.losses,
                seconds_per_epoch,
                evaluation,
                draw0,
            });
        }
    }
    Ok(runs)
}
