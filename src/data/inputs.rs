//! The ranges of a model's training inputs (**ours**), kept in its data record
//! ([`crate::data::timing::DataRecord`]) so that a log driven or loaded unlike
//! the training trials is named: a commanded torque the model was not trained
//! on, forces beyond the training data's (a heavier payload, a collision), an
//! encoder travel unlike any training trial's (a slower or blocked robot).
//! Each is a per-trial quantity that does not depend on the sample rate.

/// One trial's inputs, as [`InputRanges`] compares them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputFacts {
    /// The median commanded torques tau1, tau4, N m.
    pub torque_nm: [f64; 2],
    /// The largest |Fx|, |Fy| of the trial, N.
    pub force_peak_n: [f64; 2],
    /// |enc(end) - enc(start)| of the two encoders, rad.
    pub travel_rad: [f64; 2],
}

impl InputFacts {
    /// The facts of a trial with at least one sample (its labels x, y, if any,
    /// are not looked at); `None` for an empty one.
    pub fn of(trial: &crate::data::trial::RawTrial) -> Option<InputFacts> {
        let n = trial.len();
        let inputs = [
            &trial.tau1,
            &trial.tau4,
            &trial.fx,
            &trial.fy,
            &trial.enc1,
            &trial.enc2,
        ];
        if n == 0 || inputs.iter().any(|s| s.len() != n) {
            return None;
        }
        let median = |v: &[f64]| {
            let mut s = v.to_vec();
            s.sort_by(f64::total_cmp);
            s[s.len() / 2]
        };
        let peak = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        Some(InputFacts {
            torque_nm: [median(&trial.tau1), median(&trial.tau4)],
            force_peak_n: [peak(&trial.fx), peak(&trial.fy)],
            travel_rad: [
                (trial.enc1[n - 1] - trial.enc1[0]).abs(),
                (trial.enc2[n - 1] - trial.enc2[0]).abs(),
            ],
        })
    }
}

/// The smallest and largest of each [`InputFacts`] quantity over the training
/// trials.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputRanges {
    pub torque_nm: [[f64; 2]; 2],
    pub force_peak_n: [[f64; 2]; 2],
    pub travel_rad: [[f64; 2]; 2],
}

/// A commanded torque is outside the training data's when it is further than
/// this fraction of their largest magnitude (plus 1e-6 N m) from their range.
pub const WARN_TORQUE_FRACTION: f64 = 0.02;

/// A force peak is warned about above this factor of the training data's
/// largest (plus the augmented bias bound).
pub const WARN_FORCE_PEAK: f64 = 1.25;

/// An encoder travel is warned about below this factor of the training data's
/// smallest or above its inverse times their largest.
pub const WARN_TRAVEL: f64 = 0.8;

impl InputRanges {
    /// The ranges of `facts`; `None` for none.
    pub fn summarise(facts: &[InputFacts]) -> Option<InputRanges> {
        let first = facts.first()?;
        let range = |f: &dyn Fn(&InputFacts) -> [f64; 2]| {
            let mut r = [[f(first)[0]; 2], [f(first)[1]; 2]];
            for x in facts {
                for (a, v) in f(x).into_iter().enumerate() {
                    r[a] = [r[a][0].min(v), r[a][1].max(v)];
                }
            }
            r
        };
        Some(InputRanges {
            torque_nm: range(&|f| f.torque_nm),
            force_peak_n: range(&|f| f.force_peak_n),
            travel_rad: range(&|f| f.travel_rad),
        })
    }

    /// Where one trial's inputs lie outside the ranges, one sentence each
    /// (`bias_n`: the force bias the model was trained with, N, which widens
    /// the force limit).
    pub fn check(&self, f: &InputFacts, bias_n: f64) -> Vec<String> {
        let mut out = Vec::new();
        for (a, name) in ["tau1", "tau4"].into_iter().enumerate() {
            let [lo, hi] = self.torque_nm[a];
            let tol = WARN_TORQUE_FRACTION * lo.abs().max(hi.abs()) + 1e-6;
            let v = f.torque_nm[a];
            if v < lo - tol || v > hi + tol {
                out.push(format!(
                    "commanded {name} {v:.3} N m is outside the model's data's {lo:.3}..{hi:.3} N m (a torque it was not trained on)"
                ));
            }
        }
        for (a, name) in ["Fx", "Fy"].into_iter().enumerate() {
            let hi = self.force_peak_n[a][1];
            let limit = WARN_FORCE_PEAK * hi + bias_n;
            if f.force_peak_n[a] > limit {
                out.push(format!(
                    "{name} reaches {:.2} N, the model's data at most {hi:.2} N (a heavier payload or a contact?)",
                    f.force_peak_n[a]
                ));
            }
        }
        for (a, name) in ["enc1", "enc2"].into_iter().enumerate() {
            let [lo, hi] = self.travel_rad[a];
            let v = f.travel_rad[a];
            if v < WARN_TRAVEL * lo || v > hi / WARN_TRAVEL {
                out.push(format!(
                    "{name} travels {v:.3} rad, the model's trials {lo:.3}..{hi:.3} rad"
                ));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts(tau: f64, force: f64, travel: f64) -> InputFacts {
        InputFacts {
            torque_nm: [-tau, tau],
            force_peak_n: [force, 2.0 * force],
            travel_rad: [travel, travel],
        }
    }

    #[test]
    fn ranges_hold_the_training_trials_and_name_what_lies_outside() {
        let r = InputRanges::summarise(&[facts(2.0, 4.0, 0.2), facts(2.0, 5.0, 0.3)]).unwrap();
        assert_eq!(r.force_peak_n[0], [4.0, 5.0]);
        assert_eq!(r.travel_rad[1], [0.2, 0.3]);
        assert!(r.check(&facts(2.0, 4.5, 0.25), 0.0).is_empty());
        assert!(r.check(&facts(2.03, 6.2, 0.17), 0.0).is_empty());
        let w = r.check(&facts(2.5, 4.5, 0.25), 0.0);
        assert!(
            w.len() == 2 && w[1].contains("commanded tau4 2.500 N m"),
            "{w:?}"
        );
        let w = r.check(&facts(2.0, 7.0, 0.25), 0.0);
        assert!(
            w.len() == 2 && w[0].starts_with("Fx reaches 7.00 N"),
            "{w:?}"
        );
        assert!(r.check(&facts(2.0, 7.0, 0.25), 2.0).is_empty());
        let w = r.check(&facts(2.0, 4.5, 0.1), 0.0);
        assert!(
            w.len() == 2 && w[0].starts_with("enc1 travels 0.100 rad"),
            "{w:?}"
        );
        assert!(InputRanges::summarise(&[]).is_none());
    }

    #[test]
    fn an_unlabelled_log_has_facts_too() {
        let n = 5;
        let t = crate::data::trial::RawTrial {
            time: (0..n).map(|k| k as f64 * 1e-3).collect(),
            tau1: vec![-2.0; n],
            tau4: vec![2.0; n],
            fx: vec![0.5, -1.5, 1.0, 0.0, 0.2],
            fy: vec![0.0; n],
            enc1: vec![0.0, 0.1, 0.2, 0.3, 0.4],
            enc2: vec![0.0, -0.1, -0.2, -0.3, -0.5],
            ..Default::default()
        };
        assert!(t.x.is_empty());
        let f = InputFacts::of(&t).unwrap();
        assert_eq!(f.torque_nm, [-2.0, 2.0]);
        assert_eq!(f.force_peak_n, [1.5, 0.0]);
        assert_eq!(f.travel_rad, [0.4, 0.5]);
    }
}
