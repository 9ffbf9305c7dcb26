//! Sensor models: the force sensor's sampled signal chain and the incremental
//! encoders. The continuous part of the force chain (cross-talk, anti-alias filter)
//! is integrated with the dynamics (`robot::dynamics::SensorFrontEnd`); this module
//! does what happens at the 1 kHz sample instants.
//!
//! Force, per axis: reading = Q(y + n + b) with y the filter output, n white noise
//! N(0, noise_rms) per sample, b the per-trial residual bias after tare, and Q the
//! ADC quantiser with step 2 range / 2^bits (codes clamped to the signed range).
//! Encoders: the motor shaft angle N theta is counted in steps of 2 pi / 2^bits; the
//! relative reading at the link is (count(t) - count(0)) 2 pi / 2^bits / N.

use crate::robot::profile::Profile;
use rand::Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use std::f64::consts::PI;

/// The sampled part of the force sensor for one trial.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceSensor {
    /// White noise per sample, N RMS.
    pub noise_rms: f64,
    /// Residual bias of this trial per axis, N.
    pub bias: [f64; 2],
    /// Quantisation step, N.
    pub step: f64,
    /// Largest positive code (codes lie in [-max_code - 1, max_code]).
    pub max_code: f64,
}

impl ForceSensor {
    /// The sensor of a profile with this trial's bias.
    pub fn from_profile(profile: &Profile, bias: [f64; 2]) -> ForceSensor {
        let s = &profile.force_sensor;
        let half = 2f64.powi(s.bits as i32 - 1);
        ForceSensor {
            noise_rms: s.noise_rms_n,
            bias,
            step: s.range_n / half,
            max_code: half - 1.0,
        }
    }

    /// Draws this trial's bias, N(0, sigma) per axis.
    pub fn draw_bias<R: Rng>(profile: &Profile, rng: &mut R) -> [f64; 2] {
        let s = profile.force_sensor.bias_sigma_n;
        [
            s * rng.sample::<f64, _>(StandardNormal),
            s * rng.sample::<f64, _>(StandardNormal),
        ]
    }

    /// Quantises a force to the ADC grid, N.
    #[inline]
    pub(crate) fn quantise(&self, f: f64) -> f64 {
        (f / self.step)
            .round()
            .clamp(-self.max_code - 1.0, self.max_code)
            * self.step
    }

    /// One sample of both axes from the filter output `filtered` (N).
    pub fn sample<R: Rng>(&self, filtered: [f64; 2], rng: &mut R) -> [f64; 2] {
        let mut out = [0.0; 2];
        for (i, o) in out.iter_mut().enumerate() {
            let n: f64 = rng.sample(StandardNormal);
            *o = self.quantise(filtered[i] + self.noise_rms * n + self.bias[i]);
        }
        out
    }
}

/// An incremental encoder on a motor shaft, read at the link side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Encoder {
    /// Motor angle per count, rad.
    pub count_angle: f64,
    /// Gear ratio N (motor angle = N x link angle).
    pub gear_ratio: f64,
}

impl Encoder {
    /// The encoder of a profile.
    pub fn from_profile(profile: &Profile) -> Encoder {
        Encoder {
            count_angle: 2.0 * PI / 2f64.powi(profile.encoder.bits_per_motor_rev as i32),
            gear_ratio: profile.drive.gear_ratio,
        }
    }

    /// The counter value at link angle `theta` (counts are floor(N theta / step)).
    #[inline]
    pub fn count(&self, theta: f64) -> f64 {
        (self.gear_ratio * theta / self.count_angle).floor()
    }

    /// The relative link-side reading at `theta` for a counter zeroed at `theta0`, rad.
    #[inline]
    pub fn reading(&self, theta: f64, theta0: f64) -> f64 {
        (self.count(theta) - self.count(theta0)) * self.count_angle / self.gear_ratio
    }

    /// Resolution at the link side, rad.
    pub fn link_step(&self) -> f64 {
        self.count_angle / self.gear_ratio
    }
}

/// Draws 1 + N(0, sigma) (a gain or scale factor).
pub(crate) fn draw_factor<R: Rng>(sigma: f64, rng: &mut R) -> f64 {
    // Normal::new only fails for a negative or non-finite sigma, which profile
    // validation excludes; fall back to exactly 1 rather than panicking.
    Normal::new(1.0, sigma)
        .map(|d| d.sample(rng))
        .unwrap_or(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn quantiser_and_encoder_steps() {
        let p = Profile::paper();
        let s = ForceSensor::from_profile(&p, [0.0; 2]);
        assert!((s.step - 200.0 / 65536.0).abs() < 1e-15);
        assert_eq!(s.quantise(1e6), 32767.0 * s.step);
        assert_eq!(s.quantise(-1e6), -32768.0 * s.step);
        let e = Encoder::from_profile(&p);
        assert!((e.link_step() - 2.0 * PI / 2f64.powi(20) / 10.0).abs() < 1e-18);
        let _ = ChaCha8Rng::seed_from_u64(1);
    }
}
