//! Point-wise activations, forward and backward, over slices.
//!
//! Speed: in f32 (training) the slice functions use branch-free exp-based
//! approximations ([`exp_f32`], [`sigmoid_f32`], [`tanh_f32`]) that LLVM
//! vectorises, instead of one libm call per element; they are accurate to about
//! 1e-7 relative (a few f32 ulps). In f64 (gradient checks) everything stays the
//! exact libm formula, so finite-difference checks test the true derivatives.

use core::any::TypeId;

use crate::Real;

/// `x` viewed as `&mut [f32]` when `T` is `f32`, else `None`.
#[inline(always)]
pub(crate) fn as_f32_mut<T: Real>(x: &mut [T]) -> Option<&mut [f32]> {
    if TypeId::of::<T>() == TypeId::of::<f32>() {
        // SAFETY: T is f32 (same TypeId), so pointer, length and alignment are
        // those of an f32 slice. The result reborrows `x` mutably for its whole
        // lifetime, so nothing else can read or write the elements meanwhile.
        Some(unsafe { core::slice::from_raw_parts_mut(x.as_mut_ptr().cast::<f32>(), x.len()) })
    } else {
        None
    }
}

/// `x` viewed as `&[f32]` when `T` is `f32`, else `None`.
#[inline(always)]
pub(crate) fn as_f32<T: Real>(x: &[T]) -> Option<&[f32]> {
    if TypeId::of::<T>() == TypeId::of::<f32>() {
        // SAFETY: T is f32 (same TypeId); a shared reborrow of a shared slice,
        // so aliasing is as for `x` itself.
        Some(unsafe { core::slice::from_raw_parts(x.as_ptr().cast::<f32>(), x.len()) })
    } else {
        None
    }
}

/// `e^x` in f32, branch-free (vectorisable). Cephes `expf`: `x = n ln2 + r` with
/// `|r| <= ln2 / 2` (ln2 split in two for an exact reduction), `e^r` by a
/// degree-6 minimax polynomial, `2^n` by building the exponent bits. Relative
/// error below 2e-7 on `[-87, 88]`; inputs outside are clamped (so the result
/// stays finite and normal, which is all sigmoid and tanh need).
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding and subtracting 1.5 * 2^23 rounds to the nearest integer without a
    // libm call (exact for |v| < 2^22).
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let v = x * LOG2E + ROUND;
    let n = v - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let z = r * r;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let er = p * z + r + 1.0;
    // v = 1.5 * 2^23 + n exactly, so its bits are 0x4B40_0000 + n: integer n
    // without a (saturating, scalar) float-to-int cast. n is in [-126, 127] after
    // the clamp, so (n + 127) << 23 is the exponent field of the normal float 2^n.
    let n_bits = v.to_bits().wrapping_sub(0x4B40_0000);
    let two_n = f32::from_bits(n_bits.wrapping_add(127) << 23);
    er * two_n
}

/// Logistic sigmoid in f32, branch-free: `1 / (1 + e^-x)` with [`exp_f32`].
#[inline(always)]
pub fn sigmoid_f32(x: f32) -> f32 {
    1.0 / (1.0 + exp_f32(-x))
}

/// `tanh` in f32, branch-free, about 1e-7 relative error everywhere.
///
/// `|x| >= 0.625`: `1 - 2 / (e^{2|x|} + 1)` (no cancellation there since
/// `tanh >= 0.55`). `|x| < 0.625`: `x + x^3 P(x^2)` with `P` a degree-5 fit of
/// `(tanh x - x) / x^3` weighted for relative error (max 8e-8 in f32), which
/// keeps small arguments accurate where the exp form would cancel.
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    // tanh(10) rounds to 1 in f32. Written as a comparison (not `min`) so that a
    // NaN input stays NaN: a diverging run must show up in the loss.
    let a = x.abs();
    let a = if a > 10.0 { 10.0 } else { a };
    let big = 1.0 - 2.0 / (exp_f32(2.0 * a) + 1.0);
    let u = a * a;
    let p = ((((2.248_364_5e-3 * u - 8.293_027e-3) * u + 2.174_769_6e-2) * u - 5.395_539e-2) * u
        + 1.333_327_5e-1)
        * u
        - 3.333_333_3e-1;
    let small = a + a * u * p;
    let t = if a < 0.625 { small } else { big };
    t.copysign(x)
}

/// Logistic sigmoid, written to stay finite for large |x|.
#[inline(always)]
pub fn sigmoid<T: Real>(x: T) -> T {
    if x >= T::ZERO {
        T::ONE / (T::ONE + (-x).exp())
    } else {
        let e = x.exp();
        e / (T::ONE + e)
    }
}

/// y = sigmoid(x), in place (f32: [`sigmoid_f32`]).
pub fn sigmoid_inplace<T: Real>(x: &mut [T]) {
    if let Some(x) = as_f32_mut(x) {
        for v in x {
            *v = sigmoid_f32(*v);
        }
        return;
    }
    for v in x {
        *v = sigmoid(*v);
    }
}

/// y = tanh(x), in place (f32: [`tanh_f32`]).
pub fn tanh_inplace<T: Real>(x: &mut [T]) {
    if let Some(x) = as_f32_mut(x) {
        for v in x {
            *v = tanh_f32(*v);
        }
        return;
    }
    for v in x {
        *v = v.tanh();
    }
}

/// y = max(x, 0). Overwrites y.
pub fn relu_forward<T: Real>(x: &[T], y: &mut [T]) {
    assert_eq!(x.len(), y.len(), "relu_forward: x and y differ in length");
    for (yi, &xi) in y.iter_mut().zip(x) {
        *yi = if xi > T::ZERO { xi } else { T::ZERO };
    }
}

/// y = max(y, 0), in place (NaN becomes 0, as in [`relu_forward`]). Written
/// as a select, not a conditional store, so that it vectorises: the branchy
/// form was about 40x slower on random-sign data.
pub fn relu_inplace<T: Real>(y: &mut [T]) {
    for v in y {
        *v = if *v > T::ZERO { *v } else { T::ZERO };
    }
}

/// Adds `dx += dy * [y > 0]`. `y` may be the output or the input of the ReLU
/// (they are positive at the same places).
pub fn relu_backward<T: Real>(y: &[T], dy: &[T], dx: &mut [T]) {
    assert!(
        y.len() == dy.len() && dy.len() == dx.len(),
        "relu_backward: length mismatch"
    );
    for ((d, &g), &v) in dx.iter_mut().zip(dy).zip(y) {
        *d += if v > T::ZERO { g } else { T::ZERO };
    }
}

/// In place `dy *= [y > 0]` (the ReLU backward when dx aliases dy); a select,
/// so that it vectorises.
pub fn relu_backward_inplace<T: Real>(y: &[T], dy: &mut [T]) {
    assert_eq!(y.len(), dy.len(), "relu_backward_inplace: length mismatch");
    for (g, &v) in dy.iter_mut().zip(y) {
        *g = if v > T::ZERO { *g } else { T::ZERO };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_is_stable_and_symmetric() {
        for &x in &[-800.0f64, -20.0, -1.0, 0.0, 0.5, 30.0, 800.0] {
            let s = sigmoid(x);
            assert!(s.is_finite() && (0.0..=1.0).contains(&s));
            assert!((s + sigmoid(-x) - 1.0).abs() < 1e-15);
        }
        assert_eq!(sigmoid(0.0f32), 0.5);
    }

    /// Max relative error of `f` against the f64 reference over a dense grid.
    fn max_rel_err(f: impl Fn(f32) -> f32, r: impl Fn(f64) -> f64, lo: f32, hi: f32) -> f64 {
        let n = 200_000;
        (0..=n)
            .map(|k| lo + (hi - lo) * k as f32 / n as f32)
            .chain([0.0, 1e-30, -1e-30, 1e-6, 0.624_999_9, 0.625, 0.625_000_1])
            .map(|x| {
                let want = r(x as f64);
                let got = f(x) as f64;
                if want == 0.0 {
                    got.abs()
                } else {
                    ((got - want) / want).abs()
                }
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn fast_f32_functions_are_accurate() {
        let e = max_rel_err(exp_f32, f64::exp, -87.0, 88.0);
        assert!(e < 2e-7, "exp_f32 rel err {e:e}");
        let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
        // Below -87 the true sigmoid is < 2e-38, below f32's normal range.
        let e = max_rel_err(sigmoid_f32, sig, -87.0, 100.0);
        assert!(e < 3e-7, "sigmoid_f32 rel err {e:e}");
        let e = max_rel_err(tanh_f32, f64::tanh, -20.0, 20.0);
        assert!(e < 3e-7, "tanh_f32 rel err {e:e}");
        let e = max_rel_err(tanh_f32, f64::tanh, -1e-3, 1e-3);
        assert!(e < 2e-7, "tanh_f32 rel err near 0 {e:e}");
        assert_eq!(tanh_f32(0.0), 0.0);
        assert_eq!(tanh_f32(50.0), 1.0);
        assert_eq!(tanh_f32(-50.0), -1.0);
        assert!(sigmoid_f32(-200.0) < 1e-37);
        assert_eq!(sigmoid_f32(200.0), 1.0);
        assert!(tanh_f32(f32::NAN).is_nan() && sigmoid_f32(f32::NAN).is_nan());
    }

    #[test]
    fn inplace_uses_fast_f32_and_exact_f64() {
        let xs = [-3.0, -0.5, -1e-4, 0.0, 0.3, 2.0, 12.0];
        let mut a: Vec<f32> = xs.iter().map(|&v| v as f32).collect();
        let mut b = xs.to_vec();
        tanh_inplace(&mut a);
        tanh_inplace(&mut b);
        for ((a, b), x) in a.iter().zip(&b).zip(&xs) {
            assert_eq!(*b, x.tanh(), "f64 must be exact");
            assert!((*a as f64 - b).abs() <= 3e-7 * b.abs());
        }
        let mut a: Vec<f32> = xs.iter().map(|&v| v as f32).collect();
        let mut b = xs.to_vec();
        sigmoid_inplace(&mut a);
        sigmoid_inplace(&mut b);
        for ((a, b), x) in a.iter().zip(&b).zip(&xs) {
            assert_eq!(*b, sigmoid(*x), "f64 must be exact");
            assert!((*a as f64 - b).abs() <= 3e-7 * b.abs());
        }
    }

    #[test]
    fn relu_backward_masks() {
        let y = [0.0, 2.0, -1.0, 3.0];
        let dy = [1.0, 1.0, 1.0, 1.0];
        let mut dx = [10.0; 4];
        relu_backward(&y, &dy, &mut dx);
        assert_eq!(dx, [10.0, 11.0, 10.0, 11.0]);
    }
}
