//! What a real logger or sensor does to a trial that the simulator's does not:
//! time stamps that jitter around the sampling instants, dropped samples, a
//! force bias (a tare that is off), more force noise. Used to test a model on
//! logs as real loggers record them (`fivebar perturb`) and to train on them.
//! The sample rate is the simulator profile's (`trial.record_rate_hz`).

use crate::data::trial::RawTrial;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// The changes made to every trial (each drawn per trial from its own stream).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoggerEffects {
    /// Each time stamp moves by a uniform draw in +-`jitter` sample periods;
    /// the values stay those of the sampling instants.
    pub jitter: f64,
    /// Each sample is dropped with this probability (at least two stay).
    pub drop: f64,
    /// Added to Fx and Fy, N.
    pub bias_n: [f64; 2],
    /// White noise added to Fx and Fy, N RMS per sample.
    pub noise_rms_n: f64,
}

impl LoggerEffects {
    /// Whether the effects are possible: jitter in [0, 0.5), drop in [0, 0.5],
    /// finite bias and non-negative noise. The message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..0.5).contains(&self.jitter) {
            return Err(format!(
                "jitter {} must be in [0, 0.5) periods",
                self.jitter
            ));
        }
        if !(0.0..=0.5).contains(&self.drop) {
            return Err(format!("drop {} must be in [0, 0.5]", self.drop));
        }
        if !self.bias_n.iter().all(|b| b.is_finite()) {
            return Err(format!("bias {:?} must be finite", self.bias_n));
        }
        if !(self.noise_rms_n >= 0.0 && self.noise_rms_n.is_finite()) {
            return Err(format!(
                "noise {} must be a finite RMS >= 0",
                self.noise_rms_n
            ));
        }
        Ok(())
    }

    /// `trial` as the logger records it, drawn from the stream `seed`.
    pub fn apply(&self, trial: &RawTrial, seed: u64) -> RawTrial {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut t = trial.clone();
        let n = t.len();
        if n < 2 {
            return t;
        }
        for (f, b) in [&mut t.fx, &mut t.fy].into_iter().zip(self.bias_n) {
            for v in f.iter_mut() {
                *v += b;
                if self.noise_rms_n > 0.0 {
                    *v += self.noise_rms_n * rng.sample::<f64, _>(StandardNormal);
                }
            }
        }
        if self.jitter > 0.0 {
            let period = (t.time[n - 1] - t.time[0]) / (n - 1) as f64;
            for v in t.time.iter_mut() {
                *v += self.jitter * period * rng.gen_range(-1.0..1.0);
            }
        }
        if self.drop > 0.0 {
            let keep: Vec<bool> = (0..n).map(|_| rng.gen::<f64>() >= self.drop).collect();
            if keep.iter().filter(|&&k| k).count() >= 2 {
                for s in t.signals_mut() {
                    if s.len() == n {
                        let mut i = 0;
                        s.retain(|_| {
                            i += 1;
                            keep[i - 1]
                        });
                    }
                }
            }
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial() -> RawTrial {
        let time: Vec<f64> = (0..150).map(|k| k as f64 / 1000.0).collect();
        RawTrial {
            tau1: vec![1.0; 150],
            tau4: vec![-1.0; 150],
            fx: time.iter().map(|t| 5.0 * t).collect(),
            fy: vec![0.0; 150],
            enc1: time.clone(),
            enc2: time.clone(),
            x: vec![10.0; 150],
            y: vec![-300.0; 150],
            time,
            ..Default::default()
        }
    }

    #[test]
    fn each_effect_does_what_it_says() {
        let t = trial();
        assert_eq!(LoggerEffects::default().apply(&t, 1), t);
        let b = LoggerEffects {
            bias_n: [0.2, -0.1],
            ..Default::default()
        }
        .apply(&t, 1);
        assert!(b
            .fx
            .iter()
            .zip(&t.fx)
            .all(|(a, c)| (a - c - 0.2).abs() < 1e-12));
        assert!(b.fy.iter().all(|a| (a + 0.1).abs() < 1e-12));
        let j = LoggerEffects {
            jitter: 0.25,
            ..Default::default()
        }
        .apply(&t, 2);
        assert_eq!(j.fx, t.fx);
        let worst = j
            .time
            .iter()
            .zip(&t.time)
            .fold(0.0f64, |m, (a, c)| m.max((a - c).abs()));
        assert!(worst > 0.0002 && worst <= 0.00025, "{worst}");
        let d = LoggerEffects {
            drop: 0.1,
            ..Default::default()
        }
        .apply(&t, 3);
        assert!(d.len() < 145 && d.len() > 120, "{}", d.len());
        assert!(d.signals().iter().all(|s| s.len() == d.len()));
        let n = LoggerEffects {
            noise_rms_n: 0.05,
            ..Default::default()
        }
        .apply(&t, 4);
        let rms = (n.fy.iter().map(|v| v * v).sum::<f64>() / 150.0).sqrt();
        assert!((rms - 0.05).abs() < 0.015, "{rms}");
        assert_eq!(
            n,
            LoggerEffects {
                noise_rms_n: 0.05,
                ..Default::default()
            }
            .apply(&t, 4)
        );
        assert!(LoggerEffects {
            jitter: 0.5,
            ..Default::default()
        }
        .validate()
        .is_err());
    }
}
