//! Joint friction at the link side: Stribeck + Coulomb + viscous,
//! tau_f(w) = (tau_c + (tau_s - tau_c) exp(-(w / w_s)^2)) tanh(w / w_0) + b w.
//!
//! tau_f is odd in w and w tau_f(w) >= 0 for every w (all three factors keep the
//! sign of w), so friction never adds energy. The tanh replaces sign(w) so the
//! equations stay smooth; its slope at rest, tau_s / w_0, is what makes the
//! system stiff (see `robot::dynamics` for the integrator consequence).

use crate::robot::profile::Profile;

/// Friction parameters of both actuated joints for one trial.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Friction {
    /// Coulomb torque per joint (left, right), N m.
    pub coulomb: [f64; 2],
    /// Stiction torque per joint, N m.
    pub stiction: [f64; 2],
    /// Stribeck speed w_s, rad/s.
    pub stribeck_speed: f64,
    /// tanh regularisation speed w_0, rad/s.
    pub tanh_speed: f64,
    /// Viscous coefficient b, N m s/rad.
    pub viscous: f64,
}

impl Friction {
    /// Friction of the profile with the per-trial Coulomb scale factors applied
    /// (1 + N(0, sigma) per joint, drawn by the caller; stiction follows Coulomb).
    pub fn from_profile(profile: &Profile, coulomb_scale: [f64; 2]) -> Friction {
        let f = &profile.friction;
        let coulomb = [
            f.coulomb_left_nm * coulomb_scale[0],
            f.coulomb_right_nm * coulomb_scale[1],
        ];
        Friction {
            coulomb,
            stiction: [coulomb[0] * f.stiction_ratio, coulomb[1] * f.stiction_ratio],
            stribeck_speed: f.stribeck_speed_rad_s,
            tanh_speed: f.tanh_speed_rad_s,
            viscous: f.viscous_nm_s_rad,
        }
    }

    /// No friction at all.
    pub fn none() -> Friction {
        Friction {
            coulomb: [0.0; 2],
            stiction: [0.0; 2],
            stribeck_speed: 1.0,
            tanh_speed: 1.0,
            viscous: 0.0,
        }
    }

    /// Friction torque of joint `i` (0 left, 1 right) at link speed `w`, N m.
    #[inline]
    pub fn torque(&self, i: usize, w: f64) -> f64 {
        let r = w / self.stribeck_speed;
        let level = self.coulomb[i] + (self.stiction[i] - self.coulomb[i]) * (-r * r).exp();
        level * (w / self.tanh_speed).tanh() + self.viscous * w
    }

    /// Both joints' friction torques.
    #[inline]
    pub fn torques(&self, w: [f64; 2]) -> [f64; 2] {
        [self.torque(0, w[0]), self.torque(1, w[1])]
    }

    /// Slope d tau_f / dw of joint `i` at rest: tau_s / w_0 + b, the largest slope
    /// anywhere (the Stribeck dip only lowers it), N m s/rad.
    pub(crate) fn max_slope(&self, i: usize) -> f64 {
        self.stiction[i].max(self.coulomb[i]) / self.tanh_speed + self.viscous
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn friction_is_odd_dissipative_and_has_the_documented_levels() {
        let f = Friction::from_profile(&Profile::paper(), [1.0, 1.0]);
        for w in [-3.0, -0.1, -1e-3, -1e-6, 0.0, 1e-6, 1e-3, 0.1, 3.0] {
            for i in 0..2 {
                assert_eq!(f.torque(i, w), -f.torque(i, -w));
                assert!(w * f.torque(i, w) >= 0.0);
            }
        }
        // Well above w_s: Coulomb + viscous; between w_0 and w_s: about stiction.
        assert!((f.torque(0, 1.0) - (0.80 + 0.02)).abs() < 1e-9);
        assert!((f.torque(1, 0.01) - 1.1 * 0.82 * 0.0f64.max(1.0)).abs() < 0.03);
        // The slope at rest bounds the numerical slope.
        let h = 1e-9;
        let slope = (f.torque(0, h) - f.torque(0, -h)) / (2.0 * h);
        assert!(
            (slope - f.max_slope(0)).abs() < 1e-3 * slope,
            "{slope} vs {}",
            f.max_slope(0)
        );
    }
}
