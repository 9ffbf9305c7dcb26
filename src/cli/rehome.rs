//! `fivebar rehome`: the absolute reference of a robot that lost it (the
//! paper's future work 3), from the log of one trial.
//!
//! The model estimates the start (x0, y0); the start's inverse kinematics
//! gives the absolute motor angles theta1(0), theta4(0), and the offsets
//! `theta_abs(0) - enc(0)` added to the encoder readings restore the absolute
//! reference: theta_abs(t) = enc(t) + offset.
//!
//! - Kinematic head: the start is the head's pooled estimate (the mean over
//!   time of the per-step start estimates, `src/nn/kinematic.rs`).
//! - Direct head: every predicted step P(t) gives a start consistent with the
//!   encoders, q0(t) = IK(P(t)) - dq(t); their mean over time is the start's
//!   angles, FK of it the start.
//!
//! The uncertainty is the RMS spread over time of those per-step estimates
//! (the start in mm for the kinematic head, mapped to joint angles through
//! the inverse Jacobian; the angles for the direct head, mapped to mm
//! through the Jacobian), and so it measures how much the steps agree. That
//! is not an error bar: a model that is consistently wrong has a small
//! spread, and the kinematic head's loss sees only the mean of its per-step
//! estimates, so they need not agree (on the simulated trial of
//! `tests/rehome.rs` their spread in x was 41 mm with the mean 0.9 mm off). The error to expect is the model's test RMSE (from `evaluate`),
//! which the model file does not carry.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::Serialize;

use crate::data::dataset::Sequences;
use crate::data::trial::RawTrial;
use crate::infer::{predict_into, Predictor};
use crate::nn::{HeadKind, KinematicParams};
use crate::robot::kinematics::{self, wrap_angle, Leg};

/// Arguments of `fivebar rehome`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar rehome --model runs/kinematic/model.safetensors --input lost_reference.csv\n  fivebar rehome --model runs/kinematic/model.safetensors --input lost_reference.csv --json\n\n\
The log is one trial as a CSV file with columns time,tau1,tau4,Fx,Fy,enc1,enc2 (x and y may\n\
be absent: they are not used). Prints the absolute start, theta1 and theta4 at t = 0 and the\n\
offsets to add to the encoder readings, with the spread of the model's per-step estimates."
)]
pub struct RehomeArgs {
    /// Trained model (model.safetensors from `fivebar train`).
    #[arg(long)]
    pub model: PathBuf,
    /// The log of one trial (CSV; a data set of one trial also reads).
    #[arg(long)]
    pub input: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// How the log names and scales its columns.
    #[command(flatten)]
    pub log: super::logs::LogArgs,
}

/// The spread of the per-step estimates (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Spread {
    /// Of the start (x, y), mm.
    pub start_mm: [f64; 2],
    /// Of theta1, theta4 at t = 0, rad.
    pub theta_rad: [f64; 2],
    /// What the numbers are.
    pub what: String,
}

/// The restored reference.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Rehome {
    /// "kinematic" or "direct".
    pub head: String,
    /// How the start was obtained.
    pub method: String,
    /// Absolute start (x, y), mm.
    pub start_mm: [f64; 2],
    /// Absolute motor angles theta1, theta4 at t = 0, rad, in (-pi, pi].
    pub theta_rad: [f64; 2],
    /// The encoder readings at t = 0 (enc1, enc2), rad.
    pub encoder_at_start_rad: [f64; 2],
    /// Offsets to add to enc1, enc2 to get theta1, theta4, rad.
    pub encoder_offsets_rad: [f64; 2],
    /// The uncertainty, with what it is.
    pub uncertainty: Spread,
    /// The working and assembly modes the angles are in.
    pub working_mode: String,
    pub assembly_mode: String,
}

/// The robot of a model: its kinematic head's, or the paper profile's for a
/// direct-head model (which carries none).
fn robot_of(p: &Predictor) -> (KinematicParams, bool) {
    match p.model.cfg.kinematic {
        Some(k) => (k, true),
        None => (KinematicParams::default(), false),
    }
}

/// Restores the reference of `trial` (its first sequence) with the model `p`.
pub fn rehome(p: &mut Predictor, trial: &RawTrial) -> anyhow::Result<Rehome> {
    if trial.enc1.is_empty() || trial.enc2.is_empty() {
        bail!("the log has no encoder samples");
    }
    let seqs = Sequences::from_trials(std::slice::from_ref(trial), &p.preprocess)
        .context("preprocessing the log")?;
    let mut ws = p.workspace(1);
    let xy = predict_into(&mut p.model, &p.normaliser, &p.preprocess, &seqs, &mut ws)
        .context("predicting")?;
    let (k, from_model) = robot_of(p);
    let enc0 = [trial.enc1[0], trial.enc2[0]];
    let t = seqs.seq_len;
    let (head, method, start, q0, spread) = match p.model.cfg.head {
        HeadKind::Kinematic => {
            let c = ws
                .kinematic()
                .context("the kinematic head kept no start estimate")?;
            let start = [c.start_mm[0], c.start_mm[1]];
            let s = [c.spread_mm[0], c.spread_mm[1]];
            let (q0, ji) = k.start_angles(start);
            // rad/m -> rad/mm; x and y spreads combined as independent.
            let sq = |r: usize| {
                ((ji[r][0] * 1e-3 * s[0]).powi(2) + (ji[r][1] * 1e-3 * s[1]).powi(2)).sqrt()
            };
            (
                "kinematic",
                "the kinematic head's start estimate (mean over time of its per-step estimates)",
                start,
                q0,
                Spread {
                    start_mm: s,
                    theta_rad: [sq(0), sq(1)],
                    what: "RMS spread over time of the per-step start estimates before pooling \
                           (mm), mapped to joint angles through the inverse Jacobian at the start. \
                           The loss sees only their mean, so the steps need not agree and this \
                           spread can be large while the mean is right: a consistency indicator, \
                           not the error to expect (that is the model's test RMSE from \
                           `fivebar evaluate`)"
                        .into(),
                },
            )
        }
        HeadKind::Direct => {
            // Per step: the start angles consistent with P(t) and the encoders.
            let g = &k.geometry;
            let wm = k.working_mode;
            let mut est = Vec::with_capacity(t);
            for s in 0..t {
                let pt = [xy[2 * s] * 1e-3, xy[2 * s + 1] * 1e-3];
                let (t1, _) = kinematics::leg_angle_smooth(g, pt, Leg::Left, wm.s1);
                let (t4, _) = kinematics::leg_angle_smooth(g, pt, Leg::Right, wm.s2);
                est.push([t1 - seqs.dq[2 * s], t4 - seqs.dq[2 * s + 1]]);
            }
            // Mean of the angles relative to the first estimate (no 2 pi jumps).
            let mut q0 = [0.0; 2];
            let mut var = [0.0; 2];
            for c in 0..2 {
                let r = est[0][c];
                let d: Vec<f64> = est.iter().map(|e| wrap_angle(e[c] - r)).collect();
                let m = d.iter().sum::<f64>() / t as f64;
                var[c] = d.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / t as f64;
                q0[c] = r + m;
            }
            let sd = [var[0].sqrt(), var[1].sqrt()];
            let (start, j) = k.position_mm(q0);
            let sm = |r: usize| ((j[r][0] * sd[0]).powi(2) + (j[r][1] * sd[1]).powi(2)).sqrt();
            (
                "direct",
                "direct head: mean over time of the start angles IK(X(t), Y(t)) - dq(t) \
                 consistent with each predicted step and the encoders, FK of it the start",
                start,
                q0,
                Spread {
                    start_mm: [sm(0), sm(1)],
                    theta_rad: sd,
                    what: "RMS spread over time of the per-step start angles IK(P(t)) - dq(t) \
                           (rad), mapped to mm through the Jacobian at the start; it says how well \
                           the steps agree, not the error to expect (that is the model's test RMSE \
                           from `fivebar evaluate`)"
                        .into(),
                },
            )
        }
    };
    let theta = [wrap_angle(q0[0]), wrap_angle(q0[1])];
    let mut method = method.to_string();
    if !from_model {
        method.push_str("; robot: the paper profile's (a direct-head model carries no geometry)");
    }
    if let Some(v) = start
        .iter()
        .chain(&theta)
        .chain(&spread.start_mm)
        .find(|v| !v.is_finite())
    {
        bail!("the estimate is not finite ({v})");
    }
    Ok(Rehome {
        head: head.into(),
        method,
        start_mm: start,
        theta_rad: theta,
        encoder_at_start_rad: enc0,
        encoder_offsets_rad: [
            wrap_angle(theta[0] - enc0[0]),
            wrap_angle(theta[1] - enc0[1]),
        ],
        uncertainty: spread,
        working_mode: k.working_mode.to_string(),
        assembly_mode: k.assembly_mode.to_string(),
    })
}

/// Reads one trial from a CSV log (x and y optional, in `fmt`) or a data set.
pub fn read_one_trial(path: &Path, fmt: &crate::data::csv::LogFormat) -> anyhow::Result<RawTrial> {
    let trials = super::logs::read_trials(path, fmt)?;
    match trials.len() {
        1 => Ok(trials.into_iter().next().unwrap_or_default()),
        n => bail!(
            "{}: holds {n} trials; rehoming reads the log of one trial",
            path.display()
        ),
    }
}

/// Runs `fivebar rehome`.
pub fn run(args: RehomeArgs) -> anyhow::Result<()> {
    let mut p = Predictor::load(&args.model).context("loading the model")?;
    let fmt = args.log.format()?;
    let trial = read_one_trial(&args.input, &fmt)?;
    super::logs::warn_on_data(
        p.timing.as_ref(),
        p.profile.as_ref(),
        &p.preprocess,
        std::slice::from_ref(&trial),
        &args.input,
    );
    let r = rehome(&mut p, &trial)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    let deg = |v: f64| v.to_degrees();
    println!("model: {} ({} head)", args.model.display(), r.head);
    println!("method: {}", r.method);
    println!(
        "absolute start: x = {:.2} mm, y = {:.2} mm (spread {:.2}, {:.2} mm)",
        r.start_mm[0], r.start_mm[1], r.uncertainty.start_mm[0], r.uncertainty.start_mm[1]
    );
    println!(
        "theta1(0) = {:.6} rad ({:.3} deg), theta4(0) = {:.6} rad ({:.3} deg) (spread {:.2e}, {:.2e} rad); working mode {}, assembly mode {}",
        r.theta_rad[0],
        deg(r.theta_rad[0]),
        r.theta_rad[1],
        deg(r.theta_rad[1]),
        r.uncertainty.theta_rad[0],
        r.uncertainty.theta_rad[1],
        r.working_mode,
        r.assembly_mode
    );
    println!(
        "encoder offsets (add to enc1, enc2): {:+.6} rad, {:+.6} rad (enc(0) = {:.6}, {:.6} rad)",
        r.encoder_offsets_rad[0],
        r.encoder_offsets_rad[1],
        r.encoder_at_start_rad[0],
        r.encoder_at_start_rad[1]
    );
    println!("uncertainty: {}", r.uncertainty.what);
    Ok(())
}
