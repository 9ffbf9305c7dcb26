//! The physics of the simulator proves itself: energy conservation, the work
//! balance with friction, symmetry, an independent joint-coordinate formulation
//! with Lagrange multipliers, the integrator's stability margin, and the sensor
//! statistics.

use fivebar::robot::dynamics::{Drive, Mechanism, Payload, Plant, SensorFrontEnd, State};
use fivebar::robot::experiment::Grid;
use fivebar::robot::friction::Friction;
use fivebar::robot::kinematics::{self, Geometry, WorkingMode};
use fivebar::robot::profile::Profile;
use fivebar::robot::sensor::{Encoder, ForceSensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const H: f64 = 1e-4;

fn plant(profile: &Profile, drive: Drive, friction: Friction) -> Plant {
    Plant {
        mechanism: Mechanism::from_profile(profile).unwrap(),
        drive,
        friction,
        payload: Payload::from_profile(profile),
        sensor: SensorFrontEnd::from_profile(profile),
    }
}

fn no_payload() -> Profile {
    let mut p = Profile::paper();
    p.payload.mass_kg = 0.0;
    p
}

/// State at platform position `p_m` with motor rates `qd`, the payload (if any)
/// moving with the platform and the sensor relaxed.
fn moving_state(pl: &Plant, p_m: [f64; 2], qd: [f64; 2]) -> State {
    let j = kinematics::inverse(&pl.mechanism.geometry, p_m, WorkingMode::ELBOWS_OUT).unwrap();
    let t = pl.mechanism.terms(j.actuated(), qd).unwrap();
    let mut x = Plant::rest_state(j.actuated(), t.p);
    x[2] = qd[0];
    x[3] = qd[1];
    x[6] = t.pd[0];
    x[7] = t.pd[1];
    x
}

fn total_energy(pl: &Plant, x: &State) -> f64 {
    let e = pl.energy(x).unwrap();
    e.kinetic + e.spring
}

/// Integrates 1 s (10,000 steps of `H`) without friction or torque from a moving
/// start; returns the largest relative drift of the total energy and the end state.
fn energy_drift_over_1s(pl: &Plant) -> (f64, State) {
    let mut x = moving_state(pl, [0.03, -0.30], [0.25, -0.15]);
    let e0 = total_energy(pl, &x);
    let mut worst: f64 = 0.0;
    for _ in 0..10_000 {
        pl.rk4_step(&mut x, H).unwrap();
        worst = worst.max((total_energy(pl, &x) - e0).abs() / e0);
    }
    (worst, x)
}

#[test]
fn kinetic_energy_is_conserved_without_friction_and_torque() {
    let pl = plant(&no_payload(), Drive::constant([0.0; 2]), Friction::none());
    let (worst, x) = energy_drift_over_1s(&pl);
    assert!(worst < 1e-8, "relative KE drift {worst:e} over 1 s");
    // The mechanism really moved (so the test exercises M(q) and h).
    assert!((x[0] - moving_state(&pl, [0.03, -0.30], [0.0; 2])[0]).abs() > 0.1);

    // With the payload on an undamped sensor spring, KE + spring energy is conserved.
    let mut p = Profile::paper();
    p.payload.sensor_damping_ratio = 0.0;
    let pl = plant(&p, Drive::constant([0.0; 2]), Friction::none());
    let (worst, _) = energy_drift_over_1s(&pl);
    assert!(
        worst < 1e-8,
        "relative energy drift with payload {worst:e} over 1 s"
    );
}

#[test]
fn constant_torque_conserves_ke_minus_work_potential() {
    let tau = [-0.9, 0.9];
    let mut p = Profile::paper();
    p.payload.sensor_damping_ratio = 0.0;
    let pl = plant(&p, Drive::constant(tau), Friction::none());
    let mut x = moving_state(&pl, [-0.05, -0.32], [0.0; 2]);
    let h_of = |x: &State| total_energy(&pl, x) - tau[0] * x[0] - tau[1] * x[1];
    let h0 = h_of(&x);
    let mut worst: f64 = 0.0;
    for _ in 0..5_000 {
        pl.rk4_step(&mut x, H).unwrap();
        worst = worst.max((h_of(&x) - h0).abs());
    }
    let ke = pl.energy(&x).unwrap().kinetic;
    assert!(
        ke > 0.01,
        "the torque should have accelerated the robot, KE = {ke}"
    );
    assert!(worst / ke < 1e-8, "H drift {worst:e} J against KE {ke} J");
}

#[test]
fn friction_work_balance_holds_and_friction_never_adds_energy() {
    let p = no_payload();
    let friction = Friction::from_profile(&p, [1.0, 1.0]);
    let drive = Drive::from_profile(&p, [-0.9, 0.9], [1.0, 1.0]);
    let pl = plant(&p, drive, friction);
    // Start moving in the direction the drives push, so the joints stay out of the
    // stiff stiction region and the work integral is smooth.
    let mut x = moving_state(&pl, [0.0, -0.33], [-0.4, 0.4]);
    let h = 2.5e-5;
    let power = |x: &State| {
        let (q, qd) = ([x[0], x[1]], [x[2], x[3]]);
        let tau = pl.drive.torques(q);
        let tf = pl.friction.torques(qd);
        (
            qd[0] * (tau[0] - tf[0]) + qd[1] * (tau[1] - tf[1]),
            -(qd[0] * tf[0] + qd[1] * tf[1]),
        )
    };
    let ke0 = pl.energy(&x).unwrap().kinetic;
    let mut work = 0.0;
    let (mut p_prev, fp) = power(&x);
    assert!(fp <= 0.0);
    let mut friction_work = 0.0;
    let mut worst: f64 = 0.0;
    let mut ke_prev = ke0;
    for step in 0..8_000 {
        let x_prev = x;
        pl.rk4_step(&mut x, h).unwrap();
        let (p_now, f_now) = power(&x);
        assert!(f_now <= 0.0, "friction power {f_now} W > 0 at step {step}");
        // Simpson on the half step: evaluate the power at the midpoint state.
        let mut mid = x_prev;
        pl.rk4_step(&mut mid, 0.5 * h).unwrap();
        let (p_mid, f_mid) = power(&mid);
        work += h / 6.0 * (p_prev + 4.0 * p_mid + p_now);
        friction_work += h / 6.0 * (power(&x_prev).1 + 4.0 * f_mid + f_now);
        p_prev = p_now;
        let ke = pl.energy(&x).unwrap().kinetic;
        // Local balance: dKE/dt = qdot . (tau - tau_f) at the midpoint.
        let dke = (ke - ke_prev) / h;
        worst = worst.max((dke - p_mid).abs() / p_mid.abs().max(1e-3));
        ke_prev = ke;
    }
    let ke = pl.energy(&x).unwrap().kinetic;
    assert!(
        friction_work < -0.01,
        "friction must have dissipated energy: {friction_work} J"
    );
    assert!(
        ((ke - ke0) - work).abs() < 1e-9 * (1.0 + work.abs()),
        "KE change {} vs work {work}",
        ke - ke0
    );
    assert!(
        worst < 1e-6,
        "local work balance off by {worst:e} (relative)"
    );
}

#[test]
fn pure_y_motion_at_x0_by_symmetry() {
    let p = Profile::paper();
    // The paper robot is symmetric except its Coulomb levels; equalise them.
    let mut friction = Friction::from_profile(&p, [1.0, 1.0]);
    friction.coulomb = [0.8, 0.8];
    friction.stiction = [0.8 * 1.05, 0.8 * 1.05];
    // Ripple included: k = 8 x 10 = 80 is even, so sin(k (pi - t)) = -sin(k t)
    // and the ripple torques mirror too.
    let drive = Drive::from_profile(&p, [-0.9, 0.9], [1.0, 1.0]);
    let pl = plant(&p, drive, friction);
    let mut x = moving_state(&pl, [0.0, -0.30], [0.0; 2]);
    let y0 = pl.mechanism.terms([x[0], x[1]], [0.0; 2]).unwrap().p[1];
    let mut worst: f64 = 0.0;
    for _ in 0..20_000 {
        pl.rk4_step(&mut x, 2.5e-5).unwrap();
        let t = pl.mechanism.terms([x[0], x[1]], [x[2], x[3]]).unwrap();
        worst = worst.max(t.p[0].abs()).max(t.pd[0].abs()).max(x[4].abs());
    }
    let y1 = pl.mechanism.terms([x[0], x[1]], [0.0; 2]).unwrap().p[1];
    assert!(
        y1 - y0 > 0.005,
        "the robot should move up by several mm: dy = {} m",
        y1 - y0
    );
    assert!(worst < 1e-12, "x, xdot or payload x left zero: {worst:e}");
}

/// An independent model in joint coordinates z = (t1, t2, t4, t5): every body is on
/// a serial chain, M_z is block-simple, and the loop closure
/// phi(z) = P_left(t1, t2) - P_right(t4, t5) = 0 is enforced with Lagrange
/// multipliers: [M_z, Phi_z^T; Phi_z, 0] [zdd; -lambda] = [Q - h_z; -Phi_z_dot zdot].
struct Lagrange {
    g: Geometry,
    mp: f64,
    rp: [f64; 2],
    ip: f64,
    md: f64,
    rd: [f64; 2],
    id: f64,
    mplat: f64,
    rotor: f64,
    drive: Drive,
    friction: Friction,
    payload: Payload,
}

/// State: z (0..4), zdot (4..8), payload position (8..10), velocity (10..12).
type Z = [f64; 12];

fn solve6(mut a: [[f64; 7]; 6]) -> [f64; 6] {
    for c in 0..6 {
        let piv = (c..6)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap();
        a.swap(c, piv);
        for r in 0..6 {
            if r != c {
                let f = a[r][c] / a[c][c];
                let pivot_row = a[c];
                for (x, pv) in a[r][c..].iter_mut().zip(&pivot_row[c..]) {
                    *x -= f * pv;
                }
            }
        }
    }
    std::array::from_fn(|i| a[i][6] / a[i][i])
}

impl Lagrange {
    fn new(p: &Profile, drive: Drive, friction: Friction) -> Lagrange {
        let g = p.kinematic_geometry();
        let b = &p.bodies;
        let d = &p.drive;
        Lagrange {
            g,
            mp: b.proximal_mass_kg,
            rp: [
                b.proximal_com_fraction * g.l1,
                b.proximal_com_fraction * g.l4,
            ],
            ip: b.proximal_inertia_kg_m2,
            md: b.distal_mass_kg,
            rd: [b.distal_com_fraction * g.l2, b.distal_com_fraction * g.l3],
            id: b.distal_inertia_kg_m2,
            mplat: b.platform_mass_kg,
            rotor: d.gear_ratio * d.gear_ratio * (d.rotor_inertia_kg_m2 + d.gear_inertia_kg_m2),
            drive,
            friction,
            payload: Payload::from_profile(p),
        }
    }

    /// Platform position through the left chain.
    fn platform(&self, z: &Z) -> [f64; 2] {
        let g = &self.g;
        [
            -0.5 * g.l5 + g.l1 * z[0].cos() + g.l2 * z[1].cos() + 0.5 * g.l6,
            g.l1 * z[0].sin() + g.l2 * z[1].sin(),
        ]
    }

    fn deriv(&self, s: &Z) -> Z {
        let g = &self.g;
        let (z, zd) = (&s[0..4], &s[4..8]);
        let ep = |a: f64| [-a.sin(), a.cos()];
        let e = |a: f64| [a.cos(), a.sin()];
        // Each point body: list of (joint index, arm length) along its chain.
        let bodies: [(f64, Vec<(usize, f64)>); 5] = [
            (self.mp, vec![(0, self.rp[0])]),
            (self.md, vec![(0, g.l1), (1, self.rd[0])]),
            (self.mp, vec![(2, self.rp[1])]),
            (self.md, vec![(2, g.l4), (3, self.rd[1])]),
            (self.mplat, vec![(0, g.l1), (1, g.l2)]),
        ];
        let mut m = [[0.0; 4]; 4];
        let mut hz = [0.0; 4];
        for (mass, chain) in &bodies {
            let mut jac = [[0.0; 2]; 4];
            let mut a0 = [0.0; 2];
            for &(k, l) in chain {
                let (n, u) = (ep(z[k]), e(z[k]));
                jac[k] = [l * n[0], l * n[1]];
                a0[0] -= l * zd[k] * zd[k] * u[0];
                a0[1] -= l * zd[k] * zd[k] * u[1];
            }
            for r in 0..4 {
                for c in 0..4 {
                    m[r][c] += mass * (jac[r][0] * jac[c][0] + jac[r][1] * jac[c][1]);
                }
                hz[r] += mass * (jac[r][0] * a0[0] + jac[r][1] * a0[1]);
            }
        }
        m[0][0] += self.ip + self.rotor;
        m[2][2] += self.ip + self.rotor;
        m[1][1] += self.id;
        m[3][3] += self.id;
        // Forces: drives and friction on t1, t4; -F_s on the platform (left chain).
        let pp = self.platform(s);
        let (n1, n2) = (ep(z[0]), ep(z[1]));
        let ppd = [
            g.l1 * n1[0] * zd[0] + g.l2 * n2[0] * zd[1],
            g.l1 * n1[1] * zd[0] + g.l2 * n2[1] * zd[1],
        ];
        let pl = &self.payload;
        let fs = if pl.mass > 0.0 {
            [
                pl.stiffness * (pp[0] - s[8]) + pl.damping * (ppd[0] - s[10]),
                pl.stiffness * (pp[1] - s[9]) + pl.damping * (ppd[1] - s[11]),
            ]
        } else {
            [0.0; 2]
        };
        let tau = self.drive.torques([z[0], z[2]]);
        let tf = self.friction.torques([zd[0], zd[2]]);
        let mut qz = [tau[0] - tf[0], 0.0, tau[1] - tf[1], 0.0];
        qz[0] -= g.l1 * (n1[0] * fs[0] + n1[1] * fs[1]);
        qz[1] -= g.l2 * (n2[0] * fs[0] + n2[1] * fs[1]);
        // Constraint Jacobian of phi = left chain - right chain, and Phi_dot zdot.
        let (n4, n5) = (ep(z[2]), ep(z[3]));
        let phi_z = [
            [g.l1 * n1[0], g.l2 * n2[0], -g.l4 * n4[0], -g.l3 * n5[0]],
            [g.l1 * n1[1], g.l2 * n2[1], -g.l4 * n4[1], -g.l3 * n5[1]],
        ];
        let lens = [g.l1, g.l2, -g.l4, -g.l3];
        let mut gamma = [0.0; 2];
        for k in 0..4 {
            let u = e(z[k]);
            gamma[0] -= lens[k] * zd[k] * zd[k] * u[0];
            gamma[1] -= lens[k] * zd[k] * zd[k] * u[1];
        }
        let mut a = [[0.0; 7]; 6];
        for r in 0..4 {
            for c in 0..4 {
                a[r][c] = m[r][c];
            }
            a[r][4] = phi_z[0][r];
            a[r][5] = phi_z[1][r];
            a[r][6] = qz[r] - hz[r];
        }
        for r in 0..2 {
            for c in 0..4 {
                a[4 + r][c] = phi_z[r][c];
            }
            a[4 + r][6] = -gamma[r];
        }
        let sol = solve6(a);
        let mut d = [0.0; 12];
        d[..4].copy_from_slice(&s[4..8]);
        d[4..8].copy_from_slice(&sol[..4]);
        if pl.mass > 0.0 {
            d[8] = s[10];
            d[9] = s[11];
            d[10] = fs[0] / pl.mass;
            d[11] = fs[1] / pl.mass;
        }
        d
    }

    fn rk4(&self, s: &mut Z, h: f64) {
        let add = |s: &Z, k: &Z, f: f64| -> Z { std::array::from_fn(|i| s[i] + f * k[i]) };
        let k1 = self.deriv(s);
        let k2 = self.deriv(&add(s, &k1, 0.5 * h));
        let k3 = self.deriv(&add(s, &k2, 0.5 * h));
        let k4 = self.deriv(&add(s, &k3, h));
        for i in 0..12 {
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

#[test]
fn joint_coordinate_lagrange_formulation_agrees() {
    let p = Profile::paper();
    let friction = Friction::from_profile(&p, [1.0, 1.0]);
    let drive = Drive::from_profile(&p, [-0.9, 0.9], [1.004, 0.993]);
    let pl = plant(&p, drive, friction);
    let lg = Lagrange::new(&p, drive, friction);
    let mut x = moving_state(&pl, [0.06, -0.29], [-0.35, 0.3]);
    let t = pl.mechanism.terms([x[0], x[1]], [x[2], x[3]]).unwrap();
    let mut s: Z = [0.0; 12];
    let j = t.joints();
    s[..4].copy_from_slice(&[j.t1, j.t2, j.t4, j.t5]);
    s[4..8].copy_from_slice(&[x[2], t.passive_rates[0], x[3], t.passive_rates[1]]);
    s[8..12].copy_from_slice(&x[4..8]);
    let mut worst: f64 = 0.0;
    let mut travelled: f64 = 0.0;
    let p0 = t.p;
    for _ in 0..500 {
        for _ in 0..10 {
            pl.rk4_step(&mut x, H).unwrap();
            lg.rk4(&mut s, H);
        }
        let a = pl.mechanism.terms([x[0], x[1]], [0.0; 2]).unwrap().p;
        let b = lg.platform(&s);
        worst = worst.max((a[0] - b[0]).hypot(a[1] - b[1]));
        travelled = travelled.max((a[0] - p0[0]).hypot(a[1] - p0[1]));
    }
    assert!(
        travelled > 0.005,
        "platform should travel several mm, got {travelled} m"
    );
    assert!(worst < 1e-9, "formulations differ by {worst:e} m");
}

#[test]
fn rk4_step_is_stable_for_the_friction_stiffness_with_the_profile_substeps() {
    let p = Profile::paper();
    // Worst case over trials: Coulomb scaled by 1 + 5 sigma on both joints.
    let scale = 1.0 + 5.0 * p.friction.coulomb_sigma;
    let pl = plant(
        &p,
        Drive::constant([0.0; 2]),
        Friction::from_profile(&p, [scale, scale]),
    );
    let h = 1.0 / p.trial.integration_rate_hz;
    let mut worst: f64 = 0.0;
    for (x, y) in Grid::Train
        .positions_mm()
        .into_iter()
        .chain(Grid::Test.positions_mm())
    {
        let j = kinematics::inverse(
            &pl.mechanism.geometry,
            [x * 1e-3, y * 1e-3],
            WorkingMode::ELBOWS_OUT,
        )
        .unwrap();
        worst = worst.max(pl.friction_stiffness(j.actuated()).unwrap());
    }
    // RK4's stability interval on the negative real axis ends at -2.785.
    assert!(
        worst * h > 2.785,
        "a single RK4 step at 10 kHz would be stable ({}); substeps unnecessary",
        worst * h
    );
    let margin = worst * h / p.trial.substeps as f64;
    assert!(
        margin < 2.785 / 2.0,
        "lambda h per substep = {margin}: RK4 unstable or without margin"
    );
}

#[test]
fn force_sensor_statistics_match_the_profile() {
    let p = Profile::paper();
    let s = ForceSensor::from_profile(&p, [0.0; 2]);
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let n = 20_000;
    let (mut sum, mut sum2) = ([0.0; 2], [0.0; 2]);
    let truth = [1.2345, -37.5];
    for _ in 0..n {
        let r = s.sample(truth, &mut rng);
        for k in 0..2 {
            let code = r[k] / s.step;
            assert!(
                (code - code.round()).abs() < 1e-9,
                "{} is not on the ADC grid",
                r[k]
            );
            sum[k] += r[k] - truth[k];
            sum2[k] += (r[k] - truth[k]) * (r[k] - truth[k]);
        }
    }
    assert!((s.step - 200.0 / 65536.0).abs() < 1e-15);
    for k in 0..2 {
        let mean = sum[k] / n as f64;
        let rms = (sum2[k] / n as f64 - mean * mean).sqrt();
        assert!(
            (rms - 0.02).abs() < 0.002,
            "axis {k}: noise RMS {rms} N, profile 0.02 N"
        );
        assert!(mean.abs() < 0.001, "axis {k}: mean error {mean} N");
    }
    // The per-trial bias is N(0, 0.01 N).
    let b: Vec<f64> = (0..4000)
        .flat_map(|_| ForceSensor::draw_bias(&p, &mut rng))
        .collect();
    let rms = (b.iter().map(|v| v * v).sum::<f64>() / b.len() as f64).sqrt();
    assert!(
        (rms - 0.01).abs() < 0.001,
        "bias RMS {rms} N, profile 0.01 N"
    );
    // Encoders: zero at the start, multiples of 2 pi / 2^20 / 10 at the link.
    let e = Encoder::from_profile(&p);
    assert_eq!(e.reading(-1.234, -1.234), 0.0);
    let r = e.reading(-1.234 + 0.01, -1.234) / e.link_step();
    assert!((r - r.round()).abs() < 1e-6 && (r - 0.01 / e.link_step()).abs() <= 1.0);
}

#[test]
fn a_resting_trial_records_only_sensor_noise_and_bias() {
    let mut p = Profile::paper();
    p.drive.command_torque_nm = 0.0;
    p.drive.ripple_fraction = 0.0;
    // 500 samples, so the noise RMS is known to 3 % (1 / sqrt(2 n)).
    p.trial.duration_s = 0.5;
    let t = fivebar::robot::experiment::simulate_trial(&p, 3, 4, (20.0, -300.0), 9).unwrap();
    assert_eq!(t.len(), p.samples_per_trial());
    assert!(!t.meta.stopped);
    let n = t.len() as f64;
    for f in [&t.fx, &t.fy] {
        let mean = f.iter().sum::<f64>() / n;
        let rms = (f.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt();
        assert!((rms - 0.02).abs() < 0.002, "noise RMS {rms} N at rest");
        assert!(mean.abs() < 0.05, "bias {mean} N is far beyond 5 sigma");
    }
    assert!(
        t.enc1.iter().chain(&t.enc2).all(|&v| v == 0.0),
        "encoders moved at rest"
    );
    let last = t.len() - 1;
    assert!((t.x[last] - t.x[0]).abs() < 1e-9 && (t.y[last] - t.y[0]).abs() < 1e-9);
}
