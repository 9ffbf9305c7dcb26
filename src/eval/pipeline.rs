//! The paper's experiment end to end (`src/doc/PAPER.md` sections 3-7): simulate (or
//! reuse) the training set and the test draws, train every row of the
//! protocol on its training seeds (or reuse the finished models), score each
//! on every test draw with bootstrap intervals, add the reference rows, draw
//! the figures and write the report. The CLI commands `evaluate`, `ablate` and
//! `reproduce` are thin wrappers around this module.
//!
//! Data: `data/train.safetensors` (seed rule: `seed::train_set_seed`) and one
//! file per test draw, `data/test.safetensors` (draw 0, the paper's test set)
//! and `data/test_<k>.safetensors` (draw k >= 1, `seed::test_draw_seed`):
//! exactly the files `fivebar simulate --seed S --test-draws K` writes.
//!
//! Rows ([`RowSpec`]): a label, the changes a row makes to the protocol's
//! training config (whatever that config contains), its input set and its
//! number of training seeds. Seed j of row `key` trains in
//! `runs/<key>/seed-<j>/`; a finished model there made with the same config on
//! data of the same profile is reused, a checkpoint resumed.
//!
//! Reference rows ([`ReferenceHook`]): functions that get the profile and the
//! test draws and return per-sequence errors of an estimator (the physics
//! baseline) or a bound with its interval (the floor); [`default_references`]
//! lists those a protocol runs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::data::dataset::{Sequences, TrialSource};
use crate::data::features::FeatureSet;
use crate::data::store::{Dataset, DatasetKind, DatasetReader};
use crate::data::trial::RawTrial;
use crate::eval::metrics::{self, Bootstrap, Evaluation, MapCell};
use crate::eval::paper::FIGURE_POSITIONS_MM;
use crate::eval::report::{
    PaperNumbers, ReferenceResult, ReferenceRow, Report, ReportTable, RowResult, RunInfo,
    SeedResult,
};
use crate::plot::eval as plots;
use crate::robot::experiment::{simulate_positions, Grid};
use crate::robot::profile::Profile;
use crate::train::checkpoint::TrainedModel;
use crate::train::config::TrainConfig;
use crate::train::trainer::{self, TrainOptions, CHECKPOINT_FILE, MODEL_FILE};

/// Grid spacing of the paper's train and test grids, mm.
pub const GRID_STEP_MM: f64 = 20.0;
/// Batch size used for inference (any size gives the same predictions).
pub const EVAL_BATCH: usize = 32;
/// The run-folder file recording how long training took per epoch (so a
/// reused model still reports it).
pub const TRAIN_TIME_FILE: &str = "train_time.json";
/// Per-sequence errors of a model on every test draw (in a run folder and,
/// for the headline model, beside the report).
pub const SEQUENCES_CSV: &str = "test_sequences.csv";

/// The file name of test draw `draw`: `test.safetensors` for draw 0 (the
/// paper's test set, what every command looks for in a data folder),
/// `test_<draw>.safetensors` for the others.
pub fn test_draw_file(draw: usize) -> String {
    if draw == 0 {
        "test.safetensors".into()
    } else {
        format!("test_{draw}.safetensors")
    }
}

/// The test draws in a data folder: `test.safetensors` and every
/// `test_<k>.safetensors`, in the order of k.
pub fn test_draw_files(dir: &Path) -> Result<Vec<PathBuf>, PipelineError> {
    let list = std::fs::read_dir(dir).map_err(|source| PipelineError::Dir {
        dir: dir.to_path_buf(),
        source,
    })?;
    let mut draws: Vec<(usize, PathBuf)> = list
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let k = if name == "test.safetensors" {
                0
            } else {
                name.strip_prefix("test_")?
                    .strip_suffix(".safetensors")?
                    .parse::<usize>()
                    .ok()
                    .filter(|&k| k > 0)?
            };
            Some((k, e.path()))
        })
        .collect();
    draws.sort();
    Ok(draws.into_iter().map(|(_, p)| p).collect())
}

/// Anything that can go wrong in the pipeline; each names what it was doing.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("{context}")]
    Data {
        context: String,
        source: crate::data::store::DataError,
    },
    #[error("simulating the {what} set")]
    Sim {
        what: String,
        source: crate::robot::experiment::SimError,
    },
    #[error("{context}")]
    Dataset {
        context: String,
        source: crate::data::dataset::DatasetError,
    },
    #[error("training {row}")]
    Train {
        row: String,
        // Boxed: a training error is large and rare, and every pipeline
        // result carries the size of the largest variant.
        source: Box<trainer::TrainError>,
    },
    #[error("evaluating")]
    Checkpoint(#[from] crate::train::checkpoint::CheckpointError),
    #[error("figure")]
    Plot(#[from] plots::PlotError),
    #[error("report")]
    Report(#[from] crate::eval::report::ReportError),
    #[error(transparent)]
    File(#[from] crate::fsio::FileError),
    #[error("{dir}: cannot create or list folder")]
    Dir {
        dir: PathBuf,
        source: std::io::Error,
    },
    #[error("protocol: {field} {problem}")]
    Protocol { field: String, problem: String },
    #[error("reference row {name}")]
    Reference {
        name: String,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

fn mkdir(dir: &Path) -> Result<(), PipelineError> {
    std::fs::create_dir_all(dir).map_err(|source| PipelineError::Dir {
        dir: dir.to_path_buf(),
        source,
    })
}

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
    preprocess: &crate::data::dataset::Preprocess,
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
pub fn score_draws(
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
pub fn score_ensemble(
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
    preprocess: &crate::data::dataset::Preprocess,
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

/// Writes Figures 6-8 into `dir` from `draw0` (those of the paper's three
/// positions that are in the test set) and the error map of `all` (mean per
/// position over the test draws). Returns the file names written (relative to
/// `dir`).
pub fn evaluation_figures(
    dir: &Path,
    draw0: &Scored,
    all: &Evaluation,
    label: &str,
) -> Result<Vec<String>, PipelineError> {
    let mut files = trace_figures(dir, draw0, label)?;
    files.extend(map_figure(
        &dir.join("error_map"),
        &format!(
            "Per-position RMSE over the test grid, {label}, mean of {} test draws",
            all.test_draws
        ),
        &all.map,
    )?);
    Ok(files)
}

/// Figures 6-8 of one scored test draw.
fn trace_figures(dir: &Path, s: &Scored, label: &str) -> Result<Vec<String>, PipelineError> {
    mkdir(dir)?;
    let mut files = Vec::new();
    let t = s.sequences.seq_len;
    for (k, &(gx, gy)) in FIGURE_POSITIONS_MM.iter().enumerate() {
        let Some(i) = s
            .sequences
            .meta
            .iter()
            .position(|m| (m.grid_x_mm - gx).abs() < 1e-6 && (m.grid_y_mm - gy).abs() < 1e-6)
        else {
            continue;
        };
        let e = &s.evaluation.sequences[i];
        let title = format!(
            "Figure {}: test position ({gx:.0}, {gy:.0}) mm, {label}: RMSE X {:.2} mm, Y {:.2} mm",
            6 + k,
            e.rmse_x_mm,
            e.rmse_y_mm
        );
        let range = i * t * 2..(i + 1) * t * 2;
        let stem = dir.join(format!("fig{}_{gx:.0}_{gy:.0}", 6 + k));
        for p in plots::trace_figure(
            &stem,
            &title,
            &s.predictions[range.clone()],
            &s.sequences.targets[range],
        )? {
            files.push(file_name(&p));
        }
    }
    Ok(files)
}

fn map_figure(stem: &Path, title: &str, cells: &[MapCell]) -> Result<Vec<String>, PipelineError> {
    if let Some(dir) = stem.parent() {
        mkdir(dir)?;
    }
    Ok(plots::error_map(stem, title, cells, GRID_STEP_MM)?
        .iter()
        .map(|p| file_name(p))
        .collect())
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Writes the per-sequence errors as CSV.
pub fn write_sequence_csv(path: &Path, e: &Evaluation) -> Result<(), PipelineError> {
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

/// `train_time.json`: wall time per epoch of the epochs trained in the last
/// invocation that trained any.
#[derive(serde::Serialize, serde::Deserialize)]
struct TrainTime {
    seconds_per_epoch: f64,
    epochs_timed: usize,
}

fn read_train_time(dir: &Path) -> Option<f64> {
    let bytes = std::fs::read(dir.join(TRAIN_TIME_FILE)).ok()?;
    let t: TrainTime = serde_json::from_slice(&bytes).ok()?;
    t.seconds_per_epoch
        .is_finite()
        .then_some(t.seconds_per_epoch)
}

/// Trains `cfg` in `dir`, reusing a finished model trained with the same
/// config on data of the same profile, or resuming a checkpoint made with it.
/// `train` may be a data-set file read a few trials at a time
/// ([`DatasetReader`]). Returns the model and its seconds per epoch (as
/// recorded when it was trained; none if never recorded).
pub fn train_or_reuse<S: TrialSource + ?Sized>(
    train: &S,
    cfg: &TrainConfig,
    dir: &Path,
    progress: bool,
    label: &str,
) -> Result<(TrainedModel, Option<f64>), PipelineError> {
    let model_path = dir.join(MODEL_FILE);
    if model_path.exists() {
        if let Ok(m) = TrainedModel::load(&model_path) {
            if m.config == *cfg
                && m.losses.len() == cfg.epochs
                && m.profile.as_ref() == train.profile_stamp()
            {
                return Ok((m, read_train_time(dir)));
            }
        }
    }
    let resume_from = if dir.join(CHECKPOINT_FILE).exists() {
        crate::train::checkpoint::Checkpoint::load(&dir.join(CHECKPOINT_FILE))
            .ok()
            .filter(|c| {
                let mut same = c.trained.config.clone();
                same.epochs = cfg.epochs;
                same == *cfg
                    && c.next_epoch <= cfg.epochs
                    && c.trained.profile.as_ref() == train.profile_stamp()
            })
            .map(|c| c.next_epoch)
    } else {
        None
    };
    let opts = TrainOptions {
        out_dir: dir.to_path_buf(),
        resume: resume_from.is_some(),
        progress,
        label: label.to_string(),
    };
    let run = trainer::train(train, cfg, &opts).map_err(|source| PipelineError::Train {
        row: label.to_string(),
        source: Box::new(source),
    })?;
    let epochs_timed = cfg.epochs - resume_from.unwrap_or(0);
    let mut seconds_per_epoch = read_train_time(dir);
    if epochs_timed > 0 {
        let t = TrainTime {
            seconds_per_epoch: run.seconds / epochs_timed as f64,
            epochs_timed,
        };
        let json = serde_json::to_string_pretty(&t).unwrap_or_default();
        crate::fsio::write_atomic(&dir.join(TRAIN_TIME_FILE), json.as_bytes())?;
        seconds_per_epoch = Some(t.seconds_per_epoch);
    }
    Ok((run.trained, seconds_per_epoch))
}

/// One model configuration of a report: trained on `seeds` training seeds and
/// scored on every test draw.
#[derive(Clone, Debug)]
pub struct RowSpec {
    /// Its run folder under `runs/` and its id in report.json, e.g. "direct-12".
    pub key: String,
    /// The model, without its inputs, e.g. "direct head".
    pub model: String,
    /// The input channels (set in the row's config before `variant`).
    pub features: FeatureSet,
    /// What the row changes in the protocol's training config (another head,
    /// another recurrent kind, ...); [`no_change`] for the paper's model.
    pub variant: fn(&mut TrainConfig),
    /// Training seeds: `seed::training_seed(config seed, 0..seeds)`.
    pub seeds: usize,
    /// The paper's model: the headline shows it, Table 2 puts the paper's row
    /// of the same inputs beside it.
    pub paper_model: bool,
    /// The tables it appears in.
    pub tables: Vec<ReportTable>,
    /// Its seeds are the protocol's 12-input seed count, which
    /// [`Protocol::set_seeds_12`] (`reproduce --seeds`) sets: the paper's
    /// 12-input model, the 12-input kinematic row and the best configuration.
    pub follows_seeds_12: bool,
}

/// The variant of the paper's model: the protocol's config as it is.
pub fn no_change(_: &mut TrainConfig) {}

impl RowSpec {
    /// A row of the paper's model (Table 2) with `features`.
    pub fn paper_model(features: FeatureSet, seeds: usize) -> RowSpec {
        RowSpec {
            key: format!("direct-{}", features.c_in()),
            model: "direct head".into(),
            features,
            variant: no_change,
            seeds,
            paper_model: true,
            tables: vec![ReportTable::Table2],
            follows_seeds_12: features == FeatureSet::Twelve,
        }
    }

    /// Another configuration: `variant` applied to the protocol's config.
    pub fn variant(
        key: &str,
        model: &str,
        features: FeatureSet,
        seeds: usize,
        tables: &[ReportTable],
        variant: fn(&mut TrainConfig),
    ) -> RowSpec {
        RowSpec {
            key: key.into(),
            model: model.into(),
            features,
            variant,
            seeds,
            paper_model: false,
            tables: tables.to_vec(),
            follows_seeds_12: false,
        }
    }

    /// The row with its seeds set by `--seeds` ([`RowSpec::follows_seeds_12`]).
    pub fn on_seeds_12(mut self) -> RowSpec {
        self.follows_seeds_12 = true;
        self
    }

    /// "direct head, 12 inputs".
    pub fn label(&self) -> String {
        format!("{}, {} inputs", self.model, self.features.c_in())
    }

    /// The training config of seed `index`: `base` with this row's inputs and
    /// variant, and training seed `index` of `base.seed`.
    pub fn config(&self, base: &TrainConfig, index: usize) -> TrainConfig {
        let mut c = base.clone();
        c.data.features = self.features;
        (self.variant)(&mut c);
        c.seed = crate::seed::training_seed(base.seed, index);
        c
    }

    /// The run folder of seed `index`, relative to the output folder.
    pub fn run_dir(&self, index: usize) -> PathBuf {
        PathBuf::from("runs")
            .join(&self.key)
            .join(format!("seed-{index}"))
    }
}

/// Training seeds of the paper's 12-input model in the full protocol.
pub const FULL_SEEDS_12: usize = 3;

/// The rows of Table 2 with `seeds_12` training seeds for the 12-input rows
/// and one for the others: the paper's model with 12, 4 and 2 inputs (the
/// 12-input model first: it is the main one). Every protocol takes its rows
/// from here; a new configuration (e.g. the kinematic head for 4 and 12
/// inputs) is one `RowSpec::variant(...)` line each, with its change to the
/// config as a closure, e.g.
///
/// ```text
/// RowSpec::variant("kinematic-12", "kinematic head", FeatureSet::Twelve, seeds_12,
///                  &[ReportTable::Table2], |c| c.model.head = Head::Kinematic),
/// ```
pub fn table2_rows(seeds_12: usize) -> Vec<RowSpec> {
    vec![
        RowSpec::paper_model(FeatureSet::Twelve, seeds_12),
        RowSpec::paper_model(FeatureSet::Four, 1),
        RowSpec::paper_model(FeatureSet::Two, 1),
        RowSpec::variant(
            "kinematic-12",
            "kinematic head",
            FeatureSet::Twelve,
            seeds_12,
            &[ReportTable::Table2],
            kinematic_head,
        )
        .on_seeds_12(),
        RowSpec::variant(
            "kinematic-4",
            "kinematic head",
            FeatureSet::Four,
            1,
            &[ReportTable::Table2],
            kinematic_head,
        ),
    ]
}

/// A variant that swaps the network for preset `name` of
/// [`crate::train::config::PRESETS`] (the rest of the config stays).
pub fn preset_variant(name: &str) -> Option<fn(&mut TrainConfig)> {
    use crate::train::config::Arch;
    macro_rules! swap {
        ($n:literal) => {
            (|c: &mut TrainConfig| {
                if let Some(a) = Arch::preset($n) {
                    c.model = a;
                }
            }) as fn(&mut TrainConfig)
        };
    }
    Some(match name {
        "cnn-bilstm" => no_change,
        "cnn-bigru" => swap!("cnn-bigru"),
        "cnn-birnn" => swap!("cnn-birnn"),
        "cnn-lstm" => swap!("cnn-lstm"),
        "bilstm" => swap!("bilstm"),
        "cnn-bilstm-2layer" => swap!("cnn-bilstm-2layer"),
        "mlp" => swap!("mlp"),
        _ => return None,
    })
}

/// The row of model kind `name` (a preset) with `features`: the paper's
/// model row itself for `cnn-bilstm` (so Table 2 and Table 3 share its
/// runs), else `<name>-<inputs>`; `None` for an unknown name.
pub fn model_kind_row(name: &str, features: FeatureSet, seeds: usize) -> Option<RowSpec> {
    let variant = preset_variant(name)?;
    let label = crate::train::config::Arch::preset_label(name)?;
    if name == "cnn-bilstm" {
        let mut r = RowSpec::paper_model(features, seeds);
        r.tables.push(ReportTable::Table3);
        return Some(r);
    }
    Some(RowSpec::variant(
        &format!("{name}-{}", features.c_in()),
        label,
        features,
        seeds,
        &[ReportTable::Table3],
        variant,
    ))
}

/// Table 3's rows other than the paper's model (which `table2_rows` has): every
/// other preset with 12 inputs, one training seed each.
pub fn table3_rows() -> Vec<RowSpec> {
    crate::train::config::PRESETS
        .iter()
        .filter(|&&n| n != "cnn-bilstm")
        .filter_map(|n| model_kind_row(n, FeatureSet::Twelve, 1))
        .collect()
}

/// The key of the project's best configuration so far: the CNN-BiGRU of
/// Table 3 with the kinematic head. It is trained on as many seeds as the
/// 12-input rows of Table 2 (`--seeds` sets both).
pub const BEST_ROW: &str = "cnn-bigru-kinematic-12";

/// The row of the best configuration ([`BEST_ROW`]), in Table 3.
pub fn best_row(seeds: usize) -> RowSpec {
    RowSpec::variant(
        BEST_ROW,
        "CNN-BiGRU, kinematic head",
        FeatureSet::Twelve,
        seeds,
        &[ReportTable::Table3],
        bigru_kinematic,
    )
    .on_seeds_12()
}

/// The variant of [`BEST_ROW`]: preset `cnn-bigru` with the kinematic head.
pub fn bigru_kinematic(c: &mut TrainConfig) {
    if let Some(a) = crate::train::config::Arch::preset("cnn-bigru") {
        c.model = a;
    }
    kinematic_head(c);
}

/// The variant of the kinematic-head rows (`src/nn/kinematic.rs`): the paper's
/// network, its per-step outputs pooled into a start carried along by the
/// encoders. It needs the encoders, so there is no 2-input row.
pub fn kinematic_head(c: &mut TrainConfig) {
    c.model.head = crate::nn::HeadKind::Kinematic;
}

/// What a reference hook is given.
pub struct ReferenceInput<'a> {
    /// The simulator profile of the run.
    pub profile: &'a Profile,
    /// The test draws, draw 0 first; their trials in grid order.
    pub test_draws: &'a [Dataset],
    /// Resampled length of a test sequence (the models' `seq_len`).
    pub seq_len: usize,
}

/// A function computing reference rows.
pub type ReferenceFn =
    fn(&ReferenceInput<'_>) -> Result<Vec<ReferenceRow>, Box<dyn std::error::Error + Send + Sync>>;

/// A named source of reference rows (the physics baseline, the Cramér-Rao
/// floor).
#[derive(Clone, Debug)]
pub struct ReferenceHook {
    /// Named in errors and in the wall-time table; its rows are cached in
    /// `references/` under this name, so two hooks that compute different
    /// rows need different names.
    pub name: &'static str,
    pub run: ReferenceFn,
}

/// The reference rows every protocol runs: the physics baseline (per-trial
/// Gauss-Newton estimates on every test draw, scored as
/// `ReferenceValues::Sequences`) and the Cramér-Rao floor
/// (`ReferenceValues::Bound` with its per-position map); see `crate::floor`.
pub fn default_references() -> Vec<ReferenceHook> {
    vec![
        ReferenceHook {
            name: "physics baseline",
            run: crate::floor::baseline::physics_baseline,
        },
        ReferenceHook {
            name: "floor",
            run: crate::floor::baseline::floor,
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
            run: crate::floor::baseline::physics_baseline_draw0,
        },
        ReferenceHook {
            name: "floor",
            run: crate::floor::baseline::floor,
        },
    ]
}

/// The full protocol's rows: Table 2, then Table 3's other model kinds (the
/// paper's 12-input row is in both), then the best configuration
/// ([`BEST_ROW`]) on [`FULL_SEEDS_12`] seeds.
pub fn full_rows() -> Vec<RowSpec> {
    let mut rows = table2_rows(FULL_SEEDS_12);
    for r in rows.iter_mut() {
        if r.paper_model && r.features == FeatureSet::Twelve {
            r.tables.push(ReportTable::Table3);
        }
    }
    rows.extend(table3_rows());
    rows.push(best_row(FULL_SEEDS_12));
    rows
}

/// The protocol of a `reproduce` run.
#[derive(Clone, Debug)]
pub struct Protocol {
    /// "full", "quick" or "custom" (shown in the report).
    pub mode: String,
    /// Simulator profile and its name.
    pub profile: Profile,
    pub profile_name: String,
    /// Training and test positions, mm.
    pub train_positions: Vec<(f64, f64)>,
    pub test_positions: Vec<(f64, f64)>,
    /// Trials per training position (each test draw has one per position, as in the paper).
    pub trials_per_position: usize,
    /// Data seed: the training set and the test draws follow `seed::train_set_seed`
    /// and `seed::test_draw_seed`.
    pub data_seed: u64,
    /// Independent test draws (draw 0 is the paper's test set).
    pub test_draws: usize,
    /// Training configuration; every row sets its inputs (its `data.features`
    /// is replaced) and its variant on it.
    pub train: TrainConfig,
    /// The rows of the report, trained in this order (the headline is the
    /// first 12-input row of the paper's model).
    pub rows: Vec<RowSpec>,
    /// Rows computed outside the learned models.
    pub references: Vec<ReferenceHook>,
    /// How the intervals are made.
    pub bootstrap: Bootstrap,
    /// Draw progress bars.
    pub progress: bool,
}

/// Test draws of the full and the quick protocol.
pub const TEST_DRAWS: usize = 5;

impl Protocol {
    /// The paper's full protocol: 152 x 50 training trials, 100 epochs, Table
    /// 2 (the 12-input model on three training seeds), scored on five test
    /// draws of the 126 test positions.
    pub fn full() -> Protocol {
        Protocol {
            mode: "full".into(),
            profile: Profile::paper(),
            profile_name: "paper".into(),
            train_positions: Grid::Train.positions_mm(),
            test_positions: Grid::Test.positions_mm(),
            trials_per_position: crate::eval::paper::TRIALS_PER_POSITION,
            data_seed: crate::seed::DEFAULT_DATA_SEED,
            test_draws: TEST_DRAWS,
            train: TrainConfig::default(),
            rows: full_rows(),
            references: default_references(),
            bootstrap: Bootstrap::default(),
            progress: true,
        }
    }

    /// The quick protocol: every position of both grids and every row but the
    /// 4-input kinematic one, with fewer trials per training position, fewer epochs and one training seed
    /// per row (see [`QUICK_TRIALS`], [`QUICK_EPOCHS`], [`QUICK_SEEDS`]).
    pub fn quick() -> Protocol {
        let mut p = Protocol::full();
        p.mode = "quick".into();
        p.trials_per_position = QUICK_TRIALS;
        p.train.epochs = QUICK_EPOCHS;
        p.train.optim.lr_drop_period = QUICK_DROP_PERIOD;
        // Both heads, but the 4-input kinematic row only in the full protocol:
        // the quick run stays under 5 minutes.
        p.rows = table2_rows(QUICK_SEEDS)
            .into_iter()
            .filter(|r| r.key != "kinematic-4")
            .collect();
        p.references = quick_references();
        p
    }

    /// Sets the training seeds of the rows that follow the 12-input seed
    /// count ([`RowSpec::follows_seeds_12`]: Table 2's 12-input rows and the
    /// best configuration); Table 3's other model kinds keep one.
    pub fn set_seeds_12(&mut self, seeds: usize) {
        for r in self.rows.iter_mut().filter(|r| r.follows_seeds_12) {
            r.seeds = seeds;
        }
    }

    /// Checks the protocol can run: something to train on and test on, at
    /// least one trial, draw, row and seed, distinct row keys, a valid config.
    pub fn validate(&self) -> Result<(), PipelineError> {
        let bad = |field: &str, problem: &str| {
            Err(PipelineError::Protocol {
                field: field.into(),
                problem: problem.into(),
            })
        };
        if self.trials_per_position == 0 {
            return bad(
                "trials per training position",
                "is 0: the training set would be empty",
            );
        }
        if self.test_draws == 0 {
            return bad("test draws", "is 0: nothing to test on");
        }
        if self.train_positions.is_empty() || self.test_positions.is_empty() {
            return bad("positions", "are empty");
        }
        if self.rows.is_empty() {
            return bad("rows", "are empty: no model to train");
        }
        for (i, r) in self.rows.iter().enumerate() {
            if r.seeds == 0 {
                return bad(&format!("row {}", r.key), "has 0 training seeds");
            }
            if self.rows[..i].iter().any(|o| o.key == r.key) {
                return bad(&format!("row {}", r.key), "appears twice");
            }
            for j in 0..r.seeds {
                if let Err(e) = r.config(&self.train, j).validate("protocol") {
                    return bad(&format!("row {}", r.key), &e.to_string());
                }
            }
        }
        Ok(())
    }
}

/// Quick mode: trials per training position.
pub const QUICK_TRIALS: usize = 6;
/// Quick mode: epochs.
pub const QUICK_EPOCHS: usize = 25;
/// Quick mode: the learning rate halves every this many epochs (the full
/// protocol halves it every 25 of 100 epochs; here every 10 of 25).
pub const QUICK_DROP_PERIOD: usize = 10;
/// Quick mode: training seeds per row.
pub const QUICK_SEEDS: usize = 1;

/// Opens `path` if it holds the trials this protocol asks for, else simulates
/// them, writes them there and opens the file written. Only the header is kept
/// (the trials are read again when needed), so a simulated set is not held in
/// memory while training.
fn data_set(
    path: &Path,
    p: &Protocol,
    positions: &[(f64, f64)],
    kind: DatasetKind,
    trials: usize,
    seed: u64,
    what: &str,
) -> Result<(DatasetReader, f64), PipelineError> {
    simulated_set(
        path, &p.profile, p.progress, positions, kind, trials, seed, what,
    )
}

/// Opens `path` if it holds `trials` trials per position of `positions` made
/// with `profile` and `seed`, else simulates them, writes them there (atomic)
/// and opens the file written; returns the reader and the simulation time, s
/// (0 when reused).
#[allow(clippy::too_many_arguments)]
pub fn simulated_set(
    path: &Path,
    profile: &Profile,
    progress: bool,
    positions: &[(f64, f64)],
    kind: DatasetKind,
    trials: usize,
    seed: u64,
    what: &str,
) -> Result<(DatasetReader, f64), PipelineError> {
    let open = |context: &str| {
        DatasetReader::open(path).map_err(|source| PipelineError::Data {
            context: format!("{context} {}", path.display()),
            source,
        })
    };
    if path.exists() {
        let ds = open("reading")?;
        let same_grid = ds.len() == positions.len() * trials
            && ds.seed() == seed
            && ds.kind() == kind
            && ds.metas().iter().all(|m| {
                m.trial_index < trials
                    && positions.get(m.position_index).is_some_and(|&(x, y)| {
                        (x - m.grid_x_mm).abs() < 1e-9 && (y - m.grid_y_mm).abs() < 1e-9
                    })
            });
        if same_grid && ds.profile() == Some(profile.to_toml().as_str()) {
            return Ok((ds, 0.0));
        }
    }
    let t0 = Instant::now();
    let bar = if progress {
        indicatif::ProgressBar::new((positions.len() * trials) as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "simulating {prefix} set [{bar:30}] {pos}/{len} trials, ETA {eta}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(what.to_string());
    let cb = |done: usize, _total: usize| bar.set_position(done as u64);
    let ds = simulate_positions(profile, positions, kind, trials, seed, Some(&cb)).map_err(
        |source| PipelineError::Sim {
            what: what.to_string(),
            source,
        },
    )?;
    bar.finish_and_clear();
    ds.write(path).map_err(|source| PipelineError::Data {
        context: format!("writing {}", path.display()),
        source,
    })?;
    drop(ds);
    let seconds = t0.elapsed().as_secs_f64();
    Ok((open("reading back")?, seconds))
}

/// The estimated wall time of a protocol, s: simulation from timing a few
/// trials, training from timing a few steps of each row's model.
pub fn estimate_seconds(p: &Protocol) -> Result<f64, PipelineError> {
    let t0 = Instant::now();
    let probe = 4.min(p.train_positions.len());
    simulate_positions(
        &p.profile,
        &p.train_positions[..probe],
        DatasetKind::Train,
        1,
        p.data_seed ^ 0x5eed,
        None,
    )
    .map_err(|source| PipelineError::Sim {
        what: "probe".into(),
        source,
    })?;
    let per_trial = t0.elapsed().as_secs_f64() / probe.max(1) as f64;
    let trials =
        p.train_positions.len() * p.trials_per_position + p.test_positions.len() * p.test_draws;
    let mut training = 0.0;
    for r in &p.rows {
        let cfg = r.config(&p.train, 0);
        let step = trainer::time_per_step(&cfg, 3).map_err(|source| PipelineError::Train {
            row: format!("{} (timing a few steps)", r.label()),
            source: Box::new(source),
        })?;
        let steps = (p.train_positions.len() * p.trials_per_position) / cfg.batch_size.max(1)
            * cfg.epochs
            * r.seeds;
        training += step * steps as f64;
    }
    Ok(per_trial * trials as f64 + training)
}

/// One training seed of a row, trained and scored.
#[derive(Clone, Debug)]
pub struct SeedRun {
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
pub struct RowRun {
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
pub const ENSEMBLE_SUFFIX: &str = "-ensemble";
/// The per-sequence errors of a row's ensemble, in `runs/<key>/`.
pub const ENSEMBLE_SEQUENCES_CSV: &str = "ensemble_test_sequences.csv";

/// `runs` with, after every row trained on more than one seed, its ensemble:
/// the mean of its seeds' predictions scored as one model, a row
/// `<key>-ensemble` in the same tables (never the paper's model: the paper
/// trains one network). The members are read back from their run folders in
/// `out`. Averaging K members' predictions removes the part of each seed's
/// error the others do not share; what is left is the configuration's own.
pub fn ensemble_runs(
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
pub fn run_rows<S: TrialSource + ?Sized>(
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

/// The headline row: the first 12-input row of the paper's model, else the
/// first row of the paper's model, else the first row.
pub fn headline_index(rows: &[RowSpec]) -> usize {
    rows.iter()
        .position(|r| r.paper_model && r.features == FeatureSet::Twelve)
        .or_else(|| rows.iter().position(|r| r.paper_model))
        .unwrap_or(0)
}

/// The training set and every test draw of `p` in `out/data/` (simulated or
/// reused), with the simulation times.
fn prepare_data(
    p: &Protocol,
    out: &Path,
    times: &mut BTreeMap<String, f64>,
) -> Result<(DatasetReader, Vec<Dataset>), PipelineError> {
    let data = out.join("data");
    mkdir(&data)?;
    let (train, t) = data_set(
        &data.join("train.safetensors"),
        p,
        &p.train_positions,
        DatasetKind::Train,
        p.trials_per_position,
        crate::seed::train_set_seed(p.data_seed),
        "train",
    )?;
    times.insert("simulate train".to_string(), t);
    let mut draws = Vec::with_capacity(p.test_draws);
    for k in 0..p.test_draws {
        let path = data.join(test_draw_file(k));
        let (file, t) = data_set(
            &path,
            p,
            &p.test_positions,
            DatasetKind::Test,
            1,
            crate::seed::test_draw_seed(p.data_seed, k),
            &format!("test draw {k}"),
        )?;
        times.insert(format!("simulate test {k}"), t);
        // A test draw (126 trials) is read whole; the training set is streamed.
        draws.push(file.read_all().map_err(|source| PipelineError::Data {
            context: format!("reading {}", path.display()),
            source,
        })?);
    }
    Ok((train, draws))
}

/// The folder of a run's reference rows (`references/<hook>.json`), reused
/// like its data and models: the physics baseline's 630 fits take minutes.
pub const REFERENCES_DIR: &str = "references";

/// What a reference row was computed from: it is reused only for the same.
/// The code of the hook is not in it: after changing an estimator, delete
/// `references/` (or its file) to recompute.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
struct ReferenceKey {
    hook: String,
    version: String,
    profile: crate::provenance::ProfileStamp,
    test_draw_seeds: Vec<u64>,
    test_positions: Vec<(f64, f64)>,
    seq_len: usize,
    bootstrap: Bootstrap,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct ReferenceCache {
    key: ReferenceKey,
    rows: Vec<ReferenceResult>,
}

/// The rows in `path` if it was written for `key`; none if it is missing,
/// unreadable or made from something else.
fn read_reference_cache(path: &Path, key: &ReferenceKey) -> Option<Vec<ReferenceResult>> {
    let bytes = std::fs::read(path).ok()?;
    let c: ReferenceCache = serde_json::from_slice(&bytes).ok()?;
    (c.key == *key).then_some(c.rows)
}

/// "physics baseline" -> "physics-baseline".
fn slug(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect()
}

/// Runs the whole protocol into `out`: `data/`, `runs/<key>/seed-<j>/`,
/// `references/`, `figures/`, `test_sequences.csv` (the headline model),
/// `report.md`, `report.json`.
pub fn reproduce(p: &Protocol, out: &Path) -> Result<Report, PipelineError> {
    p.validate()?;
    let started = Instant::now();
    let mut times = BTreeMap::new();
    let (train, draws) = prepare_data(p, out, &mut times)?;
    let trials: Vec<&[RawTrial]> = draws.iter().map(|d| d.trials.as_slice()).collect();
    let boot = &p.bootstrap;

    let runs = run_rows(
        &train, &trials, &p.train, &p.rows, out, boot, p.progress, &mut times,
    )?;
    let runs = ensemble_runs(runs, &trials, out, boot, &mut times)?;
    let rows: Vec<RowResult> = runs.iter().map(|r| r.result(boot)).collect();

    let mut references = Vec::new();
    let input = ReferenceInput {
        profile: &p.profile,
        test_draws: &draws,
        seq_len: p.train.data.seq_len,
    };
    let ref_dir = out.join(REFERENCES_DIR);
    mkdir(&ref_dir)?;
    for hook in &p.references {
        let t0 = Instant::now();
        let key = ReferenceKey {
            hook: hook.name.to_string(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            profile: p.profile.stamp(),
            test_draw_seeds: draws.iter().map(|d| d.seed).collect(),
            test_positions: p.test_positions.clone(),
            seq_len: p.train.data.seq_len,
            bootstrap: *boot,
        };
        let path = ref_dir.join(format!("{}.json", slug(hook.name)));
        if let Some(cached) = read_reference_cache(&path, &key) {
            references.extend(cached);
            times.insert(format!("reference {}", hook.name), 0.0);
            continue;
        }
        let made = (hook.run)(&input).map_err(|source| PipelineError::Reference {
            name: hook.name.to_string(),
            source,
        })?;
        let made: Vec<ReferenceResult> = made
            .into_iter()
            .map(|r| ReferenceResult::from_row(r, boot))
            .collect();
        let file = ReferenceCache {
            key,
            rows: made.clone(),
        };
        if let Ok(json) = serde_json::to_string_pretty(&file) {
            crate::fsio::write_atomic(&path, json.as_bytes())?;
        }
        references.extend(made);
        times.insert(
            format!("reference {}", hook.name),
            t0.elapsed().as_secs_f64(),
        );
    }

    let head = runs
        .iter()
        .position(|r| r.spec.key == p.rows[headline_index(&p.rows)].key)
        .unwrap_or(0);
    let best = (0..rows.len())
        .min_by(|&a, &b| rows[a].rmse_2d_mm().total_cmp(&rows[b].rmse_2d_mm()))
        .unwrap_or(head);
    let fig_dir = out.join("figures");
    mkdir(&fig_dir)?;
    let mut figures = Vec::new();
    let mut notes = Vec::new();
    let headline = &runs[head];
    let main = &headline.seeds[0];
    let label = format!(
        "{} (ours, simulator), training seed {}",
        headline.spec.label(),
        main.train_seed
    );
    for f in trace_figures(&fig_dir, &main.draw0, &label)? {
        figures.push(format!("figures/{f}"));
    }
    let best_run = &runs[best].seeds[0];
    let trained = match runs[best].ensemble_of {
        Some(k) => format!("mean of {k} training seeds' predictions"),
        None => format!("training seed {}", best_run.train_seed),
    };
    for f in map_figure(
        &fig_dir.join("error_map"),
        &format!(
            "Per-position RMSE, our best: {} (ours, simulator), {trained}, mean of {} test draws",
            runs[best].spec.label(),
            best_run.evaluation.test_draws
        ),
        &best_run.evaluation.map,
    )? {
        figures.push(format!("figures/{f}"));
    }
    let floor_map = references.iter().find_map(|r| {
        (r.kind == crate::eval::report::ReferenceKind::Bound)
            .then_some(r.map.as_ref().map(|m| (&r.label, m)))
            .flatten()
    });
    if let Some((name, cells)) = floor_map {
        for f in map_figure(
            &fig_dir.join("floor_map"),
            &format!("Per-position {name} (ours, simulator)"),
            cells,
        )? {
            figures.push(format!("figures/{f}"));
        }
    }
    write_sequence_csv(&out.join(SEQUENCES_CSV), &main.evaluation)?;
    let missing: Vec<String> = FIGURE_POSITIONS_MM
        .iter()
        .filter(|(x, y)| {
            !main
                .draw0
                .sequences
                .meta
                .iter()
                .any(|m| (m.grid_x_mm - x).abs() < 1e-6 && (m.grid_y_mm - y).abs() < 1e-6)
        })
        .map(|(x, y)| format!("({x:.0}, {y:.0})"))
        .collect();
    if !missing.is_empty() {
        notes.push(format!(
            "The test set has no sequence at {}, so those figures are missing.",
            missing.join(", ")
        ));
    }
    let series: Vec<(String, Vec<f64>)> = runs
        .iter()
        .filter(|r| r.ensemble_of.is_none())
        .map(|r| (r.spec.label(), r.seeds[0].losses.clone()))
        .collect();
    for f in plots::loss_curve(
        &fig_dir.join("loss"),
        "Training loss per epoch, first training seed of each row (ours, simulator)",
        &series,
    )? {
        figures.push(format!("figures/{}", file_name(&f)));
    }
    let stopped = train
        .metas()
        .iter()
        .chain(draws.iter().flat_map(|d| d.trials.iter().map(|t| &t.meta)))
        .filter(|m| m.stopped)
        .count();
    if p.mode == "quick" {
        notes.push(format!(
            "Quick run: {} trials per training position instead of 50, {} epochs instead of 100 (learning rate halved every {} epochs instead of 25) and one training seed per row. Use `fivebar reproduce` without `--quick` for the paper's protocol.",
            p.trials_per_position, p.train.epochs, p.train.optim.lr_drop_period
        ));
    }
    notes.push("Paper numbers: a real robot (Baek 2026, section 5). Ours: the physics simulator of this project; they are a reference, not a target. The paper's model runs with the paper's hyper-parameters as they are (fixtures/train.toml), whatever it gives; nothing in that row is tuned toward the paper.".into());
    notes.push(format!(
        "Seeds: data seed {S} makes the training set (seed {S}) and test draw k (seed derive({S}, [1 + k])), as `fivebar simulate --seed {S} --test-draws {}` does, so the files in data/ are those simulate writes; a row's training seed j is the config seed for j = 0 and derive(config seed, [stream, j]) after that (src/seed.rs).",
        p.test_draws,
        S = p.data_seed
    ));
    notes.push("Table 1 shares count test sequences with RMSE strictly below each threshold; Total = (X share + Y share) / 2, which reproduces the paper's Total row from its X and Y rows.".into());
    notes.push("Sequences: each trial linearly interpolated onto 256 uniform samples over its recorded span; 12 channels as PAPER.md section 4; z-score with training-set statistics only.".into());
    if p.references.is_empty() {
        notes.push("No reference rows (physics baseline, Cramér-Rao floor) in this build's protocol (`pipeline::default_references`).".into());
    }
    times.insert("total".to_string(), started.elapsed().as_secs_f64());
    let report = Report {
        run: RunInfo {
            mode: p.mode.clone(),
            profile: p.profile_name.clone(),
            profile_stamp: p.profile.stamp(),
            train_positions: p.train_positions.len(),
            trials_per_position: p.trials_per_position,
            train_sequences: train.len(),
            test_draws: draws.len(),
            test_sequences: draws.iter().map(|d| d.trials.len()).sum(),
            test_draw_seeds: draws.iter().map(|d| d.seed).collect(),
            stopped_trials: stopped,
            epochs: p.train.epochs,
            batch_size: p.train.batch_size,
            train_seed: p.train.seed,
            data_seed: p.data_seed,
            parameters: main.parameters,
            bootstrap: *boot,
            wall_time_s: times,
        },
        headline_row: headline.spec.key.clone(),
        best_row: runs[best].spec.key.clone(),
        ours_simulator: main.evaluation.clone(),
        best_simulator: (best != head).then(|| best_run.evaluation.clone()),
        rows,
        references,
        paper_real_robot: PaperNumbers::default(),
        figures,
        notes,
    };
    report.write(out)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn test_draw_files_are_named_and_found_in_draw_order() {
        assert_eq!(test_draw_file(0), "test.safetensors");
        assert_eq!(test_draw_file(3), "test_3.safetensors");
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "test_10.safetensors",
            "test_2.safetensors",
            "test.safetensors",
            "test_0.safetensors",
            "test_x.safetensors",
            "train.safetensors",
        ] {
            std::fs::write(dir.path().join(name), b"").unwrap();
        }
        let found: Vec<String> = test_draw_files(dir.path())
            .unwrap()
            .iter()
            .map(|p| file_name(p))
            .collect();
        assert_eq!(
            found,
            [
                "test.safetensors",
                "test_2.safetensors",
                "test_10.safetensors"
            ]
        );
    }

    #[test]
    fn protocols_take_their_rows_from_one_list() {
        let full = Protocol::full();
        let quick = Protocol::quick();
        let keys = |p: &Protocol| p.rows.iter().map(|r| r.key.clone()).collect::<Vec<_>>();
        assert_eq!(
            keys(&full)[..5],
            [
                "direct-12",
                "direct-4",
                "direct-2",
                "kinematic-12",
                "kinematic-4"
            ]
        );
        // The kinematic rows train the kinematic head, on 3 seeds for 12 inputs.
        let k12 = full.rows[3].config(&full.train, 0);
        assert_eq!(k12.model.head, crate::nn::HeadKind::Kinematic);
        assert_eq!(full.rows[3].seeds, FULL_SEEDS_12);
        assert_eq!(keys(&quick), keys(&full)[..4]);
        // Table 3: every other model kind with 12 inputs, the paper's row shared.
        assert_eq!(
            keys(&full)[5..],
            [
                "cnn-bigru-12",
                "cnn-birnn-12",
                "cnn-lstm-12",
                "bilstm-12",
                "cnn-bilstm-2layer-12",
                "mlp-12",
                BEST_ROW
            ]
        );
        // The best configuration: the BiGRU with the kinematic head, on the
        // 12-input rows' seeds (set by --seeds with them).
        let best = full.rows.last().unwrap();
        let c = best.config(&full.train, 0);
        assert_eq!(c.model.head, crate::nn::HeadKind::Kinematic);
        let mut gru = crate::train::config::Arch::preset("cnn-bigru").unwrap();
        gru.head = crate::nn::HeadKind::Kinematic;
        assert_eq!(c.model, gru);
        assert_eq!(best.seeds, FULL_SEEDS_12);
        let mut two = Protocol::full();
        two.set_seeds_12(2);
        let seeds = |p: &Protocol, k: &str| p.rows.iter().find(|r| r.key == k).unwrap().seeds;
        assert_eq!(seeds(&two, BEST_ROW), 2);
        assert_eq!(seeds(&two, "direct-12"), 2);
        assert_eq!(seeds(&two, "cnn-bigru-12"), 1);
        assert_eq!(seeds(&two, "kinematic-12"), 2);
        assert_eq!(
            (seeds(&two, "direct-4"), seeds(&two, "kinematic-4")),
            (1, 1)
        );
        assert!(full.rows[0].tables.contains(&ReportTable::Table3));
        assert!(full.rows[1..5]
            .iter()
            .all(|r| !r.tables.contains(&ReportTable::Table3)));
        assert!(model_kind_row("transformer", FeatureSet::Twelve, 1).is_none());
        let gru = full.rows[5].config(&full.train, 0);
        assert_eq!(
            gru.model,
            crate::train::config::Arch::preset("cnn-bigru").unwrap()
        );
        assert_eq!(full.rows[0].seeds, FULL_SEEDS_12);
        assert!(quick.rows.iter().all(|r| r.seeds == QUICK_SEEDS));
        assert_eq!(
            (full.test_draws, quick.test_draws),
            (TEST_DRAWS, TEST_DRAWS)
        );
        assert_eq!(full.data_seed, crate::seed::DEFAULT_DATA_SEED);
        assert_eq!(headline_index(&full.rows), 0);
        full.validate().unwrap();
        quick.validate().unwrap();
        // Row configs: inputs set, seed j derived, the rest the protocol's.
        let c = full.rows[2].config(&full.train, 1);
        assert_eq!(c.data.features, FeatureSet::Two);
        assert_eq!(c.seed, crate::seed::training_seed(full.train.seed, 1));
        assert_eq!(c.epochs, full.train.epochs);
        let mut zero = Protocol::quick();
        zero.trials_per_position = 0;
        let e = zero.validate().unwrap_err().to_string();
        assert!(
            e.contains("trials per training position") && e.contains("empty"),
            "{e}"
        );
        let mut twice = Protocol::quick();
        twice.rows.push(twice.rows[0].clone());
        assert!(twice.validate().unwrap_err().to_string().contains("twice"));
    }
}
