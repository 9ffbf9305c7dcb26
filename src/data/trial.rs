//! One trial as recorded: the raw 1 kHz signals and their metadata.
//!
//! This is the common currency between the simulator, real robot logs (CSV) and
//! the feature pipeline. Units are SI except the position labels, which are in
//! millimetres like the paper's tables.

use serde::{Deserialize, Serialize};

/// The names of the recorded signals, in storage (and CSV column) order.
pub const SIGNALS: [&str; 9] = ["time", "tau1", "tau4", "Fx", "Fy", "enc1", "enc2", "x", "y"];

/// Where a trial came from and how it ended.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrialMeta {
    /// Index of the grid position in its grid (train or test), row-major in the
    /// order the grid is generated.
    pub position_index: usize,
    /// Index of the trial at that position.
    pub trial_index: usize,
    /// The nominal grid point, mm.
    pub grid_x_mm: f64,
    pub grid_y_mm: f64,
    /// The true start position (grid point plus the initial position error), mm.
    pub start_x_mm: f64,
    pub start_y_mm: f64,
    /// The seed of this trial's random generator (derived from the data-set seed,
    /// the position index and the trial index).
    pub seed: u64,
    /// Whether the singularity watchdog stopped the trial early.
    pub stopped: bool,
}

/// The raw signals of one trial, all of the same length N.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RawTrial {
    pub meta: TrialMeta,
    /// Time since the torque step, s.
    pub time: Vec<f64>,
    /// Commanded output-side motor torques, N m.
    pub tau1: Vec<f64>,
    pub tau4: Vec<f64>,
    /// Force sensor reading at the end-effector, N.
    pub fx: Vec<f64>,
    pub fy: Vec<f64>,
    /// Relative encoder readings at the link side, rad (arbitrary offset: only
    /// differences carry information).
    pub enc1: Vec<f64>,
    pub enc2: Vec<f64>,
    /// Reference absolute end-effector position, mm (the labels): N samples,
    /// or both empty for an unlabelled trial (a robot's log has no absolute
    /// reference; see [`RawTrial::is_labelled`]).
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

impl RawTrial {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// Whether the trial carries its labels x, y (a trial of no samples counts
    /// as labelled). Unlabelled trials have both empty: they can be predicted
    /// on, not trained or scored on.
    pub fn is_labelled(&self) -> bool {
        self.time.is_empty() || !(self.x.is_empty() && self.y.is_empty())
    }

    /// The signals in [`SIGNALS`] order, mutable.
    pub fn signals_mut(&mut self) -> [&mut Vec<f64>; 9] {
        [
            &mut self.time,
            &mut self.tau1,
            &mut self.tau4,
            &mut self.fx,
            &mut self.fy,
            &mut self.enc1,
            &mut self.enc2,
            &mut self.x,
            &mut self.y,
        ]
    }

    /// The signals in [`SIGNALS`] order.
    pub fn signals(&self) -> [&[f64]; 9] {
        [
            &self.time, &self.tau1, &self.tau4, &self.fx, &self.fy, &self.enc1, &self.enc2,
            &self.x, &self.y,
        ]
    }
}
