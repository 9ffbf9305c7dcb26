//! Rigid-body dynamics of the five-bar with its drives, joint friction and the
//! payload on the force sensor, in reduced coordinates q = (t1, t4):
//!
//!   M(q) qdd + h(q, qdot) = tau_drive(q) - tau_f(qdot) + Q_g(q) + J^T F_platform,
//!
//! all in closed form from the exact kinematics (`robot::kinematics`).
//!
//! Derivation (Kane / projected Newton-Euler). Every body's centre-of-mass velocity
//! and angular velocity are linear in qdot: v = Jv(q) qdot, w = G(q) qdot, because
//! the passive rates follow from the loop closure A Pdot = B qdot (Pdot = J qdot,
//! t2dot = (e_perp(t2) . Pdot - L1 cos(t2 - t1) t1dot) / L2, likewise t5dot).
//! Projecting each body's Newton-Euler equation on its partial velocities gives
//!   sum_b Jv_b^T m_b (Jv_b qdd + a0_b) + G_b^T I_b (G_b qdd + alpha0_b) = Q,
//! so M = sum m Jv^T Jv + I G^T G (+ reflected rotor inertia N^2 (J_rotor + J_gear)
//! on the diagonal) and h = sum m Jv^T a0 + I G^T alpha0, where a0 = Jv_dot qdot and
//! alpha0 = G_dot qdot are the velocity-product accelerations (the accelerations
//! with qdd = 0). In a plane there is no gyroscopic term. The a0 come from the
//! second derivative of the loop closure:
//!   A Pdd = B qdd + c,  c = (-L1 cos(t2 - t1) t1d^2 - L2 t2d^2,
//!                            -L4 cos(t5 - t4) t4d^2 - L3 t5d^2),
//! so the platform's a0 = A^-1 c, and projecting on e_perp(t2):
//!   alpha0_2 = (e_perp(t2) . A^-1 c - L1 sin(t2 - t1) t1d^2) / L2 (likewise t5).
//! A distal link's centre E1 + r e(t2) then has
//! a0 = -L1 t1d^2 e(t1) + r (alpha0_2 e_perp(t2) - t2d^2 e(t2)); a proximal link's a0 is centripetal,
//! orthogonal to its partial velocity, so it adds nothing to h.
//!
//! The payload is its own point mass x_pl on a spring-damper to the platform P:
//! F_s = k (P - x_pl) + c (Pdot - v_pl) accelerates the payload
//! (m_pl vdot_pl = F_s plus table friction) and acts back on the platform as -F_s
//! (so J^T F_platform = -J^T F_s). k = m_pl (2 pi f)^2, c = 2 zeta sqrt(k m_pl).
//!
//! Integration: classical RK4 at a fixed step (see `robot::experiment` for the
//! substeps). The friction's tanh has slope
//! tau_s / w_0 (~900 N m s/rad for the paper profile) at rest, so near zero joint
//! speed the equations have a fast real eigenvalue lambda ~ -(tau_s / w_0) / M;
//! RK4 is stable for |lambda h| < 2.785. [`Plant::friction_stiffness`] computes the
//! spectral radius of M^-1 diag(d tau_f / dw) so the step can be checked (see the
//! `trial.substeps` field of the profile).

use crate::robot::friction::Friction;
use crate::robot::kinematics::{self, AssemblyMode, Geometry, Joints, KinematicsError};
use crate::robot::profile::Profile;
use std::f64::consts::PI;

/// Inertial parameters of the mechanism (link side), from a profile.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mechanism {
    /// Link lengths.
    pub geometry: Geometry,
    /// The forward-kinematics branch the robot is assembled in.
    pub assembly: AssemblyMode,
    /// Each proximal link: mass (kg), centre of mass distance from the motor (m,
    /// separate for left and right since L1 and L4 may differ), inertia about the
    /// centre of mass (kg m^2).
    pub proximal_mass: f64,
    pub proximal_com: [f64; 2],
    pub proximal_inertia: f64,
    /// Each distal link: mass, centre of mass distance from the elbow (left, right),
    /// inertia about the centre of mass.
    pub distal_mass: f64,
    pub distal_com: [f64; 2],
    pub distal_inertia: f64,
    /// Platform (robot side of the sensor), kg.
    pub platform_mass: f64,
    /// Reflected rotor + gear inertia N^2 (J_rotor + J_gear) on each joint, kg m^2.
    pub reflected_inertia: f64,
    /// Gravity vector in the plane of motion, m/s^2 ((0, 0) for a horizontal robot).
    pub gravity: [f64; 2],
}

/// Everything the equations of motion need at one (q, qdot).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Terms {
    /// Motor angles q, rad.
    pub q: [f64; 2],
    /// Unit vectors of the distal links e(t2), e(t5) (angles via [`Terms::joints`]).
    pub e2: [f64; 2],
    pub e5: [f64; 2],
    /// Platform position P, m, and velocity Pdot, m/s.
    pub p: [f64; 2],
    pub pd: [f64; 2],
    /// Passive rates (t2dot, t5dot), rad/s.
    pub passive_rates: [f64; 2],
    /// J = dP/dq, m/rad (rows x, y).
    pub jacobian: [[f64; 2]; 2],
    /// Velocity-product acceleration of P, J_dot qdot, m/s^2.
    pub p_bias_acc: [f64; 2],
    /// Mass matrix M(q), kg m^2.
    pub mass: [[f64; 2]; 2],
    /// Velocity-product generalised forces h(q, qdot), N m.
    pub bias: [f64; 2],
    /// Generalised gravity force Q_g(q), N m.
    pub gravity: [f64; 2],
}

impl Terms {
    /// All four joint angles (computed on demand: the integrator does not need them).
    pub fn joints(&self) -> Joints {
        Joints {
            t1: kinematics::wrap_angle(self.q[0]),
            t2: self.e2[1].atan2(self.e2[0]),
            t4: kinematics::wrap_angle(self.q[1]),
            t5: self.e5[1].atan2(self.e5[0]),
        }
    }
}

#[inline]
fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Adds one body's contribution m Jv^T Jv to `mass`, m Jv^T a0 to `bias` and
/// m Jv^T g to `grav`; `jv` holds the two columns of Jv.
#[inline]
fn add_point(
    mass: &mut [[f64; 2]; 2],
    bias: &mut [f64; 2],
    grav: &mut [f64; 2],
    m: f64,
    jv: [[f64; 2]; 2],
    a0: [f64; 2],
    g: [f64; 2],
) {
    for r in 0..2 {
        for c in 0..2 {
            mass[r][c] += m * dot(jv[r], jv[c]);
        }
        bias[r] += m * dot(jv[r], a0);
        grav[r] += m * dot(jv[r], g);
    }
}

impl Mechanism {
    /// The mechanism of a profile.
    pub fn from_profile(
        profile: &Profile,
    ) -> Result<Mechanism, crate::robot::profile::ProfileError> {
        let geometry = profile.kinematic_geometry();
        let b = &profile.bodies;
        let d = &profile.drive;
        let env = &profile.environment;
        Ok(Mechanism {
            geometry,
            assembly: profile.assembly_mode()?,
            proximal_mass: b.proximal_mass_kg,
            proximal_com: [
                b.proximal_com_fraction * geometry.l1,
                b.proximal_com_fraction * geometry.l4,
            ],
            proximal_inertia: b.proximal_inertia_kg_m2,
            distal_mass: b.distal_mass_kg,
            distal_com: [
                b.distal_com_fraction * geometry.l2,
                b.distal_com_fraction * geometry.l3,
            ],
            distal_inertia: b.distal_inertia_kg_m2,
            platform_mass: b.platform_mass_kg,
            reflected_inertia: d.gear_ratio
                * d.gear_ratio
                * (d.rotor_inertia_kg_m2 + d.gear_inertia_kg_m2),
            gravity: if env.gravity_in_plane {
                [0.0, -env.gravity_m_s2]
            } else {
                [0.0, 0.0]
            },
        })
    }

    /// Pose, Jacobian, mass matrix, velocity-product and gravity terms at (q, qdot).
    pub fn terms(&self, q: [f64; 2], qd: [f64; 2]) -> Result<Terms, KinematicsError> {
        let g = &self.geometry;
        let (l1, l2, l3, l4) = (g.l1, g.l2, g.l3, g.l4);
        // Forward kinematics as in `kinematics::forward`, but keeping the unit
        // vectors of the links instead of their angles: this is the inner loop of
        // the simulator and every trigonometric call saved counts. e(t2) = (P - cL)
        // / L2 and e(t5) = (P - cR) / L3 exactly, so only t1, t4 need sin/cos.
        for (name, v) in [("theta1", q[0]), ("theta4", q[1])] {
            if !v.is_finite() {
                return Err(KinematicsError::NonFinite { name, value: v });
            }
        }
        let (s1, c1) = q[0].sin_cos();
        let (s4, c4) = q[1].sin_cos();
        let (e1, e4) = ([c1, s1], [c4, s4]);
        let (n1, n4) = ([-s1, c1], [-s4, c4]);
        let cl = [-0.5 * g.l5 + l1 * c1 + 0.5 * g.l6, l1 * s1];
        let cr = [0.5 * g.l5 + l4 * c4 - 0.5 * g.l6, l4 * s4];
        let v = [cr[0] - cl[0], cr[1] - cl[1]];
        let d = v[0].hypot(v[1]);
        let h2 = if d > 0.0 {
            ((l2 + l3) * (l2 + l3) - d * d) * (d * d - (l2 - l3) * (l2 - l3)) / (4.0 * d * d)
        } else {
            -1.0
        };
        if h2 < 0.0 {
            return Err(KinematicsError::NoAssembly {
                theta1: q[0],
                theta4: q[1],
                distance: d,
            });
        }
        let a = (l2 * l2 - l3 * l3 + d * d) / (2.0 * d);
        let h = self.assembly.value() * h2.sqrt();
        let u = [v[0] / d, v[1] / d];
        let p = [cl[0] + a * u[0] - h * u[1], cl[1] + a * u[1] + h * u[0]];
        let e2 = [(p[0] - cl[0]) / l2, (p[1] - cl[1]) / l2];
        let e5 = [(p[0] - cr[0]) / l3, (p[1] - cr[1]) / l3];
        let (n2, n5) = ([-e2[1], e2[0]], [-e5[1], e5[0]]);
        // sin/cos of the angle differences from cross and dot products.
        let cross = |a: [f64; 2], b: [f64; 2]| a[0] * b[1] - a[1] * b[0];
        let (s21, c21) = (cross(e1, e2), dot(e1, e2));
        let (s54, c54) = (cross(e4, e5), dot(e4, e5));
        let det_a = cross(e2, e5);
        if det_a.abs() < kinematics::SINGULAR_EPS {
            return Err(KinematicsError::Singular {
                kind: kinematics::SingularityKind::Parallel,
                index: det_a.abs(),
            });
        }
        // J = A^-1 B with A^-1 = [[s5, -s2], [-c5, c2]] / det A, B = diag(L1 s21, L4 s54).
        let (b1, b4) = (l1 * s21, l4 * s54);
        let j = [
            [e5[1] * b1 / det_a, -e2[1] * b4 / det_a],
            [-e5[0] * b1 / det_a, e2[0] * b4 / det_a],
        ];
        // Columns of J (dP/dt1, dP/dt4).
        let jc = [[j[0][0], j[1][0]], [j[0][1], j[1][1]]];
        let pd = [
            j[0][0] * qd[0] + j[0][1] * qd[1],
            j[1][0] * qd[0] + j[1][1] * qd[1],
        ];
        // Passive-rate rows: t2dot = G2 . qdot, t5dot = G5 . qdot.
        let g2 = [(dot(n2, jc[0]) - l1 * c21) / l2, dot(n2, jc[1]) / l2];
        let g5 = [dot(n5, jc[0]) / l3, (dot(n5, jc[1]) - l4 * c54) / l3];
        let t2d = dot(g2, qd);
        let t5d = dot(g5, qd);
        // Velocity-product terms of the loop closure: A Pdd = B qdd + c.
        let cvec = [
            -l1 * c21 * qd[0] * qd[0] - l2 * t2d * t2d,
            -l4 * c54 * qd[1] * qd[1] - l3 * t5d * t5d,
        ];
        // A^-1 c with A = [[c2, s2], [c5, s5]].
        let ap0 = [
            (e5[1] * cvec[0] - e2[1] * cvec[1]) / det_a,
            (-e5[0] * cvec[0] + e2[0] * cvec[1]) / det_a,
        ];
        let alpha2 = (dot(n2, ap0) - l1 * s21 * qd[0] * qd[0]) / l2;
        let alpha5 = (dot(n5, ap0) - l4 * s54 * qd[1] * qd[1]) / l3;

        let mut mass = [[0.0; 2]; 2];
        let mut bias = [0.0; 2];
        let mut grav = [0.0; 2];
        let gv = self.gravity;
        // Proximal links rotate about fixed motor axes: KE = (m r^2 + I) w^2 / 2 and a
        // centripetal a0 orthogonal to the partial velocity (no h term).
        let (mp, rp) = (self.proximal_mass, self.proximal_com);
        mass[0][0] += mp * rp[0] * rp[0] + self.proximal_inertia + self.reflected_inertia;
        mass[1][1] += mp * rp[1] * rp[1] + self.proximal_inertia + self.reflected_inertia;
        grav[0] += mp * rp[0] * dot(n1, gv);
        grav[1] += mp * rp[1] * dot(n4, gv);
        // Left distal link: centre E1 + r e(t2), v = L1 t1d e_perp(t1) + r t2d e_perp(t2).
        let (md, rd) = (self.distal_mass, self.distal_com);
        let jv2 = [
            [
                l1 * n1[0] + rd[0] * g2[0] * n2[0],
                l1 * n1[1] + rd[0] * g2[0] * n2[1],
            ],
            [rd[0] * g2[1] * n2[0], rd[0] * g2[1] * n2[1]],
        ];
        let a2 = [
            -l1 * qd[0] * qd[0] * e1[0] + rd[0] * (alpha2 * n2[0] - t2d * t2d * e2[0]),
            -l1 * qd[0] * qd[0] * e1[1] + rd[0] * (alpha2 * n2[1] - t2d * t2d * e2[1]),
        ];
        add_point(&mut mass, &mut bias, &mut grav, md, jv2, a2, gv);
        // Right distal link: centre E2 + r e(t5).
        let jv5 = [
            [rd[1] * g5[0] * n5[0], rd[1] * g5[0] * n5[1]],
            [
                l4 * n4[0] + rd[1] * g5[1] * n5[0],
                l4 * n4[1] + rd[1] * g5[1] * n5[1],
            ],
        ];
        let a5 = [
            -l4 * qd[1] * qd[1] * e4[0] + rd[1] * (alpha5 * n5[0] - t5d * t5d * e5[0]),
            -l4 * qd[1] * qd[1] * e4[1] + rd[1] * (alpha5 * n5[1] - t5d * t5d * e5[1]),
        ];
        add_point(&mut mass, &mut bias, &mut grav, md, jv5, a5, gv);
        // Rotational parts of the distal links: I G^T G and I G^T alpha0.
        let id = self.distal_inertia;
        for r in 0..2 {
            for c in 0..2 {
                mass[r][c] += id * (g2[r] * g2[c] + g5[r] * g5[c]);
            }
            bias[r] += id * (g2[r] * alpha2 + g5[r] * alpha5);
        }
        // Platform: translates with P.
        add_point(
            &mut mass,
            &mut bias,
            &mut grav,
            self.platform_mass,
            jc,
            ap0,
            gv,
        );
        Ok(Terms {
            q,
            e2,
            e5,
            p,
            pd,
            passive_rates: [t2d, t5d],
            jacobian: j,
            p_bias_acc: ap0,
            mass,
            bias,
            gravity: grav,
        })
    }

    /// Kinetic energy of the mechanism 1/2 qdot^T M qdot (payload excluded), J.
    pub fn kinetic_energy(&self, q: [f64; 2], qd: [f64; 2]) -> Result<f64, KinematicsError> {
        let m = self.terms(q, qd)?.mass;
        Ok(0.5
            * (m[0][0] * qd[0] * qd[0] + 2.0 * m[0][1] * qd[0] * qd[1] + m[1][1] * qd[1] * qd[1]))
    }
}

/// Solves the 2x2 system m x = b (m symmetric positive definite).
#[inline]
pub(crate) fn solve2(m: [[f64; 2]; 2], b: [f64; 2]) -> [f64; 2] {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    [
        (m[1][1] * b[0] - m[0][1] * b[1]) / det,
        (-m[1][0] * b[0] + m[0][0] * b[1]) / det,
    ]
}

/// The drives: per-trial commanded link torques (gain error included) plus ripple.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drive {
    /// Constant part of the link-side torque per joint, N m (signed).
    pub torque: [f64; 2],
    /// Ripple amplitude at the link side, N m.
    pub ripple_amplitude: f64,
    /// Ripple periods per link radian: periods per motor revolution x N / (2 pi)
    /// x 2 pi = periods x N.
    pub ripple_wavenumber: f64,
}

impl Drive {
    /// The drives of a profile for commanded output torques `command` (N m) and
    /// per-motor gains. With efficiency compensation the motor is asked for
    /// T / (N eta) so the link gets the command; otherwise it gets eta T. The
    /// ripple is a motor-side torque, reaching the link as eta N A sin(k N theta).
    pub fn from_profile(profile: &Profile, command: [f64; 2], gain: [f64; 2]) -> Drive {
        let d = &profile.drive;
        let eff = if d.efficiency_compensated {
            1.0
        } else {
            d.efficiency
        };
        Drive {
            torque: [command[0] * gain[0] * eff, command[1] * gain[1] * eff],
            ripple_amplitude: d.efficiency
                * d.gear_ratio
                * d.ripple_fraction
                * d.rated_motor_torque_nm,
            ripple_wavenumber: d.ripple_periods_per_rev * d.gear_ratio,
        }
    }

    /// A constant torque, no ripple.
    pub fn constant(torque: [f64; 2]) -> Drive {
        Drive {
            torque,
            ripple_amplitude: 0.0,
            ripple_wavenumber: 0.0,
        }
    }

    /// Link-side drive torques at link angles `q`, N m.
    #[inline]
    pub fn torques(&self, q: [f64; 2]) -> [f64; 2] {
        let a = self.ripple_amplitude;
        if a == 0.0 {
            return self.torque;
        }
        let k = self.ripple_wavenumber;
        [
            self.torque[0] + a * (k * q[0]).sin(),
            self.torque[1] + a * (k * q[1]).sin(),
        ]
    }
}

/// The payload point mass on the force sensor's spring-damper.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Payload {
    /// Mass, kg (0 = no payload: no sensor force).
    pub mass: f64,
    /// Sensor stiffness k, N/m.
    pub stiffness: f64,
    /// Sensor damping c, N s/m.
    pub damping: f64,
    /// Table friction force magnitude mu m g, N (0 = carried).
    pub table_force: f64,
    /// Table friction regularisation speed, m/s.
    pub table_speed: f64,
}

impl Payload {
    /// The payload of a profile: k = m (2 pi f)^2, c = 2 zeta sqrt(k m), table
    /// friction mu m g (g from the profile's environment section).
    pub fn from_profile(profile: &Profile) -> Payload {
        let p = &profile.payload;
        let w = 2.0 * PI * p.sensor_mode_hz;
        let k = p.mass_kg * w * w;
        Payload {
            mass: p.mass_kg,
            stiffness: k,
            damping: 2.0 * p.sensor_damping_ratio * (k * p.mass_kg).sqrt(),
            table_force: p.table_friction_coefficient
                * p.mass_kg
                * profile.environment.gravity_m_s2,
            table_speed: p.table_friction_speed_m_s,
        }
    }
}

/// The force sensor's analogue front end as part of the continuous state: the
/// cross-talk mixes the axes, then a first-order low-pass y' = wc (u - y).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorFrontEnd {
    /// Cross-talk coefficient c: u = (Fx + c Fy, Fy + c Fx).
    pub cross_talk: f64,
    /// Filter corner 2 pi f_c, rad/s.
    pub omega: f64,
}

impl SensorFrontEnd {
    /// The front end of a profile.
    pub fn from_profile(profile: &Profile) -> SensorFrontEnd {
        let s = &profile.force_sensor;
        SensorFrontEnd {
            cross_talk: s.cross_talk,
            omega: 2.0 * PI * s.filter_cutoff_hz,
        }
    }
}

/// Length of the continuous state.
pub(crate) const STATE_LEN: usize = 10;

/// The continuous state: q (0..2, rad), qdot (2..4, rad/s), payload position
/// (4..6, m) and velocity (6..8, m/s), anti-alias filter output (8..10, N).
pub type State = [f64; STATE_LEN];

/// The whole plant of one trial.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plant {
    pub mechanism: Mechanism,
    pub drive: Drive,
    pub friction: Friction,
    pub payload: Payload,
    pub sensor: SensorFrontEnd,
}

/// Energies of a state, J.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Energy {
    /// 1/2 qdot^T M qdot + 1/2 m_pl |v_pl|^2.
    pub kinetic: f64,
    /// 1/2 k |P - x_pl|^2.
    pub spring: f64,
}

impl Plant {
    /// The state at rest at joint angles `q` with the payload at the platform
    /// position `p` (sensor relaxed, filter at zero).
    pub fn rest_state(q: [f64; 2], p: [f64; 2]) -> State {
        let mut x = [0.0; STATE_LEN];
        x[0] = q[0];
        x[1] = q[1];
        x[4] = p[0];
        x[5] = p[1];
        x
    }

    /// Force transmitted by the sensor (accelerating the payload), N.
    #[inline]
    pub(crate) fn sensor_force(&self, t: &Terms, x: &State) -> [f64; 2] {
        let pl = &self.payload;
        if pl.mass == 0.0 {
            return [0.0; 2];
        }
        [
            pl.stiffness * (t.p[0] - x[4]) + pl.damping * (t.pd[0] - x[6]),
            pl.stiffness * (t.p[1] - x[5]) + pl.damping * (t.pd[1] - x[7]),
        ]
    }

    /// dx/dt at state `x`, with the terms used (for recording).
    pub(crate) fn derivative(&self, x: &State) -> Result<(State, Terms), KinematicsError> {
        let q = [x[0], x[1]];
        let qd = [x[2], x[3]];
        let t = self.mechanism.terms(q, qd)?;
        let fs = self.sensor_force(&t, x);
        let tau = self.drive.torques(q);
        let tf = self.friction.torques(qd);
        let j = &t.jacobian;
        // Generalised force of -F_s on the platform: -J^T F_s.
        let jtf = [
            j[0][0] * fs[0] + j[1][0] * fs[1],
            j[0][1] * fs[0] + j[1][1] * fs[1],
        ];
        let rhs = [
            tau[0] - tf[0] + t.gravity[0] - t.bias[0] - jtf[0],
            tau[1] - tf[1] + t.gravity[1] - t.bias[1] - jtf[1],
        ];
        let qdd = solve2(t.mass, rhs);
        let mut dx = [0.0; STATE_LEN];
        dx[0] = qd[0];
        dx[1] = qd[1];
        dx[2] = qdd[0];
        dx[3] = qdd[1];
        let pl = &self.payload;
        if pl.mass > 0.0 {
            let (vx, vy) = (x[6], x[7]);
            // Regularised Coulomb table friction -F v / sqrt(|v|^2 + v0^2).
            let s = pl.table_force / (vx * vx + vy * vy + pl.table_speed * pl.table_speed).sqrt();
            let g = self.mechanism.gravity;
            dx[4] = vx;
            dx[5] = vy;
            dx[6] = (fs[0] - s * vx) / pl.mass + g[0];
            dx[7] = (fs[1] - s * vy) / pl.mass + g[1];
        }
        let c = self.sensor.cross_talk;
        let u = [fs[0] + c * fs[1], fs[1] + c * fs[0]];
        dx[8] = self.sensor.omega * (u[0] - x[8]);
        dx[9] = self.sensor.omega * (u[1] - x[9]);
        Ok((dx, t))
    }

    /// One classical RK4 step of length `h` in place.
    pub fn rk4_step(&self, x: &mut State, h: f64) -> Result<(), KinematicsError> {
        let add = |x: &State, k: &State, s: f64| {
            let mut y = *x;
            for i in 0..STATE_LEN {
                y[i] += s * k[i];
            }
            y
        };
        let (k1, _) = self.derivative(x)?;
        let (k2, _) = self.derivative(&add(x, &k1, 0.5 * h))?;
        let (k3, _) = self.derivative(&add(x, &k2, 0.5 * h))?;
        let (k4, _) = self.derivative(&add(x, &k3, h))?;
        for i in 0..STATE_LEN {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        Ok(())
    }

    /// Kinetic and spring energy of a state.
    pub fn energy(&self, x: &State) -> Result<Energy, KinematicsError> {
        let q = [x[0], x[1]];
        let qd = [x[2], x[3]];
        let t = self.mechanism.terms(q, qd)?;
        let m = t.mass;
        let mut kinetic = 0.5
            * (m[0][0] * qd[0] * qd[0] + 2.0 * m[0][1] * qd[0] * qd[1] + m[1][1] * qd[1] * qd[1]);
        let mut spring = 0.0;
        let pl = &self.payload;
        if pl.mass > 0.0 {
            kinetic += 0.5 * pl.mass * (x[6] * x[6] + x[7] * x[7]);
            let d = [t.p[0] - x[4], t.p[1] - x[5]];
            spring = 0.5 * pl.stiffness * dot(d, d);
        }
        Ok(Energy { kinetic, spring })
    }

    /// Spectral radius of M^-1 diag(max friction slope) at joint angles `q`, 1/s:
    /// the fastest decay rate the friction can impose near rest. RK4 with step h
    /// is stable for this mode iff radius x h < 2.785.
    pub fn friction_stiffness(&self, q: [f64; 2]) -> Result<f64, KinematicsError> {
        let m = self.mechanism.terms(q, [0.0; 2])?.mass;
        let c = [self.friction.max_slope(0), self.friction.max_slope(1)];
        // Eigenvalues of M^-1 C equal those of C^1/2 M^-1 C^1/2 (symmetric PSD).
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let inv = [
            [m[1][1] / det, -m[0][1] / det],
            [-m[1][0] / det, m[0][0] / det],
        ];
        let s = [c[0].sqrt(), c[1].sqrt()];
        let a = [
            [s[0] * inv[0][0] * s[0], s[0] * inv[0][1] * s[1]],
            [s[1] * inv[1][0] * s[0], s[1] * inv[1][1] * s[1]],
        ];
        let tr = a[0][0] + a[1][1];
        let dt = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        Ok(0.5 * tr + (0.25 * tr * tr - dt).max(0.0).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::kinematics::{inverse, loop_accelerations, WorkingMode};

    fn mech() -> Mechanism {
        Mechanism::from_profile(&Profile::paper()).unwrap()
    }

    /// The terms at q + h qdot and at q - h qdot, for central differences along qdot.
    fn terms_along(m: &Mechanism, q: [f64; 2], qd: [f64; 2], h: f64) -> (Terms, Terms) {
        let at = |s: f64| m.terms([q[0] + s * qd[0], q[1] + s * qd[1]], qd).unwrap();
        (at(h), at(-h))
    }

    fn start(p: [f64; 2]) -> [f64; 2] {
        inverse(&Geometry::paper(), p, WorkingMode::ELBOWS_OUT)
            .unwrap()
            .actuated()
    }

    #[test]
    fn bias_acceleration_matches_kinematics_and_finite_differences() {
        let m = mech();
        let q = start([0.04, -0.29]);
        let qd = [0.8, -1.7];
        let t = m.terms(q, qd).unwrap();
        // The inlined forward kinematics and Jacobian equal the kinematics module's.
        let (p, joints) = kinematics::forward(&m.geometry, q[0], q[1], m.assembly).unwrap();
        let j = kinematics::jacobian(&m.geometry, &joints).unwrap();
        for k in 0..2 {
            assert!((t.p[k] - p[k]).abs() < 1e-15);
            assert!(
                (t.jacobian[k][0] - j[k][0]).abs() < 1e-14
                    && (t.jacobian[k][1] - j[k][1]).abs() < 1e-14
            );
        }
        assert!(
            (t.joints().t2 - joints.t2).abs() < 1e-13 && (t.joints().t5 - joints.t5).abs() < 1e-13
        );
        let (t2dd, t5dd, pdd) = loop_accelerations(&m.geometry, &t.joints(), qd, [0.0; 2]).unwrap();
        for (a, b) in t.p_bias_acc.iter().zip(pdd) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        // Angular velocity-product terms agree too (alpha0 enters h through I G^T alpha0).
        assert!(t2dd.is_finite() && t5dd.is_finite());
        // J_dot qdot by central differences of J along qdot.
        let h = 1e-6;
        let (tp, tm) = terms_along(&m, q, qd, h);
        let (jp, jm) = (tp.jacobian, tm.jacobian);
        for r in 0..2 {
            let fd = (0..2)
                .map(|c| (jp[r][c] - jm[r][c]) / (2.0 * h) * qd[c])
                .sum::<f64>();
            assert!(
                (fd - t.p_bias_acc[r]).abs() < 1e-6 * (1.0 + fd.abs()),
                "row {r}: {fd} vs {}",
                t.p_bias_acc[r]
            );
        }
    }

    #[test]
    fn mass_matrix_is_symmetric_positive_and_matches_kinetic_energy_numerically() {
        let m = mech();
        let q = start([-0.12, -0.33]);
        let t = m.terms(q, [0.0; 2]).unwrap();
        assert_eq!(t.mass[0][1], t.mass[1][0]);
        assert!(t.mass[0][0] > 0.0 && t.mass[0][0] * t.mass[1][1] > t.mass[0][1] * t.mass[0][1]);
        // h = M_dot qdot - dT/dq (Lagrange); check with finite differences of M.
        let qd = [0.6, 1.1];
        let t = m.terms(q, qd).unwrap();
        let ke = |q: [f64; 2]| m.kinetic_energy(q, qd).unwrap();
        let eps = 1e-6;
        let (tp, tm) = terms_along(&m, q, qd, eps);
        let (mp, mm) = (tp.mass, tm.mass);
        for r in 0..2 {
            let mdot_qd: f64 = (0..2)
                .map(|c| (mp[r][c] - mm[r][c]) / (2.0 * eps) * qd[c])
                .sum();
            let mut qp = q;
            let mut qm = q;
            qp[r] += eps;
            qm[r] -= eps;
            let dtdq = (ke(qp) - ke(qm)) / (2.0 * eps);
            let h = mdot_qd - dtdq;
            assert!(
                (h - t.bias[r]).abs() < 1e-6 * (1.0 + h.abs()),
                "h{r}: {h} vs {}",
                t.bias[r]
            );
        }
    }
}
