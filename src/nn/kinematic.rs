//! The kinematics-informed head: the network estimates the start, the
//! kinematics carry it along the trial.
//!
//! ```text
//! y (B, T, 2)  last FC output, z-scored like the targets
//!  -> s_b = mean_t y(b, t)                  one start estimate per sequence
//!  -> p0 = (s std + mean) / 1000            the start in m (target normaliser)
//!  -> q0 = IK(p0)                           motor angles at t = 0 (working mode)
//!  -> P(t) = FK(q0 + dq(t))                 dq: relative encoder angles, rad
//!  -> out(b, t) = (1000 P(t) - mean) / std  z-scored again: what the loss sees
//! ```
//!
//! **Pooling by the mean over time.** With a bidirectional recurrent stack
//! every step has seen the whole trial, so every step's output is an estimate
//! of the same quantity; the mean is their least-squares combination, is
//! smooth (so the gradient reaches every step, 1/T each) and lets no single
//! step dominate. A learned attention would add parameters and a failure mode
//! for no measured gain. The spread of the per-step estimates around the mean
//! is kept ([`KinematicCache`]): `fivebar rehome` reports it.
//!
//! **Normalisation.** The head reads and writes the z-scored space the loss
//! works in (`src/data/normalise.rs`: z = (v - mean) / std per output channel,
//! fitted on the training targets in mm), so the model file's normaliser
//! inverts the head's output like a direct head's. The target statistics are
//! part of [`KinematicParams`] and so of the model description.
//!
//! **Outside the workspace.** IK and FK are the total maps of
//! [`crate::robot::kinematics::leg_angle_smooth`] and
//! [`crate::robot::kinematics::forward_smooth`]: the exact closed forms above a
//! smooth floor on their discriminants (at [`SMOOTH_FLOOR`] of the largest
//! value, i.e. about |sin| < 0.1 from a singularity), a positive C1 extension
//! below it. A start estimate beyond reach or at a singular pose therefore
//! gets a defined value (the nearest-to-straight leg pose) and a finite
//! gradient, never NaN; the gradient fades with the distance beyond the
//! boundary. The train grid is well above the floor.
//!
//! The kinematics run in f64 whatever the network's float is (they are 2x2
//! per step, nothing next to the LSTM), so f32 training and the f64
//! gradient check run the same arithmetic.
//!
//! [`SMOOTH_FLOOR`]: crate::robot::kinematics::SMOOTH_FLOOR

use crate::robot::kinematics::{
    forward_smooth, leg_angle_smooth, AssemblyMode, Geometry, KinematicsError, Leg, WorkingMode,
};
use crate::Real;
use serde::{Deserialize, Serialize};

/// What the kinematic head needs besides the network: the robot and the
/// target scale. Part of [`crate::nn::ModelConfig`], so a model file carries it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KinematicParams {
    /// Link lengths, m.
    pub geometry: Geometry,
    /// IK branch at the start.
    pub working_mode: WorkingMode,
    /// FK branch along the trial.
    pub assembly_mode: AssemblyMode,
    /// Target normaliser mean (X, Y), mm.
    pub target_mean_mm: [f64; 2],
    /// Target normaliser standard deviation (X, Y), mm.
    pub target_std_mm: [f64; 2],
}

impl Default for KinematicParams {
    /// The paper profile's robot, elbows out, assembly `-`, and a target scale
    /// of the paper's train grid (centre (0, -310) mm, the spreads of a
    /// uniform grid) until the trainer sets the fitted one.
    fn default() -> Self {
        KinematicParams {
            geometry: Geometry::paper(),
            working_mode: WorkingMode::ELBOWS_OUT,
            assembly_mode: AssemblyMode::Minus,
            target_mean_mm: [0.0, -310.0],
            target_std_mm: [110.0, 45.0],
        }
    }
}

impl KinematicParams {
    /// Checks the geometry and that the scale is usable.
    pub fn validate(&self) -> Result<(), String> {
        self.geometry
            .validate()
            .map_err(|e: KinematicsError| e.to_string())?;
        for c in 0..2 {
            let (m, s) = (self.target_mean_mm[c], self.target_std_mm[c]);
            if !(m.is_finite() && s.is_finite() && s > 0.0) {
                return Err(format!(
                    "kinematic head: target scale of output {c} must be finite with a positive std (mean {m} mm, std {s} mm)"
                ));
            }
        }
        Ok(())
    }

    /// z-scored -> mm for output channel `c`.
    pub fn to_mm(&self, z: f64, c: usize) -> f64 {
        z * self.target_std_mm[c] + self.target_mean_mm[c]
    }

    /// mm -> z-scored for output channel `c`.
    pub fn to_z(&self, mm: f64, c: usize) -> f64 {
        (mm - self.target_mean_mm[c]) / self.target_std_mm[c]
    }

    /// The start's motor angles and d(t1, t4)/d(x0, y0) (rad/m, rows t1, t4)
    /// for a start in mm.
    pub(crate) fn start_angles(&self, start_mm: [f64; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
        let p0 = [start_mm[0] * 1e-3, start_mm[1] * 1e-3];
        let g = &self.geometry;
        let (t1, g1) = leg_angle_smooth(g, p0, Leg::Left, self.working_mode.s1);
        let (t4, g4) = leg_angle_smooth(g, p0, Leg::Right, self.working_mode.s2);
        ([t1, t4], [g1, g4])
    }

    /// The position in mm and d P / d q (mm/rad) for motor angles `q`.
    pub(crate) fn position_mm(&self, q: [f64; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
        let (p, j) = forward_smooth(&self.geometry, q[0], q[1], self.assembly_mode);
        (
            [p[0] * 1e3, p[1] * 1e3],
            [
                [j[0][0] * 1e3, j[0][1] * 1e3],
                [j[1][0] * 1e3, j[1][1] * 1e3],
            ],
        )
    }
}

/// The head's descriptor (no parameters of its own).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct KinematicHead {
    pub params: KinematicParams,
}

/// What forward keeps for backward (and for re-homing), for one `(B, T)`.
#[derive(Clone, Debug)]
pub struct KinematicCache<T> {
    /// (B, 2) pooled start estimate, mm.
    pub start_mm: Vec<f64>,
    /// (B, 2) start motor angles (t1, t4), rad.
    pub q0: Vec<f64>,
    /// (B, 2) RMS spread over time of the per-step start estimates, mm.
    pub spread_mm: Vec<f64>,
    /// (B, 4) d(t1, t4)/d(x0, y0) row-major, rad/mm.
    ik_jac: Vec<f64>,
    /// (B, T, 4) d(X, Y)/d(t1, t4) row-major, mm/rad.
    fk_jac: Vec<f64>,
    _t: core::marker::PhantomData<T>,
}

impl<T: Real> KinematicCache<T> {
    /// Buffers for batches of `b` sequences of `t` steps.
    pub fn new(b: usize, t: usize) -> Self {
        KinematicCache {
            start_mm: vec![0.0; 2 * b],
            q0: vec![0.0; 2 * b],
            spread_mm: vec![0.0; 2 * b],
            ik_jac: vec![0.0; 4 * b],
            fk_jac: vec![0.0; 4 * b * t],
            _t: core::marker::PhantomData,
        }
    }
}

impl KinematicHead {
    /// Assigns `out (B, T, 2)` from the last FC's `y (B, T, 2)` and the
    /// relative encoder angles `dq (B, T, 2)` (rad), both z-scored spaces as
    /// in the module docs.
    pub fn forward<T: Real>(
        &self,
        y: &[T],
        dq: &[T],
        out: &mut [T],
        cache: &mut KinematicCache<T>,
        b: usize,
        t: usize,
    ) {
        let k = &self.params;
        let inv_t = 1.0 / t as f64;
        for e in 0..b {
            let ys = &y[e * t * 2..(e + 1) * t * 2];
            let mut s = [0.0f64; 2];
            for row in ys.chunks_exact(2) {
                s[0] += row[0].to_f64();
                s[1] += row[1].to_f64();
            }
            let s = [s[0] * inv_t, s[1] * inv_t];
            let mut var = [0.0f64; 2];
            for row in ys.chunks_exact(2) {
                for c in 0..2 {
                    let d = row[c].to_f64() - s[c];
                    var[c] += d * d;
                }
            }
            let start = [k.to_mm(s[0], 0), k.to_mm(s[1], 1)];
            let (q0, gik) = k.start_angles(start);
            cache.start_mm[2 * e..2 * e + 2].copy_from_slice(&start);
            cache.q0[2 * e..2 * e + 2].copy_from_slice(&q0);
            for c in 0..2 {
                cache.spread_mm[2 * e + c] = (var[c] * inv_t).sqrt() * k.target_std_mm[c];
            }
            // rad/m -> rad/mm.
            cache.ik_jac[4 * e..4 * e + 4].copy_from_slice(&[
                gik[0][0] * 1e-3,
                gik[0][1] * 1e-3,
                gik[1][0] * 1e-3,
                gik[1][1] * 1e-3,
            ]);
            for s in 0..t {
                let i = e * t + s;
                let q = [q0[0] + dq[2 * i].to_f64(), q0[1] + dq[2 * i + 1].to_f64()];
                let (p, j) = k.position_mm(q);
                out[2 * i] = T::from_f64(k.to_z(p[0], 0));
                out[2 * i + 1] = T::from_f64(k.to_z(p[1], 1));
                cache.fk_jac[4 * i..4 * i + 4]
                    .copy_from_slice(&[j[0][0], j[0][1], j[1][0], j[1][1]]);
            }
        }
    }

    /// Adds `dL/dy` into `dy (B, T, 2)` given `dout = dL/dout (B, T, 2)`:
    /// dL/dq0 = sum_t J_FK(t)^T dL/dP(t), dL/dp0 = J_IK^T dL/dq0, and each
    /// step's share of the pooled start is std/T.
    pub fn backward<T: Real>(
        &self,
        dout: &[T],
        cache: &KinematicCache<T>,
        dy: &mut [T],
        b: usize,
        t: usize,
    ) {
        let k = &self.params;
        for e in 0..b {
            let mut gq = [0.0f64; 2];
            for s in 0..t {
                let i = e * t + s;
                // out = (P - mean) / std.
                let gp = [
                    dout[2 * i].to_f64() / k.target_std_mm[0],
                    dout[2 * i + 1].to_f64() / k.target_std_mm[1],
                ];
                let j = &cache.fk_jac[4 * i..4 * i + 4];
                gq[0] += j[0] * gp[0] + j[2] * gp[1];
                gq[1] += j[1] * gp[0] + j[3] * gp[1];
            }
            let ji = &cache.ik_jac[4 * e..4 * e + 4];
            let gstart = [ji[0] * gq[0] + ji[2] * gq[1], ji[1] * gq[0] + ji[3] * gq[1]];
            let gy = [
                T::from_f64(gstart[0] * k.target_std_mm[0] / t as f64),
                T::from_f64(gstart[1] * k.target_std_mm[1] / t as f64),
            ];
            for row in dy[e * t * 2..(e + 1) * t * 2].chunks_exact_mut(2) {
                row[0] += gy[0];
                row[1] += gy[1];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_constant_output_is_a_start_carried_by_the_encoders() {
        let k = KinematicParams::default();
        let head = KinematicHead { params: k };
        let (b, t) = (1, 3);
        // The network says the start is (50, -300) mm at every step.
        let z = [k.to_z(50.0, 0), k.to_z(-300.0, 1)];
        let y: Vec<f64> = (0..t).flat_map(|_| z).collect();
        let dq = vec![0.0, 0.0, 0.01, -0.02, -0.03, 0.01];
        let mut out = vec![0.0; 6];
        let mut cache = KinematicCache::<f64>::new(b, t);
        head.forward(&y, &dq, &mut out, &mut cache, b, t);
        assert!((k.to_mm(out[0], 0) - 50.0).abs() < 1e-6);
        assert!((k.to_mm(out[1], 1) + 300.0).abs() < 1e-6);
        let q =
            crate::robot::kinematics::inverse(&k.geometry, [0.05, -0.3], WorkingMode::ELBOWS_OUT)
                .unwrap();
        let (p, _) = crate::robot::kinematics::forward(
            &k.geometry,
            q.t1 + 0.01,
            q.t4 - 0.02,
            AssemblyMode::Minus,
        )
        .unwrap();
        assert!((k.to_mm(out[2], 0) - 1e3 * p[0]).abs() < 1e-6);
        assert!((k.to_mm(out[3], 1) - 1e3 * p[1]).abs() < 1e-6);
        assert!(cache.spread_mm.iter().all(|s| s.abs() < 1e-9));
    }

    #[test]
    fn unreachable_starts_give_finite_values_and_gradients() {
        let head = KinematicHead {
            params: KinematicParams::default(),
        };
        let (b, t) = (3, 2);
        // z = 1e3 is 110 m away; z = -7 in y is above the motors.
        let y = vec![1e3, 0.0, 1e3, 0.0, 0.0, 7.0, 0.0, 7.0, 0.0, 1e-3, 0.0, 1e-3];
        let dq = vec![
            0.0, 0.0, 3.0, -3.0, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0, 40.0, 40.0,
        ];
        let mut out = vec![0.0; 12];
        let mut cache = KinematicCache::<f64>::new(b, t);
        head.forward(&y, &dq, &mut out, &mut cache, b, t);
        assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
        let mut dy = vec![0.0; 12];
        head.backward(&[1.0; 12], &cache, &mut dy, b, t);
        assert!(dy.iter().all(|v| v.is_finite()), "{dy:?}");
    }
}
