//! One trial as a mean model of its parameters: the start (x0, y0) in mm and
//! every per-trial random quantity of the profile (`src/doc/SIMULATOR.md` section "The
//! paper profile", per trial): torque gains, Coulomb scales, force biases, and the
//! encoder zero offsets (the quantiser's fraction at t = 0, see below). The
//! per-trial start error is not a separate nuisance: (x0, y0) is the true
//! start, grid point plus error, and gets no prior.
//!
//! Signals per recorded sample k: Fx, Fy (N) and, from k = 1, enc1, enc2 (rad);
//! enc(0) is exactly 0 whatever the parameters, so it carries nothing.
//! Noise (R, diagonal): force noise_rms^2 + q_F^2 / 12 (white noise after the
//! filter plus the ADC step q_F as uniform rounding); encoders q_E^2 / 12 per
//! reading plus a per-trial offset of variance q_E^2 / 12: the relative
//! reading floor(a_k) - floor(a_0) errs by frac(a_0) - frac(a_k), a common term
//! and a per-sample term, each uniform over one count. The offset enters
//! linearly, like the force bias; both get analytic sensitivity columns.

use nalgebra::DMatrix;

use crate::floor::crlb::{central_differences, MeanModel, Sensitivity};
use crate::robot::experiment::{mean_trial, StartError, TrialDraws};
use crate::robot::profile::Profile;
use crate::robot::sensor::{Encoder, ForceSensor};

/// The parameters of a trial, in the order of the model's theta (those whose
/// prior sigma is 0 in the profile are fixed at their nominal value and left out).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Param {
    X0,
    Y0,
    Gain1,
    Gain2,
    Coulomb1,
    Coulomb2,
    BiasX,
    BiasY,
    Offset1,
    Offset2,
}

impl Param {
    /// Name with unit.
    pub fn name(self) -> &'static str {
        match self {
            Param::X0 => "x0 (mm)",
            Param::Y0 => "y0 (mm)",
            Param::Gain1 => "torque gain 1",
            Param::Gain2 => "torque gain 2",
            Param::Coulomb1 => "Coulomb scale 1",
            Param::Coulomb2 => "Coulomb scale 2",
            Param::BiasX => "force bias x (N)",
            Param::BiasY => "force bias y (N)",
            Param::Offset1 => "encoder 1 offset (rad)",
            Param::Offset2 => "encoder 2 offset (rad)",
        }
    }
    fn linear(self) -> bool {
        matches!(
            self,
            Param::BiasX | Param::BiasY | Param::Offset1 | Param::Offset2
        )
    }
}

/// The trial of a profile as a mean model.
#[derive(Clone, Debug)]
pub struct TrialModel {
    pub profile: Profile,
    /// The parameters in theta order (x0, y0 first).
    pub params: Vec<Param>,
    /// Prior standard deviation per parameter (None for x0, y0).
    pub prior_sigma: Vec<Option<f64>>,
    /// Nominal value (prior mean) per parameter (x0, y0: the grid point).
    nominal_nuisance: Vec<f64>,
    /// Force reading variance, N^2, and encoder reading variance, rad^2.
    pub force_var: f64,
    pub encoder_var: f64,
}

impl TrialModel {
    /// The model of `profile`'s trial.
    pub fn new(profile: &Profile) -> TrialModel {
        let fs = ForceSensor::from_profile(profile, [0.0; 2]);
        let enc = Encoder::from_profile(profile);
        let q_e = enc.link_step();
        let all = [
            (Param::X0, None, 0.0),
            (Param::Y0, None, 0.0),
            (Param::Gain1, Some(profile.drive.torque_gain_sigma), 1.0),
            (Param::Gain2, Some(profile.drive.torque_gain_sigma), 1.0),
            (Param::Coulomb1, Some(profile.friction.coulomb_sigma), 1.0),
            (Param::Coulomb2, Some(profile.friction.coulomb_sigma), 1.0),
            (Param::BiasX, Some(profile.force_sensor.bias_sigma_n), 0.0),
            (Param::BiasY, Some(profile.force_sensor.bias_sigma_n), 0.0),
            (Param::Offset1, Some(q_e / 12f64.sqrt()), 0.0),
            (Param::Offset2, Some(q_e / 12f64.sqrt()), 0.0),
        ];
        let kept: Vec<_> = all
            .into_iter()
            .filter(|(_, s, _)| s.is_none_or(|s| s > 0.0))
            .collect();
        TrialModel {
            profile: profile.clone(),
            params: kept.iter().map(|k| k.0).collect(),
            prior_sigma: kept.iter().map(|k| k.1).collect(),
            nominal_nuisance: kept.iter().map(|k| k.2).collect(),
            force_var: fs.noise_rms * fs.noise_rms + fs.step * fs.step / 12.0,
            encoder_var: q_e * q_e / 12.0,
        }
    }

    /// The nominal theta at start `start_mm`: nuisances at their prior means.
    pub fn nominal(&self, start_mm: (f64, f64)) -> Vec<f64> {
        let mut t = self.nominal_nuisance.clone();
        t[0] = start_mm.0;
        t[1] = start_mm.1;
        t
    }

    /// The prior variances (None for x0, y0).
    pub(crate) fn prior_var(&self) -> Vec<Option<f64>> {
        self.prior_sigma.iter().map(|s| s.map(|s| s * s)).collect()
    }

    /// The difference step per parameter for relative step `rel`: `rel` mm
    /// for x0, y0, `rel` prior sigmas for the nuisances.
    pub fn steps(&self, rel: f64) -> Vec<f64> {
        self.prior_sigma
            .iter()
            .map(|s| rel * s.unwrap_or(1.0))
            .collect()
    }

    /// The reading variances of a signal vector of `len` rows.
    pub(crate) fn noise_var(&self, len: usize) -> Vec<f64> {
        (0..len)
            .map(|r| match channel_of(r) {
                Channel::Force(_) => self.force_var,
                Channel::Encoder(_) => self.encoder_var,
            })
            .collect()
    }

    fn draws(&self, theta: &[f64]) -> TrialDraws {
        let mut d = TrialDraws {
            start_error_mm: [0.0; 2],
            gain: [1.0; 2],
            coulomb_scale: [1.0; 2],
            force_bias: [0.0; 2],
        };
        for (p, &v) in self.params.iter().zip(theta) {
            match p {
                Param::Gain1 => d.gain[0] = v,
                Param::Gain2 => d.gain[1] = v,
                Param::Coulomb1 => d.coulomb_scale[0] = v,
                Param::Coulomb2 => d.coulomb_scale[1] = v,
                Param::BiasX => d.force_bias[0] = v,
                Param::BiasY => d.force_bias[1] = v,
                _ => {}
            }
        }
        d
    }

    fn offsets(&self, theta: &[f64]) -> [f64; 2] {
        let mut o = [0.0; 2];
        for (p, &v) in self.params.iter().zip(theta) {
            match p {
                Param::Offset1 => o[0] = v,
                Param::Offset2 => o[1] = v,
                _ => {}
            }
        }
        o
    }

    /// The noise-free trial at `theta` (force bias in, encoder offsets not).
    pub fn trial(&self, theta: &[f64]) -> Result<crate::data::trial::RawTrial, StartError> {
        mean_trial(&self.profile, (theta[0], theta[1]), &self.draws(theta))
    }
}

/// Which signal a row of the signal vector is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Channel {
    /// Force axis 0 (x) or 1 (y).
    Force(usize),
    /// Encoder 0 (motor 1) or 1 (motor 2).
    Encoder(usize),
}

/// Row r of the signal vector: sample 0 is [Fx, Fy], sample k >= 1 is
/// [Fx, Fy, enc1, enc2].
pub(crate) fn channel_of(r: usize) -> Channel {
    if r < 2 {
        return Channel::Force(r);
    }
    match (r - 2) % 4 {
        c @ (0 | 1) => Channel::Force(c),
        c => Channel::Encoder(c - 2),
    }
}

/// The sample index of row r.
pub fn sample_of(r: usize) -> usize {
    if r < 2 {
        0
    } else {
        1 + (r - 2) / 4
    }
}

/// The signal vector of a trial's readings plus encoder offsets `o`.
pub(crate) fn signal_vector(
    fx: &[f64],
    fy: &[f64],
    enc1: &[f64],
    enc2: &[f64],
    o: [f64; 2],
) -> Vec<f64> {
    let n = fx.len().min(fy.len()).min(enc1.len()).min(enc2.len());
    let mut v = Vec::with_capacity(4 * n);
    for k in 0..n {
        v.push(fx[k]);
        v.push(fy[k]);
        if k > 0 {
            v.push(enc1[k] + o[0]);
            v.push(enc2[k] + o[1]);
        }
    }
    v
}

impl MeanModel for TrialModel {
    type Error = StartError;

    fn dim(&self) -> usize {
        self.params.len()
    }

    fn mean(&self, theta: &[f64]) -> Result<Vec<f64>, StartError> {
        let t = self.trial(theta)?;
        Ok(signal_vector(
            &t.fx,
            &t.fy,
            &t.enc1,
            &t.enc2,
            self.offsets(theta),
        ))
    }

    /// Central differences for the physical parameters, exact columns for the
    /// linear ones (force bias, encoder offsets), which saves their simulations.
    fn sensitivities(&self, theta: &[f64], steps: &[f64]) -> Result<Sensitivity, StartError> {
        let physical: Vec<usize> = (0..self.params.len())
            .filter(|&i| !self.params[i].linear())
            .collect();
        let sub = SubModel {
            model: self,
            theta,
            free: &physical,
        };
        let sub_theta: Vec<f64> = physical.iter().map(|&i| theta[i]).collect();
        let sub_steps: Vec<f64> = physical.iter().map(|&i| steps[i]).collect();
        let ps = central_differences(&sub, &sub_theta, &sub_steps)?;
        let rows = ps.s.nrows();
        let mut s = DMatrix::zeros(rows, self.params.len());
        for (c, &i) in physical.iter().enumerate() {
            s.set_column(i, &ps.s.column(c));
        }
        for (i, p) in self.params.iter().enumerate() {
            let target = match p {
                Param::BiasX => Channel::Force(0),
                Param::BiasY => Channel::Force(1),
                Param::Offset1 => Channel::Encoder(0),
                Param::Offset2 => Channel::Encoder(1),
                _ => continue,
            };
            for r in 0..rows {
                if channel_of(r) == target {
                    s[(r, i)] = 1.0;
                }
            }
        }
        Ok(Sensitivity { mean: ps.mean, s })
    }
}

/// The model with only some parameters free (the others held at `theta`).
struct SubModel<'a> {
    model: &'a TrialModel,
    theta: &'a [f64],
    free: &'a [usize],
}

impl MeanModel for SubModel<'_> {
    type Error = StartError;
    fn dim(&self) -> usize {
        self.free.len()
    }
    fn mean(&self, sub: &[f64]) -> Result<Vec<f64>, StartError> {
        let mut t = self.theta.to_vec();
        for (&i, &v) in self.free.iter().zip(sub) {
            t[i] = v;
        }
        self.model.mean(&t)
    }
}
