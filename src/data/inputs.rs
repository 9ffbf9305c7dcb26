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
    /// The RMS force over the RMS joint acceleration, N s^2 / rad
    /// ([`force_per_accel`]): about the payload's mass times the Jacobian's
    /// scale, so a lighter or heavier load than the training data's moves it.
    /// `None` for a trial too short to tell.
    pub force_per_accel: Option<f64>,
}

/// The step of [`force_per_accel`]'s second differences, s: long against the
/// force sensor's ringing (its 200 Hz mode) and any logger's sample period,
/// short against the trial (about 1 s).
pub const ACCEL_STEP_S: f64 = 0.01;

/// The RMS of (Fx, Fy) over the RMS of the joint accelerations (enc1'',
/// enc2''), both on a uniform grid of step [`ACCEL_STEP_S`] from the trial's
/// own time stamps (linear interpolation, so any rate, jitter or dropped
/// samples read alike): the encoders' second differences, and the forces
/// averaged over the same +- one step. The encoders' unknown offsets cancel in
/// a difference. The force a carried payload puts on the sensor is its mass
/// times the platform's acceleration, and that is the Jacobian times the joint
/// accelerations (plus velocity terms): their ratio is the payload's mass
/// times a scale that varies over the workspace within the training trials'
/// range. `None` with fewer than 3 grid steps or no motion.
pub fn force_per_accel(trial: &crate::data::trial::RawTrial) -> Option<f64> {
    let t = &trial.time;
    let n = t.len();
    if n < 2 {
        return None;
    }
    let h = ACCEL_STEP_S;
    let steps = ((t[n - 1] - t[0]) / h).floor() as usize;
    if steps < 3 {
        return None;
    }
    let grid: Vec<f64> = (0..=steps).map(|k| t[0] + k as f64 * h).collect();
    let mut e = [vec![0.0; grid.len()], vec![0.0; grid.len()]];
    for (c, enc) in [&trial.enc1, &trial.enc2].into_iter().enumerate() {
        // Linear interpolation at increasing times, with a cursor.
        let mut j = 0usize;
        for (k, &tau) in grid.iter().enumerate() {
            while j + 2 < n && t[j + 1] < tau {
                j += 1;
            }
            let (t0, t1) = (t[j], t[j + 1]);
            let w = if t1 > t0 {
                ((tau - t0) / (t1 - t0)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            e[c][k] = enc[j] + w * (enc[j + 1] - enc[j]);
        }
    }
    // Forces averaged over each sample window [tau - h, tau + h].
    let mut prefix = [vec![0.0; n + 1], vec![0.0; n + 1]];
    for (c, f) in [&trial.fx, &trial.fy].into_iter().enumerate() {
        for i in 0..n {
            prefix[c][i + 1] = prefix[c][i] + f[i];
        }
    }
    let (mut f2, mut a2) = (0.0, 0.0);
    let (mut lo, mut hi) = (0usize, 0usize);
    for k in 1..steps {
        for ec in &e {
            let a = (ec[k + 1] - 2.0 * ec[k] + ec[k - 1]) / (h * h);
            a2 += a * a;
        }
        while lo < n && t[lo] < grid[k - 1] {
            lo += 1;
        }
        while hi < n && t[hi] <= grid[k + 1] {
            hi += 1;
        }
        if hi > lo {
            for p in &prefix {
                let m = (p[hi] - p[lo]) / (hi - lo) as f64;
                f2 += m * m;
            }
        }
    }
    (a2 > 0.0 && f2.is_finite() && a2.is_finite()).then(|| (f2 / a2).sqrt())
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
            force_per_accel: force_per_accel(trial),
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
    /// Of [`InputFacts::force_per_accel`], N s^2 / rad (absent in files
    /// written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force_per_accel: Option<[f64; 2]>,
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

/// A force per joint acceleration is warned about below the training data's
/// smallest over this factor or above their largest times it. Over the
/// workspace the training trials span 0.205..0.277 N s^2 / rad at the paper's
/// 1.6 kg, and it scales with the payload (1.2 kg: 0.163..0.208, 2.4 kg:
/// 0.313..0.414, one seeded test draw each), so this names a payload about
/// 25 % off at most positions and 50 % off at all.
pub const WARN_FORCE_PER_ACCEL: f64 = 1.08;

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
            force_per_accel: facts
                .iter()
                .filter_map(|f| f.force_per_accel)
                .fold(None, |r: Option<[f64; 2]>, v| {
                    Some(r.map_or([v, v], |[lo, hi]| [lo.min(v), hi.max(v)]))
                }),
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
        if let (Some([lo, hi]), Some(v)) = (self.force_per_accel, f.force_per_accel) {
            if v < lo / WARN_FORCE_PER_ACCEL || v > hi * WARN_FORCE_PER_ACCEL {
                out.push(format!(
                    "the force per joint acceleration is {v:.3} N s^2/rad, the model's data's {lo:.3}..{hi:.3} (a {} payload?)",
                    if v < lo { "lighter" } else { "heavier" }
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
            force_per_accel: None,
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

    /// A platform on one axis whose payload `m` feels F = m a (the encoders
    /// read the motion through a scale of 1 rad per mm), at `rate` Hz.
    fn shaken(m: f64, rate: f64) -> crate::data::trial::RawTrial {
        let n = rate as usize + 1;
        let time: Vec<f64> = (0..n).map(|k| k as f64 / rate).collect();
        let w = 2.0 * std::f64::consts::PI * 3.0;
        let pos: Vec<f64> = time.iter().map(|t| 1e-3 * (w * t).sin()).collect();
        let acc: Vec<f64> = time.iter().map(|t| -1e-3 * w * w * (w * t).sin()).collect();
        crate::data::trial::RawTrial {
            tau1: vec![-2.0; n],
            tau4: vec![2.0; n],
            fx: acc.iter().map(|a| m * a).collect(),
            fy: vec![0.0; n],
            enc1: pos.iter().map(|p| 1e3 * p + 0.7).collect(),
            enc2: vec![0.3; n],
            time,
            ..Default::default()
        }
    }

    #[test]
    fn the_force_per_joint_acceleration_is_the_payload_at_any_rate() {
        for rate in [250.0, 1000.0, 4000.0] {
            for m in [0.8, 1.6, 3.2] {
                // F = m a with a = 1e-3 enc'': the ratio is m / 1e3 (the
                // smoothing over +- 10 ms costs both sides the same 1 %).
                let v = force_per_accel(&shaken(m, rate)).unwrap();
                assert!(
                    (v / (m * 1e-3) - 1.0).abs() < 0.01,
                    "{rate} Hz, {m} kg: {v}"
                );
            }
        }
        let r = InputRanges::summarise(&[
            InputFacts::of(&shaken(1.5, 1000.0)).unwrap(),
            InputFacts::of(&shaken(1.7, 1000.0)).unwrap(),
        ])
        .unwrap();
        let check = |m: f64| r.check(&InputFacts::of(&shaken(m, 500.0)).unwrap(), 0.0);
        assert!(check(1.6).is_empty(), "{:?}", check(1.6));
        assert!(check(1.8).is_empty(), "within the margin");
        let w = check(2.4);
        assert!(w.iter().any(|s| s.contains("a heavier payload")), "{w:?}");
        let w = check(1.2);
        assert!(w.iter().any(|s| s.contains("a lighter payload")), "{w:?}");
        // Too short to tell, or no motion: no fact, no warning.
        let mut still = shaken(1.6, 1000.0);
        still.enc1 = vec![0.0; still.len()];
        assert_eq!(force_per_accel(&still), None);
        let mut short = shaken(1.6, 1000.0);
        for v in [
            &mut short.time,
            &mut short.fx,
            &mut short.fy,
            &mut short.enc1,
            &mut short.enc2,
        ] {
            v.truncate(20);
        }
        assert_eq!(force_per_accel(&short), None);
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
