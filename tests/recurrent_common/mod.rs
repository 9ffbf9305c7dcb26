//! What the recurrent layers' gradient and semantics tests share, generic over
//! the cell kind (`tests/gradcheck_lstm.rs`, `tests/gradcheck_recurrent.rs`):
//! finite-difference checks of every parameter and the input, backward adding,
//! hand-computed tiny cases, the reverse direction walking backwards, and the
//! same bits at 1 and 2 threads.

use fivebar::nn::gradcheck::{check_coords, dot2, Tolerance};
use fivebar::nn::recurrent::{Cell, RecurrentCache, RecurrentLayer};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Parameters before and after the layer's range, so offsets are exercised.
pub const PAD: usize = 3;

fn uniform(rng: &mut ChaCha8Rng, n: usize, k: f64) -> Vec<f64> {
    (0..n).map(|_| rng.gen_range(-k..k)).collect()
}

/// A layer at offset `PAD` with `PAD` spare parameters after it, random
/// parameters (wider than PyTorch's init so that gates saturate a little),
/// input `x` (B, T, C) and loss weights `w` (B, T, D*H).
pub struct Case<C: Cell> {
    pub layer: RecurrentLayer<C>,
    pub b: usize,
    pub t: usize,
    pub p: Vec<f64>,
    pub x: Vec<f64>,
    pub w: Vec<f64>,
}

impl<C: Cell> Case<C> {
    pub fn new(b: usize, t: usize, c: usize, h: usize, bidirectional: bool, seed: u64) -> Self {
        let layer = RecurrentLayer::<C>::new(c, h, bidirectional, PAD);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let p = uniform(&mut rng, layer.num_params() + 2 * PAD, 0.6);
        let x = uniform(&mut rng, b * t * c, 1.5);
        let w = uniform(&mut rng, b * t * layer.out_dim(), 1.0);
        Self {
            layer,
            b,
            t,
            p,
            x,
            w,
        }
    }

    pub fn forward(&self, p: &[f64], x: &[f64]) -> Vec<f64> {
        let mut cache = RecurrentCache::<C, f64>::new(&self.layer, self.b, self.t);
        let mut y = vec![f64::NAN; self.w.len()];
        self.layer.forward(p, x, &mut y, &mut cache, self.b, self.t);
        y
    }

    /// L = sum(w * y), summed in doubled precision.
    pub fn loss(&self, p: &[f64], x: &[f64]) -> f64 {
        dot2(&self.forward(p, x), &self.w)
    }

    /// (dL/dp, dL/dx) from the layer's backward with dy = w.
    pub fn analytic(&self) -> (Vec<f64>, Vec<f64>) {
        let mut cache = RecurrentCache::<C, f64>::new(&self.layer, self.b, self.t);
        let mut y = vec![0.0; self.w.len()];
        self.layer
            .forward(&self.p, &self.x, &mut y, &mut cache, self.b, self.t);
        let mut g = vec![0.0; self.p.len()];
        let mut dx = vec![0.0; self.x.len()];
        self.layer.backward(
            &self.p,
            &self.x,
            &self.w,
            &mut cache,
            &mut g,
            Some(&mut dx),
            self.b,
            self.t,
        );
        (g, dx)
    }
}

/// Every coordinate of the layer's parameters and of the input against the
/// library's extrapolated central differences (`fivebar::nn::gradcheck`).
pub fn check<C: Cell>(case: &Case<C>) -> Result<(), TestCaseError> {
    let (g, dx) = case.analytic();
    let range = case.layer.range();
    for (i, &an) in g.iter().enumerate() {
        if !range.contains(&i) {
            prop_assert_eq!(an, 0.0, "gradient written outside the layer at {}", i);
        }
    }
    let tol = Tolerance::default();
    let mut p = case.p.clone();
    for (name, _, r) in case.layer.tensors() {
        let coords: Vec<usize> = r.collect();
        let res = check_coords(&name, &g, &coords, tol, 0, &mut |i, d| {
            p[i] += d;
            let l = case.loss(&p, &case.x);
            p[i] -= d;
            (l, 0)
        });
        prop_assert!(res.pass && res.checked == coords.len(), "{:?}", res);
    }
    let mut x = case.x.clone();
    let coords: Vec<usize> = (0..x.len()).collect();
    let res = check_coords("input", &dx, &coords, tol, 0, &mut |i, d| {
        x[i] += d;
        let l = case.loss(&case.p, &x);
        x[i] -= d;
        (l, 0)
    });
    prop_assert!(res.pass && res.checked == coords.len(), "{:?}", res);
    Ok(())
}

/// Straddle the shapes proptest may not hit: T = 1 (one step per direction),
/// H = 1, C = 1, and a bidirectional case with every size > 1.
pub fn fixed_shapes<C: Cell>(what: &str) {
    for &(b, t, c, h, bi) in &[
        (1, 1, 1, 1, true),
        (2, 1, 3, 2, false),
        (1, 7, 1, 1, true),
        (3, 9, 4, 5, true),
        (2, 17, 3, 16, false),
    ] {
        let case = Case::<C>::new(b, t, c, h, bi, 42);
        if let Err(e) = check(&case) {
            panic!("{what} B={b} T={t} C={c} H={h} bidirectional={bi}: {e}");
        }
    }
}

/// Backward adds into the gradients and dx instead of assigning them.
pub fn backward_accumulates<C: Cell>() {
    let case = Case::<C>::new(2, 5, 3, 4, true, 7);
    let (g1, dx1) = case.analytic();
    let mut cache = RecurrentCache::<C, f64>::new(&case.layer, case.b, case.t);
    let mut y = vec![0.0; case.w.len()];
    let (mut g, mut dx) = (g1.clone(), dx1.clone());
    case.layer
        .forward(&case.p, &case.x, &mut y, &mut cache, case.b, case.t);
    case.layer.backward(
        &case.p,
        &case.x,
        &case.w,
        &mut cache,
        &mut g,
        Some(&mut dx),
        case.b,
        case.t,
    );
    assert!(g1.iter().any(|&v| v != 0.0) && dx1.iter().any(|&v| v != 0.0));
    for (a, b) in g.iter().zip(&g1).chain(dx.iter().zip(&dx1)) {
        assert!((a - 2.0 * b).abs() <= 1e-14 * b.abs().max(1.0));
    }
}

/// Runs a bidirectional layer with C = H = 1 on `x = [1, -2]` (B = 1, T = 2) in
/// f64 and f32 against `want_fwd`, `want_rev`; and the one-way layer (the first
/// half of `p`) against `want_fwd`.
pub fn tiny_case<C: Cell>(p: &[f64], want_fwd: [f64; 2], want_rev: [f64; 2]) {
    let x = [1.0, -2.0];
    let bi = RecurrentLayer::<C>::new(1, 1, true, 0);
    assert_eq!(bi.num_params(), p.len());
    let mut cache = RecurrentCache::<C, f64>::new(&bi, 1, 2);
    let mut y = [0.0; 4];
    bi.forward(p, &x, &mut y, &mut cache, 1, 2);
    for t in 0..2 {
        assert!(
            (y[2 * t] - want_fwd[t]).abs() < 1e-15,
            "fwd t={t}: {}",
            y[2 * t]
        );
        assert!(
            (y[2 * t + 1] - want_rev[t]).abs() < 1e-15,
            "rev t={t}: {}",
            y[2 * t + 1]
        );
    }
    let uni = RecurrentLayer::<C>::new(1, 1, false, 0);
    let mut cache = RecurrentCache::<C, f64>::new(&uni, 1, 2);
    let mut y = [0.0; 2];
    uni.forward(&p[..p.len() / 2], &x, &mut y, &mut cache, 1, 2);
    assert!((y[0] - want_fwd[0]).abs() < 1e-15 && (y[1] - want_fwd[1]).abs() < 1e-15);
    // The same in f32 (the training type) to f32 accuracy.
    let p32: Vec<f32> = p.iter().map(|&v| v as f32).collect();
    let mut cache = RecurrentCache::<C, f32>::new(&bi, 1, 2);
    let mut y = [0.0f32; 4];
    bi.forward(&p32, &[1.0, -2.0], &mut y, &mut cache, 1, 2);
    for t in 0..2 {
        assert!((y[2 * t] as f64 - want_fwd[t]).abs() < 1e-6);
        assert!((y[2 * t + 1] as f64 - want_rev[t]).abs() < 1e-6);
    }
}

/// The reverse direction starts at t = T-1: its output there sees only x[T-1],
/// while its output at t = 0 sees the whole sequence. (A "reverse" direction
/// that renamed weights but still walked forwards would fail both.)
pub fn reverse_walks_backwards<C: Cell>() {
    let (b, t, c, h) = (2, 6, 3, 4);
    let case = Case::<C>::new(b, t, c, h, true, 11);
    let y0 = case.forward(&case.p, &case.x);
    let mut x1 = case.x.clone();
    for bi in 0..b {
        for v in &mut x1[bi * t * c..(bi * t + t - 1) * c] {
            *v += 0.7;
        }
    }
    let y1 = case.forward(&case.p, &x1);
    let dh = 2 * h;
    for bi in 0..b {
        let last = (bi * t + t - 1) * dh;
        assert_eq!(
            y0[last + h..last + dh],
            y1[last + h..last + dh],
            "reverse at T-1"
        );
        let first = bi * t * dh;
        let moved = (0..h).any(|j| (y0[first + h + j] - y1[first + h + j]).abs() > 1e-6);
        assert!(moved, "reverse output at t=0 must depend on earlier inputs");
    }
    // Symmetrically the forward direction at t = 0 sees only x[0].
    let mut x2 = case.x.clone();
    for bi in 0..b {
        for v in &mut x2[(bi * t + 1) * c..(bi + 1) * t * c] {
            *v -= 0.9;
        }
    }
    let y2 = case.forward(&case.p, &x2);
    for bi in 0..b {
        let first = bi * t * dh;
        assert_eq!(y0[first..first + h], y2[first..first + h], "forward at 0");
    }
}

/// The reverse half of a bidirectional layer equals a one-way layer with the
/// reverse weights run over the time-flipped input, read back flipped.
pub fn reverse_is_forward_on_flipped_time<C: Cell>() {
    let (b, t, c, h) = (3, 8, 5, 4);
    let case = Case::<C>::new(b, t, c, h, true, 5);
    let y = case.forward(&case.p, &case.x);
    let uni = RecurrentLayer::<C>::new(c, h, false, 0);
    let pd = uni.num_params();
    let p_rev = &case.p[PAD + pd..PAD + 2 * pd];
    let mut xf = vec![0.0; case.x.len()];
    for bi in 0..b {
        for ti in 0..t {
            let (s, d) = ((bi * t + ti) * c, (bi * t + t - 1 - ti) * c);
            xf[d..d + c].copy_from_slice(&case.x[s..s + c]);
        }
    }
    let mut cache = RecurrentCache::<C, f64>::new(&uni, b, t);
    let mut yf = vec![0.0; b * t * h];
    uni.forward(p_rev, &xf, &mut yf, &mut cache, b, t);
    for bi in 0..b {
        for ti in 0..t {
            for j in 0..h {
                let got = y[(bi * t + ti) * 2 * h + h + j];
                let want = yf[(bi * t + t - 1 - ti) * h + j];
                assert!(
                    (got - want).abs() < 1e-14,
                    "b={bi} t={ti} j={j}: {got} vs {want}"
                );
            }
        }
    }
}

/// Same bits from a pool of 1 and of 2 threads (forward and backward, f32), at
/// an odd shape and at the paper's (B=6, T=256, C=36, H=64).
pub fn one_and_two_threads<C: Cell>(b: usize, t: usize, c: usize, h: usize) {
    let layer = RecurrentLayer::<C>::new(c, h, true, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let p: Vec<f32> = (0..layer.num_params() + 1)
        .map(|_| rng.gen_range(-0.4..0.4))
        .collect();
    let x: Vec<f32> = (0..b * t * c).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let dy: Vec<f32> = (0..b * t * 2 * h)
        .map(|_| rng.gen_range(-1.0..1.0))
        .collect();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut cache = RecurrentCache::<C, f32>::new(&layer, b, t);
            let mut y = vec![0.0f32; dy.len()];
            layer.forward(&p, &x, &mut y, &mut cache, b, t);
            let mut g = vec![0.0f32; p.len()];
            let mut dx = vec![0.0f32; x.len()];
            layer.backward(&p, &x, &dy, &mut cache, &mut g, Some(&mut dx), b, t);
            let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            (bits(&y), bits(&g), bits(&dx))
        })
    };
    let one = run(1);
    let two = run(2);
    assert_eq!(one.0, two.0, "y differs");
    assert_eq!(one.1, two.1, "grads differ");
    assert_eq!(one.2, two.2, "dx differs");
    assert!(one.1.iter().any(|&v| v != 0), "gradients were computed");
    assert!(one.2.iter().any(|&v| v != 0), "dx was computed");
}

/// The tests every kind runs, as a module per kind (`kind_tests!(gru: GruCell)`
/// gives `gru::backward_accumulates`, ...): gradients against central
/// differences at random shapes (proptest) and at fixed ones, backward adding,
/// the reverse direction walking backwards and equal to the forward one on
/// flipped time, and the same bits at 1 and 2 threads (an odd shape and the
/// paper's, B=6, T=256, C=36, H=64).
macro_rules! kind_tests {
    ($($kind:ident: $cell:ty),* $(,)?) => {$(
        mod $kind {
            use super::recurrent_common::*;
            use super::*;
            use proptest::prelude::*;

            proptest! {
                // A case at the largest shapes costs ~10^4 finite differences of a
                // full forward (seconds even in --release, as CI runs it), so a few
                // cases only; the dev profile (opt-level 0) is ~20x slower still.
                #![proptest_config(ProptestConfig {
                    cases: if cfg!(debug_assertions) { 3 } else { 8 },
                    ..ProptestConfig::default()
                })]

                #[test]
                fn gradients_match_central_differences(
                    b in 1usize..=4,
                    t in 1usize..=40,
                    c in 1usize..=20,
                    h in 1usize..=20,
                    bidirectional in any::<bool>(),
                    seed in any::<u64>(),
                ) {
                    check(&Case::<$cell>::new(b, t, c, h, bidirectional, seed))?;
                }
            }

            #[test]
            fn gradients_match_at_fixed_shapes() {
                fixed_shapes::<$cell>(stringify!($kind));
            }

            #[test]
            fn backward_accumulates() {
                super::recurrent_common::backward_accumulates::<$cell>();
            }

            #[test]
            fn reverse_direction_walks_backwards() {
                reverse_walks_backwards::<$cell>();
            }

            #[test]
            fn reverse_direction_is_forward_on_flipped_time() {
                reverse_is_forward_on_flipped_time::<$cell>();
            }

            #[test]
            fn one_and_two_threads_give_identical_bits() {
                one_and_two_threads::<$cell>(3, 33, 7, 9);
                one_and_two_threads::<$cell>(6, 256, 36, 64);
            }
        }
    )*};
}
