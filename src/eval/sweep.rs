//! The payload x torque robustness study (the paper's future work 2):
//! `fivebar sweep`.
//!
//! A condition is the base profile (revision 2 by default) with its payload
//! mass and command torque set to one pair of the sweep's values; nothing else
//! changes. For each condition the study simulates a training set and test
//! draws (the same data seed for every condition, so the noise and the
//! per-trial draws are common to all: differences between conditions are the
//! physics, not the luck of the draw), and scores
//! - the **default model**, trained once on the base profile: how far a model
//!   carries to a robot it was not trained on;
//! - the **own model**, trained on the condition itself: what the condition
//!   allows a model of this kind to learn (for the base condition it is the
//!   default model);
//! - the **mixed model**, trained once on a training set that takes each trial
//!   (position p, trial i) from condition `(p * trials + i) mod conditions`, as
//!   large as one condition's: one model for every payload and torque;
//! - the condition's **floor**: the pooled Cramér-Rao bound on the start
//!   position over the test grid ([`default_floor`], `fivebar floor`).
//!
//! Jobs and shards: the conditions in order (payload-major) and then the mixed
//! model are the jobs; `--shard i/N` runs jobs `j` with `j mod N == i`. A job
//! writes `conditions/<name>/result.json` (or `mixed/result.json`) atomically
//! when it is done and is skipped when that file exists with the same spec;
//! training inside a job resumes from its checkpoint. `merge` reads every
//! job's result and writes `sweep.md`, `sweep.json` and the heat maps; it
//! refuses while a job's result is missing, naming it. Every job simulates
//! what it needs itself (deterministic), so shards need no shared files but
//! their results. Every condition job needs the default model: a shard
//! trains it (or reuses it) in `default/model/`; shards sharing one folder
//! find its run-folder lock held and wait for the shard that trains it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::data::dataset::{PrepareError, TrialSource};
use crate::data::store::{DatasetKind, DatasetReader};
use crate::data::trial::RawTrial;
use crate::eval::{self, simulated_set, PipelineError};
use crate::provenance::ProfileStamp;
use crate::robot::experiment::{simulate_trial, Grid};
use crate::robot::profile::Profile;
use crate::stats::{Bootstrap, Evaluation};
use crate::train::checkpoint::TrainedModel;
use crate::train::config::TrainConfig;

/// The floor of a profile, (x, y) mm, if the build computes one.
pub(crate) type FloorFn =
    fn(&Profile) -> Result<[f64; 2], Box<dyn std::error::Error + Send + Sync>>;

/// Why a sweep could not run.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("sweep: {what}")]
    Spec { what: String },
    #[error("condition {condition}: the profile is invalid")]
    Profile {
        condition: String,
        #[source]
        source: crate::robot::profile::ProfileError,
    },
    #[error("condition {condition}: simulating trial {trial} of position {position}")]
    Sim {
        condition: String,
        position: usize,
        trial: usize,
        #[source]
        source: crate::robot::experiment::SimError,
    },
    #[error("{job}")]
    Pipeline {
        job: String,
        // Boxed: the pipeline's errors are large and every result carries
        // the size of the largest variant.
        #[source]
        source: Box<PipelineError>,
    },
    #[error("condition {condition}: the floor")]
    Floor {
        condition: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("reading {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: crate::fsio::FileError,
    },
    #[error("{path}: cannot serialise ({message})")]
    Serialise { path: PathBuf, message: String },
    #[error("{path}: not a sweep result ({message})")]
    Parse { path: PathBuf, message: String },
    #[error("merge: {missing} job(s) have no result yet ({names}); run their shards first")]
    Missing { missing: usize, names: String },
    #[error("writing {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: crate::fsio::FileError,
    },
    #[error("drawing the heat maps")]
    Plot(#[from] crate::plot::FigureError),
}

/// One payload and torque pair.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Condition {
    pub payload_kg: f64,
    pub torque_nm: f64,
}

fn num(x: f64) -> String {
    let s = format!("{x:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

impl Condition {
    /// Its folder name, e.g. `payload-1.6kg_torque-2nm`.
    pub fn name(&self) -> String {
        format!(
            "payload-{}kg_torque-{}nm",
            num(self.payload_kg),
            num(self.torque_nm)
        )
    }

    /// `base` with this payload mass and command torque.
    pub fn profile(&self, base: &Profile) -> Result<Profile, SweepError> {
        let mut p = base.clone();
        p.payload.mass_kg = self.payload_kg;
        p.drive.command_torque_nm = self.torque_nm;
        p.validate().map_err(|source| SweepError::Profile {
            condition: self.name(),
            source,
        })?;
        Ok(p)
    }
}

/// What a sweep runs.
#[derive(Clone, Debug)]
pub struct SweepSpec {
    /// "quick" or "full".
    pub mode: String,
    pub payloads_kg: Vec<f64>,
    pub torques_nm: Vec<f64>,
    /// The profile the conditions change (and the default model trains on).
    pub base: Profile,
    pub data_seed: u64,
    /// Trials per training position.
    pub trials_per_position: usize,
    /// Test draws per condition.
    pub test_draws: usize,
    /// The training config of every model (the paper's 12-input model by default).
    pub train: TrainConfig,
    pub train_positions: Vec<(f64, f64)>,
    pub test_positions: Vec<(f64, f64)>,
    pub bootstrap: Bootstrap,
    pub progress: bool,
    /// The floor per condition, if the build has one.
    pub floor: Option<FloorFn>,
}

/// Test draws per condition in quick mode (full: [`eval::TEST_DRAWS`]).
pub(crate) const QUICK_TEST_DRAWS: usize = 1;

impl SweepSpec {
    /// The full protocol for these values: the paper's (152 x 50 training
    /// trials, 100 epochs, 5 test draws).
    pub fn full(payloads_kg: Vec<f64>, torques_nm: Vec<f64>) -> SweepSpec {
        let p = eval::Protocol::full();
        SweepSpec {
            mode: "full".into(),
            payloads_kg,
            torques_nm,
            base: p.profile,
            data_seed: p.data_seed,
            trials_per_position: p.trials_per_position,
            test_draws: p.test_draws,
            train: p.train,
            train_positions: Grid::Train.positions_mm(),
            test_positions: Grid::Test.positions_mm(),
            bootstrap: p.bootstrap,
            progress: true,
            floor: default_floor(),
        }
    }

    /// `reproduce --quick`'s training (6 trials per position, 25 epochs) and one
    /// test draw per condition.
    pub fn quick(payloads_kg: Vec<f64>, torques_nm: Vec<f64>) -> SweepSpec {
        let q = eval::Protocol::quick();
        SweepSpec {
            mode: "quick".into(),
            trials_per_position: q.trials_per_position,
            test_draws: QUICK_TEST_DRAWS,
            train: q.train,
            ..SweepSpec::full(payloads_kg, torques_nm)
        }
    }

    /// The conditions, payload-major.
    pub fn conditions(&self) -> Vec<Condition> {
        self.payloads_kg
            .iter()
            .flat_map(|&payload_kg| {
                self.torques_nm.iter().map(move |&torque_nm| Condition {
                    payload_kg,
                    torque_nm,
                })
            })
            .collect()
    }

    /// Checks the values and the config.
    pub fn validate(&self) -> Result<(), SweepError> {
        let bad = |what: String| Err(SweepError::Spec { what });
        if self.payloads_kg.is_empty() || self.torques_nm.is_empty() {
            return bad("at least one payload and one torque are needed".into());
        }
        for (what, values) in [("payload", &self.payloads_kg), ("torque", &self.torques_nm)] {
            for (i, v) in values.iter().enumerate() {
                if !v.is_finite() || *v < 0.0 || (what == "torque" && *v == 0.0) {
                    return bad(format!("{what} value {v} is not a valid {what}"));
                }
                if values[..i].iter().any(|o| num(*o) == num(*v)) {
                    return bad(format!("{what} value {v} appears twice"));
                }
            }
        }
        if self.trials_per_position == 0 || self.test_draws == 0 {
            return bad("trials per position and test draws must be at least 1".into());
        }
        self.train.validate("sweep").map_err(|e| SweepError::Spec {
            what: e.to_string(),
        })?;
        for c in self.conditions() {
            c.profile(&self.base)?;
        }
        Ok(())
    }

    /// What makes a job's result valid for this spec (compared on resume).
    fn key(&self) -> String {
        let cfg = serde_json::to_string(&self.train).unwrap_or_default();
        format!(
            "{}|{}|{}|{}|{}|{}|{:016x}",
            self.base.stamp(),
            self.data_seed,
            self.trials_per_position,
            self.test_draws,
            self.train_positions.len(),
            self.test_positions.len(),
            crate::provenance::fnv1a64(cfg.as_bytes())
        )
    }
}

/// The floor of a condition: the pooled Cramér-Rao bound on the start
/// position over the paper's test grid (`crate::floor::pooled_floor`).
pub fn default_floor() -> Option<FloorFn> {
    Some(|p| Ok(crate::floor::pooled_floor(p, &crate::floor::FloorOptions::default())?.pooled_mm))
}

/// A model's score on one condition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Pooled RMSE [X, Y], mm.
    pub rmse_mm: [f64; 2],
    /// Its 95 % bootstrap interval over the test sequences.
    pub rmse_ci95_mm: [[f64; 2]; 2],
    pub sequences: usize,
}

impl Score {
    fn of(e: &Evaluation) -> Score {
        Score {
            rmse_mm: e.pooled_rmse_mm,
            rmse_ci95_mm: e.pooled_rmse_ci95_mm,
            sequences: e.sequences.len(),
        }
    }
}

/// A finished condition job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConditionResult {
    pub condition: Condition,
    pub profile: ProfileStamp,
    /// The spec the result was made under.
    pub spec: String,
    /// Trials the watchdog stopped (training set and test draws).
    pub stopped_trials: usize,
    pub train_sequences: usize,
    pub default_model: Score,
    pub own_model: Score,
    /// Whether the own model is the default model (the base condition).
    pub own_is_default: bool,
    pub own_final_train_loss: Option<f64>,
    pub own_seconds_per_epoch: Option<f64>,
    /// The floor (x, y), mm, if computed.
    pub floor_mm: Option<[f64; 2]>,
    pub seconds: BTreeMap<String, f64>,
}

/// The finished mixed-model job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MixedResult {
    pub spec: String,
    pub train_sequences: usize,
    pub final_train_loss: Option<f64>,
    pub seconds_per_epoch: Option<f64>,
    /// Its score on each condition, in condition order.
    pub scores: Vec<(Condition, Score)>,
    /// On every condition's test draws together.
    pub pooled: Score,
    pub seconds: BTreeMap<String, f64>,
}

/// A job of the sweep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Job {
    Condition(usize),
    Mixed,
}

/// The jobs in order: every condition, then the mixed model.
pub fn jobs(spec: &SweepSpec) -> Vec<Job> {
    let mut j: Vec<Job> = (0..spec.conditions().len()).map(Job::Condition).collect();
    j.push(Job::Mixed);
    j
}

/// Shard `index` of `count`: the jobs `j` with `j mod count == index`.
pub fn shard(all: &[Job], index: usize, count: usize) -> Vec<Job> {
    all.iter()
        .enumerate()
        .filter(|(j, _)| count > 0 && j % count == index)
        .map(|(_, job)| *job)
        .collect()
}

fn condition_dir(out: &Path, c: &Condition) -> PathBuf {
    out.join("conditions").join(c.name())
}

const RESULT: &str = "result.json";

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, SweepError> {
    let bytes = crate::fsio::read(path).map_err(|source| SweepError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|e| SweepError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<(), SweepError> {
    let text = serde_json::to_string_pretty(v).map_err(|e| SweepError::Serialise {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    crate::fsio::write_atomic(path, text.as_bytes()).map_err(|source| SweepError::Write {
        path: path.to_path_buf(),
        source,
    })
}

fn pipe(job: &str) -> impl Fn(PipelineError) -> SweepError + '_ {
    move |source| SweepError::Pipeline {
        job: job.to_string(),
        source: Box::new(source),
    }
}

/// A condition's (or the base's) training set and test draws, simulated into
/// `dir/data/` or reused.
fn condition_data(
    spec: &SweepSpec,
    profile: &Profile,
    dir: &Path,
    job: &str,
) -> Result<(DatasetReader, Vec<Vec<RawTrial>>), SweepError> {
    let data = dir.join("data");
    std::fs::create_dir_all(&data).map_err(|e| SweepError::Write {
        path: data.clone(),
        source: crate::fsio::FileError {
            path: data.clone(),
            source: e,
        },
    })?;
    let (train, _) = simulated_set(
        &data.join("train.safetensors"),
        profile,
        spec.progress,
        &spec.train_positions,
        DatasetKind::Train,
        spec.trials_per_position,
        crate::seed::train_set_seed(spec.data_seed),
        &format!("{job} train"),
    )
    .map_err(pipe(job))?;
    let mut draws = Vec::new();
    for k in 0..spec.test_draws {
        let path = data.join(eval::test_draw_file(k));
        let (reader, _) = simulated_set(
            &path,
            profile,
            spec.progress,
            &spec.test_positions,
            DatasetKind::Test,
            1,
            crate::seed::test_draw_seed(spec.data_seed, k),
            &format!("{job} test draw {k}"),
        )
        .map_err(pipe(job))?;
        let ds = reader.read_all().map_err(|source| SweepError::Pipeline {
            job: job.to_string(),
            source: Box::new(PipelineError::Data {
                context: format!("reading {}", path.display()),
                source,
            }),
        })?;
        draws.push(ds.trials);
    }
    Ok((train, draws))
}

fn evaluate(
    model: &mut TrainedModel,
    draws: &[Vec<RawTrial>],
    spec: &SweepSpec,
    job: &str,
) -> Result<Evaluation, SweepError> {
    let refs: Vec<&[RawTrial]> = draws.iter().map(Vec::as_slice).collect();
    let (e, _) = eval::score_draws(model, &refs, &spec.bootstrap).map_err(pipe(job))?;
    Ok(e)
}

/// The default model: trained on the base profile in `out/default/` (or reused).
fn default_model(spec: &SweepSpec, out: &Path) -> Result<(TrainedModel, Option<f64>), SweepError> {
    let dir = out.join("default");
    let (train, _) = condition_data(spec, &spec.base, &dir, "default model")?;
    let mut told = false;
    loop {
        match eval::train_or_reuse(
            &train,
            &spec.train,
            &dir.join("model"),
            spec.progress,
            "sweep: default model",
        ) {
            // Shards sharing one output folder: another shard trains the
            // default model; wait for it and reuse (or resume) its model.
            Err(PipelineError::Train { source, .. })
                if matches!(
                    *source,
                    crate::train::trainer::TrainError::Lock(crate::runlock::LockError::Held { .. })
                ) =>
            {
                if !told {
                    eprintln!("sweep: {source}; waiting for it");
                    told = true;
                }
                std::thread::sleep(std::time::Duration::from_secs(10));
            }
            r => return r.map_err(pipe("default model")),
        }
    }
}

/// Runs one condition job (or skips it when its result is there).
fn run_condition(
    spec: &SweepSpec,
    out: &Path,
    index: usize,
    default: &mut Option<(TrainedModel, Option<f64>)>,
) -> Result<ConditionResult, SweepError> {
    let c = spec.conditions()[index];
    let dir = condition_dir(out, &c);
    let result_path = dir.join(RESULT);
    let key = spec.key();
    let profile = c.profile(&spec.base)?;
    if let Ok(mut r) = read_json::<ConditionResult>(&result_path) {
        if r.spec == key && r.condition == c {
            // A result without a floor (made by a build without one) gets it here.
            if let (None, Some(f)) = (r.floor_mm, spec.floor) {
                let t0 = Instant::now();
                r.floor_mm = Some(f(&profile).map_err(|source| SweepError::Floor {
                    condition: c.name(),
                    source,
                })?);
                r.seconds.insert("floor".into(), t0.elapsed().as_secs_f64());
                write_json(&result_path, &r)?;
            }
            return Ok(r);
        }
    }
    let job = format!("condition {}", c.name());
    let mut seconds = BTreeMap::new();
    let t0 = Instant::now();
    let (train, draws) = condition_data(spec, &profile, &dir, &job)?;
    seconds.insert("simulate".into(), t0.elapsed().as_secs_f64());
    if default.is_none() {
        let t0 = Instant::now();
        *default = Some(default_model(spec, out)?);
        seconds.insert("default model".into(), t0.elapsed().as_secs_f64());
    }
    let Some((dm, default_spe)) = default.as_mut() else {
        return Err(SweepError::Spec {
            what: "the default model is missing".into(),
        });
    };
    let t0 = Instant::now();
    let default_eval = evaluate(dm, &draws, spec, &job)?;
    let own_is_default = profile.stamp() == spec.base.stamp();
    let (own_eval, loss, spe) = if own_is_default {
        (
            default_eval.clone(),
            dm.losses.last().copied(),
            *default_spe,
        )
    } else {
        let (mut own, spe) = eval::train_or_reuse(
            &train,
            &spec.train,
            &dir.join("model"),
            spec.progress,
            &format!("sweep: {}", c.name()),
        )
        .map_err(pipe(&job))?;
        seconds.insert("train own".into(), t0.elapsed().as_secs_f64());
        (
            evaluate(&mut own, &draws, spec, &job)?,
            own.losses.last().copied(),
            spe,
        )
    };
    let floor_mm = match spec.floor {
        Some(f) => {
            let t0 = Instant::now();
            let v = f(&profile).map_err(|source| SweepError::Floor {
                condition: c.name(),
                source,
            })?;
            seconds.insert("floor".into(), t0.elapsed().as_secs_f64());
            Some(v)
        }
        None => None,
    };
    let stopped = train.metas().iter().filter(|m| m.stopped).count()
        + draws.iter().flatten().filter(|t| t.meta.stopped).count();
    let r = ConditionResult {
        condition: c,
        profile: profile.stamp(),
        spec: key,
        stopped_trials: stopped,
        train_sequences: train.len(),
        default_model: Score::of(&default_eval),
        own_model: Score::of(&own_eval),
        own_is_default,
        own_final_train_loss: loss,
        own_seconds_per_epoch: spe,
        floor_mm,
        seconds,
    };
    write_json(&result_path, &r)?;
    Ok(r)
}

/// The mixed training set (see the module docs), labelled with a stamp of
/// its own.
struct Mixed {
    trials: Vec<RawTrial>,
    stamp: ProfileStamp,
}

impl TrialSource for Mixed {
    fn trial_count(&self) -> usize {
        self.trials.len()
    }
    fn profile_stamp(&self) -> Option<&ProfileStamp> {
        Some(&self.stamp)
    }
    fn for_each_trial(
        &self,
        f: &mut dyn FnMut(usize, &RawTrial) -> Result<(), crate::data::dataset::DatasetError>,
    ) -> Result<(), PrepareError> {
        self.trials.for_each_trial(f)
    }
}

fn mixed_set(spec: &SweepSpec, profiles: &[Profile]) -> Result<Mixed, SweepError> {
    use rayon::prelude::*;
    let conditions = spec.conditions();
    let n = profiles.len();
    let tpp = spec.trials_per_position;
    let seed = crate::seed::train_set_seed(spec.data_seed);
    let jobs: Vec<(usize, usize)> = (0..spec.train_positions.len())
        .flat_map(|p| (0..tpp).map(move |t| (p, t)))
        .collect();
    let trials = jobs
        .par_iter()
        .map(|&(p, t)| {
            let c = (p * tpp + t) % n;
            simulate_trial(&profiles[c], p, t, spec.train_positions[p], seed).map_err(|source| {
                SweepError::Sim {
                    condition: conditions[c].name(),
                    position: p,
                    trial: t,
                    source,
                }
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let hashes: Vec<String> = profiles.iter().map(|p| p.stamp().hash).collect();
    Ok(Mixed {
        trials,
        stamp: ProfileStamp {
            name: format!("{} mixed over {} sweep conditions", spec.base.name, n),
            revision: spec.base.revision,
            hash: format!(
                "{:016x}",
                crate::provenance::fnv1a64(hashes.join(",").as_bytes())
            ),
        },
    })
}

fn run_mixed(spec: &SweepSpec, out: &Path) -> Result<MixedResult, SweepError> {
    let dir = out.join("mixed");
    let result_path = dir.join(RESULT);
    let key = spec.key();
    if let Ok(r) = read_json::<MixedResult>(&result_path) {
        if r.spec == key && r.scores.len() == spec.conditions().len() {
            return Ok(r);
        }
    }
    let job = "mixed model";
    let mut seconds = BTreeMap::new();
    let conditions = spec.conditions();
    let profiles: Vec<Profile> = conditions
        .iter()
        .map(|c| c.profile(&spec.base))
        .collect::<Result<_, _>>()?;
    let t0 = Instant::now();
    let set = mixed_set(spec, &profiles)?;
    seconds.insert("simulate".into(), t0.elapsed().as_secs_f64());
    let t0 = Instant::now();
    let (mut model, spe) = eval::train_or_reuse(
        &set,
        &spec.train,
        &dir.join("model"),
        spec.progress,
        "sweep: mixed model",
    )
    .map_err(pipe(job))?;
    seconds.insert("train".into(), t0.elapsed().as_secs_f64());
    let t0 = Instant::now();
    let mut scores = Vec::new();
    let mut all = Vec::new();
    for (i, (c, p)) in conditions.iter().zip(&profiles).enumerate() {
        let (_, draws) = condition_data(spec, p, &condition_dir(out, c), job)?;
        let e = evaluate(&mut model, &draws, spec, job)?;
        // Keep each condition's sequences apart in the pooled score.
        all.extend(e.sequences.iter().cloned().map(|mut s| {
            s.test_draw += i * spec.test_draws;
            s
        }));
        scores.push((*c, Score::of(&e)));
    }
    let pooled = Evaluation::from_sequences(model.preprocess.features.c_in(), all, &spec.bootstrap);
    seconds.insert("evaluate".into(), t0.elapsed().as_secs_f64());
    let r = MixedResult {
        spec: key,
        train_sequences: set.trials.len(),
        final_train_loss: model.losses.last().copied(),
        seconds_per_epoch: spe,
        scores,
        pooled: Score::of(&pooled),
        seconds,
    };
    write_json(&result_path, &r)?;
    Ok(r)
}

/// Runs `jobs` of `spec` into `out` (finished ones are kept).
pub fn run(spec: &SweepSpec, out: &Path, jobs: &[Job]) -> Result<(), SweepError> {
    spec.validate()?;
    let mut default = None;
    for job in jobs {
        match *job {
            Job::Condition(i) => {
                run_condition(spec, out, i, &mut default)?;
            }
            Job::Mixed => {
                run_mixed(spec, out)?;
            }
        }
    }
    Ok(())
}

/// The merged study.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepReport {
    pub mode: String,
    pub base_profile: ProfileStamp,
    pub data_seed: u64,
    pub trials_per_position: usize,
    pub test_draws: usize,
    pub epochs: usize,
    pub payloads_kg: Vec<f64>,
    pub torques_nm: Vec<f64>,
    pub conditions: Vec<ConditionResult>,
    pub mixed: MixedResult,
    pub figures: Vec<String>,
}

/// Reads every job's result under `out` and writes `sweep.md`, `sweep.json`
/// and the heat maps (`figures/sweep_rmse.{svg,png}`).
pub fn merge(spec: &SweepSpec, out: &Path) -> Result<SweepReport, SweepError> {
    spec.validate()?;
    let key = spec.key();
    let mut missing = Vec::new();
    let mut conditions = Vec::new();
    for c in spec.conditions() {
        match read_json::<ConditionResult>(&condition_dir(out, &c).join(RESULT)) {
            Ok(r) if r.spec == key => conditions.push(r),
            _ => missing.push(c.name()),
        }
    }
    let mixed = match read_json::<MixedResult>(&out.join("mixed").join(RESULT)) {
        Ok(r) if r.spec == key => Some(r),
        _ => {
            missing.push("mixed".into());
            None
        }
    };
    let Some(mixed) = mixed.filter(|_| missing.is_empty()) else {
        return Err(SweepError::Missing {
            missing: missing.len(),
            names: missing.join(", "),
        });
    };
    let figures = heat_maps(spec, out, &conditions, &mixed)?;
    let report = SweepReport {
        mode: spec.mode.clone(),
        base_profile: spec.base.stamp(),
        data_seed: spec.data_seed,
        trials_per_position: spec.trials_per_position,
        test_draws: spec.test_draws,
        epochs: spec.train.epochs,
        payloads_kg: spec.payloads_kg.clone(),
        torques_nm: spec.torques_nm.clone(),
        conditions,
        mixed,
        figures,
    };
    write_json(&out.join("sweep.json"), &report)?;
    let md = markdown(&report);
    crate::fsio::write_atomic(&out.join("sweep.md"), md.as_bytes()).map_err(|source| {
        SweepError::Write {
            path: out.join("sweep.md"),
            source,
        }
    })?;
    Ok(report)
}

fn heat_maps(
    spec: &SweepSpec,
    out: &Path,
    conditions: &[ConditionResult],
    mixed: &MixedResult,
) -> Result<Vec<String>, SweepError> {
    let fig = out.join("figures");
    std::fs::create_dir_all(&fig).map_err(|e| SweepError::Write {
        path: fig.clone(),
        source: crate::fsio::FileError {
            path: fig.clone(),
            source: e,
        },
    })?;
    let mut panels: Vec<(String, Vec<Option<f64>>)> = Vec::new();
    for axis in 0..2 {
        let a = ["X", "Y"][axis];
        panels.push((
            format!("default model, RMSE {a}"),
            conditions
                .iter()
                .map(|r| Some(r.default_model.rmse_mm[axis]))
                .collect(),
        ));
        panels.push((
            format!("own model, RMSE {a}"),
            conditions
                .iter()
                .map(|r| Some(r.own_model.rmse_mm[axis]))
                .collect(),
        ));
        panels.push((
            format!("mixed model, RMSE {a}"),
            mixed
                .scores
                .iter()
                .map(|(_, s)| Some(s.rmse_mm[axis]))
                .collect(),
        ));
        panels.push((
            format!("floor {a}"),
            conditions
                .iter()
                .map(|r| r.floor_mm.map(|f| f[axis]))
                .collect(),
        ));
    }
    let files = crate::plot::eval::condition_heat_maps(
        &fig.join("sweep_rmse"),
        &format!(
            "Pooled RMSE per payload x torque condition, mm ({} sweep, ours, simulator)",
            spec.mode
        ),
        &spec.payloads_kg,
        &spec.torques_nm,
        &panels,
    )?;
    Ok(files
        .iter()
        .filter_map(|f| f.file_name())
        .map(|n| format!("figures/{}", n.to_string_lossy()))
        .collect())
}

fn ci(s: &Score, axis: usize) -> String {
    format!(
        "{:.2} [{:.2}, {:.2}]",
        s.rmse_mm[axis], s.rmse_ci95_mm[axis][0], s.rmse_ci95_mm[axis][1]
    )
}

/// The table of a merged sweep.
pub(crate) fn markdown(r: &SweepReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Payload x torque sweep ({} protocol, ours, simulator)\n",
        r.mode
    );
    let _ = writeln!(
        s,
        "Base profile {}; each condition changes the payload mass and the command torque only. {} trials per training position, {} epochs, {} test draw(s) of the 126 test positions per condition, data seed {} for every condition. Pooled RMSE in mm with 95 % bootstrap intervals over the test sequences; X then Y.\n",
        r.base_profile, r.trials_per_position, r.epochs, r.test_draws, r.data_seed
    );
    let _ = writeln!(
        s,
        "| payload (kg) | torque (N m) | default model X | default model Y | own model X | own model Y | mixed model X | mixed model Y | floor X | floor Y | stopped trials |\n|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for (c, (_, m)) in r.conditions.iter().zip(&r.mixed.scores) {
        let floor = |a: usize| c.floor_mm.map_or("-".into(), |f| format!("{:.5}", f[a]));
        let own = |a: usize| {
            if c.own_is_default {
                format!("{} (= default)", ci(&c.own_model, a))
            } else {
                ci(&c.own_model, a)
            }
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            num(c.condition.payload_kg),
            num(c.condition.torque_nm),
            ci(&c.default_model, 0),
            ci(&c.default_model, 1),
            own(0),
            own(1),
            ci(m, 0),
            ci(m, 1),
            floor(0),
            floor(1),
            c.stopped_trials
        );
    }
    let _ = writeln!(
        s,
        "\nMixed model over every condition's test draws together: X {}, Y {} ({} training sequences, each trial from one condition in turn).\n",
        ci(&r.mixed.pooled, 0),
        ci(&r.mixed.pooled, 1),
        r.mixed.train_sequences
    );
    let _ = writeln!(
        s,
        "Default model: trained once on the base profile. Own model: trained on the condition. Mixed model: one model trained on all conditions mixed. Floor: the Cramér-Rao bound on the start position of the condition (`fivebar floor`), where the build has it.\n"
    );
    for f in r.figures.iter().filter(|f| f.ends_with(".png")) {
        let _ = writeln!(s, "![{f}]({f})\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conditions_names_and_shards() {
        let s = SweepSpec::quick(vec![0.8, 1.6, 3.2], vec![1.5, 2.0, 2.5]);
        s.validate().unwrap();
        let c = s.conditions();
        assert_eq!(c.len(), 9);
        assert_eq!(c[0].name(), "payload-0.8kg_torque-1.5nm");
        assert_eq!(c[4].name(), "payload-1.6kg_torque-2nm");
        let all = jobs(&s);
        assert_eq!(all.len(), 10);
        let mut seen: Vec<Job> = (0..3).flat_map(|i| shard(&all, i, 3)).collect();
        assert_eq!(seen.len(), all.len());
        seen.dedup();
        assert_eq!(seen.len(), all.len());
        assert_eq!(shard(&all, 0, 3)[1], Job::Condition(3));
        assert!(shard(&all, 2, 3).contains(&Job::Condition(8)));
        // The base condition's profile is the base.
        assert_eq!(c[4].profile(&s.base).unwrap().stamp(), s.base.stamp());
        assert_ne!(c[0].profile(&s.base).unwrap().stamp(), s.base.stamp());
    }

    #[test]
    fn bad_values_are_refused() {
        for (p, t, want) in [
            (vec![], vec![2.0], "at least one"),
            (vec![1.6, 1.6], vec![2.0], "twice"),
            (vec![-1.0], vec![2.0], "payload value -1"),
            (vec![1.6], vec![0.0], "torque value 0"),
            (vec![f64::NAN], vec![2.0], "payload value NaN"),
        ] {
            let e = SweepSpec::quick(p, t).validate().unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
    }
}
