//! The information floor: the CRLB core against a closed form, the trial
//! bound's behaviour (noise, mirror symmetry, stopped trials) and the
//! Gauss-Newton fit on noise-free data.

use fivebar::floor::crlb::{bound_variances, central_differences, information, MeanModel};
use fivebar::floor::fit::{fit_local, FitOptions};
use fivebar::floor::model::TrialModel;
use fivebar::floor::{pooled_floor, position_bound, FloorError, FloorOptions};
use fivebar::robot::experiment::{mean_trial, TrialDraws};
use fivebar::robot::profile::Profile;
use nalgebra::DMatrix;

/// mu(theta) = A theta (linear-Gaussian toy).
struct Linear {
    a: DMatrix<f64>,
}

impl MeanModel for Linear {
    type Error = ();
    fn dim(&self) -> usize {
        self.a.ncols()
    }
    fn mean(&self, theta: &[f64]) -> Result<Vec<f64>, ()> {
        let t = nalgebra::DVector::from_column_slice(theta);
        Ok((&self.a * t).iter().copied().collect())
    }
}

#[test]
fn on_a_linear_gaussian_toy_the_bound_is_the_closed_form() {
    // 7 readings, 3 parameters: the first two without prior, the third with one.
    let a = DMatrix::from_fn(7, 3, |r, c| {
        ((r * 3 + c) as f64 * 0.7).sin() + 0.1 * c as f64
    });
    let var: Vec<f64> = (0..7).map(|r| 0.5 + 0.1 * r as f64).collect();
    let prior = vec![None, None, Some(0.3)];
    let toy = Linear { a: a.clone() };
    let s = central_differences(&toy, &[0.2, -1.0, 3.0], &[1e-3; 3]).unwrap();
    let j = information(&s.s, &var, &prior);
    let got = bound_variances(&j, 2).unwrap();
    // Closed form: (A' R^-1 A + diag(0, 0, 1/0.3))^-1, by LU.
    let rinv = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        7,
        var.iter().map(|v| 1.0 / v),
    ));
    let mut jj = a.transpose() * rinv * &a;
    jj[(2, 2)] += 1.0 / 0.3;
    let inv = jj.lu().try_inverse().unwrap();
    for i in 0..2 {
        assert!(
            (got[i] - inv[(i, i)]).abs() < 1e-9 * inv[(i, i)],
            "{i}: {} vs {}",
            got[i],
            inv[(i, i)]
        );
    }
    // Without the prior on the third parameter the bound can only grow.
    let j0 = information(&s.s, &var, &[None, None, None]);
    let wider = bound_variances(&j0, 2).unwrap();
    assert!(wider[0] >= got[0] && wider[1] >= got[1]);
}

#[test]
fn the_bound_falls_when_the_force_noise_falls() {
    let at = (-50.0, -330.0);
    let bound = |p: &Profile| position_bound(&TrialModel::new(p), at, 1e-2).unwrap().0;
    let p = Profile::paper();
    let mut quiet = p.clone();
    quiet.force_sensor.noise_rms_n = p.force_sensor.noise_rms_n / 4.0;
    let (loud, soft) = (bound(&p), bound(&quiet));
    // With the paper's 20-bit encoders the start is known mostly from the
    // encoders: a quieter force sensor helps, but little.
    for i in 0..2 {
        assert!(soft[i] < loud[i], "axis {i}: {} vs {}", soft[i], loud[i]);
    }
    // With coarse (12-bit) encoders the force sensor carries more of it.
    let (mut coarse, mut coarse_quiet) = (p.clone(), quiet.clone());
    coarse.encoder.bits_per_motor_rev = 12;
    coarse_quiet.encoder.bits_per_motor_rev = 12;
    let (loud, soft) = (bound(&coarse), bound(&coarse_quiet));
    for i in 0..2 {
        assert!(
            soft[i] < 0.9 * loud[i],
            "12-bit axis {i}: {} vs {}",
            soft[i],
            loud[i]
        );
    }
}

#[test]
fn the_bound_is_mirror_symmetric_in_x_for_a_symmetric_robot() {
    // The paper profile is not exactly symmetric (Coulomb 0.80 / 0.82 N m, and
    // the cross-talk mixes Fx into Fy with the same sign both ways), so the
    // check uses the paper profile with those two made symmetric.
    let mut p = Profile::paper();
    p.friction.coulomb_right_nm = p.friction.coulomb_left_nm;
    p.force_sensor.cross_talk = 0.0;
    let opts = FloorOptions {
        positions_mm: vec![(70.0, -290.0), (-70.0, -290.0)],
        ..FloorOptions::default()
    };
    let r = pooled_floor(&p, &opts).unwrap();
    let (a, b) = (&r.positions[0], &r.positions[1]);
    for i in 0..2 {
        let rel = (a.sigma_mm[i] - b.sigma_mm[i]).abs() / a.sigma_mm[i];
        assert!(
            rel < 1e-3,
            "axis {i}: {} vs {}",
            a.sigma_mm[i],
            b.sigma_mm[i]
        );
    }
    assert!(
        r.max_step_disagreement < 1e-2,
        "{}",
        r.max_step_disagreement
    );
}

#[test]
fn stopped_trials_give_a_bound_or_a_typed_error_never_a_panic() {
    // Driven into the watchdog's margin mid-trial: a bound from the samples kept.
    let mut p = Profile::paper();
    p.drive.command_torque_nm = 30.0;
    let (v, readings, stopped) = position_bound(&TrialModel::new(&p), (0.0, -300.0), 1e-2).unwrap();
    assert!(
        stopped && v.iter().all(|v| v.is_finite() && *v > 0.0),
        "{v:?}"
    );
    assert!(readings < 2 + 4 * (p.samples_per_trial() - 1));
    // Stopped at once (no samples): nothing identifies the start.
    let mut p = Profile::paper();
    p.watchdog.min_parallel_sin = 0.9999;
    let e = position_bound(&TrialModel::new(&p), (60.0, -300.0), 1e-2).unwrap_err();
    assert!(matches!(e, FloorError::Singular { .. }), "{e}");
}

#[test]
fn gauss_newton_reaches_the_truth_on_noise_free_data() {
    let p = Profile::paper();
    let model = TrialModel::new(&p);
    let truth = (-30.3, -321.7);
    let draws = TrialDraws {
        start_error_mm: [0.0; 2],
        gain: [1.004, 0.997],
        coulomb_scale: [0.98, 1.03],
        force_bias: [0.008, -0.005],
    };
    let trial = mean_trial(&p, truth, &draws).unwrap();
    let f = fit_local(&model, &trial, (-30.0, -322.0), &FitOptions::default()).unwrap();
    // Within 0.5 um (the bound is ~0.6-1.5 um): noise-free data, but the
    // nuisances' priors pull the fit a little toward their means (MAP).
    assert!(f.converged);
    assert!(
        (f.theta[0] - truth.0).abs() < 5e-4 && (f.theta[1] - truth.1).abs() < 5e-4,
        "fitted ({}, {}) vs {truth:?} after {} iterations",
        f.theta[0],
        f.theta[1],
        f.iterations
    );
}

/// The ripple's aliases at one position, cheaply: the nearest alias in theta1
/// is far worse than the truth on noise-free data (so the HCR bound at its
/// offset is the CRB), a start 1 mm off comes back, and without the ripple
/// there are no aliases.
#[test]
fn the_ripples_alias_is_a_far_worse_peak_and_a_near_start_comes_back() {
    use fivebar::floor::ambiguity::{position_ambiguity, AmbiguityOptions};
    let opts = AmbiguityOptions {
        aliases: vec![[1, 0]],
        radii_mm: vec![1.0],
        directions: 2,
        max_iterations: 25,
        ..AmbiguityOptions::default()
    };
    let p = fivebar::robot::profile::Profile::paper();
    let model = TrialModel::new(&p);
    let a = position_ambiguity(&model, (10.0, -310.0), &opts, 1e-2).unwrap();
    assert_eq!(a.aliases.len(), 1);
    let alias = &a.aliases[0];
    // About one ripple period (2 pi / 80 of a 0.18 m link: 14 mm) away.
    assert!((10.0..18.0).contains(&alias.offset_mm), "{alias:?}");
    assert!(alias.gap > 1e4, "{alias:?}");
    assert_eq!(a.hcr_mm, a.crb_mm);
    assert!(a.p_noise_flip < 1e-12);
    assert_eq!(a.capture[0].returned, 2, "{:?}", a.capture);
    assert_eq!(a.capture_radius_mm, 1.0);
    // Beyond the last tested radius everything counts as lost.
    let p_lock: Vec<f64> = a.p_lock.iter().map(|l| l[1]).collect();
    assert!(p_lock.windows(2).all(|w| w[0] <= w[1]), "{p_lock:?}");
    assert!(
        (p_lock[0] - (-2.0f64).exp()).abs() < 1e-12,
        "sigma0 0.5 mm: exp(-1/(2 0.25))"
    );

    let mut smooth = p.clone();
    smooth.drive.ripple_fraction = 0.0;
    let b = position_ambiguity(&TrialModel::new(&smooth), (10.0, -310.0), &opts, 1e-2).unwrap();
    assert!(b.aliases.is_empty());
    assert!(
        b.crb_mm[0] > 10.0 * a.crb_mm[0],
        "{:?} vs {:?}",
        b.crb_mm,
        a.crb_mm
    );
}
