//! Training on logs as loggers record them (**ours**): with `[augment]` in the
//! training config, each training trial is changed, once, by logger variations
//! drawn for it ([`LoggerRanges`]): recorded at a whole fraction of the data's
//! rate, time stamps jittered, samples dropped, a force bias, more force noise.
//! The changed trial then goes through the preprocessing a log goes through at
//! inference ([`crate::data::timing::regularise`] to the data's rate, the
//! resampling, the features), so the network learns on what it will be given.
//!
//! A slower logger is made by keeping every k-th sample from t = 0: the
//! simulator's force sensor filters before the logger samples (its cut-off does
//! not depend on the rate), so this is the trial a logger at rate / k records,
//! the same noise per sample included. The draws come from the stream
//! `seed::derive(seed, [AUGMENT_STREAM, index])` of the training seed, so a run
//! has the same bits with any thread count and on resume.

use crate::data::dataset::{DatasetError, PrepareError, TrialSource};
use crate::data::logger::LoggerEffects;
use crate::data::timing::LoggerRanges;
use crate::data::trial::RawTrial;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The stream index under the training seed that the augmentation draws use
/// (0: initialisation, 1: the shuffles).
pub const AUGMENT_STREAM: u64 = 3;

/// What one trial is given.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Draw {
    /// Every `decimation`-th sample is kept (1: all).
    pub decimation: usize,
    /// Then these.
    pub effects: LoggerEffects,
}

impl Draw {
    /// The draw for trial `index`: each variation with probability
    /// `ranges.share`, its size uniform up to its bound. `noise_n` is the
    /// data's own force noise, N RMS per sample, which the added noise is scaled
    /// from.
    pub fn new(ranges: &LoggerRanges, noise_n: f64, seed: u64, index: usize) -> Draw {
        let mut rng =
            ChaCha8Rng::seed_from_u64(crate::seed::derive(seed, &[AUGMENT_STREAM, index as u64]));
        let mut on = || rng.gen::<f64>() < ranges.share;
        let (dec, jit, drop, bias, noise) = (on(), on(), on(), on(), on());
        let mut d = Draw {
            decimation: 1,
            effects: LoggerEffects::default(),
        };
        if dec && ranges.max_decimation > 1 {
            d.decimation = rng.gen_range(2..=ranges.max_decimation);
        }
        if jit && ranges.jitter > 0.0 {
            d.effects.jitter = rng.gen_range(0.0..ranges.jitter);
        }
        if drop && ranges.drop > 0.0 {
            d.effects.drop = rng.gen_range(0.0..ranges.drop);
        }
        if bias && ranges.bias_n > 0.0 {
            d.effects.bias_n = [
                rng.gen_range(-ranges.bias_n..ranges.bias_n),
                rng.gen_range(-ranges.bias_n..ranges.bias_n),
            ];
        }
        if noise && ranges.noise_variance > 1.0 {
            let factor: f64 = rng.gen_range(1.0..ranges.noise_variance);
            d.effects.noise_rms_n = noise_n * (factor - 1.0).sqrt();
        }
        d
    }

    /// `trial` as the drawn logger records it (`seed` as in [`Draw::new`]).
    pub fn apply(&self, trial: &RawTrial, seed: u64, index: usize) -> RawTrial {
        let t = decimate(trial, self.decimation);
        self.effects.apply(
            &t,
            crate::seed::derive(seed, &[AUGMENT_STREAM, index as u64, 1]),
        )
    }
}

/// Every `k`-th sample of `trial` from the first (all of them for `k` <= 1).
pub fn decimate(trial: &RawTrial, k: usize) -> RawTrial {
    let mut t = trial.clone();
    if k <= 1 {
        return t;
    }
    let n = t.len();
    for s in t.signals_mut() {
        if s.len() == n {
            *s = s.iter().step_by(k).copied().collect();
        }
    }
    t
}

/// A training source whose trials are changed by their draws (the rest of the
/// source, its file and its profile, as it is).
pub struct Augmented<'a, S: TrialSource + ?Sized> {
    pub inner: &'a S,
    pub ranges: &'a LoggerRanges,
    /// The data's force noise, N RMS ([`Draw::new`]).
    pub noise_n: f64,
    /// The training seed.
    pub seed: u64,
}

impl<S: TrialSource + ?Sized> TrialSource for Augmented<'_, S> {
    fn trial_count(&self) -> usize {
        self.inner.trial_count()
    }

    fn file(&self) -> Option<&std::path::Path> {
        self.inner.file()
    }

    fn profile_toml(&self) -> Option<&str> {
        self.inner.profile_toml()
    }

    fn profile_stamp(&self) -> Option<&crate::provenance::ProfileStamp> {
        self.inner.profile_stamp()
    }

    fn for_each_trial(
        &self,
        f: &mut dyn FnMut(usize, &RawTrial) -> Result<(), DatasetError>,
    ) -> Result<(), PrepareError> {
        self.inner.for_each_trial(&mut |i, t| {
            let d = Draw::new(self.ranges, self.noise_n, self.seed, i);
            f(i, &d.apply(t, self.seed, i))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(n: usize) -> RawTrial {
        let time: Vec<f64> = (0..n).map(|k| k as f64 / 1000.0).collect();
        RawTrial {
            tau1: vec![1.0; n],
            tau4: vec![-1.0; n],
            fx: time.iter().map(|t| 5.0 * t).collect(),
            fy: vec![0.0; n],
            enc1: time.clone(),
            enc2: time.clone(),
            x: vec![10.0; n],
            y: vec![-300.0; n],
            time,
            ..Default::default()
        }
    }

    #[test]
    fn decimation_keeps_every_kth_sample_from_the_first() {
        let t = trial(150);
        let d = decimate(&t, 4);
        assert_eq!(d.len(), 38);
        assert!(d.signals().iter().all(|s| s.len() == 38));
        assert_eq!(d.time[1], t.time[4]);
        assert_eq!(d.fx[37], t.fx[148]);
        assert_eq!(decimate(&t, 1), t);
    }

    #[test]
    fn draws_are_seeded_per_trial_and_share_and_bounds_hold() {
        let r = LoggerRanges::default();
        let draws: Vec<Draw> = (0..2000).map(|i| Draw::new(&r, 0.02, 7, i)).collect();
        assert_eq!(draws[5], Draw::new(&r, 0.02, 7, 5));
        assert_ne!(draws[5], Draw::new(&r, 0.02, 8, 5));
        let share = |f: &dyn Fn(&Draw) -> bool| {
            draws.iter().filter(|d| f(d)).count() as f64 / draws.len() as f64
        };
        for s in [
            share(&|d| d.decimation > 1),
            share(&|d| d.effects.jitter > 0.0),
            share(&|d| d.effects.drop > 0.0),
            share(&|d| d.effects.bias_n != [0.0; 2]),
            share(&|d| d.effects.noise_rms_n > 0.0),
        ] {
            assert!((s - 0.5).abs() < 0.05, "{s}");
        }
        assert!(draws.iter().all(|d| (1..=4).contains(&d.decimation)
            && d.effects.jitter < 0.3
            && d.effects.drop < 0.05
            && d.effects.bias_n.iter().all(|b| b.abs() < 0.6)
            && d.effects.noise_rms_n < 0.02 * 3f64.sqrt()));
        let none = LoggerRanges {
            share: 0.0,
            ..Default::default()
        };
        let t = trial(150);
        assert_eq!(Draw::new(&none, 0.02, 7, 3).apply(&t, 7, 3), t);
    }
}
