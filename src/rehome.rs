//! Re-homing (the paper's future work 3, **ours**): the absolute start of a
//! robot that lost its reference, from the logs of one or more trials taken at
//! that start, by one model or an ensemble, with a calibrated 95 % region and
//! a verdict a controller can act on.
//!
//! - **One member** (a model) estimates the start (x0, y0) of a trial. A
//!   kinematic head gives its pooled estimate (the mean over time of its
//!   per-step estimates, `src/nn/kinematic.rs`); a direct head gives, per
//!   step, the start angles consistent with the predicted point and the
//!   encoders, `IK(P(t)) - dq(t)`, whose mean over time is the start's angles,
//!   FK of it the start.
//! - **An ensemble** pools its members' starts by their mean, as `fivebar
//!   evaluate` pools their predictions. Its **disagreement** is the sample
//!   standard deviation of the members' starts, per axis.
//! - **k trials** at the same start (a trial and its repetition after the robot
//!   was driven back, say) pool by the mean of their starts.
//! - **The region** is split-conformal ([`Calibration`]): an uncertainty
//!   measure u per axis, u = sqrt(floor^2 + m^2) with m the ensemble
//!   disagreement, the members' per-step spread or nothing (a constant
//!   region), and a quantile q of the scores |error| / u measured on a
//!   validation set of positions that are neither training nor test
//!   positions, for each k. The region is start +- q u per axis, and for the
//!   start point the ellipse of semi-axes q_point u. Which measure and floor
//!   is chosen on half of the validation positions (the smallest mean ellipse
//!   at 95 %), the quantiles on the other half, so the coverage is that of a
//!   held-out set. The error of k trials at one start is not k independent
//!   errors (a model's error depends on the position), so each k has its own
//!   quantile, measured on groups of k trials at one validation position.
//! - **The verdict** is `ok`, or `unreliable` with every reason: no
//!   calibration, a region wider than the caller's limit, a log outside the
//!   models' training data (its timing, force channels, torques, force peaks
//!   or travel; [`crate::data::timing::warnings`]), models trained on
//!   different profiles or robots, data of another profile.
//!
//! The members' per-step spread is kept as a diagnostic: a kinematic head's
//! loss sees only the mean of its per-step estimates, so they need not agree
//! and the spread can be large while the mean is right.

use std::borrow::{Borrow, BorrowMut};
use std::path::Path;

use crate::data::dataset::Sequences;
use crate::data::trial::RawTrial;
use crate::infer::{predict_into, InferError, Predictor};
use crate::nn::{HeadKind, KinematicParams, Workspace};
use crate::provenance::ProfileStamp;
use crate::robot::kinematics::{self, wrap_angle, Leg};

/// `format` of a calibration file.
pub const CALIBRATION_FORMAT: &str = "fivebar-rehome-calibration";
/// `version` of the calibration files this build writes and reads.
pub const CALIBRATION_VERSION: u32 = 1;
/// The coverage the region is calibrated to.
pub const LEVEL: f64 = 0.95;
/// The default limit on the region: the larger semi-axis of the start's 95 %
/// ellipse, mm, above which the verdict is `unreliable`.
pub const DEFAULT_MAX_REGION_MM: f64 = 5.0;
/// The fewest groups a quantile is computed from (with fewer, the 95 %
/// conformal quantile is the largest score or beyond it).
pub const MIN_GROUPS: usize = 40;

/// What can go wrong in a re-home.
#[derive(Debug, thiserror::Error)]
pub enum RehomeError {
    /// No model was given.
    #[error("no model: a re-home needs at least one")]
    NoModels,
    /// No trial was given.
    #[error("no trial: a re-home needs the log of at least one")]
    NoTrials,
    /// A trial without encoder samples.
    #[error("trial {trial}: the log has no encoder samples")]
    NoEncoders { trial: usize },
    /// Preprocessing or prediction failed.
    #[error("trial {trial}, model {model}: {source}")]
    Infer {
        trial: usize,
        model: String,
        #[source]
        source: Box<InferError>,
    },
    /// The models do not take the same log (another input length would be
    /// preprocessed differently; that is fine) or one has no start estimate.
    #[error("model {model}: {message}")]
    Model { model: String, message: String },
    /// An estimate is NaN or infinite.
    #[error("trial {trial}: the start estimate is not finite")]
    NonFinite { trial: usize },
    /// A calibration file that does not fit (other models, format, content).
    #[error("calibration {name}: {message}")]
    Calibration { name: String, message: String },
}

/// One model of a re-home: the predictor, its name and the fingerprint of its
/// file (FNV-1a 64 of the bytes, which a calibration names).
#[derive(Clone, Debug)]
pub struct Member {
    pub name: String,
    pub fingerprint: u64,
    pub predictor: Predictor,
}

impl Member {
    /// A member from a model file's bytes (`name` names it in messages).
    pub fn from_bytes(bytes: &[u8], name: &Path) -> Result<Member, InferError> {
        Ok(Member {
            name: name.display().to_string(),
            fingerprint: crate::provenance::fnv1a64(bytes),
            predictor: Predictor::from_bytes(bytes, name)?,
        })
    }

    /// Reads a model file.
    pub fn load(path: &Path) -> Result<Member, InferError> {
        let bytes = crate::fsio::read(path).map_err(crate::nn::weights::WeightsError::from)?;
        Member::from_bytes(&bytes, path)
    }

    /// The fingerprint as a calibration file writes it.
    pub fn fingerprint_hex(&self) -> String {
        format!("{:016x}", self.fingerprint)
    }

    /// The robot the member's start is in: its kinematic head's, or the paper
    /// profile's for a direct head (which carries none).
    pub fn robot(&self) -> (KinematicParams, bool) {
        match self.predictor.model.cfg.kinematic {
            Some(k) => (k, true),
            None => (KinematicParams::default(), false),
        }
    }
}

/// One member's start of one trial.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MemberStart {
    /// (x0, y0), mm.
    pub start_mm: [f64; 2],
    /// RMS spread over time of the per-step estimates, mm.
    pub spread_mm: [f64; 2],
}

/// The member's start of `trial` (see the module docs), in `ws` (a workspace
/// for B = 1 of the member's predictor).
pub fn member_start(
    m: &mut Member,
    ws: &mut Workspace<f32>,
    trial: &RawTrial,
) -> Result<MemberStart, InferError> {
    let (k, _) = m.robot();
    let p = &mut m.predictor;
    let seqs = Sequences::from_trials(std::slice::from_ref(trial), &p.preprocess)?;
    let xy = predict_into(&mut p.model, &p.normaliser, &p.preprocess, &seqs, ws)?;
    match p.model.cfg.head {
        HeadKind::Kinematic => {
            let c = ws.kinematic().ok_or(InferError::NonFinitePrediction {
                sequence: 0,
                step: 0,
            })?;
            Ok(MemberStart {
                start_mm: [c.start_mm[0], c.start_mm[1]],
                spread_mm: [c.spread_mm[0], c.spread_mm[1]],
            })
        }
        HeadKind::Direct => {
            let g = &k.geometry;
            let wm = k.working_mode;
            let t = seqs.seq_len;
            let mut est = Vec::with_capacity(t);
            for s in 0..t {
                let pt = [xy[2 * s] * 1e-3, xy[2 * s + 1] * 1e-3];
                let (t1, _) = kinematics::leg_angle_smooth(g, pt, Leg::Left, wm.s1);
                let (t4, _) = kinematics::leg_angle_smooth(g, pt, Leg::Right, wm.s2);
                est.push([t1 - seqs.dq[2 * s], t4 - seqs.dq[2 * s + 1]]);
            }
            // Mean of the angles relative to the first estimate (no 2 pi jumps).
            let mut q0 = [0.0; 2];
            let mut sd = [0.0; 2];
            for c in 0..2 {
                let r = est[0][c];
                let d: Vec<f64> = est.iter().map(|e| wrap_angle(e[c] - r)).collect();
                let mean = d.iter().sum::<f64>() / t as f64;
                let var = d.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / t as f64;
                q0[c] = r + mean;
                sd[c] = var.sqrt();
            }
            let (start, j) = k.position_mm(q0);
            let sm = |r: usize| ((j[r][0] * sd[0]).powi(2) + (j[r][1] * sd[1]).powi(2)).sqrt();
            Ok(MemberStart {
                start_mm: start,
                spread_mm: [sm(0), sm(1)],
            })
        }
    }
}

/// The ensemble's start of one trial.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialStart {
    /// Each member's start, mm.
    pub members_mm: Vec<[f64; 2]>,
    /// Their mean, mm.
    pub start_mm: [f64; 2],
    /// The sample standard deviation of the members' starts, mm (0 for one).
    pub disagreement_mm: [f64; 2],
    /// The RMS over members of their per-step spreads, mm.
    pub spread_mm: [f64; 2],
    /// enc1, enc2 at t = 0, rad.
    pub encoder_at_start_rad: [f64; 2],
    /// Where the trial lies outside a member's training data (each sentence
    /// once).
    pub warnings: Vec<String>,
}

/// The ensemble's start of `trial` (`index` names it in errors).
pub fn trial_start<M: BorrowMut<Member>>(
    members: &mut [M],
    trial: &RawTrial,
    index: usize,
) -> Result<TrialStart, RehomeError> {
    if members.is_empty() {
        return Err(RehomeError::NoModels);
    }
    if trial.enc1.is_empty() || trial.enc2.is_empty() {
        return Err(RehomeError::NoEncoders { trial: index });
    }
    let mut starts = Vec::with_capacity(members.len());
    let mut spread2 = [0.0; 2];
    let mut warnings: Vec<String> = Vec::new();
    for m in members.iter_mut() {
        let m = m.borrow_mut();
        let mut ws = m.predictor.workspace(1);
        let s = member_start(m, &mut ws, trial).map_err(|e| RehomeError::Infer {
            trial: index,
            model: m.name.clone(),
            source: Box::new(e),
        })?;
        if s.start_mm
            .iter()
            .chain(&s.spread_mm)
            .any(|v| !v.is_finite())
        {
            return Err(RehomeError::NonFinite { trial: index });
        }
        starts.push(s.start_mm);
        for (acc, v) in spread2.iter_mut().zip(s.spread_mm) {
            *acc += v * v;
        }
        for w in m.predictor.timing_warnings(trial) {
            if !warnings.contains(&w) {
                warnings.push(w);
            }
        }
    }
    let n = starts.len() as f64;
    let mean = mean2(starts.iter().copied());
    let mut sd = [0.0; 2];
    for c in 0..2 {
        if starts.len() > 1 {
            let ss: f64 = starts.iter().map(|s| (s[c] - mean[c]).powi(2)).sum();
            sd[c] = (ss / (n - 1.0)).sqrt();
        }
    }
    Ok(TrialStart {
        members_mm: starts,
        start_mm: mean,
        disagreement_mm: sd,
        spread_mm: [(spread2[0] / n).sqrt(), (spread2[1] / n).sqrt()],
        encoder_at_start_rad: [trial.enc1[0], trial.enc2[0]],
        warnings,
    })
}

/// What the region's uncertainty measure m is (u = sqrt(floor^2 + m^2)).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Measure {
    /// None: the region has the same size everywhere.
    Constant,
    /// The ensemble's disagreement (needs at least two members).
    Disagreement,
    /// The members' per-step spread.
    Spread,
}

impl Measure {
    /// Every measure, in the order a calibration tries them.
    pub const ALL: [Measure; 3] = [Measure::Constant, Measure::Disagreement, Measure::Spread];

    /// m of one trial, mm.
    pub fn of(self, t: &TrialStart) -> [f64; 2] {
        match self {
            Measure::Constant => [0.0; 2],
            Measure::Disagreement => t.disagreement_mm,
            Measure::Spread => t.spread_mm,
        }
    }

    /// Its name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Measure::Constant => "constant",
            Measure::Disagreement => "disagreement",
            Measure::Spread => "spread",
        }
    }
}

impl std::fmt::Display for Measure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The quantiles of the scores for k trials at one start.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quantile {
    /// Trials pooled.
    pub k: usize,
    /// Groups of k trials the quantiles were computed from.
    pub groups: usize,
    /// Of |error x| / u_x and |error y| / u_y.
    pub axis: [f64; 2],
    /// Of the point score sqrt((e_x / u_x)^2 + (e_y / u_y)^2).
    pub point: f64,
}

/// A model a calibration was made for.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibratedModel {
    /// The file as named when calibrating.
    pub name: String,
    /// FNV-1a 64 of its bytes, hex.
    pub fingerprint: String,
}

/// One (measure, floor) a calibration compared, on the selection half.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Candidate {
    pub measure: Measure,
    pub floor_mm: [f64; 2],
    /// The floor as a multiple of the measure's median (none for the constant
    /// region).
    pub relative_floor: Option<f64>,
    /// The mean area of the start's 95 % ellipse for one trial, mm^2.
    pub mean_area_mm2: f64,
    /// The mean larger semi-axis of that ellipse, mm.
    pub mean_radius_mm: f64,
}

/// Where the validation trials came from.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationInfo {
    /// The files, as named.
    pub files: Vec<String>,
    /// Validation positions (starts) and trials.
    pub positions: usize,
    pub trials: usize,
    /// Positions used to choose the measure (the rest gave the quantiles).
    pub selection_positions: usize,
    /// The simulator profile of the data, if simulated.
    pub profile: Option<ProfileStamp>,
}

/// A calibration of the re-home region of one set of models (a JSON file,
/// `fivebar calibrate`); see the module docs.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    pub format: String,
    pub version: u32,
    /// The coverage the quantiles are for.
    pub level: f64,
    /// The models, in any order.
    pub models: Vec<CalibratedModel>,
    pub measure: Measure,
    /// The floor of u per axis, mm.
    pub floor_mm: [f64; 2],
    /// For k = 1, 2, ...: ascending in k, k = 1 first.
    pub quantiles: Vec<Quantile>,
    pub validation: ValidationInfo,
    /// What the choice of measure compared.
    pub candidates: Vec<Candidate>,
    /// The record of the models' training data the checks used (their
    /// first's; a paper-profile file that predates it gets the profile's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<crate::data::timing::DataRecord>,
}

/// A validation (or test) trial with its known start.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelledStart {
    /// Trials with the same key started at the same position.
    pub position: usize,
    pub truth_mm: [f64; 2],
    pub start: TrialStart,
}

/// The ⌈(n + 1) level⌉-th smallest of `scores` (the split-conformal quantile),
/// `None` when that is beyond n.
pub fn conformal_quantile(scores: &[f64], level: f64) -> Option<f64> {
    let n = scores.len();
    let rank = ((n as f64 + 1.0) * level).ceil() as usize;
    if rank == 0 || rank > n {
        return None;
    }
    let mut s = scores.to_vec();
    s.sort_by(f64::total_cmp);
    Some(s[rank - 1])
}

/// u of a group of trials: sqrt(floor^2 + mean over the trials of m^2).
fn group_u(measure: Measure, floor: [f64; 2], trials: &[&TrialStart]) -> [f64; 2] {
    let mut u = [0.0; 2];
    for c in 0..2 {
        let m2 = trials.iter().map(|t| measure.of(t)[c].powi(2)).sum::<f64>() / trials.len() as f64;
        u[c] = (floor[c] * floor[c] + m2).sqrt();
    }
    u
}

/// The mean of points (x, y); NaN for none.
fn mean2(points: impl ExactSizeIterator<Item = [f64; 2]>) -> [f64; 2] {
    let n = points.len() as f64;
    let s = points.fold([0.0; 2], |a, p| [a[0] + p[0], a[1] + p[1]]);
    [s[0] / n, s[1] / n]
}

/// The mean of the trials' starts.
fn group_start(trials: &[&TrialStart]) -> [f64; 2] {
    mean2(trials.iter().map(|t| t.start_mm))
}

/// Groups of k trials at one position: per position (in order of first
/// appearance), consecutive disjoint runs of k of its trials.
pub fn groups(trials: &[LabelledStart], k: usize) -> Vec<Vec<&LabelledStart>> {
    let mut order: Vec<usize> = Vec::new();
    let mut by: std::collections::BTreeMap<usize, Vec<&LabelledStart>> = Default::default();
    for t in trials {
        let e = by.entry(t.position).or_default();
        if e.is_empty() {
            order.push(t.position);
        }
        e.push(t);
    }
    let mut out = Vec::new();
    for p in order {
        for c in by[&p].chunks_exact(k.max(1)) {
            out.push(c.to_vec());
        }
    }
    out
}

/// The true start of a group: the mean of its trials' (simulated trials at one
/// grid point differ by the profile's start error, 0.05 mm in the paper's).
pub fn group_truth(g: &[&LabelledStart]) -> [f64; 2] {
    mean2(g.iter().map(|t| t.truth_mm))
}

/// The scores (x, y, point) of a group: |error| / u.
fn scores(measure: Measure, floor: [f64; 2], g: &[&LabelledStart]) -> [f64; 3] {
    let ts: Vec<&TrialStart> = g.iter().map(|t| &t.start).collect();
    let u = group_u(measure, floor, &ts);
    let s = group_start(&ts);
    let truth = group_truth(g);
    let ex = (s[0] - truth[0]).abs() / u[0];
    let ey = (s[1] - truth[1]).abs() / u[1];
    [ex, ey, ex.hypot(ey)]
}

/// The quantiles of `groups` for `measure` and `floor`.
fn quantiles_of(
    measure: Measure,
    floor: [f64; 2],
    groups: &[Vec<&LabelledStart>],
    k: usize,
    level: f64,
) -> Option<Quantile> {
    let sc: Vec<[f64; 3]> = groups.iter().map(|g| scores(measure, floor, g)).collect();
    let q = |i: usize| conformal_quantile(&sc.iter().map(|s| s[i]).collect::<Vec<_>>(), level);
    Some(Quantile {
        k,
        groups: groups.len(),
        axis: [q(0)?, q(1)?],
        point: q(2)?,
    })
}

/// Candidates whose mean ellipse area is within this fraction of the smallest
/// count as the same size (see [`calibrate`]).
pub const TIE_AREA: f64 = 0.05;

/// The floors a calibration tries for a measure, as multiples of the
/// measure's median on the selection half (per axis).
pub const FLOOR_FACTORS: [f64; 7] = [0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0];

/// Calibrates the region of `members` on validation trials (see the module
/// docs): the measure and floor with the smallest mean one-trial ellipse on
/// the selection half (every other position, from the first; among those
/// within [`TIE_AREA`] of it, the smallest floor relative to its measure), the quantiles
/// for every k with at least [`MIN_GROUPS`] groups on the other half
/// (`only`: try that measure alone).
pub fn calibrate<M: Borrow<Member>>(
    members: &[M],
    trials: &[LabelledStart],
    mut validation: ValidationInfo,
    only: Option<Measure>,
) -> Result<Calibration, String> {
    let mut order: Vec<usize> = Vec::new();
    for t in trials {
        if !order.contains(&t.position) {
            order.push(t.position);
        }
    }
    if order.len() < 2 * MIN_GROUPS {
        return Err(format!(
            "{} validation positions: at least {} are needed ({} to choose the measure, {} for the quantiles)",
            order.len(),
            2 * MIN_GROUPS,
            MIN_GROUPS,
            MIN_GROUPS
        ));
    }
    let selection: Vec<usize> = order.iter().step_by(2).copied().collect();
    let (sel, cal): (Vec<LabelledStart>, Vec<LabelledStart>) = trials
        .iter()
        .cloned()
        .partition(|t| selection.contains(&t.position));
    let sel_groups = groups(&sel, 1);
    let median = |measure: Measure, c: usize| {
        let v: Vec<f64> = sel.iter().map(|t| measure.of(&t.start)[c]).collect();
        conformal_quantile(&v, 0.5).unwrap_or(0.0)
    };
    let mut candidates = Vec::new();
    for measure in Measure::ALL {
        if only.is_some_and(|m| m != measure) {
            continue;
        }
        let floors: Vec<[f64; 2]> = match measure {
            Measure::Constant => vec![[1.0, 1.0]],
            Measure::Disagreement if members.len() < 2 => continue,
            _ => {
                let med = [median(measure, 0), median(measure, 1)];
                if med.iter().any(|m| !(m.is_finite() && *m > 0.0)) {
                    continue;
                }
                FLOOR_FACTORS
                    .iter()
                    .map(|f| [f * med[0], f * med[1]])
                    .collect()
            }
        };
        for floor in floors {
            let Some(q) = quantiles_of(measure, floor, &sel_groups, 1, LEVEL) else {
                continue;
            };
            let (mut area, mut radius) = (0.0, 0.0);
            for g in &sel_groups {
                let u = group_u(measure, floor, &[&g[0].start]);
                area += std::f64::consts::PI * q.point * q.point * u[0] * u[1];
                radius += q.point * u[0].max(u[1]);
            }
            let n = sel_groups.len() as f64;
            candidates.push(Candidate {
                measure,
                relative_floor: match measure {
                    Measure::Constant => None,
                    _ => Some(floor[0] / median(measure, 0)),
                },
                floor_mm: floor,
                mean_area_mm2: area / n,
                mean_radius_mm: radius / n,
            });
        }
    }
    let smallest = candidates
        .iter()
        .map(|c| c.mean_area_mm2)
        .min_by(f64::total_cmp)
        .ok_or("no uncertainty measure could be calibrated")?;
    // Within TIE_AREA of the smallest, the candidate whose region follows its
    // measure most (the smallest floor relative to the measure; a constant
    // region last): a region that grows where the models' measure grows is
    // the one that can flag an input unlike the validation data, and the
    // validation data cannot tell candidates of about the same size apart.
    let best = candidates
        .iter()
        .filter(|c| c.mean_area_mm2 <= smallest * (1.0 + TIE_AREA))
        .min_by(|a, b| {
            let r = |c: &Candidate| c.relative_floor.unwrap_or(f64::INFINITY);
            r(a).total_cmp(&r(b))
        })
        .ok_or("no uncertainty measure could be calibrated")?
        .clone();
    let mut quantiles = Vec::new();
    for k in 1.. {
        let g = groups(&cal, k);
        if g.len() < MIN_GROUPS {
            break;
        }
        match quantiles_of(best.measure, best.floor_mm, &g, k, LEVEL) {
            Some(q) => quantiles.push(q),
            None => break,
        }
    }
    if quantiles.is_empty() {
        return Err(format!(
            "the quantile half has fewer than {MIN_GROUPS} trials"
        ));
    }
    validation.selection_positions = selection.len();
    Ok(Calibration {
        format: CALIBRATION_FORMAT.into(),
        version: CALIBRATION_VERSION,
        level: LEVEL,
        models: members
            .iter()
            .map(|m| CalibratedModel {
                name: m.borrow().name.clone(),
                fingerprint: m.borrow().fingerprint_hex(),
            })
            .collect(),
        record: members
            .first()
            .and_then(|m| m.borrow().predictor.timing.clone()),
        measure: best.measure,
        floor_mm: best.floor_mm,
        quantiles,
        validation,
        candidates,
    })
}

impl Calibration {
    /// Parses a calibration file's text (`name` names it in errors) and checks
    /// its format and content.
    pub fn from_json(text: &str, name: &str) -> Result<Calibration, RehomeError> {
        let bad = |message: String| RehomeError::Calibration {
            name: name.into(),
            message,
        };
        let c: Calibration =
            serde_json::from_str(text).map_err(|e| bad(format!("not a calibration file: {e}")))?;
        if c.format != CALIBRATION_FORMAT {
            return Err(bad(format!(
                "format {:?}, expected {CALIBRATION_FORMAT:?}",
                c.format
            )));
        }
        if c.version != CALIBRATION_VERSION {
            return Err(bad(format!(
                "version {} is not supported (this build reads {CALIBRATION_VERSION})",
                c.version
            )));
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if c.quantiles.is_empty()
            || c.quantiles.iter().enumerate().any(|(i, q)| {
                q.k != i + 1 || !q.axis.iter().all(|&v| positive(v)) || !positive(q.point)
            })
            || !c.floor_mm.iter().all(|&v| v.is_finite() && v >= 0.0)
            || (c.measure == Measure::Constant && !c.floor_mm.iter().all(|&v| positive(v)))
        {
            return Err(bad(
                "its quantiles (k = 1, 2, ... in order, positive) or floors are malformed".into(),
            ));
        }
        Ok(c)
    }

    /// Reads a calibration file.
    pub fn load(path: &Path) -> Result<Calibration, RehomeError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| RehomeError::Calibration {
            name: name.clone(),
            message: format!("reading it: {e}"),
        })?;
        Calibration::from_json(&text, &name)
    }

    /// Refuses members that are not the calibrated models (by fingerprint,
    /// in any order).
    pub fn check_members<M: Borrow<Member>>(
        &self,
        members: &[M],
        name: &str,
    ) -> Result<(), RehomeError> {
        let mut want: Vec<&str> = self.models.iter().map(|m| m.fingerprint.as_str()).collect();
        let mut have: Vec<String> = members
            .iter()
            .map(|m| m.borrow().fingerprint_hex())
            .collect();
        want.sort_unstable();
        have.sort_unstable();
        if want != have {
            let names: Vec<&str> = self.models.iter().map(|m| m.name.as_str()).collect();
            return Err(RehomeError::Calibration {
                name: name.into(),
                message: format!(
                    "it was made for other models ({}); these are {}",
                    names.join(", "),
                    members
                        .iter()
                        .map(|m| m.borrow().name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            });
        }
        Ok(())
    }

    /// Gives members whose file has no record of its training data, or one
    /// without its input ranges, the record the calibration was made with
    /// (`fivebar calibrate` fills a paper-profile file's from the profile),
    /// so the checks are the same wherever the calibration goes.
    pub fn fill_records<M: BorrowMut<Member>>(&self, members: &mut [M]) {
        let Some(r) = &self.record else { return };
        for m in members.iter_mut() {
            let p = &mut m.borrow_mut().predictor;
            if p.timing.as_ref().is_none_or(|t| t.inputs.is_none()) {
                p.timing = Some(r.clone());
            }
        }
    }

    /// The quantiles for k trials: k's own, or the largest calibrated k's
    /// (the error shrinks with k, so that region is the larger one) and false.
    pub fn quantile(&self, k: usize) -> (&Quantile, bool) {
        match self.quantiles.get(k.max(1) - 1) {
            Some(q) => (q, true),
            None => (self.quantiles.last().unwrap_or(&self.quantiles[0]), false),
        }
    }

    /// The region of the pooled start of `trials` (see the module docs).
    pub fn region(&self, trials: &[&TrialStart]) -> Region {
        let (q, own) = self.quantile(trials.len());
        let u = group_u(self.measure, self.floor_mm, trials);
        Region {
            level: self.level,
            half_width_mm: [q.axis[0] * u[0], q.axis[1] * u[1]],
            ellipse_mm: [q.point * u[0], q.point * u[1]],
            theta_half_width_rad: [0.0; 2],
            calibrated_k: q.k,
            what: format!(
                "split-conformal {:.0} % region from the calibration's validation set: start +- q u per axis, \
                 the start inside the ellipse of semi-axes q_point u, u = sqrt(floor^2 + m^2) with m the {}{}",
                100.0 * self.level,
                match self.measure {
                    Measure::Constant => "nothing (a constant region)",
                    Measure::Disagreement => "ensemble's disagreement (sample standard deviation of the members' starts)",
                    Measure::Spread => "members' per-step spread",
                },
                if own {
                    String::new()
                } else {
                    format!(
                        "; calibrated for up to k = {} trials, so the region of {} is that of {} (larger than its own)",
                        q.k,
                        trials.len(),
                        q.k
                    )
                }
            ),
        }
    }
}

/// A calibrated region around a start.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Region {
    /// Its coverage on the validation set's held-out half.
    pub level: f64,
    /// Per axis: the start within +- this, mm.
    pub half_width_mm: [f64; 2],
    /// The start point within the ellipse of these semi-axes (x, y), mm.
    pub ellipse_mm: [f64; 2],
    /// The per-axis box mapped to theta1, theta4 through the inverse Jacobian
    /// at the start (the box's exact projection), rad.
    pub theta_half_width_rad: [f64; 2],
    /// The k whose quantiles were used.
    pub calibrated_k: usize,
    /// What it is.
    pub what: String,
}

/// Whether a controller may use the answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    Ok,
    Unreliable,
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Verdict::Ok => "ok",
            Verdict::Unreliable => "unreliable",
        })
    }
}

/// The limits of the verdict.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// The larger semi-axis of the start's ellipse, mm.
    pub max_region_mm: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_region_mm: DEFAULT_MAX_REGION_MM,
        }
    }
}

/// A restored reference.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Rehomed {
    pub verdict: Verdict,
    /// Why `unreliable` (empty for `ok`).
    pub reasons: Vec<String>,
    /// Whether the region reaches beyond the limit (one of the reasons).
    pub region_too_wide: bool,
    /// "kinematic", "direct" or "mixed".
    pub head: String,
    pub models: usize,
    pub trials: usize,
    /// Absolute start (x, y), mm: the mean over trials of the members' mean.
    pub start_mm: [f64; 2],
    /// Absolute motor angles theta1, theta4 at t = 0, rad, in (-pi, pi].
    pub theta_rad: [f64; 2],
    /// `None` without a calibration.
    pub region: Option<Region>,
    /// Per trial: enc1, enc2 at t = 0, rad.
    pub encoder_at_start_rad: Vec<[f64; 2]>,
    /// Per trial: offsets to add to its enc1, enc2 to get theta1, theta4, rad.
    pub encoder_offsets_rad: Vec<[f64; 2]>,
    /// Per trial: the ensemble's start, mm.
    pub trial_starts_mm: Vec<[f64; 2]>,
    /// Per member: its start, the mean over trials, mm.
    pub member_starts_mm: Vec<[f64; 2]>,
    /// RMS over trials of the ensemble disagreement, mm.
    pub disagreement_mm: [f64; 2],
    /// RMS over trials of the members' per-step spread (a diagnostic), mm.
    pub spread_mm: [f64; 2],
    pub working_mode: String,
    pub assembly_mode: String,
}

/// Re-homes from `trials`, all taken at one unknown start, with `members`
/// (checked against `calibration` when given; `data_profile`: the trials'
/// simulator profile, if known). Errors only where no answer exists; every
/// doubt about the answer is a reason of an `unreliable` verdict.
pub fn rehome<M: BorrowMut<Member>>(
    members: &mut [M],
    trials: &[RawTrial],
    calibration: Option<(&Calibration, &str)>,
    data_profile: Option<&ProfileStamp>,
    limits: Limits,
) -> Result<Rehomed, RehomeError> {
    if members.is_empty() {
        return Err(RehomeError::NoModels);
    }
    if trials.is_empty() {
        return Err(RehomeError::NoTrials);
    }
    if let Some((c, name)) = calibration {
        c.check_members(members, name)?;
        c.fill_records(members);
    }
    let starts: Vec<TrialStart> = trials
        .iter()
        .enumerate()
        .map(|(i, t)| trial_start(members, t, i))
        .collect::<Result<_, _>>()?;
    let refs: Vec<&TrialStart> = starts.iter().collect();
    assess(
        members,
        &refs,
        calibration.map(|c| c.0),
        data_profile,
        limits,
    )
}

/// The answer and verdict of [`rehome`] from the trials' starts (computed
/// once when many groups of them are scored).
pub fn assess<M: Borrow<Member>>(
    members: &[M],
    starts: &[&TrialStart],
    calibration: Option<&Calibration>,
    data_profile: Option<&ProfileStamp>,
    limits: Limits,
) -> Result<Rehomed, RehomeError> {
    if members.is_empty() {
        return Err(RehomeError::NoModels);
    }
    if starts.is_empty() {
        return Err(RehomeError::NoTrials);
    }
    let refs = starts;
    let start = group_start(refs);
    let mut reasons = Vec::new();
    let (k, from_model) = members[0].borrow().robot();
    if members
        .iter()
        .any(|m| m.borrow().robot().0.geometry != k.geometry)
        || members.iter().any(|m| {
            let r = m.borrow().robot().0;
            r.working_mode != k.working_mode || r.assembly_mode != k.assembly_mode
        })
    {
        reasons.push("the models describe different robots (geometry or modes)".to_string());
    }
    let profiles: Vec<Option<&ProfileStamp>> = members
        .iter()
        .map(|m| m.borrow().predictor.profile.as_ref())
        .collect();
    if profiles.iter().any(|p| *p != profiles[0]) {
        reasons.push("the models were trained on data of different simulator profiles".into());
    }
    if let (Some(d), Some(Some(m))) = (data_profile, profiles.first()) {
        if d != *m {
            reasons.push(format!(
                "the log was simulated with profile {d}, the models trained on {m}"
            ));
        }
    }
    for (i, s) in starts.iter().enumerate() {
        for w in &s.warnings {
            reasons.push(if starts.len() > 1 {
                format!("trial {}: {w}", i + 1)
            } else {
                w.clone()
            });
        }
    }
    let (q0, ji) = k.start_angles(start);
    let region = calibration.map(|c| {
        let mut r = c.region(refs);
        // rad/m -> rad/mm.
        for (row, h) in r.theta_half_width_rad.iter_mut().enumerate() {
            *h = 1e-3
                * (ji[row][0].abs() * r.half_width_mm[0] + ji[row][1].abs() * r.half_width_mm[1]);
        }
        r
    });
    let mut region_too_wide = false;
    match &region {
        None => reasons.push(
            "no calibration: the uncertainty of the answer is not known (make one with `fivebar calibrate`)"
                .into(),
        ),
        Some(r) => {
            let radius = r.ellipse_mm[0].max(r.ellipse_mm[1]);
            if radius.is_nan() || radius > limits.max_region_mm {
                region_too_wide = true;
                reasons.push(format!(
                    "the {:.0} % region reaches {radius:.2} mm from the estimate, beyond the limit of {:.2} mm",
                    100.0 * r.level,
                    limits.max_region_mm
                ));
            }
        }
    }
    let theta = [wrap_angle(q0[0]), wrap_angle(q0[1])];
    if start.iter().chain(&theta).any(|v| !v.is_finite()) {
        return Err(RehomeError::NonFinite { trial: 0 });
    }
    let heads: Vec<HeadKind> = members
        .iter()
        .map(|m| m.borrow().predictor.model.cfg.head)
        .collect();
    let head = if heads.iter().all(|h| *h == HeadKind::Kinematic) {
        "kinematic"
    } else if heads.iter().all(|h| *h == HeadKind::Direct) {
        if from_model {
            "direct"
        } else {
            "direct (robot: the paper profile's; a direct-head model carries no geometry)"
        }
    } else {
        "mixed"
    };
    let rms = |f: &dyn Fn(&TrialStart) -> [f64; 2], c: usize| {
        (starts.iter().map(|s| f(s)[c].powi(2)).sum::<f64>() / starts.len() as f64).sqrt()
    };
    let member_starts_mm = (0..members.len())
        .map(|m| mean2(starts.iter().map(|s| s.members_mm[m])))
        .collect();
    Ok(Rehomed {
        verdict: if reasons.is_empty() {
            Verdict::Ok
        } else {
            Verdict::Unreliable
        },
        reasons,
        region_too_wide,
        head: head.into(),
        models: members.len(),
        trials: starts.len(),
        start_mm: start,
        theta_rad: theta,
        region,
        encoder_at_start_rad: starts.iter().map(|s| s.encoder_at_start_rad).collect(),
        encoder_offsets_rad: starts
            .iter()
            .map(|s| {
                [
                    wrap_angle(theta[0] - s.encoder_at_start_rad[0]),
                    wrap_angle(theta[1] - s.encoder_at_start_rad[1]),
                ]
            })
            .collect(),
        trial_starts_mm: starts.iter().map(|s| s.start_mm).collect(),
        member_starts_mm,
        disagreement_mm: [
            rms(&|s| s.disagreement_mm, 0),
            rms(&|s| s.disagreement_mm, 1),
        ],
        spread_mm: [rms(&|s| s.spread_mm, 0), rms(&|s| s.spread_mm, 1)],
        working_mode: k.working_mode.to_string(),
        assembly_mode: k.assembly_mode.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_conformal_quantile_is_the_ceil_n_plus_1_level_th_smallest() {
        let s: Vec<f64> = (1..=19).rev().map(f64::from).collect();
        // (19 + 1) 0.95 = 19: the largest.
        assert_eq!(conformal_quantile(&s, 0.95), Some(19.0));
        // 18 scores: rank 19 is beyond them, no finite quantile.
        assert_eq!(conformal_quantile(&s[1..], 0.95), None);
        let s: Vec<f64> = (1..=99).map(f64::from).collect();
        assert_eq!(conformal_quantile(&s, 0.95), Some(95.0));
        assert_eq!(conformal_quantile(&s, 0.5), Some(50.0));
        assert_eq!(conformal_quantile(&[], 0.95), None);
    }

    fn start(x: f64, d: f64) -> TrialStart {
        TrialStart {
            members_mm: vec![[x - d, 0.0], [x + d, 0.0]],
            start_mm: [x, 0.0],
            disagreement_mm: [d * std::f64::consts::SQRT_2, 0.0],
            spread_mm: [0.0; 2],
            encoder_at_start_rad: [0.0; 2],
            warnings: Vec::new(),
        }
    }

    #[test]
    fn groups_are_disjoint_runs_of_k_trials_at_one_position() {
        let t: Vec<LabelledStart> = [0, 1, 0, 0, 1, 2]
            .iter()
            .enumerate()
            .map(|(i, &p)| LabelledStart {
                position: p,
                truth_mm: [i as f64, 0.0],
                start: start(i as f64, 0.0),
            })
            .collect();
        let g = groups(&t, 2);
        // Position 0 has 3 trials (one run of 2), 1 has 2, 2 has 1 (none).
        let idx: Vec<Vec<f64>> = g
            .iter()
            .map(|g| g.iter().map(|t| t.truth_mm[0]).collect())
            .collect();
        assert_eq!(idx, vec![vec![0.0, 2.0], vec![1.0, 4.0]]);
        assert_eq!(group_truth(&g[1]), [2.5, 0.0]);
        assert_eq!(groups(&t, 1).len(), 6);
        assert!(groups(&t, 4).is_empty());
    }

    #[test]
    fn a_region_is_q_times_u_and_k_beyond_the_calibration_takes_its_largest() {
        let q = |k, v| Quantile {
            k,
            groups: 100,
            axis: [v, v],
            point: 2.0 * v,
        };
        let cal = Calibration {
            format: CALIBRATION_FORMAT.into(),
            version: CALIBRATION_VERSION,
            level: LEVEL,
            models: Vec::new(),
            measure: Measure::Disagreement,
            floor_mm: [3.0, 1.0],
            quantiles: vec![q(1, 1.0), q(2, 0.5)],
            validation: ValidationInfo {
                files: Vec::new(),
                positions: 0,
                trials: 0,
                selection_positions: 0,
                profile: None,
            },
            candidates: Vec::new(),
            record: None,
        };
        let a = start(0.0, 4.0 / std::f64::consts::SQRT_2);
        // u_x = sqrt(3^2 + 4^2) = 5, u_y = 1.
        let r = cal.region(&[&a]);
        assert!((r.half_width_mm[0] - 5.0).abs() < 1e-12 && r.half_width_mm[1] == 1.0);
        assert!((r.ellipse_mm[0] - 10.0).abs() < 1e-12);
        assert_eq!(r.calibrated_k, 1);
        let r = cal.region(&[&a, &a, &a]);
        assert_eq!(r.calibrated_k, 2);
        assert!((r.half_width_mm[0] - 2.5).abs() < 1e-12);
        assert!(r.what.contains("calibrated for up to k = 2"), "{}", r.what);
        // A file whose quantiles skip a k is refused.
        let mut bad = cal.clone();
        bad.quantiles[1].k = 3;
        let text = serde_json::to_string(&bad).unwrap();
        let e = Calibration::from_json(&text, "c.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.json") && e.contains("malformed"), "{e}");
        let e = Calibration::from_json("{}", "c.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a calibration file"), "{e}");
    }
}
