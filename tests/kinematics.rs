//! Exact five-bar kinematics: round trips, Jacobian against finite differences,
//! the test vectors of `src/doc/SIMULATOR.md` section "Kinematics", mirror symmetry
//! and the typed errors.

use fivebar::robot::kinematics::{
    self, det_j, forward, inverse, inverse_jacobian, jacobian, leg_angle, passive_angles,
    wrap_angle, AssemblyMode, Geometry, Joints, KinematicsError, Leg, Sign, SingularityKind,
    WorkingMode,
};
use fivebar::robot::manipulability;
use proptest::prelude::*;

mod common;
use std::f64::consts::PI;

/// Angle difference modulo 2 pi, in (-pi, pi].
fn angle_diff(a: f64, b: f64) -> f64 {
    wrap_angle(a - b)
}

fn joints_close(a: &Joints, b: &Joints, tol: f64) -> bool {
    [(a.t1, b.t1), (a.t2, b.t2), (a.t4, b.t4), (a.t5, b.t5)]
        .iter()
        .all(|&(x, y)| angle_diff(x, y).abs() <= tol)
}

/// Random geometries, asymmetric allowed, with every length positive.
fn geometry() -> impl Strategy<Value = Geometry> {
    (
        0.10..0.30f64,
        0.18..0.40f64,
        0.18..0.40f64,
        0.10..0.30f64,
        0.04..0.25f64,
        0.01..0.10f64,
    )
        .prop_map(|(l1, l2, l3, l4, l5, l6)| Geometry::new(l1, l2, l3, l4, l5, l6).unwrap())
}

fn assembly() -> impl Strategy<Value = AssemblyMode> {
    prop_oneof![Just(AssemblyMode::Plus), Just(AssemblyMode::Minus)]
}

/// Pose conditioning we test round trips at: away from both singularity types, so
/// that 1e-12 is a fair bound (errors grow like eps / kappa).
const KAPPA_MIN: f64 = 0.05;

fn well_conditioned(q: &Joints) -> bool {
    q.kappa_parallel() > KAPPA_MIN && q.kappa_serial() > KAPPA_MIN
}

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 256,
        max_global_rejects: 20_000,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    /// IK(FK(q)) = q: forward from random motor angles, then inverse in the working
    /// mode the result is in gives back all four angles.
    #[test]
    fn ik_of_fk_is_identity(g in geometry(), t1 in -PI..PI, t4 in -PI..PI, a in assembly()) {
        let fk = forward(&g, t1, t4, a);
        prop_assume!(fk.is_ok());
        let (p, q) = fk.unwrap();
        prop_assume!(well_conditioned(&q));
        prop_assert_eq!(AssemblyMode::of(&q), a);
        let back = inverse(&g, p, WorkingMode::of(&q)).unwrap();
        prop_assert!(joints_close(&back, &q, 1e-12), "{:?} vs {:?}", back, q);
    }

    /// FK(IK(p)) = p in every working mode that reaches p, with the assembly mode
    /// the IK solution is in; the other assembly mode gives a different point.
    #[test]
    fn fk_of_ik_is_identity(g in geometry(), x in -0.5..0.5f64, y in -0.7..0.2f64) {
        let mut any = false;
        for mode in WorkingMode::ALL {
            let Ok(q) = inverse(&g, [x, y], mode) else { continue };
            if !well_conditioned(&q) {
                continue;
            }
            any = true;
            prop_assert_eq!(WorkingMode::of(&q), mode);
            let a = AssemblyMode::of(&q);
            let (p, q2) = forward(&g, q.t1, q.t4, a).unwrap();
            prop_assert!((p[0] - x).abs() < 1e-12 && (p[1] - y).abs() < 1e-12, "{:?} vs ({}, {}) in {}", p, x, y, mode);
            prop_assert!(joints_close(&q, &q2, 1e-12));
            let other = if a == AssemblyMode::Plus { AssemblyMode::Minus } else { AssemblyMode::Plus };
            let (p_other, _) = forward(&g, q.t1, q.t4, other).unwrap();
            prop_assert!((p_other[0] - x).hypot(p_other[1] - y) > 1e-9);
        }
        prop_assume!(any);
    }

    /// J = A^-1 B equals central finite differences of FK, det J matches the
    /// closed form, and J^-1 J = I.
    #[test]
    fn jacobian_matches_finite_differences(g in geometry(), t1 in -PI..PI, t4 in -PI..PI, a in assembly()) {
        let fk = forward(&g, t1, t4, a);
        prop_assume!(fk.is_ok());
        let (_, q) = fk.unwrap();
        prop_assume!(q.kappa_parallel() > 0.1 && q.kappa_serial() > KAPPA_MIN);
        let j = jacobian(&g, &q).unwrap();
        let h = 1e-6;
        let f = |d1: f64, d4: f64| forward(&g, t1 + d1, t4 + d4, a).unwrap().0;
        let (c1p, c1m, c4p, c4m) = (f(h, 0.0), f(-h, 0.0), f(0.0, h), f(0.0, -h));
        let fd = [
            [(c1p[0] - c1m[0]) / (2.0 * h), (c4p[0] - c4m[0]) / (2.0 * h)],
            [(c1p[1] - c1m[1]) / (2.0 * h), (c4p[1] - c4m[1]) / (2.0 * h)],
        ];
        let norm = j.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
        for r in 0..2 {
            for c in 0..2 {
                prop_assert!((j[r][c] - fd[r][c]).abs() <= 1e-7 * norm, "J{}{}: {} vs {}", r, c, j[r][c], fd[r][c]);
            }
        }
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        let closed = det_j(&g, &q).unwrap();
        prop_assert!((det - closed).abs() <= 1e-12 * closed.abs().max(1e-3), "{} vs {}", det, closed);
        let ji = inverse_jacobian(&g, &q).unwrap();
        let prod = [
            [ji[0][0] * j[0][0] + ji[0][1] * j[1][0], ji[0][0] * j[0][1] + ji[0][1] * j[1][1]],
            [ji[1][0] * j[0][0] + ji[1][1] * j[1][0], ji[1][0] * j[0][1] + ji[1][1] * j[1][1]],
        ];
        let off_identity = (prod[0][0] - 1.0).abs().max(prod[0][1].abs()).max(prod[1][0].abs()).max((prod[1][1] - 1.0).abs());
        prop_assert!(off_identity < 1e-10, "J^-1 J = {:?}", prod);
        let m = manipulability::at_joints(&g, &q).unwrap();
        prop_assert!((m.w - closed.abs()).abs() <= 1e-12 * closed.abs().max(1e-3));
    }

    /// Loop rates: Pdot from J, and the passive rates agree with finite differences
    /// of the passive angles along the motion.
    #[test]
    fn loop_rates_match_finite_differences(g in geometry(), t1 in -PI..PI, t4 in -PI..PI, a in assembly(), w1 in -2.0..2.0f64, w4 in -2.0..2.0f64) {
        let fk = forward(&g, t1, t4, a);
        prop_assume!(fk.is_ok());
        let (_, q) = fk.unwrap();
        prop_assume!(q.kappa_parallel() > 0.1 && q.kappa_serial() > KAPPA_MIN);
        let (t2d, t5d, _) = kinematics::loop_rates(&g, &q, [w1, w4]).unwrap();
        let h = 1e-6;
        let (_, qp) = forward(&g, t1 + w1 * h, t4 + w4 * h, a).unwrap();
        let (_, qm) = forward(&g, t1 - w1 * h, t4 - w4 * h, a).unwrap();
        let fd2 = angle_diff(qp.t2, qm.t2) / (2.0 * h);
        let fd5 = angle_diff(qp.t5, qm.t5) / (2.0 * h);
        let scale = 1.0 + t2d.abs().max(t5d.abs());
        prop_assert!((t2d - fd2).abs() < 1e-6 * scale && (t5d - fd5).abs() < 1e-6 * scale, "{} {} vs {} {}", t2d, t5d, fd2, fd5);
    }

    /// On a symmetric robot, x -> -x mirrors the angles (t1 <-> pi - t4,
    /// t2 <-> pi - t5) and keeps w and both indices.
    #[test]
    fn mirror_symmetry(l1 in 0.10..0.30f64, l2 in 0.18..0.40f64, l5 in 0.04..0.25f64, l6 in 0.01..0.10f64, x in -0.4..0.4f64, y in -0.6..-0.02f64) {
        let g = Geometry::new(l1, l2, l2, l1, l5, l6).unwrap();
        let r = inverse(&g, [x, y], WorkingMode::ELBOWS_OUT);
        let m = inverse(&g, [-x, y], WorkingMode::ELBOWS_OUT);
        prop_assert_eq!(r.is_ok(), m.is_ok());
        prop_assume!(r.is_ok());
        let (q, qm) = (r.unwrap(), m.unwrap());
        prop_assume!(well_conditioned(&q));
        for (a, b) in [(qm.t1, PI - q.t4), (qm.t4, PI - q.t1), (qm.t2, PI - q.t5), (qm.t5, PI - q.t2)] {
            prop_assert!(angle_diff(a, b).abs() < 1e-12, "{} vs {}", a, b);
        }
        prop_assert_eq!(AssemblyMode::of(&q), AssemblyMode::of(&qm));
        let (w, wm) = (det_j(&g, &q).unwrap().abs(), det_j(&g, &qm).unwrap().abs());
        prop_assert!((w - wm).abs() <= 1e-12 * w.max(1e-6));
        // J mirrors as diag(-1, 1) J P with P swapping the motors and negating them.
        let (j, jm) = (jacobian(&g, &q).unwrap(), jacobian(&g, &qm).unwrap());
        let tol = 1e-12 * (1.0 + j.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs())));
        prop_assert!((jm[0][0] - j[0][1]).abs() < tol && (jm[0][1] - j[0][0]).abs() < tol);
        prop_assert!((jm[1][0] + j[1][1]).abs() < tol && (jm[1][1] + j[1][0]).abs() < tol);
    }
}

#[test]
fn simulator_md_test_vector() {
    let g = Geometry::paper();
    let q = inverse(&g, [0.0, -0.30], WorkingMode::ELBOWS_OUT).unwrap();
    let want = [-2.57723, -0.81478, -0.56437, -2.32681];
    // 1e-5: the document rounds to 5 decimals, and its t4 = -0.56437 is itself
    // rounded up from -0.5643649 (= -pi - t1 by symmetry).
    for (got, want) in [q.t1, q.t2, q.t4, q.t5].into_iter().zip(want) {
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    }
    assert_eq!(AssemblyMode::of(&q), AssemblyMode::default());
    assert_eq!(AssemblyMode::default(), AssemblyMode::Minus);
    assert_eq!(WorkingMode::of(&q), WorkingMode::default());
    let j = jacobian(&g, &q).unwrap();
    let want = [[0.128789, 0.128789], [-0.121433, 0.121433]];
    for r in 0..2 {
        for c in 0..2 {
            assert!((j[r][c] - want[r][c]).abs() < 5e-7, "J{r}{c} = {}", j[r][c]);
        }
    }
    assert!((det_j(&g, &q).unwrap().abs() - 0.031278).abs() < 5e-7);
    // The documented formula 2 atan2(B + s sqrt D, A + C) gives the same angle.
    let (dx, dy) = (-0.03 + 0.07, -0.30);
    let (a, b) = (2.0 * 0.18 * dx, 2.0 * 0.18 * dy);
    let c = dx * dx + dy * dy + 0.18f64.powi(2) - 0.28f64.powi(2);
    let d = (a * a + b * b - c * c).sqrt();
    assert!(angle_diff(2.0 * (b - d).atan2(a + c), q.t1).abs() < 1e-12);
    assert!(
        angle_diff(
            leg_angle(&g, [0.0, -0.3], Leg::Left, Sign::Minus).unwrap(),
            q.t1
        )
        .abs()
            < 1e-15
    );
}

#[test]
fn paper_geometry_reaches_both_grids_elbows_out_assembly_minus() {
    let g = Geometry::paper();
    for ix in 0..19 {
        for iy in 0..8 {
            let p = [0.18 - 0.02 * ix as f64, -0.38 + 0.02 * iy as f64];
            let q = inverse(&g, p, WorkingMode::ELBOWS_OUT).unwrap();
            assert_eq!(AssemblyMode::of(&q), AssemblyMode::Minus, "{p:?}");
            assert!(
                q.kappa_parallel() > 0.2 && q.kappa_serial() > 0.05,
                "{p:?}: {q:?}"
            );
        }
    }
}

#[test]
fn unreachable_points_name_the_leg() {
    let g = Geometry::paper();
    let leg_of = |p: [f64; 2]| match inverse(&g, p, WorkingMode::ELBOWS_OUT) {
        Err(KinematicsError::Unreachable { leg, x, y }) => {
            assert_eq!([x, y], p);
            Some(leg)
        }
        other => panic!("{p:?}: {other:?}"),
    };
    // Too far for both: the left leg is checked first.
    assert_eq!(leg_of([0.5, -0.3]), Some(Leg::Left));
    // Too far for the right leg only.
    assert_eq!(leg_of([-0.33, -0.3]), Some(Leg::Right));
    // Too close: inside the left leg's inner radius |L1 - L2| = 0.10 m.
    assert_eq!(leg_of([0.0, -0.05]), Some(Leg::Left));
    let msg = inverse(&g, [-0.33, -0.3], WorkingMode::ELBOWS_OUT)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("right leg") && msg.contains("-0.33"), "{msg}");
}

#[test]
fn no_assembly_when_distal_circles_do_not_meet() {
    // Elbows stretched apart: centres 0.44 m apart but L2 + L3 = 0.40 m.
    let g = Geometry::new(0.18, 0.20, 0.20, 0.18, 0.14, 0.06).unwrap();
    match forward(&g, PI, 0.0, AssemblyMode::Minus) {
        Err(KinematicsError::NoAssembly {
            theta1,
            theta4,
            distance,
        }) => {
            assert_eq!((theta1, theta4), (PI, 0.0));
            assert!((distance - 0.44).abs() < 1e-12);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn parallel_singularity_is_a_typed_error() {
    // Symmetric robot at x = 0: t5 = pi - t2, so t2 = -pi/2 (both distal links
    // vertical, hence parallel) where ((L5 - L6)/2)^2 + (y + L2)^2 = L1^2.
    let g = Geometry::paper();
    let y = -g.l2 + (g.l1.powi(2) - (0.5 * (g.l5 - g.l6)).powi(2)).sqrt();
    let mut hit = 0;
    for mode in WorkingMode::ALL {
        let q = inverse(&g, [0.0, y], mode).unwrap();
        if q.kappa_parallel() < 1e-9 {
            hit += 1;
            match jacobian(&g, &q) {
                Err(KinematicsError::Singular {
                    kind: SingularityKind::Parallel,
                    index,
                }) => assert!(index < 1e-9),
                other => panic!("{mode}: {other:?}"),
            }
            assert!(det_j(&g, &q).is_err() && manipulability::at_joints(&g, &q).is_err());
            // The motors can still be inverted there (serial-regular).
            assert!(inverse_jacobian(&g, &q).is_ok());
        }
    }
    assert!(
        hit > 0,
        "no working mode reaches the parallel singularity at y = {y}"
    );
}

#[test]
fn serial_singularity_is_a_typed_error() {
    // Left leg straight: P = A0 + (L1 + L2) e(t) + (L6/2, 0).
    let g = Geometry::paper();
    let t = -1.4f64;
    let p = [
        -0.5 * g.l5 + (g.l1 + g.l2) * t.cos() + 0.5 * g.l6,
        (g.l1 + g.l2) * t.sin(),
    ];
    let t4 = leg_angle(&g, p, Leg::Right, Sign::Plus).unwrap();
    let (_, t5) = passive_angles(&g, t, t4, p);
    let q = Joints {
        t1: t,
        t2: t,
        t4,
        t5,
    };
    match inverse_jacobian(&g, &q) {
        Err(KinematicsError::Singular {
            kind: SingularityKind::Serial { leg: Leg::Left },
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    // J itself is fine there (rank 1) and w = 0.
    assert!(det_j(&g, &q).unwrap().abs() < 1e-15);
}

#[test]
fn invalid_inputs_are_typed_errors_never_nan() {
    for (i, bad) in [0.0, -0.1, f64::NAN, f64::INFINITY].into_iter().enumerate() {
        let mut l = [0.18, 0.28, 0.28, 0.18, 0.14, 0.06];
        l[i + 1] = bad;
        match Geometry::new(l[0], l[1], l[2], l[3], l[4], l[5]) {
            Err(KinematicsError::InvalidGeometry { name, value }) => {
                assert_eq!(name, ["L2", "L3", "L4", "L5"][i]);
                assert!(value.to_bits() == bad.to_bits());
            }
            other => panic!("{other:?}"),
        }
    }
    let g = Geometry::paper();
    assert!(matches!(
        inverse(&g, [f64::NAN, -0.3], WorkingMode::ELBOWS_OUT),
        Err(KinematicsError::NonFinite { name: "x", .. })
    ));
    assert!(matches!(
        forward(&g, 0.0, f64::INFINITY, AssemblyMode::Minus),
        Err(KinematicsError::NonFinite { name: "theta4", .. })
    ));
    let literal = Geometry {
        l6: -1.0,
        ..Geometry::paper()
    };
    assert!(matches!(
        inverse(&literal, [0.0, -0.3], WorkingMode::ELBOWS_OUT),
        Err(KinematicsError::InvalidGeometry { name: "L6", .. })
    ));
}

#[test]
fn geometry_round_trips_through_serde() {
    let g = Geometry::new(0.2, 0.3, 0.25, 0.19, 0.12, 0.05).unwrap();
    let s = serde_json::to_string(&g).unwrap();
    assert_eq!(serde_json::from_str::<Geometry>(&s).unwrap(), g);
    assert_eq!(Geometry::default(), Geometry::paper());
}

fn fivebar(args: &[&str]) -> std::process::Output {
    common::fivebar(args)
        .output()
        .expect("running the fivebar binary")
}

/// The JSON `fivebar` prints for the command line `line` (words split at
/// spaces), which must succeed.
fn fivebar_json(line: &str) -> serde_json::Value {
    let out = common::run_ok(&mut common::fivebar(line.split(' ')));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn cli_ik_json_has_the_documented_fields() {
    let v = fivebar_json("kinematics ik --x 0 --y -0.30 --json");
    let num = |k: &str| {
        v[k].as_f64()
            .unwrap_or_else(|| panic!("{k} missing in {v}"))
    };
    assert!((num("theta1") + 2.57723).abs() < 1e-5 && (num("theta5") + 2.32681).abs() < 1e-5);
    assert!((num("w") - 0.031278).abs() < 1e-6);
    assert!((v["jacobian"][1][0].as_f64().unwrap() + 0.121433).abs() < 1e-6);
    for k in [
        "theta2",
        "theta4",
        "x",
        "y",
        "kappa_parallel",
        "kappa_serial",
    ] {
        assert!(num(k).is_finite(), "{k}");
    }
    assert_eq!(v["working_mode"], "-+");
    assert_eq!(v["assembly_mode"], "-");
}

#[test]
fn cli_fk_inverts_ik_and_bad_inputs_fail_with_a_cause() {
    let v = fivebar_json("kinematics fk --theta1 -2.142065 --theta4 -0.249515 --json");
    assert!(
        (v["x"].as_f64().unwrap() - 0.1).abs() < 1e-5
            && (v["y"].as_f64().unwrap() + 0.3).abs() < 1e-5
    );

    // (command line, what stderr must say): each must fail.
    let ik_links = |links: &'static str| ["kinematics ik --x 0 --y -0.3 --links ", links].concat();
    let cases = [
        (
            "kinematics ik --x 0.5 --y -0.3".to_string(),
            "out of reach of the left leg",
        ),
        (
            "kinematics jacobian --x 0 --y=-0.10450071225215755 --working-mode=+-".into(),
            "parallel",
        ),
        (ik_links("0.18,0.28,0.28,0.18,-0.14,0.06"), "L5"),
        (ik_links("0.18,0.28"), "six lengths"),
        (
            "kinematics fk --theta1 3.14159 --theta4 0 --links 0.18,0.2,0.2,0.18,0.14,0.06".into(),
            "no assembly",
        ),
    ];
    for (line, needle) in cases {
        let args: Vec<&str> = line.split(' ').collect();
        let out = fivebar(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(needle),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn cli_manipulability_writes_the_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("figs");
    common::run_ok(
        common::fivebar(["manipulability", "--out"])
            .arg(&out_dir)
            .args(["--map-step", "0.01"]),
    );
    for stem in ["fig4_force_ellipses", "manipulability_map"] {
        for suffix in ["", "_paper_approx"] {
            let png = std::fs::read(out_dir.join(format!("{stem}{suffix}.png"))).unwrap();
            assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
            let svg = std::fs::read_to_string(out_dir.join(format!("{stem}{suffix}.svg"))).unwrap();
            assert!(
                svg.starts_with("<svg") && svg.contains("x (mm)"),
                "{stem}{suffix}"
            );
        }
    }
    // Nothing but the eight figures (no temporaries left behind).
    assert_eq!(std::fs::read_dir(&out_dir).unwrap().count(), 8);
}

#[test]
fn paper_profile_and_paper_geometry_agree() {
    let p = fivebar::robot::profile::Profile::paper();
    assert_eq!(p.kinematic_geometry(), Geometry::paper());
    assert_eq!(p.working_mode().unwrap(), WorkingMode::default());
    assert_eq!(p.assembly_mode().unwrap(), AssemblyMode::default());
}

#[test]
fn cli_reads_links_from_a_profile() {
    let profile = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/profiles/paper.toml");
    let ik = "kinematics ik --x 0 --y -0.3 --profile";
    // The profile's path may hold spaces: it is one argument.
    let out = common::run_ok(common::fivebar(ik.split(' ')).args([profile, "--json"]));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((v["w"].as_f64().unwrap() - 0.031278).abs() < 1e-6);
    let err = common::run_err(&mut common::fivebar(
        format!("{ik} /nonexistent.toml").split(' '),
    ));
    assert!(err.contains("/nonexistent.toml"), "{err}");
}
