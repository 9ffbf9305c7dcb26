//! Manipulability of the five-bar (paper section 2.4, Figure 4).
//!
//! For Pdot = J qdot, the velocity ellipse {J qdot : |qdot| <= 1} has semi-axes
//! sigma_i (m/rad) along the left singular vectors u_i of J. Statically,
//! tau = J^T F, so the force ellipse {F : |J^T F| <= 1} has semi-axes 1/sigma_i
//! (N per N m = 1/m) along the same u_i: the robot resists forces best (small
//! joint torque per newton) where it moves worst. Yoshikawa's manipulability is
//! w = sqrt(det(J J^T)) = |det J| = sigma_1 sigma_2.

use super::kinematics::{self, Geometry, Joints, KinematicsError, WorkingMode};
use serde::{Deserialize, Serialize};

/// Singular values (sigma_1 >= sigma_2 >= 0) of a 2x2 matrix and the angle (rad,
/// from +x) of the left singular vector u_1 belonging to sigma_1.
///
/// J J^T = [[a, b], [b, c]] has eigenvalues (a + c)/2 +- sqrt(((a - c)/2)^2 + b^2)
/// with the larger one's eigenvector at angle atan2(2b, a - c)/2. sigma_2 is taken
/// as |det J| / sigma_1, which stays accurate when J is nearly singular.
pub(crate) fn svd2(j: &[[f64; 2]; 2]) -> ([f64; 2], f64) {
    let a = j[0][0] * j[0][0] + j[0][1] * j[0][1];
    let b = j[0][0] * j[1][0] + j[0][1] * j[1][1];
    let c = j[1][0] * j[1][0] + j[1][1] * j[1][1];
    let half_diff = 0.5 * (a - c);
    let lam1 = 0.5 * (a + c) + half_diff.hypot(b);
    let s1 = lam1.max(0.0).sqrt();
    let det = (j[0][0] * j[1][1] - j[0][1] * j[1][0]).abs();
    let s2 = if s1 > 0.0 { det / s1 } else { 0.0 };
    (([s1, s2.min(s1)]), 0.5 * (2.0 * b).atan2(a - c))
}

/// An ellipse by its semi-axes and the direction of the major one.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ellipse {
    /// Major semi-axis.
    pub major: f64,
    /// Minor semi-axis.
    pub minor: f64,
    /// Angle of the major axis from +x (rad, in (-pi/2, pi/2]).
    pub angle: f64,
}

/// Wraps an axis direction (defined modulo pi) into (-pi/2, pi/2].
fn axis_angle(a: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let w = a.rem_euclid(pi);
    if w > 0.5 * pi {
        w - pi
    } else {
        w
    }
}

/// Everything the manipulability analysis reports for one pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manipulability {
    /// The Jacobian used (exact or the paper's approximation), Pdot = J qdot.
    pub jacobian: [[f64; 2]; 2],
    /// Yoshikawa manipulability w = |det J| (m^2/rad^2).
    pub w: f64,
    /// Singular values sigma_1 >= sigma_2 (m/rad).
    pub sigma: [f64; 2],
    /// Velocity ellipse: semi-axes sigma_1, sigma_2 (m/s per rad/s).
    pub velocity: Ellipse,
    /// Force ellipse: semi-axes 1/sigma_2, 1/sigma_1 (N per N m), major along u_2.
    /// `None` when sigma_2 = 0 (the ellipse degenerates to an infinite strip).
    pub force: Option<Ellipse>,
    /// Inverse condition number sigma_2 / sigma_1 (1 = isotropic, 0 = singular).
    pub isotropy: f64,
    /// Parallel-singularity index |sin(t5 - t2)|.
    pub kappa_parallel: f64,
    /// Serial-singularity index min over legs of |sin(distal - proximal)|.
    pub kappa_serial: f64,
}

/// Analyses an arbitrary 2x2 Jacobian at joint angles `q` (for the indices).
pub(crate) fn analyze_matrix(j: [[f64; 2]; 2], q: &Joints) -> Manipulability {
    let (sigma, angle) = svd2(&j);
    let velocity = Ellipse {
        major: sigma[0],
        minor: sigma[1],
        angle: axis_angle(angle),
    };
    let force = (sigma[1] > 0.0).then(|| Ellipse {
        major: 1.0 / sigma[1],
        minor: 1.0 / sigma[0],
        angle: axis_angle(angle + 0.5 * std::f64::consts::PI),
    });
    Manipulability {
        jacobian: j,
        w: sigma[0] * sigma[1],
        sigma,
        velocity,
        force,
        isotropy: if sigma[0] > 0.0 {
            sigma[1] / sigma[0]
        } else {
            0.0
        },
        kappa_parallel: q.kappa_parallel(),
        kappa_serial: q.kappa_serial(),
    }
}

/// Exact manipulability at joint angles `q` (J = A^-1 B). Errors at a parallel
/// singularity, where J is unbounded.
pub fn at_joints(g: &Geometry, q: &Joints) -> Result<Manipulability, KinematicsError> {
    Ok(analyze_matrix(kinematics::jacobian(g, q)?, q))
}

/// Exact manipulability at end-effector position `p` in working mode `mode`.
pub fn at_point(
    g: &Geometry,
    p: [f64; 2],
    mode: WorkingMode,
) -> Result<(Joints, Manipulability), KinematicsError> {
    let q = kinematics::inverse(g, p, mode)?;
    Ok((q, at_joints(g, &q)?))
}

/// **The paper's approximation, not the robot's Jacobian.** Baek (2026) eq. for
/// J(q) = (J_R + J_L)/2: the average of the two serial two-link Jacobians, each in
/// the paper's relative-angle form (proximal angle, distal angle relative to it):
///   J_L = [[-L1 s1 - L2 s2, -L2 s2], [L1 c1 + L2 c2, L2 c2]] (t1, t2 - t1),
///   J_R = [[-L4 s4 - L3 s5, -L3 s5], [L4 c4 + L3 c5, L3 c5]] (t4, t5 - t4).
/// It maps no real joint-rate vector to Pdot, and on x = 0 with a symmetric robot
/// its second row vanishes (c4 = -c1, c5 = -c2), so it is exactly singular there.
/// Provided only to reproduce the paper's Figure 4 for comparison.
pub(crate) fn paper_average_jacobian(g: &Geometry, q: &Joints) -> [[f64; 2]; 2] {
    let (s1, c1) = q.t1.sin_cos();
    let (s2, c2) = q.t2.sin_cos();
    let (s4, c4) = q.t4.sin_cos();
    let (s5, c5) = q.t5.sin_cos();
    let jl = [
        [-g.l1 * s1 - g.l2 * s2, -g.l2 * s2],
        [g.l1 * c1 + g.l2 * c2, g.l2 * c2],
    ];
    let jr = [
        [-g.l4 * s4 - g.l3 * s5, -g.l3 * s5],
        [g.l4 * c4 + g.l3 * c5, g.l3 * c5],
    ];
    [
        [0.5 * (jl[0][0] + jr[0][0]), 0.5 * (jl[0][1] + jr[0][1])],
        [0.5 * (jl[1][0] + jr[1][0]), 0.5 * (jl[1][1] + jr[1][1])],
    ]
}

/// Manipulability with the paper's averaged-arm approximation (see
/// [`paper_average_jacobian`]); never errors on a singular matrix.
pub(crate) fn paper_at_joints(g: &Geometry, q: &Joints) -> Manipulability {
    analyze_matrix(paper_average_jacobian(g, q), q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::kinematics::{inverse, AssemblyMode};

    #[test]
    fn svd_matches_definition() {
        let j = [[0.3, -0.1], [0.2, 0.05]];
        let (s, ang) = svd2(&j);
        // J J^T u1 = sigma1^2 u1.
        let u = [ang.cos(), ang.sin()];
        let jjt = [[0.1, 0.055], [0.055, 0.0425]];
        let v = [
            jjt[0][0] * u[0] + jjt[0][1] * u[1],
            jjt[1][0] * u[0] + jjt[1][1] * u[1],
        ];
        assert!(
            (v[0] - s[0] * s[0] * u[0]).abs() < 1e-14 && (v[1] - s[0] * s[0] * u[1]).abs() < 1e-14
        );
        assert!((s[0] * s[1] - (0.3f64 * 0.05 + 0.1 * 0.2)).abs() < 1e-15);
        assert!((s[0] * s[0] + s[1] * s[1] - (0.09 + 0.01 + 0.04 + 0.0025)).abs() < 1e-15);
    }

    #[test]
    fn test_vector_and_ellipses() {
        let g = Geometry::paper();
        let (q, m) = at_point(&g, [0.0, -0.30], WorkingMode::ELBOWS_OUT).unwrap();
        assert_eq!(AssemblyMode::of(&q), AssemblyMode::Minus);
        assert!((m.w - 0.031278).abs() < 1e-6, "w = {}", m.w);
        // J = [[a, a], [-b, b]]: columns orthogonal, singular values sqrt(2) a and
        // sqrt(2) b, with u along x for the larger (a > b).
        assert!((m.sigma[0] - 0.128789 * 2f64.sqrt()).abs() < 1e-5);
        assert!((m.sigma[1] - 0.121433 * 2f64.sqrt()).abs() < 1e-5);
        assert!(m.velocity.angle.abs() < 1e-9);
        let f = m.force.unwrap();
        assert!((f.angle.abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert!((f.major - 1.0 / m.sigma[1]).abs() < 1e-12);
        assert!((m.kappa_parallel - (q.t5 - q.t2).sin().abs()).abs() < 1e-15);
    }

    #[test]
    fn paper_approximation_is_singular_on_the_axis() {
        let g = Geometry::paper();
        let q = inverse(&g, [0.0, -0.30], WorkingMode::ELBOWS_OUT).unwrap();
        let m = paper_at_joints(&g, &q);
        assert!(m.w < 1e-15, "w = {}", m.w);
        assert!(m.force.is_none() || m.force.unwrap().major > 1e12);
        let q = inverse(&g, [0.1, -0.30], WorkingMode::ELBOWS_OUT).unwrap();
        assert!(paper_at_joints(&g, &q).w > 1e-4);
    }
}
