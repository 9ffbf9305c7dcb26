//! The simulated experiment (`src/doc/SIMULATOR.md` section "The trial", `src/doc/PAPER.md`
//! section 3 "The experiment"): the paper's grids, one trial's protocol with the
//! singularity watchdog, and the parallel generation of whole data sets.
//!
//! A trial: the robot rests at its start position (the grid point plus an
//! N(0, start_sigma) error per axis), then from t = 0 the drives apply
//! tau1 = -T, tau4 = +T (output side, with this trial's gain errors and the ripple)
//! for the trial duration with no position control. The state is integrated with
//! RK4 at the profile's integration rate (times `substeps` while a joint is in
//! the friction's stiff region near rest, see `trial.substeps`) and recorded at
//! the recording rate, sample k at t = k / rate. The watchdog checks every
//! integration step; a trial that comes within its margins (or loses the assembly) is cut
//! there, keeps the samples recorded so far and is marked `meta.stopped`.
//!
//! Randomness: one ChaCha8 generator per trial, seeded with
//! `seed::derive(dataset_seed, [position_index, trial_index])`. Draw order: start
//! error x, y (mm); torque gains left, right; Coulomb scales left, right; force bias
//! x, y; then per recorded sample the force noise x, y. So a trial regenerated
//! alone equals its copy in any data set, whatever the thread count.

use crate::data::store::{Dataset, DatasetKind};
use crate::data::trial::{RawTrial, TrialMeta};
use crate::robot::dynamics::{Drive, Mechanism, Payload, Plant, SensorFrontEnd, State};
use crate::robot::friction::Friction;
use crate::robot::kinematics::{self, Joints, KinematicsError};
use crate::robot::profile::{Profile, ProfileError};
use crate::robot::sensor::{draw_factor, Encoder, ForceSensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The profile is invalid.
    #[error(transparent)]
    Profile(#[from] ProfileError),
    /// A start position cannot be reached (or is singular) in the profile's
    /// working mode.
    #[error(
        "position {position_index} trial {trial_index}: start ({x_mm} mm, {y_mm} mm): {source}"
    )]
    Start {
        position_index: usize,
        trial_index: usize,
        x_mm: f64,
        y_mm: f64,
        source: KinematicsError,
    },
    /// The inverse kinematics of a start position lands in the other assembly mode.
    #[error("position {position_index}: start ({x_mm} mm, {y_mm} mm) is not in the profile's assembly mode")]
    AssemblyMismatch {
        position_index: usize,
        x_mm: f64,
        y_mm: f64,
    },
}

/// Which positions to simulate.
#[derive(Clone, Debug, PartialEq)]
pub enum Grid {
    /// The paper's training grid: X +180..-180 mm, Y -380..-240 mm, 20 mm steps
    /// (19 x 8 = 152 positions).
    Train,
    /// The paper's test grid: X +170..-170 mm, Y -370..-250 mm, 20 mm steps
    /// (18 x 7 = 126 positions), disjoint from the training grid.
    Test,
    /// Any positions (x, y) in mm, e.g. a subset for a quick run.
    Custom(Vec<(f64, f64)>),
}

fn grid(x_from: i32, x_to: i32, y_from: i32, y_to: i32) -> Vec<(f64, f64)> {
    let mut v = Vec::new();
    let mut y = y_from;
    while y <= y_to {
        let mut x = x_from;
        while x >= x_to {
            v.push((x as f64, y as f64));
            x -= 20;
        }
        y += 20;
    }
    v
}

impl Grid {
    /// The positions in mm, row-major: Y ascending (outer), X descending (inner) as
    /// the paper lists them. The index in this list is `meta.position_index`.
    pub fn positions_mm(&self) -> Vec<(f64, f64)> {
        match self {
            Grid::Train => grid(180, -180, -380, -240),
            Grid::Test => grid(170, -170, -370, -250),
            Grid::Custom(v) => v.clone(),
        }
    }

    /// The data-set kind a simulation of this grid produces (custom grids count
    /// as training data; use [`simulate_positions`] to choose).
    pub fn kind(&self) -> DatasetKind {
        match self {
            Grid::Test => DatasetKind::Test,
            _ => DatasetKind::Train,
        }
    }
}

/// The per-trial random draws (see the module docs for their order).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialDraws {
    /// Initial position error, mm.
    pub start_error_mm: [f64; 2],
    /// Torque gain per motor.
    pub gain: [f64; 2],
    /// Coulomb friction scale per joint.
    pub coulomb_scale: [f64; 2],
    /// Force sensor residual bias per axis, N.
    pub force_bias: [f64; 2],
}

impl TrialDraws {
    /// Draws a trial's parameters from its generator.
    pub fn draw<R: Rng>(profile: &Profile, rng: &mut R) -> TrialDraws {
        let s = profile.trial.start_sigma_mm;
        let start_error_mm = [
            s * rng.sample::<f64, _>(StandardNormal),
            s * rng.sample::<f64, _>(StandardNormal),
        ];
        let gs = profile.drive.torque_gain_sigma;
        let gain = [draw_factor(gs, rng), draw_factor(gs, rng)];
        let cs = profile.friction.coulomb_sigma;
        let coulomb_scale = [draw_factor(cs, rng), draw_factor(cs, rng)];
        let force_bias = ForceSensor::draw_bias(profile, rng);
        TrialDraws {
            start_error_mm,
            gain,
            coulomb_scale,
            force_bias,
        }
    }
}

/// The plant of a trial: the profile's robot with this trial's torque gains and
/// friction, commanding tau1 = -T, tau4 = +T.
pub(crate) fn trial_plant(profile: &Profile, draws: &TrialDraws) -> Result<Plant, ProfileError> {
    let t = profile.drive.command_torque_nm;
    Ok(Plant {
        mechanism: Mechanism::from_profile(profile)?,
        drive: Drive::from_profile(profile, [-t, t], draws.gain),
        friction: Friction::from_profile(profile, draws.coulomb_scale),
        payload: Payload::from_profile(profile),
        sensor: SensorFrontEnd::from_profile(profile),
    })
}

/// Whether joint angles are within the watchdog's margins (true = safe).
pub(crate) fn watchdog_ok(profile: &Profile, j: &Joints) -> bool {
    j.kappa_parallel() >= profile.watchdog.min_parallel_sin
        && j.kappa_serial() >= profile.watchdog.min_serial_sin
}

/// How the recorded signals are read from the simulated state at a sample
/// instant: with the sensors' noise and quantisation ([`NoisyReadout`], what
/// [`simulate_trial`] records) or noise-free ([`MeanReadout`], the mean signal
/// the information floor differentiates). Both run the same trial loop
/// ([`record_trial`]).
pub trait Readout {
    /// The force reading (N) from the anti-alias filter output `filtered` (N).
    fn force(&mut self, filtered: [f64; 2]) -> [f64; 2];
    /// The relative encoder reading (rad, link side) at link angle `theta` for a
    /// counter zeroed at `theta0`.
    fn encoder(&self, theta: f64, theta0: f64) -> f64;
}

/// The sensors as recorded: force Q(y + n + b), quantised relative encoders.
pub struct NoisyReadout<'a, R: Rng> {
    pub sensor: ForceSensor,
    pub encoder: Encoder,
    pub rng: &'a mut R,
}

impl<R: Rng> Readout for NoisyReadout<'_, R> {
    #[inline]
    fn force(&mut self, filtered: [f64; 2]) -> [f64; 2] {
        self.sensor.sample(filtered, self.rng)
    }
    #[inline]
    fn encoder(&self, theta: f64, theta0: f64) -> f64 {
        self.encoder.reading(theta, theta0)
    }
}

/// The noise-free mean of the sensors: force y + b (no noise, no quantiser),
/// encoders theta - theta0 (no counting). Quantisation is not in this mean; the
/// information floor adds it as variance step^2 / 12 per reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanReadout {
    /// The force bias per axis, N.
    pub force_bias: [f64; 2],
}

impl Readout for MeanReadout {
    #[inline]
    fn force(&mut self, filtered: [f64; 2]) -> [f64; 2] {
        [
            filtered[0] + self.force_bias[0],
            filtered[1] + self.force_bias[1],
        ]
    }
    #[inline]
    fn encoder(&self, theta: f64, theta0: f64) -> f64 {
        theta - theta0
    }
}

/// Why a trial could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(transparent)]
    Profile(#[from] ProfileError),
    /// The start cannot be reached (or is singular).
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// The inverse kinematics lands in the other assembly mode.
    #[error("the start is not in the profile's assembly mode")]
    Assembly,
}

/// Runs one trial from the true start `start_mm` (mm) with the nuisances of
/// `draws` (its `start_error_mm` is not used: the start is given) and reads
/// the sensors with `readout`. The returned trial's meta has only
/// `start_x_mm`, `start_y_mm` and `stopped` set. This is the one trial loop of
/// the simulator: [`simulate_trial`] calls it with [`NoisyReadout`], the
/// information floor with [`MeanReadout`].
pub fn record_trial<O: Readout>(
    profile: &Profile,
    start_mm: (f64, f64),
    draws: &TrialDraws,
    readout: &mut O,
) -> Result<RawTrial, StartError> {
    let plant = trial_plant(profile, draws)?;
    let g = plant.mechanism.geometry;
    let p0 = [start_mm.0 * 1e-3, start_mm.1 * 1e-3];
    let joints0 = kinematics::inverse(&g, p0, profile.working_mode()?)?;
    if kinematics::AssemblyMode::of(&joints0) != plant.mechanism.assembly {
        return Err(StartError::Assembly);
    }
    let q0 = joints0.actuated();
    let mut x: State = Plant::rest_state(q0, p0);
    let n = profile.samples_per_trial();
    let steps = profile.steps_per_sample();
    let substeps = profile.trial.substeps as usize;
    let h_step = 1.0 / profile.trial.integration_rate_hz;
    let h_sub = h_step / substeps as f64;
    let t_cmd = profile.drive.command_torque_nm;
    let mut trial = RawTrial {
        meta: TrialMeta {
            start_x_mm: start_mm.0,
            start_y_mm: start_mm.1,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut stopped = !watchdog_ok(profile, &joints0);
    let mut pose = (p0, joints0);
    'record: for k in 0..n {
        if stopped {
            break;
        }
        let f = readout.force([x[8], x[9]]);
        trial.time.push(k as f64 / profile.trial.record_rate_hz);
        trial.tau1.push(-t_cmd);
        trial.tau4.push(t_cmd);
        trial.fx.push(f[0]);
        trial.fy.push(f[1]);
        trial.enc1.push(readout.encoder(x[0], q0[0]));
        trial.enc2.push(readout.encoder(x[1], q0[1]));
        trial.x.push(pose.0[0] * 1e3);
        trial.y.push(pose.0[1] * 1e3);
        if k + 1 == n {
            break;
        }
        for _ in 0..steps {
            // Substeps only in the friction's stiff region (see the profile).
            let slow = x[2].abs().min(x[3].abs()) < profile.trial.substep_below_speed_rad_s;
            let (n_sub, h) = if slow { (substeps, h_sub) } else { (1, h_step) };
            for _ in 0..n_sub {
                if plant.rk4_step(&mut x, h).is_err() {
                    stopped = true;
                    continue 'record;
                }
            }
            match kinematics::forward(&g, x[0], x[1], plant.mechanism.assembly) {
                Ok(pj) if watchdog_ok(profile, &pj.1) && x.iter().all(|v| v.is_finite()) => {
                    pose = pj
                }
                _ => {
                    stopped = true;
                    continue 'record;
                }
            }
        }
    }
    trial.meta.stopped = stopped;
    Ok(trial)
}

/// The noise-free mean trial from the true start `start_mm` with the nuisances
/// of `draws` (force bias included, no noise, no quantisation).
pub fn mean_trial(
    profile: &Profile,
    start_mm: (f64, f64),
    draws: &TrialDraws,
) -> Result<RawTrial, StartError> {
    let mut readout = MeanReadout {
        force_bias: draws.force_bias,
    };
    record_trial(profile, start_mm, draws, &mut readout)
}

/// Simulates trial `trial_index` at grid position `position_index` (nominal point
/// `grid_mm`) of the data set with seed `dataset_seed`.
pub fn simulate_trial(
    profile: &Profile,
    position_index: usize,
    trial_index: usize,
    grid_mm: (f64, f64),
    dataset_seed: u64,
) -> Result<RawTrial, SimError> {
    let seed = crate::seed::derive(dataset_seed, &[position_index as u64, trial_index as u64]);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let draws = TrialDraws::draw(profile, &mut rng);
    let start_mm = (
        grid_mm.0 + draws.start_error_mm[0],
        grid_mm.1 + draws.start_error_mm[1],
    );
    let mut readout = NoisyReadout {
        sensor: ForceSensor::from_profile(profile, draws.force_bias),
        encoder: Encoder::from_profile(profile),
        rng: &mut rng,
    };
    let mut trial = record_trial(profile, start_mm, &draws, &mut readout).map_err(|e| match e {
        StartError::Profile(p) => SimError::Profile(p),
        StartError::Kinematics(source) => SimError::Start {
            position_index,
            trial_index,
            x_mm: start_mm.0,
            y_mm: start_mm.1,
            source,
        },
        StartError::Assembly => SimError::AssemblyMismatch {
            position_index,
            x_mm: start_mm.0,
            y_mm: start_mm.1,
        },
    })?;
    trial.meta.position_index = position_index;
    trial.meta.trial_index = trial_index;
    trial.meta.grid_x_mm = grid_mm.0;
    trial.meta.grid_y_mm = grid_mm.1;
    trial.meta.seed = seed;
    Ok(trial)
}

/// Simulates `trials` trials at each of `positions_mm` (the position index is the
/// index in that slice) in parallel over trials. `progress(done, total)` is called
/// after each finished trial (from worker threads).
pub fn simulate_positions(
    profile: &Profile,
    positions_mm: &[(f64, f64)],
    kind: DatasetKind,
    trials: usize,
    seed: u64,
    progress: Option<&(dyn Fn(usize, usize) + Sync)>,
) -> Result<Dataset, SimError> {
    profile.validate()?;
    let jobs: Vec<(usize, usize)> = (0..positions_mm.len())
        .flat_map(|p| (0..trials).map(move |t| (p, t)))
        .collect();
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    let out: Result<Vec<RawTrial>, SimError> = jobs
        .par_iter()
        .map(|&(p, t)| {
            let r = simulate_trial(profile, p, t, positions_mm[p], seed);
            let d = done.fetch_add(1, Ordering::Relaxed) + 1;
            if let Some(f) = progress {
                f(d, total);
            }
            r
        })
        .collect();
    Ok(Dataset {
        kind,
        profile: Some(profile.to_toml()),
        profile_stamp: Some(profile.stamp()),
        seed,
        trials: out?,
    })
}

/// Simulates a whole grid: `trials_per_position` trials at each of its positions.
pub fn simulate_dataset(
    profile: &Profile,
    grid: Grid,
    trials_per_position: usize,
    seed: u64,
    progress: Option<&(dyn Fn(usize, usize) + Sync)>,
) -> Result<Dataset, SimError> {
    simulate_positions(
        profile,
        &grid.positions_mm(),
        grid.kind(),
        trials_per_position,
        seed,
        progress,
    )
}

/// Summary statistics of a data set, for judging its physics at a glance.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Number of trials and of stopped trials.
    pub trials: usize,
    pub stopped: usize,
    /// Kept trials whose net displacement is below 1 mm (held by stiction).
    pub barely_moved: usize,
    /// Net displacement |P(end) - P(0)| over the kept trials: min, mean, max, mm.
    pub displacement_mm: [f64; 3],
    /// Mean net displacement components (dx, dy), mm.
    pub mean_delta_mm: [f64; 2],
    /// RMS of Fx and Fy over all samples, N.
    pub force_rms_n: [f64; 2],
    /// Largest |F| component over all samples, N.
    pub force_max_n: f64,
}

/// Summarises a data set (stopped trials count in the force RMS, not in the
/// displacement statistics).
pub fn summarize(ds: &Dataset) -> Summary {
    let mut d = Vec::new();
    let mut delta = [0.0; 2];
    let (mut sx, mut sy, mut n, mut fmax) = (0.0, 0.0, 0usize, 0.0f64);
    for t in &ds.trials {
        for (&fx, &fy) in t.fx.iter().zip(&t.fy) {
            sx += fx * fx;
            sy += fy * fy;
            fmax = fmax.max(fx.abs()).max(fy.abs());
            n += 1;
        }
        if t.meta.stopped || t.is_empty() {
            continue;
        }
        let l = t.len() - 1;
        let (dx, dy) = (t.x[l] - t.x[0], t.y[l] - t.y[0]);
        delta[0] += dx;
        delta[1] += dy;
        d.push(dx.hypot(dy));
    }
    let kept = d.len().max(1) as f64;
    let stats = if d.is_empty() {
        [0.0; 3]
    } else {
        [
            d.iter().cloned().fold(f64::INFINITY, f64::min),
            d.iter().sum::<f64>() / kept,
            d.iter().cloned().fold(0.0, f64::max),
        ]
    };
    let nn = n.max(1) as f64;
    Summary {
        trials: ds.trials.len(),
        stopped: ds.trials.iter().filter(|t| t.meta.stopped).count(),
        barely_moved: d.iter().filter(|&&v| v < 1.0).count(),
        displacement_mm: stats,
        mean_delta_mm: [delta[0] / kept, delta[1] / kept],
        force_rms_n: [(sx / nn).sqrt(), (sy / nn).sqrt()],
        force_max_n: fmax,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_have_the_paper_sizes_and_are_disjoint() {
        let tr = Grid::Train.positions_mm();
        let te = Grid::Test.positions_mm();
        assert_eq!(tr.len(), 152);
        assert_eq!(te.len(), 126);
        assert_eq!(tr[0], (180.0, -380.0));
        assert_eq!(tr[151], (-180.0, -240.0));
        assert!(te.iter().all(|p| !tr.contains(p)));
    }
}
