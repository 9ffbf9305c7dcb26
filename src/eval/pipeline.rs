//! The paper's experiment end to end (PAPER.md sections 3-6): simulate (or
//! reuse) the train and test sets, train the 12-input model, evaluate it
//! (Table 1, pooled RMSE, error map, Figures 6-8), train and evaluate the 2-
//! and 4-input models (Table 2), and write the report. The CLI commands
//! `evaluate`, `ablate` and `reproduce` are thin wrappers around this module.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::data::dataset::{Sequences, TrialSource};
use crate::data::features::FeatureSet;
use crate::data::store::{DatasetKind, DatasetReader};
use crate::data::trial::RawTrial;
use crate::eval::metrics::Evaluation;
use crate::eval::paper::FIGURE_POSITIONS_MM;
use crate::eval::report::{AblationRow, PaperNumbers, Report, RunInfo};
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
        what: &'static str,
        source: crate::robot::experiment::SimError,
    },
    #[error("{context}")]
    Dataset {
        context: String,
        source: crate::data::dataset::DatasetError,
    },
    #[error("training the {inputs}-input model")]
    Train {
        inputs: usize,
        source: trainer::TrainError,
    },
    #[error("evaluating")]
    Checkpoint(#[from] crate::train::checkpoint::CheckpointError),
    #[error("figure")]
    Plot(#[from] plots::PlotError),
    #[error("report")]
    Report(#[from] crate::eval::report::ReportError),
    #[error(transparent)]
    File(#[from] crate::fsio::FileError),
    #[error("{dir}: cannot create folder")]
    Dir {
        dir: PathBuf,
        source: std::io::Error,
    },
}

fn mkdir(dir: &Path) -> Result<(), PipelineError> {
    std::fs::create_dir_all(dir).map_err(|source| PipelineError::Dir {
        dir: dir.to_path_buf(),
        source,
    })
}

/// A model's predictions on a test set, scored.
#[derive(Clone, Debug)]
pub struct Scored {
    pub evaluation: Evaluation,
    /// The test sequences (physical units) the model saw.
    pub sequences: Sequences,
    /// Predictions `(N, T, 2)`, mm.
    pub predictions: Vec<f64>,
}

/// Preprocesses `test` as the model was trained, predicts, and scores.
pub fn score(model: &mut TrainedModel, test: &[RawTrial]) -> Result<Scored, PipelineError> {
    let sequences = Sequences::from_trials(test, &model.preprocess).map_err(|source| {
        PipelineError::Dataset {
            context: "test set".into(),
            source,
        }
    })?;
    let predictions = model.predict(&sequences, EVAL_BATCH)?;
    let evaluation = Evaluation::from_predictions(
        model.preprocess.features.c_in(),
        &predictions,
        &sequences.targets,
        sequences.seq_len,
        &sequences.meta,
    );
    Ok(Scored {
        evaluation,
        sequences,
        predictions,
    })
}

/// Writes the evaluation figures into `dir`: Figures 6-8 (those of the
/// paper's three positions that are in the test set) and the error map.
/// Returns the file names written (relative to `dir`).
pub fn evaluation_figures(
    dir: &Path,
    s: &Scored,
    label: &str,
) -> Result<Vec<String>, PipelineError> {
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
    for p in plots::error_map(
        &dir.join("error_map"),
        &format!("Per-position RMSE over the test grid, {label}"),
        &s.evaluation.map,
        GRID_STEP_MM,
    )? {
        files.push(file_name(&p));
    }
    Ok(files)
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Writes the per-sequence errors as CSV.
pub fn write_sequence_csv(path: &Path, e: &Evaluation) -> Result<(), PipelineError> {
    let mut s =
        String::from("position_index,trial_index,grid_x_mm,grid_y_mm,rmse_x_mm,rmse_y_mm\n");
    for q in &e.sequences {
        s.push_str(&format!(
            "{},{},{},{},{:.6},{:.6}\n",
            q.position_index, q.trial_index, q.grid_x_mm, q.grid_y_mm, q.rmse_x_mm, q.rmse_y_mm
        ));
    }
    crate::fsio::write_atomic(path, s.as_bytes())?;
    Ok(())
}

/// Trains the model of `features` in `dir`, reusing a finished model trained
/// with the same config, or resuming a checkpoint made with it. `train` may be
/// a data-set file read a few trials at a time ([`DatasetReader`]).
pub fn train_or_reuse<S: TrialSource + ?Sized>(
    train: &S,
    cfg: &TrainConfig,
    dir: &Path,
    progress: bool,
) -> Result<(TrainedModel, f64), PipelineError> {
    let inputs = cfg.data.features.c_in();
    let model_path = dir.join(MODEL_FILE);
    if model_path.exists() {
        if let Ok(m) = TrainedModel::load(&model_path) {
            if m.config == *cfg
                && m.losses.len() == cfg.epochs
                && m.profile.as_ref() == train.profile_stamp()
            {
                return Ok((m, 0.0));
            }
        }
    }
    let resume = dir.join(CHECKPOINT_FILE).exists()
        && matches!(
            crate::train::checkpoint::Checkpoint::load(&dir.join(CHECKPOINT_FILE)).map(|c| {
                let mut same = c.trained.config.clone();
                same.epochs = cfg.epochs;
                same == *cfg
                    && c.next_epoch <= cfg.epochs
                    && c.trained.profile.as_ref() == train.profile_stamp()
            }),
            Ok(true)
        );
    let opts = TrainOptions {
        out_dir: dir.to_path_buf(),
        resume,
        progress,
        label: format!("{inputs:>2} inputs"),
    };
    let run = trainer::train(train, cfg, &opts)
        .map_err(|source| PipelineError::Train { inputs, source })?;
    Ok((run.trained, run.seconds))
}

/// Table 2: trains and scores one model per feature set with the same protocol.
/// Models go to `dir/<inputs>/`. Returns the rows and each model's scores.
pub fn ablate<S: TrialSource + ?Sized>(
    train: &S,
    test: &[RawTrial],
    cfg: &TrainConfig,
    sets: &[FeatureSet],
    dir: &Path,
    progress: bool,
    times: &mut BTreeMap<String, f64>,
) -> Result<Vec<(AblationRow, Scored, TrainedModel)>, PipelineError> {
    let mut out = Vec::new();
    for &set in sets {
        let mut c = cfg.clone();
        c.data.features = set;
        let t0 = Instant::now();
        let (mut model, _) = train_or_reuse(train, &c, &dir.join(set.to_string()), progress)?;
        times.insert(format!("train {set} inputs"), t0.elapsed().as_secs_f64());
        let t0 = Instant::now();
        let s = score(&mut model, test)?;
        times.insert(format!("evaluate {set} inputs"), t0.elapsed().as_secs_f64());
        let row = AblationRow {
            inputs: set.c_in(),
            rmse_x_mm: s.evaluation.pooled_rmse_mm[0],
            rmse_y_mm: s.evaluation.pooled_rmse_mm[1],
            final_train_loss: model.losses.last().copied(),
        };
        out.push((row, s, model));
    }
    Ok(out)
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
    /// Trials per training position (the test set has one per position, as in the paper).
    pub trials_per_position: usize,
    /// Data-set seed (the test set uses a derived one).
    pub data_seed: u64,
    /// Training configuration (its `data.features` is ignored: Table 2 sets it).
    pub train: TrainConfig,
    /// Which feature sets to train (Table 2); the 12-input one is the main model.
    pub feature_sets: Vec<FeatureSet>,
    /// Draw progress bars.
    pub progress: bool,
}

impl Protocol {
    /// The paper's full protocol: 152 x 50 training trials, 126 test trials,
    /// 100 epochs, Table 2 with 2, 4 and 12 inputs.
    pub fn full() -> Protocol {
        Protocol {
            mode: "full".into(),
            profile: Profile::paper(),
            profile_name: "paper".into(),
            train_positions: Grid::Train.positions_mm(),
            test_positions: Grid::Test.positions_mm(),
            trials_per_position: 50,
            data_seed: 2026,
            train: TrainConfig::default(),
            feature_sets: FeatureSet::ALL.to_vec(),
            progress: true,
        }
    }

    /// The quick protocol: every position of both grids, but fewer trials per
    /// training position and fewer epochs (see [`QUICK_TRIALS`], [`QUICK_EPOCHS`]).
    pub fn quick() -> Protocol {
        let mut p = Protocol::full();
        p.mode = "quick".into();
        p.trials_per_position = QUICK_TRIALS;
        p.train.epochs = QUICK_EPOCHS;
        p.train.optim.lr_drop_period = QUICK_DROP_PERIOD;
        p
    }
}

/// Quick mode: trials per training position.
pub const QUICK_TRIALS: usize = 6;
/// Quick mode: epochs.
pub const QUICK_EPOCHS: usize = 25;
/// Quick mode: the learning rate halves every this many epochs (the full
/// protocol halves it every 25 of 100 epochs; here every 10 of 25).
pub const QUICK_DROP_PERIOD: usize = 10;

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
    what: &'static str,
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
            && ds.metas().iter().all(|m| {
                m.trial_index < trials
                    && positions.get(m.position_index).is_some_and(|&(x, y)| {
                        (x - m.grid_x_mm).abs() < 1e-9 && (y - m.grid_y_mm).abs() < 1e-9
                    })
            });
        if same_grid && ds.profile() == Some(p.profile.to_toml().as_str()) {
            return Ok((ds, 0.0));
        }
    }
    let t0 = Instant::now();
    let bar = if p.progress {
        indicatif::ProgressBar::new((positions.len() * trials) as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "simulating {prefix} set [{bar:30}] {pos}/{len} trials, ETA {eta}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(what);
    let cb = |done: usize, _total: usize| bar.set_position(done as u64);
    let ds = simulate_positions(&p.profile, positions, kind, trials, seed, Some(&cb))
        .map_err(|source| PipelineError::Sim { what, source })?;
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
/// trials, training from timing a few steps.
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
        what: "probe",
        source,
    })?;
    let per_trial = t0.elapsed().as_secs_f64() / probe.max(1) as f64;
    let trials = p.train_positions.len() * p.trials_per_position + p.test_positions.len();
    let step = trainer::time_per_step(&p.train, 3)
        .map_err(|source| PipelineError::Train { inputs: 12, source })?;
    let steps = (p.train_positions.len() * p.trials_per_position) / p.train.batch_size
        * p.train.epochs
        * p.feature_sets.len();
    Ok(per_trial * trials as f64 + step * steps as f64)
}

/// Runs the whole protocol into `out`: `data/`, `runs/<inputs>/`, `figures/`,
/// `report.md`, `report.json`.
pub fn reproduce(p: &Protocol, out: &Path) -> Result<Report, PipelineError> {
    let started = Instant::now();
    mkdir(&out.join("data"))?;
    let mut times = BTreeMap::new();
    let (train, t) = data_set(
        &out.join("data/train.safetensors"),
        p,
        &p.train_positions,
        DatasetKind::Train,
        p.trials_per_position,
        p.data_seed,
        "train",
    )?;
    times.insert("simulate train".to_string(), t);
    let test_seed = crate::seed::derive(p.data_seed, &[1]);
    let (test_file, t) = data_set(
        &out.join("data/test.safetensors"),
        p,
        &p.test_positions,
        DatasetKind::Test,
        1,
        test_seed,
        "test",
    )?;
    times.insert("simulate test".to_string(), t);
    // The test set (126 trials) is read whole; the training set is streamed.
    let test = test_file.read_all().map_err(|source| PipelineError::Data {
        context: format!("reading {}", out.join("data/test.safetensors").display()),
        source,
    })?;

    let mut sets = p.feature_sets.clone();
    // The 12-input model is the paper's main one; train it first.
    sets.sort_by_key(|s| std::cmp::Reverse(s.c_in()));
    let rows = ablate(
        &train,
        &test.trials,
        &p.train,
        &sets,
        &out.join("runs"),
        p.progress,
        &mut times,
    )?;
    let main = rows
        .iter()
        .find(|(r, _, _)| r.inputs == 12)
        .or(rows.first());
    let fig_dir = out.join("figures");
    mkdir(&fig_dir)?;
    let mut figures = Vec::new();
    let mut notes = Vec::new();
    let mut parameters = 0;
    let mut ours = Evaluation::from_predictions(0, &[], &[], 1, &[]);
    if let Some((row, scored, model)) = main {
        let label = format!("{} inputs (ours, simulator)", row.inputs);
        for f in evaluation_figures(&fig_dir, scored, &label)? {
            figures.push(format!("figures/{f}"));
        }
        write_sequence_csv(&out.join("test_sequences.csv"), &scored.evaluation)?;
        parameters = model.model.num_params();
        ours = scored.evaluation.clone();
        let missing: Vec<String> = FIGURE_POSITIONS_MM
            .iter()
            .filter(|(x, y)| {
                !scored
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
    }
    let series: Vec<(String, Vec<f64>)> = rows
        .iter()
        .map(|(r, _, m)| (format!("{} inputs", r.inputs), m.losses.clone()))
        .collect();
    for f in plots::loss_curve(
        &fig_dir.join("loss"),
        "Training loss per epoch (ours, simulator)",
        &series,
    )? {
        figures.push(format!("figures/{}", file_name(&f)));
    }
    let stopped = train
        .metas()
        .iter()
        .chain(test.trials.iter().map(|t| &t.meta))
        .filter(|m| m.stopped)
        .count();
    if p.mode == "quick" {
        notes.push(format!(
            "Quick run: {} trials per training position instead of 50 and {} epochs instead of 100 (learning rate halved every {} epochs instead of 25). Use `fivebar reproduce` without `--quick` for the paper's protocol.",
            p.trials_per_position, p.train.epochs, p.train.optim.lr_drop_period
        ));
    }
    notes.push("Paper numbers: a real robot (Baek 2026, section 5). Ours: the physics simulator of this project; they are a reference, not a target.".into());
    notes.push("Table 1 shares count test sequences with RMSE strictly below each threshold; Total = (X share + Y share) / 2, which reproduces the paper's Total row from its X and Y rows.".into());
    notes.push("Sequences: each trial linearly interpolated onto 256 uniform samples over its recorded span; 12 channels as PAPER.md section 4; z-score with training-set statistics only.".into());
    times.insert("total".to_string(), started.elapsed().as_secs_f64());
    let report = Report {
        run: RunInfo {
            mode: p.mode.clone(),
            profile: p.profile_name.clone(),
            profile_stamp: p.profile.stamp(),
            train_positions: p.train_positions.len(),
            trials_per_position: p.trials_per_position,
            train_sequences: train.len(),
            test_sequences: test.trials.len(),
            stopped_trials: stopped,
            epochs: p.train.epochs,
            batch_size: p.train.batch_size,
            train_seed: p.train.seed,
            data_seed: p.data_seed,
            parameters,
            wall_time_s: times,
        },
        ours_simulator: ours,
        ours_table2: rows.iter().map(|(r, _, _)| r.clone()).collect(),
        paper_real_robot: PaperNumbers::default(),
        figures,
        notes,
    };
    report.write(out)?;
    Ok(report)
}
