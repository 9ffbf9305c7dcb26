//! Exact closed-form kinematics of the five-bar (2-DOF planar delta) robot.
//!
//! Conventions (`src/doc/PAPER.md` section 1 "The robot", `src/doc/SIMULATOR.md` section
//! "Kinematics"): all angles are absolute, measured from +x counter-clockwise, in
//! radians; lengths in metres.
//! Motors sit at A0 = (-L5/2, 0) (left) and B0 = (+L5/2, 0) (right). The left leg is
//! proximal L1 (angle t1, actuated) then distal L2 (angle t2, passive); the right leg
//! is proximal L4 (t4, actuated) then distal L3 (t5, passive). The distal links end
//! on a translating platform whose joints are L6 apart: Q1 = P - (L6/2, 0) on the
//! left, Q2 = P + (L6/2, 0) on the right, P the end-effector (platform centre).
//!
//! Loop closure, per leg:
//!   P = A0 + L1 e(t1) + L2 e(t2) + (L6/2, 0) = B0 + L4 e(t4) + L3 e(t5) - (L6/2, 0)
//! with e(a) = (cos a, sin a), e_perp(a) = (-sin a, cos a).
//!
//! Differentiating and projecting on the distal directions removes the passive rates:
//!   e(t2) . Pdot = L1 sin(t2 - t1) t1dot,   e(t5) . Pdot = L4 sin(t5 - t4) t4dot,
//! i.e. A Pdot = B qdot with A = [e(t2); e(t5)] (rows), B = diag(L1 sin(t2 - t1),
//! L4 sin(t5 - t4)), so J = A^-1 B, det A = sin(t5 - t2) and
//!   det J = L1 L4 sin(t2 - t1) sin(t5 - t4) / sin(t5 - t2).

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

/// Below this |sin| a pose counts as exactly singular for the Jacobian and its
/// inverse (the matrices would have entries beyond ~1e9 m/rad). Safety margins for
/// the experiment are much larger and live in the simulator profile.
pub const SINGULAR_EPS: f64 = 1e-9;

/// Which leg of the mechanism.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Leg {
    /// Motor at A0 = (-L5/2, 0), links L1 (t1) and L2 (t2).
    Left,
    /// Motor at B0 = (+L5/2, 0), links L4 (t4) and L3 (t5).
    Right,
}

impl fmt::Display for Leg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Leg::Left => "left",
            Leg::Right => "right",
        })
    }
}

/// The two kinds of five-bar singularity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SingularityKind {
    /// Type 1 (serial): a leg is straight or folded, sin(distal - proximal) = 0. The
    /// end-effector is on the workspace boundary; the inverse Jacobian blows up.
    Serial { leg: Leg },
    /// Type 2 (parallel): the distal links are parallel, sin(t5 - t2) = 0. The two
    /// assembly modes merge; the Jacobian blows up.
    Parallel,
}

impl fmt::Display for SingularityKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SingularityKind::Serial { leg } => {
                write!(f, "serial (type 1, {leg} leg straight or folded)")
            }
            SingularityKind::Parallel => f.write_str("parallel (type 2, distal links parallel)"),
        }
    }
}

/// Everything that can go wrong in the kinematics. Never NaN: every non-finite or
/// degenerate case is one of these.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// The point is out of reach of one leg (distance from its motor outside
    /// [|a - b|, a + b]).
    #[error("point ({x}, {y}) m is out of reach of the {leg} leg")]
    Unreachable { x: f64, y: f64, leg: Leg },
    /// The distal circles do not intersect for these motor angles.
    #[error("no assembly for theta1 = {theta1} rad, theta4 = {theta4} rad: distal circle centres are {distance} m apart")]
    NoAssembly {
        theta1: f64,
        theta4: f64,
        distance: f64,
    },
    /// The pose is singular; `index` is the |sin| that vanished.
    #[error("singular pose: {kind}, index |sin| = {index:e}")]
    Singular { kind: SingularityKind, index: f64 },
    /// A link length is not positive and finite.
    #[error("invalid geometry: {name} = {value} m (must be positive and finite)")]
    InvalidGeometry { name: &'static str, value: f64 },
    /// An input value (coordinate, angle or rate) is not finite.
    #[error("invalid input: {name} = {value} (must be finite)")]
    NonFinite { name: &'static str, value: f64 },
}

fn finite(name: &'static str, value: f64) -> Result<f64, KinematicsError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(KinematicsError::NonFinite { name, value })
    }
}

/// Link lengths in metres (`src/doc/PAPER.md` section 1 "The robot"). L1, L2: left proximal and distal;
/// L4, L3: right proximal and distal; L5: distance between the motors; L6: distance
/// between the two platform joints.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Geometry {
    /// Left proximal link (motor A0 to left elbow).
    pub l1: f64,
    /// Left distal link (left elbow to left platform joint).
    pub l2: f64,
    /// Right distal link (right elbow to right platform joint).
    pub l3: f64,
    /// Right proximal link (motor B0 to right elbow).
    pub l4: f64,
    /// Distance between the two motor axes.
    pub l5: f64,
    /// Distance between the two platform joints.
    pub l6: f64,
}

impl Default for Geometry {
    fn default() -> Self {
        Self::paper()
    }
}

impl Geometry {
    /// The "paper" profile's lengths (ours; the paper does not give them):
    /// L1 = L4 = 0.18, L2 = L3 = 0.28, L5 = 0.14, L6 = 0.06 m.
    pub const fn paper() -> Self {
        Geometry {
            l1: 0.18,
            l2: 0.28,
            l3: 0.28,
            l4: 0.18,
            l5: 0.14,
            l6: 0.06,
        }
    }

    /// Checked constructor: every length must be positive and finite.
    pub fn new(
        l1: f64,
        l2: f64,
        l3: f64,
        l4: f64,
        l5: f64,
        l6: f64,
    ) -> Result<Self, KinematicsError> {
        let g = Geometry {
            l1,
            l2,
            l3,
            l4,
            l5,
            l6,
        };
        g.validate()?;
        Ok(g)
    }

    /// Checks that every length is positive and finite (for values built literally
    /// or deserialised).
    pub fn validate(&self) -> Result<(), KinematicsError> {
        for (name, value) in self.named() {
            if !(value.is_finite() && value > 0.0) {
                return Err(KinematicsError::InvalidGeometry { name, value });
            }
        }
        Ok(())
    }

    /// The lengths with their names, L1..L6.
    pub fn named(&self) -> [(&'static str, f64); 6] {
        [
            ("L1", self.l1),
            ("L2", self.l2),
            ("L3", self.l3),
            ("L4", self.l4),
            ("L5", self.l5),
            ("L6", self.l6),
        ]
    }

    /// Left motor axis A0 = (-L5/2, 0).
    pub(crate) fn motor_left(&self) -> [f64; 2] {
        [-0.5 * self.l5, 0.0]
    }

    /// Right motor axis B0 = (+L5/2, 0).
    pub(crate) fn motor_right(&self) -> [f64; 2] {
        [0.5 * self.l5, 0.0]
    }

    /// Proximal and distal lengths of one leg.
    pub(crate) fn leg_lengths(&self, leg: Leg) -> (f64, f64) {
        match leg {
            Leg::Left => (self.l1, self.l2),
            Leg::Right => (self.l4, self.l3),
        }
    }
}

/// A sign choice, +1 or -1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Sign {
    Plus,
    Minus,
}

impl Sign {
    /// +1.0 or -1.0.
    pub fn value(self) -> f64 {
        match self {
            Sign::Plus => 1.0,
            Sign::Minus => -1.0,
        }
    }

    /// The sign of `v` (zero counts as Plus).
    pub fn of(v: f64) -> Sign {
        if v < 0.0 {
            Sign::Minus
        } else {
            Sign::Plus
        }
    }

    fn symbol(self) -> char {
        match self {
            Sign::Plus => '+',
            Sign::Minus => '-',
        }
    }

    fn parse(c: char) -> Option<Sign> {
        match c {
            '+' => Some(Sign::Plus),
            '-' => Some(Sign::Minus),
            _ => None,
        }
    }
}

/// Inverse-kinematics branch per leg: proximal angle t = atan2(B, A) + s acos(C/R)
/// (see [`leg_angle`]); s1 for the left leg, s2 for the right.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct WorkingMode {
    /// Branch of the left leg.
    pub s1: Sign,
    /// Branch of the right leg.
    pub s2: Sign,
}

impl WorkingMode {
    /// Elbows out: (s1, s2) = (-, +). With the end-effector below the motors, s = -1
    /// turns the left proximal link clockwise from the motor-to-joint line, putting
    /// the left elbow on the outside (left); checked numerically in the tests.
    pub const ELBOWS_OUT: WorkingMode = WorkingMode::new(Sign::Minus, Sign::Plus);
    /// Elbows in: (+, -).
    pub(crate) const ELBOWS_IN: WorkingMode = WorkingMode::new(Sign::Plus, Sign::Minus);
    /// Both elbows to the left: (-, -).
    pub(crate) const BOTH_LEFT: WorkingMode = WorkingMode::new(Sign::Minus, Sign::Minus);
    /// Both elbows to the right: (+, +).
    pub(crate) const BOTH_RIGHT: WorkingMode = WorkingMode::new(Sign::Plus, Sign::Plus);

    /// The working mode with branch `s1` for the left leg, `s2` for the right.
    pub const fn new(s1: Sign, s2: Sign) -> WorkingMode {
        WorkingMode { s1, s2 }
    }
    /// All four working modes.
    pub const ALL: [WorkingMode; 4] = [
        Self::ELBOWS_OUT,
        Self::ELBOWS_IN,
        Self::BOTH_LEFT,
        Self::BOTH_RIGHT,
    ];

    /// The working mode a set of joint angles is in. Q - O = a e(t) + b e(t') (t
    /// proximal, t' distal) gives e(t) x (Q - O) = b sin(t' - t), and the angle from
    /// e(t) to Q - O is -s alpha (see [`leg_angle`]), so s = -sign(sin(t' - t)).
    pub fn of(q: &Joints) -> WorkingMode {
        let s = |v: f64| if v > 0.0 { Sign::Minus } else { Sign::Plus };
        WorkingMode {
            s1: s((q.t2 - q.t1).sin()),
            s2: s((q.t5 - q.t4).sin()),
        }
    }

    /// The branch sign of one leg.
    pub fn sign(&self, leg: Leg) -> Sign {
        match leg {
            Leg::Left => self.s1,
            Leg::Right => self.s2,
        }
    }
}

impl Default for WorkingMode {
    fn default() -> Self {
        Self::ELBOWS_OUT
    }
}

impl fmt::Display for WorkingMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", self.s1.symbol(), self.s2.symbol())
    }
}

/// Error parsing a working or assembly mode name.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("unknown {what} {input:?}: expected one of {expected}")]
pub struct ModeParseError {
    pub what: &'static str,
    pub input: String,
    pub expected: &'static str,
}

impl FromStr for WorkingMode {
    type Err = ModeParseError;
    /// Accepts `-+`, `+-`, `--`, `++` (s1 then s2) or `elbows-out`, `elbows-in`,
    /// `left`, `right`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || ModeParseError {
            what: "working mode",
            input: s.to_string(),
            expected: "-+, +-, --, ++, elbows-out, elbows-in, left, right",
        };
        match s.trim().to_ascii_lowercase().as_str() {
            "elbows-out" | "out" => Ok(Self::ELBOWS_OUT),
            "elbows-in" | "in" => Ok(Self::ELBOWS_IN),
            "left" | "both-left" => Ok(Self::BOTH_LEFT),
            "right" | "both-right" => Ok(Self::BOTH_RIGHT),
            t => {
                let mut c = t.chars();
                match (
                    c.next().and_then(Sign::parse),
                    c.next().and_then(Sign::parse),
                    c.next(),
                ) {
                    (Some(s1), Some(s2), None) => Ok(WorkingMode { s1, s2 }),
                    _ => Err(err()),
                }
            }
        }
    }
}

/// Forward-kinematics branch: the sign of sin(t5 - t2), i.e. which side of the
/// line between the distal circle centres the end-effector lies on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum AssemblyMode {
    /// sin(t5 - t2) > 0.
    Plus,
    /// sin(t5 - t2) < 0: the paper robot's branch (end-effector below the elbows).
    #[default]
    Minus,
}

impl AssemblyMode {
    /// +1.0 or -1.0.
    pub fn value(self) -> f64 {
        match self {
            AssemblyMode::Plus => 1.0,
            AssemblyMode::Minus => -1.0,
        }
    }

    /// The assembly mode a set of joint angles is in (sign of sin(t5 - t2); zero,
    /// the parallel singularity, counts as Plus).
    pub fn of(q: &Joints) -> AssemblyMode {
        if (q.t5 - q.t2).sin() < 0.0 {
            AssemblyMode::Minus
        } else {
            AssemblyMode::Plus
        }
    }
}

impl fmt::Display for AssemblyMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            AssemblyMode::Plus => "+",
            AssemblyMode::Minus => "-",
        })
    }
}

impl FromStr for AssemblyMode {
    type Err = ModeParseError;
    /// Accepts `+`/`plus` or `-`/`minus`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "+" | "plus" | "+1" => Ok(AssemblyMode::Plus),
            "-" | "minus" | "-1" => Ok(AssemblyMode::Minus),
            _ => Err(ModeParseError {
                what: "assembly mode",
                input: s.to_string(),
                expected: "+, -, plus, minus",
            }),
        }
    }
}

/// All four joint angles, absolute from +x counter-clockwise, in (-pi, pi].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Joints {
    /// Left proximal (actuated).
    pub t1: f64,
    /// Left distal (passive).
    pub t2: f64,
    /// Right proximal (actuated).
    pub t4: f64,
    /// Right distal (passive).
    pub t5: f64,
}

impl Joints {
    /// The actuated angles (t1, t4).
    pub fn actuated(&self) -> [f64; 2] {
        [self.t1, self.t4]
    }

    /// Parallel-singularity index |sin(t5 - t2)| (1 = best, 0 = singular).
    pub fn kappa_parallel(&self) -> f64 {
        (self.t5 - self.t2).sin().abs()
    }

    /// Serial-singularity index min(|sin(t2 - t1)|, |sin(t5 - t4)|).
    pub fn kappa_serial(&self) -> f64 {
        (self.t2 - self.t1)
            .sin()
            .abs()
            .min((self.t5 - self.t4).sin().abs())
    }
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

fn e(a: f64) -> [f64; 2] {
    [a.cos(), a.sin()]
}

/// The platform joint of one leg: Q1 = P - (L6/2, 0), Q2 = P + (L6/2, 0).
pub(crate) fn platform_joint(g: &Geometry, p: [f64; 2], leg: Leg) -> [f64; 2] {
    match leg {
        Leg::Left => [p[0] - 0.5 * g.l6, p[1]],
        Leg::Right => [p[0] + 0.5 * g.l6, p[1]],
    }
}

/// One leg's proximal and distal lengths (a, b) and (dx, dy) = Q - O, from its
/// motor axis O to its platform joint Q for the platform at `p`.
fn leg_reach(g: &Geometry, p: [f64; 2], leg: Leg) -> (f64, f64, f64, f64) {
    let (a, b) = g.leg_lengths(leg);
    let o = match leg {
        Leg::Left => g.motor_left(),
        Leg::Right => g.motor_right(),
    };
    let q = platform_joint(g, p, leg);
    (a, b, q[0] - o[0], q[1] - o[1])
}

/// Elbow points E1 = A0 + L1 e(t1) and E2 = B0 + L4 e(t4).
pub fn elbows(g: &Geometry, t1: f64, t4: f64) -> ([f64; 2], [f64; 2]) {
    let (a0, b0) = (g.motor_left(), g.motor_right());
    (
        [a0[0] + g.l1 * t1.cos(), a0[1] + g.l1 * t1.sin()],
        [b0[0] + g.l4 * t4.cos(), b0[1] + g.l4 * t4.sin()],
    )
}

/// Proximal angle of one leg reaching point `p` in branch `s`.
///
/// With (dx, dy) = Q - O, the distal constraint |Q - O - a e(t)| = b reads
/// A cos t + B sin t = C with A = 2a dx, B = 2a dy, C = dx^2 + dy^2 + a^2 - b^2,
/// i.e. R cos(t - phi) = C with R = sqrt(A^2 + B^2), phi = atan2(B, A). So
/// t = phi + s alpha with alpha = atan2(sqrt(D), C), D = R^2 - C^2 (reachable iff
/// D >= 0). This equals 2 atan2(B + s sqrt D, A + C) (sum-to-product; the form of
/// `src/doc/SIMULATOR.md` section "Kinematics") but stays well conditioned when
/// A + C -> 0.
pub fn leg_angle(g: &Geometry, p: [f64; 2], leg: Leg, s: Sign) -> Result<f64, KinematicsError> {
    let (a, b, dx, dy) = leg_reach(g, p, leg);
    let ca = 2.0 * a * dx;
    let cb = 2.0 * a * dy;
    let cc = dx * dx + dy * dy + a * a - b * b;
    // D = R^2 - C^2 = (2ar)^2 - (r^2 + a^2 - b^2)^2 factors as
    // ((a+b)^2 - r^2)(r^2 - (a-b)^2), which has no cancellation near the boundary.
    let r2 = dx * dx + dy * dy;
    let d = ((a + b) * (a + b) - r2) * (r2 - (a - b) * (a - b));
    if d < 0.0 {
        return Err(KinematicsError::Unreachable {
            x: p[0],
            y: p[1],
            leg,
        });
    }
    if r2 == 0.0 {
        // Q on the motor axis (only reachable when a = b): every t works.
        return Err(KinematicsError::Singular {
            kind: SingularityKind::Serial { leg },
            index: 0.0,
        });
    }
    Ok(wrap_angle(cb.atan2(ca) + s.value() * d.sqrt().atan2(cc)))
}

/// Distal (passive) angle of one leg from its elbow to its platform joint.
fn distal_angle(g: &Geometry, p: [f64; 2], leg: Leg, elbow: [f64; 2]) -> f64 {
    let q = platform_joint(g, p, leg);
    (q[1] - elbow[1]).atan2(q[0] - elbow[0])
}

/// The passive angles (t2, t5) for motor angles (t1, t4) and end-effector `p`.
pub fn passive_angles(g: &Geometry, t1: f64, t4: f64, p: [f64; 2]) -> (f64, f64) {
    let (e1, e2) = elbows(g, t1, t4);
    (
        distal_angle(g, p, Leg::Left, e1),
        distal_angle(g, p, Leg::Right, e2),
    )
}

/// Closed-form inverse kinematics: all four angles for end-effector `p` (m) in
/// working mode `mode`.
pub fn inverse(g: &Geometry, p: [f64; 2], mode: WorkingMode) -> Result<Joints, KinematicsError> {
    g.validate()?;
    finite("x", p[0])?;
    finite("y", p[1])?;
    let t1 = leg_angle(g, p, Leg::Left, mode.s1)?;
    let t4 = leg_angle(g, p, Leg::Right, mode.s2)?;
    let (t2, t5) = passive_angles(g, t1, t4, p);
    Ok(Joints { t1, t2, t4, t5 })
}

/// Closed-form forward kinematics (intersection of the two distal circles):
/// end-effector position and all four angles for motor angles (t1, t4).
///
/// Circle centres cL = E1 + (L6/2, 0), cR = E2 - (L6/2, 0) (the end-effector seen
/// from each elbow); d = |cR - cL|, u = (cR - cL)/d, n = (-u_y, u_x),
/// a = (L2^2 - L3^2 + d^2)/(2d), h = sqrt(L2^2 - a^2), P = cL + a u + s h n.
/// Then (P - cL) x (P - cR) = s h d, so s is the sign of sin(t5 - t2).
pub fn forward(
    g: &Geometry,
    t1: f64,
    t4: f64,
    mode: AssemblyMode,
) -> Result<([f64; 2], Joints), KinematicsError> {
    g.validate()?;
    finite("theta1", t1)?;
    finite("theta4", t4)?;
    let (e1, e2) = elbows(g, t1, t4);
    let cl = [e1[0] + 0.5 * g.l6, e1[1]];
    let cr = [e2[0] - 0.5 * g.l6, e2[1]];
    let (vx, vy) = (cr[0] - cl[0], cr[1] - cl[1]);
    let d = vx.hypot(vy);
    let no_assembly = KinematicsError::NoAssembly {
        theta1: t1,
        theta4: t4,
        distance: d,
    };
    if d == 0.0 {
        return Err(no_assembly);
    }
    // h^2 = L2^2 - a^2 = ((L2+L3)^2 - d^2)(d^2 - (L2-L3)^2) / (4 d^2), factored so
    // that it has no cancellation where the circles barely touch.
    let (l2, l3) = (g.l2, g.l3);
    let h2 = ((l2 + l3) * (l2 + l3) - d * d) * (d * d - (l2 - l3) * (l2 - l3)) / (4.0 * d * d);
    if h2 < 0.0 {
        return Err(no_assembly);
    }
    let a = (l2 * l2 - l3 * l3 + d * d) / (2.0 * d);
    let h = mode.value() * h2.sqrt();
    let (ux, uy) = (vx / d, vy / d);
    let p = [cl[0] + a * ux - h * uy, cl[1] + a * uy + h * ux];
    let t2 = (p[1] - cl[1]).atan2(p[0] - cl[0]);
    let t5 = (p[1] - cr[1]).atan2(p[0] - cr[0]);
    Ok((
        p,
        Joints {
            t1: wrap_angle(t1),
            t2,
            t4: wrap_angle(t4),
            t5,
        },
    ))
}

/// The 2x2 matrices of the loop closure A Pdot = B qdot: A = [e(t2); e(t5)] (rows),
/// B = diag(L1 sin(t2 - t1), L4 sin(t5 - t4)) (returned as its diagonal).
pub(crate) fn loop_matrices(g: &Geometry, q: &Joints) -> ([[f64; 2]; 2], [f64; 2]) {
    let a = [e(q.t2), e(q.t5)];
    let b = [g.l1 * (q.t2 - q.t1).sin(), g.l4 * (q.t5 - q.t4).sin()];
    (a, b)
}

fn parallel_check(q: &Joints) -> Result<f64, KinematicsError> {
    let det_a = (q.t5 - q.t2).sin();
    if !det_a.is_finite() || det_a.abs() < SINGULAR_EPS {
        return Err(KinematicsError::Singular {
            kind: SingularityKind::Parallel,
            index: det_a.abs(),
        });
    }
    Ok(det_a)
}

fn serial_check(g: &Geometry, q: &Joints) -> Result<[f64; 2], KinematicsError> {
    let (_, b) = loop_matrices(g, q);
    let s1 = (q.t2 - q.t1).sin();
    let s4 = (q.t5 - q.t4).sin();
    for (leg, s) in [(Leg::Left, s1), (Leg::Right, s4)] {
        if !s.is_finite() || s.abs() < SINGULAR_EPS {
            return Err(KinematicsError::Singular {
                kind: SingularityKind::Serial { leg },
                index: s.abs(),
            });
        }
    }
    Ok(b)
}

/// Exact parallel Jacobian J = A^-1 B: Pdot = J (t1dot, t4dot), in m/rad.
///
/// A^-1 = [[s5, -s2], [-c5, c2]] / sin(t5 - t2), so
/// J = [[s5 b1, -s2 b4], [-c5 b1, c2 b4]] / sin(t5 - t2).
/// Errors with a parallel singularity when |sin(t5 - t2)| < [`SINGULAR_EPS`].
pub fn jacobian(g: &Geometry, q: &Joints) -> Result<[[f64; 2]; 2], KinematicsError> {
    let det_a = parallel_check(q)?;
    let (_, b) = loop_matrices(g, q);
    let (s2, c2) = q.t2.sin_cos();
    let (s5, c5) = q.t5.sin_cos();
    Ok([
        [s5 * b[0] / det_a, -s2 * b[1] / det_a],
        [-c5 * b[0] / det_a, c2 * b[1] / det_a],
    ])
}

/// det J = L1 L4 sin(t2 - t1) sin(t5 - t4) / sin(t5 - t2) in closed form (signed).
pub fn det_j(g: &Geometry, q: &Joints) -> Result<f64, KinematicsError> {
    let det_a = parallel_check(q)?;
    Ok(g.l1 * g.l4 * (q.t2 - q.t1).sin() * (q.t5 - q.t4).sin() / det_a)
}

/// Inverse Jacobian J^-1 = B^-1 A: (t1dot, t4dot) = J^-1 Pdot, in rad/m.
/// Errors with a serial singularity when a leg is straight or folded.
pub fn inverse_jacobian(g: &Geometry, q: &Joints) -> Result<[[f64; 2]; 2], KinematicsError> {
    let b = serial_check(g, q)?;
    let (a, _) = loop_matrices(g, q);
    Ok([
        [a[0][0] / b[0], a[0][1] / b[0]],
        [a[1][0] / b[1], a[1][1] / b[1]],
    ])
}

/// Rates of the whole loop for motor rates `qdot` = (t1dot, t4dot):
/// (t2dot, t5dot, Pdot).
///
/// Pdot = J qdot; projecting the left closure derivative
/// Pdot = L1 t1dot e_perp(t1) + L2 t2dot e_perp(t2) on e_perp(t2) gives
/// t2dot = (e_perp(t2) . Pdot - L1 cos(t2 - t1) t1dot) / L2, likewise
/// t5dot = (e_perp(t5) . Pdot - L4 cos(t5 - t4) t4dot) / L3.
pub fn loop_rates(
    g: &Geometry,
    q: &Joints,
    qdot: [f64; 2],
) -> Result<(f64, f64, [f64; 2]), KinematicsError> {
    finite("theta1_dot", qdot[0])?;
    finite("theta4_dot", qdot[1])?;
    let j = jacobian(g, q)?;
    let pd = [
        j[0][0] * qdot[0] + j[0][1] * qdot[1],
        j[1][0] * qdot[0] + j[1][1] * qdot[1],
    ];
    let perp = |a: f64, v: [f64; 2]| -a.sin() * v[0] + a.cos() * v[1];
    let t2d = (perp(q.t2, pd) - g.l1 * (q.t2 - q.t1).cos() * qdot[0]) / g.l2;
    let t5d = (perp(q.t5, pd) - g.l4 * (q.t5 - q.t4).cos() * qdot[1]) / g.l3;
    Ok((t2d, t5d, pd))
}

/// Accelerations of the whole loop for motor rates `qdot` and accelerations `qddot`:
/// (t2ddot, t5ddot, Pddot). Pddot = J qddot + (velocity-product term).
///
/// Differentiating the left closure twice and projecting on e(t2):
/// e(t2) . Pdd = L1 sin(t2 - t1) t1dd - L1 cos(t2 - t1) t1d^2 - L2 t2d^2, likewise
/// on the right, so A Pdd = B qdd + c with
/// c = (-L1 cos(t2 - t1) t1d^2 - L2 t2d^2, -L4 cos(t5 - t4) t4d^2 - L3 t5d^2).
/// Projecting on e_perp(t2): e_perp(t2) . Pdd = L1 cos(t2 - t1) t1dd
/// + L1 sin(t2 - t1) t1d^2 + L2 t2dd, which gives t2dd (and t5dd likewise).
pub fn loop_accelerations(
    g: &Geometry,
    q: &Joints,
    qdot: [f64; 2],
    qddot: [f64; 2],
) -> Result<(f64, f64, [f64; 2]), KinematicsError> {
    finite("theta1_ddot", qddot[0])?;
    finite("theta4_ddot", qddot[1])?;
    let (t2d, t5d, _) = loop_rates(g, q, qdot)?;
    let det_a = parallel_check(q)?;
    let (a, b) = loop_matrices(g, q);
    let (s21, c21) = (q.t2 - q.t1).sin_cos();
    let (s54, c54) = (q.t5 - q.t4).sin_cos();
    let rhs = [
        b[0] * qddot[0] - g.l1 * c21 * qdot[0] * qdot[0] - g.l2 * t2d * t2d,
        b[1] * qddot[1] - g.l4 * c54 * qdot[1] * qdot[1] - g.l3 * t5d * t5d,
    ];
    // A^-1 rhs with A = [[c2, s2], [c5, s5]], det A = sin(t5 - t2).
    let pdd = [
        (a[1][1] * rhs[0] - a[0][1] * rhs[1]) / det_a,
        (-a[1][0] * rhs[0] + a[0][0] * rhs[1]) / det_a,
    ];
    let perp = |ang: f64, v: [f64; 2]| -ang.sin() * v[0] + ang.cos() * v[1];
    let t2dd = (perp(q.t2, pdd) - g.l1 * c21 * qddot[0] - g.l1 * s21 * qdot[0] * qdot[0]) / g.l2;
    let t5dd = (perp(q.t5, pdd) - g.l4 * c54 * qddot[1] - g.l4 * s54 * qdot[1] * qdot[1]) / g.l3;
    Ok((t2dd, t5dd, pdd))
}

/// Where the smooth (total) kinematics of [`leg_angle_smooth`] and
/// [`forward_smooth`] leave the exact closed form: the discriminant of a leg's
/// IK, D, and the numerator of the FK's h^2, N, are floored smoothly at this
/// fraction of their largest possible value (4 a^2 b^2 for a leg of lengths a,
/// b; 4 L2^2 L3^2 for the distal pair). Above the floor both functions are the
/// exact ones (the same values as [`leg_angle`] and [`forward`], the
/// derivatives [`inverse_jacobian`] and [`jacobian`]); the floor only acts
/// within ~|sin| < 0.1 of a serial or parallel singularity or beyond the
/// workspace, where the exact maps fail or their derivatives blow up. For the
/// paper geometry the whole train grid is above it (its farthest corner has
/// D / 4a^2b^2 = 0.34).
pub const SMOOTH_FLOOR: f64 = 0.01;

/// Added to squared distances that are divided by (the motor-to-joint distance
/// of a leg, the distance of the distal circle centres), m^2: keeps the total
/// maps finite at the exactly degenerate points and changes nothing measurable
/// elsewhere (positions move by ~1e-12 m).
const DEGENERATE_M2: f64 = 1e-12;

/// The smooth floor: `u` for `u >= u0`, `u0 exp(u/u0 - 1)` below (C1 at u0,
/// positive everywhere). Returns the value and its derivative.
fn smooth_floor(u: f64, u0: f64) -> (f64, f64) {
    if u >= u0 {
        (u, 1.0)
    } else {
        // exp of a very negative argument underflows to 0: floor that too, so
        // that the square root and its derivative stay finite.
        let e = (u / u0 - 1.0).exp().max(1e-300);
        (u0 * e, e)
    }
}

/// The proximal angle of one leg for platform position `p` (m), as
/// [`leg_angle`] but total: defined with a finite gradient for every finite
/// `p` (the discriminant is floored with [`SMOOTH_FLOOR`]). Returns the angle
/// (not wrapped: continuous in `p` except straight above the motor, where
/// it jumps by 2 pi) and its gradient d t / d p (rad/m), which
/// equals the leg's row of [`inverse_jacobian`] above the floor.
///
/// With (dx, dy) = Q - O, r2 = dx^2 + dy^2, C = r2 + a^2 - b^2 and
/// D = ((a+b)^2 - r2)(r2 - (a-b)^2): t = atan2(dy, dx) + s atan2(S, C) with
/// S = sqrt(floor(D)); dD/dr2 = 2(a^2 + b^2) - 2 r2, dC/dr2 = 1, dr2/dQ = 2(dx, dy),
/// d atan2(S, C) = (C dS - S dC) / (S^2 + C^2).
pub fn leg_angle_smooth(g: &Geometry, p: [f64; 2], leg: Leg, s: Sign) -> (f64, [f64; 2]) {
    let (a, b, dx, dy) = leg_reach(g, p, leg);
    let r2 = dx * dx + dy * dy;
    let r2s = r2 + DEGENERATE_M2;
    let cc = r2 + a * a - b * b;
    let d = ((a + b) * (a + b) - r2) * (r2 - (a - b) * (a - b));
    let (df, dfd) = smooth_floor(d, SMOOTH_FLOOR * 4.0 * a * a * b * b);
    let sq = df.sqrt();
    // atan2(dy, dx) with its branch cut turned to point straight up from the
    // motor (atan2's own cut, along -x, lies on the motor line next to the
    // workspace): continuous everywhere below and beside the motors.
    let phi = dx.atan2(-dy) - 0.5 * PI;
    let alpha = sq.atan2(cc);
    // d/d r2 of alpha: dS/dr2 = floor'(D) dD/dr2 / (2 S), dC/dr2 = 1.
    let dd_dr2 = 2.0 * (a * a + b * b) - 2.0 * r2;
    let ds_dr2 = dfd * dd_dr2 / (2.0 * sq);
    let dalpha_dr2 = (cc * ds_dr2 - sq) / (sq * sq + cc * cc);
    let sv = s.value();
    let grad = [
        -dy / r2s + sv * dalpha_dr2 * 2.0 * dx,
        dx / r2s + sv * dalpha_dr2 * 2.0 * dy,
    ];
    (phi + sv * alpha, grad)
}

/// Forward kinematics as [`forward`] but total: the end-effector position (m)
/// for motor angles (t1, t4) and its Jacobian d P / d (t1, t4) (m/rad, rows x
/// and y), defined and finite for all finite angles (the FK's h^2 numerator is
/// floored with [`SMOOTH_FLOOR`]); above the floor they equal [`forward`]'s
/// position and [`jacobian`].
///
/// With v = cR - cL, w = |v|^2: P = cL + k1(w) v + k2(w) perp(v), perp(v) =
/// (-v_y, v_x), k1 = (L2^2 - L3^2)/(2w) + 1/2, k2 = s sqrt(floor(N(w)))/(2w),
/// N(w) = ((L2+L3)^2 - w)(w - (L2-L3)^2). Differentiating, with dw = 2 v.dv:
/// dP = dcL + k1 dv + k2 perp(dv) + (k1' v + k2' perp(v)) dw, where dcL/dt1 =
/// L1 e_perp(t1), dcR/dt4 = L4 e_perp(t4).
pub fn forward_smooth(
    g: &Geometry,
    t1: f64,
    t4: f64,
    mode: AssemblyMode,
) -> ([f64; 2], [[f64; 2]; 2]) {
    let (e1, e2) = elbows(g, t1, t4);
    let cl = [e1[0] + 0.5 * g.l6, e1[1]];
    let cr = [e2[0] - 0.5 * g.l6, e2[1]];
    let v = [cr[0] - cl[0], cr[1] - cl[1]];
    let w = v[0] * v[0] + v[1] * v[1] + DEGENERATE_M2;
    let (l2, l3) = (g.l2, g.l3);
    let (sum2, dif2) = ((l2 + l3) * (l2 + l3), (l2 - l3) * (l2 - l3));
    let n = (sum2 - w) * (w - dif2);
    let (nf, nfd) = smooth_floor(n, SMOOTH_FLOOR * 4.0 * l2 * l2 * l3 * l3);
    let sq = nf.sqrt();
    let sgn = mode.value();
    let k1 = (l2 * l2 - l3 * l3) / (2.0 * w) + 0.5;
    let k2 = sgn * sq / (2.0 * w);
    let k1d = -(l2 * l2 - l3 * l3) / (2.0 * w * w);
    let dn = sum2 + dif2 - 2.0 * w;
    let k2d = sgn * (nfd * dn / (2.0 * sq) / (2.0 * w) - sq / (2.0 * w * w));
    let perp = |u: [f64; 2]| [-u[1], u[0]];
    let pv = perp(v);
    let p = [
        cl[0] + k1 * v[0] + k2 * pv[0],
        cl[1] + k1 * v[1] + k2 * pv[1],
    ];
    // Column j: dv for a unit rate of motor j (t1 moves cL, so dv = -dcL).
    let dcl = [-g.l1 * t1.sin(), g.l1 * t1.cos()];
    let dcr = [-g.l4 * t4.sin(), g.l4 * t4.cos()];
    let mut jac = [[0.0; 2]; 2];
    for (j, (dc_l, dv)) in [(dcl, [-dcl[0], -dcl[1]]), ([0.0, 0.0], dcr)]
        .into_iter()
        .enumerate()
    {
        let dw = 2.0 * (v[0] * dv[0] + v[1] * dv[1]);
        let pdv = perp(dv);
        for r in 0..2 {
            jac[r][j] = dc_l[r] + k1 * dv[r] + k2 * pdv[r] + (k1d * v[r] + k2d * pv[r]) * dw;
        }
    }
    (p, jac)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elbows_out_puts_the_elbows_outside() {
        let g = Geometry::paper();
        for x in [-0.15, 0.0, 0.15] {
            let p = [x, -0.30];
            let q = inverse(&g, p, WorkingMode::ELBOWS_OUT).unwrap();
            let (e1, e2) = elbows(&g, q.t1, q.t4);
            // Outside = beyond the line from each motor to its platform joint.
            let q1 = platform_joint(&g, p, Leg::Left);
            let q2 = platform_joint(&g, p, Leg::Right);
            let a0 = g.motor_left();
            let b0 = g.motor_right();
            let cross = |o: [f64; 2], t: [f64; 2], pt: [f64; 2]| {
                (t[0] - o[0]) * (pt[1] - o[1]) - (t[1] - o[1]) * (pt[0] - o[0])
            };
            // Line pointing down: the left elbow is on its right-hand side seen along
            // the direction of travel (cross < 0 means clockwise = outward left).
            assert!(cross(a0, q1, e1) < 0.0, "left elbow not outside at x = {x}");
            assert!(
                cross(b0, q2, e2) > 0.0,
                "right elbow not outside at x = {x}"
            );
        }
    }

    #[test]
    fn accelerations_match_finite_differences_of_rates() {
        let g = Geometry::paper();
        let (qd, qdd) = ([0.7, -1.3], [2.0, 0.5]);
        let q0 = inverse(&g, [0.05, -0.28], WorkingMode::ELBOWS_OUT).unwrap();
        let (t2dd, t5dd, pdd) = loop_accelerations(&g, &q0, qd, qdd).unwrap();
        // Along the path t1(s) = t1 + qd s + qdd s^2/2, rates are d/ds at s = 0.
        let rates = |s: f64| {
            let t1 = q0.t1 + qd[0] * s + 0.5 * qdd[0] * s * s;
            let t4 = q0.t4 + qd[1] * s + 0.5 * qdd[1] * s * s;
            let (_, q) = forward(&g, t1, t4, AssemblyMode::Minus).unwrap();
            loop_rates(&g, &q, [qd[0] + qdd[0] * s, qd[1] + qdd[1] * s]).unwrap()
        };
        let h = 1e-5;
        let (a, b) = (rates(h), rates(-h));
        let fd = [
            (a.0 - b.0) / (2.0 * h),
            (a.1 - b.1) / (2.0 * h),
            (a.2[0] - b.2[0]) / (2.0 * h),
            (a.2[1] - b.2[1]) / (2.0 * h),
        ];
        for (got, want) in [t2dd, t5dd, pdd[0], pdd[1]].iter().zip(fd) {
            assert!(
                (got - want).abs() < 1e-6 * (1.0 + want.abs()),
                "{got} vs {want}"
            );
        }
    }

    #[test]
    fn mode_parsing() {
        assert_eq!(
            "-+".parse::<WorkingMode>().unwrap(),
            WorkingMode::ELBOWS_OUT
        );
        assert_eq!(
            "elbows-in".parse::<WorkingMode>().unwrap(),
            WorkingMode::ELBOWS_IN
        );
        assert!("x+".parse::<WorkingMode>().is_err());
        assert_eq!(
            "minus".parse::<AssemblyMode>().unwrap(),
            AssemblyMode::Minus
        );
        assert_eq!(WorkingMode::ELBOWS_OUT.to_string(), "-+");
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn smooth_maps_are_the_exact_ones_inside_and_finite_everywhere() {
        let g = Geometry::paper();
        let mode = WorkingMode::ELBOWS_OUT;
        for &(x, y) in &[(0.0, -0.30), (0.18, -0.38), (-0.18, -0.24), (0.1, -0.35)] {
            let p = [x, y];
            let q = inverse(&g, p, mode).unwrap();
            let (t1, g1) = leg_angle_smooth(&g, p, Leg::Left, mode.s1);
            let (t4, g4) = leg_angle_smooth(&g, p, Leg::Right, mode.s2);
            assert!(wrap_angle(t1 - q.t1).abs() < 1e-12 && wrap_angle(t4 - q.t4).abs() < 1e-12);
            let ji = inverse_jacobian(&g, &q).unwrap();
            for c in 0..2 {
                assert!(
                    (g1[c] - ji[0][c]).abs() < 1e-9 * ji[0][c].abs().max(1.0),
                    "{g1:?} {ji:?}"
                );
                assert!(
                    (g4[c] - ji[1][c]).abs() < 1e-9 * ji[1][c].abs().max(1.0),
                    "{g4:?} {ji:?}"
                );
            }
            let (pf, jf) = forward_smooth(&g, t1, t4, AssemblyMode::Minus);
            // Within the 1e-12 m^2 regularisation of the circle distance.
            assert!(
                (pf[0] - x).abs() < 1e-10 && (pf[1] - y).abs() < 1e-10,
                "{pf:?}"
            );
            let j = jacobian(&g, &q).unwrap();
            for r in 0..2 {
                for c in 0..2 {
                    assert!((jf[r][c] - j[r][c]).abs() < 1e-10, "{jf:?} {j:?}");
                }
            }
        }
        // Far outside the workspace, on a motor axis and at a folded pose:
        // finite values, derivatives matching central differences.
        let h = 1e-7;
        for &(x, y) in &[
            (0.0, -0.9),
            (2.0, 3.0),
            (-0.03, 0.0),
            (0.07, 0.0),
            (0.0, -0.0001),
        ] {
            for (leg, s) in [(Leg::Left, mode.s1), (Leg::Right, mode.s2)] {
                let (t, gr) = leg_angle_smooth(&g, [x, y], leg, s);
                assert!(t.is_finite() && gr[0].is_finite() && gr[1].is_finite());
                let fd = |dx: f64, dy: f64| {
                    (leg_angle_smooth(&g, [x + dx, y + dy], leg, s).0
                        - leg_angle_smooth(&g, [x - dx, y - dy], leg, s).0)
                        / (2.0 * h)
                };
                let num = [fd(h, 0.0), fd(0.0, h)];
                for c in 0..2 {
                    assert!(
                        (num[c] - gr[c]).abs() < 1e-4 * gr[c].abs().max(1.0),
                        "{x} {y} {leg}: {num:?} vs {gr:?}"
                    );
                }
            }
        }
        for &(t1, t4) in &[(0.0, PI), (-1.0, -2.0), (3.0, 0.2), (-PI / 2.0, -PI / 2.0)] {
            for mode in [AssemblyMode::Minus, AssemblyMode::Plus] {
                let (p, j) = forward_smooth(&g, t1, t4, mode);
                assert!(p.iter().chain(j.iter().flatten()).all(|v| v.is_finite()));
                for c in 0..2 {
                    let d = if c == 0 { [h, 0.0] } else { [0.0, h] };
                    let a = forward_smooth(&g, t1 + d[0], t4 + d[1], mode).0;
                    let b = forward_smooth(&g, t1 - d[0], t4 - d[1], mode).0;
                    for r in 0..2 {
                        let num = (a[r] - b[r]) / (2.0 * h);
                        assert!(
                            (num - j[r][c]).abs() < 1e-5 * j[r][c].abs().max(1.0),
                            "{t1} {t4}: {num} vs {}",
                            j[r][c]
                        );
                    }
                }
            }
        }
    }
}
