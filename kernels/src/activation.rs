//! Point-wise activations, forward and backward, over slices.
//!
//! Speed: in f32 (training) the slice functions use branch-free exp-based
//! approximations ([`exp_f32`], [`sigmoid_f32`], [`tanh_f32`]) that LLVM
//! vectorises, instead of one libm call per element; they are accurate to about
//! 2e-7 relative (a few f32 ulps). In f64 (gradient checks) everything stays the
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
///
/// Written with fused multiply-adds (`mul_add`): one rounding per Horner step
/// instead of two, and half the instructions of the separate multiply and add.
/// The AVX-512 twin (`simd::exp`) performs the same operations, so the bits
/// agree on every path; on a CPU without FMA `mul_add` is a (slow, exact) libm
/// call, so the slice functions here pick an FMA build at run time.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    let (em1, two_n) = exp_parts(x.clamp(-87.0, 88.0));
    (em1 + 1.0) * two_n
}

/// `(e^r - 1, 2^n)` with `e^x = 2^n e^r`, for `x` in `[-87, 88]` (unchecked).
/// `e^r - 1 = r + r^2 P(r)` keeps its full relative accuracy for small `r`,
/// which `tanh` relies on near zero.
#[inline(always)]
pub(crate) fn exp_parts(x: f32) -> (f32, f32) {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding and subtracting 1.5 * 2^23 rounds to the nearest integer without a
    // libm call (exact for |v| < 2^22).
    const ROUND: f32 = 12_582_912.0;
    let v = x.mul_add(LOG2E, ROUND);
    let n = v - ROUND;
    let r = (-n).mul_add(LN2_HI, x);
    let r = (-n).mul_add(LN2_LO, r);
    let z = r * r;
    let p = 1.987_569_1e-4f32
        .mul_add(r, 1.398_199_9e-3)
        .mul_add(r, 8.333_452e-3)
        .mul_add(r, 4.166_579_6e-2)
        .mul_add(r, 1.666_666_5e-1)
        .mul_add(r, 0.5);
    let em1 = p.mul_add(z, r);
    // v = 1.5 * 2^23 + n exactly, so its bits are 0x4B40_0000 + n: integer n
    // without a (saturating, scalar) float-to-int cast. n is in [-126, 127] for
    // x in [-87, 88], so (n + 127) << 23 is the exponent field of the normal
    // float 2^n.
    let n_bits = v.to_bits().wrapping_sub(0x4B40_0000);
    (em1, f32::from_bits(n_bits.wrapping_add(127) << 23))
}

/// Logistic sigmoid in f32, branch-free: `1 / (1 + e^-x)` with [`exp_f32`].
#[inline(always)]
pub fn sigmoid_f32(x: f32) -> f32 {
    1.0 / (1.0 + exp_f32(-x))
}

/// `tanh` in f32, branch-free, about 2e-7 relative error everywhere.
///
/// `tanh a = m / (m + 2)` with `m = e^{2a} - 1` for `a = |x|` (clamped to 10,
/// where tanh rounds to 1 in f32), then the sign of `x`. `m` comes from
/// `exp_parts` as `2^n (e^r - 1) + (2^n - 1)` in one fused step: for `n = 0`
/// (`|x| < 0.17`) that is `e^r - 1` itself, accurate to the last bits as `x`
/// goes to 0, and for `n >= 1` the subtraction loses at most a bit. One
/// division, no branch.
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    // Written as a comparison (not `min`) so that a NaN input stays NaN: a
    // diverging run must show up in the loss.
    let a = x.abs();
    let a = if a > 10.0 { 10.0 } else { a };
    let (em1, two_n) = exp_parts(a + a);
    let m = two_n.mul_add(em1, two_n - 1.0);
    (m / (m + 2.0)).copysign(x)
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
        map_f32(x, sigmoid_f32);
        return;
    }
    for v in x {
        *v = sigmoid(*v);
    }
}

/// y = tanh(x), in place (f32: [`tanh_f32`]).
pub fn tanh_inplace<T: Real>(x: &mut [T]) {
    if let Some(x) = as_f32_mut(x) {
        map_f32(x, tanh_f32);
        return;
    }
    for v in x {
        *v = v.tanh();
    }
}

/// `x[i] = f(x[i])`, compiled with FMA (and AVX-512 or AVX2) where the CPU has
/// it, so that `mul_add` is an instruction, not a libm call; the bits are the
/// same either way.
#[inline(always)]
fn map_f32<F: Fn(f32) -> f32 + Copy>(x: &mut [f32], f: F) {
    #[inline(always)]
    fn body<F: Fn(f32) -> f32>(x: &mut [f32], f: F) {
        for v in x {
            *v = f(*v);
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,fma")]
        fn avx512<F: Fn(f32) -> f32>(x: &mut [f32], f: F) {
            body(x, f)
        }
        #[target_feature(enable = "avx2,fma")]
        fn avx2<F: Fn(f32) -> f32>(x: &mut [f32], f: F) {
            body(x, f)
        }
        if crate::cpu::avx512f_fma() {
            // SAFETY: the CPU has AVX-512F and FMA, the function's only
            // requirement.
            unsafe { avx512(x, f) };
            return;
        }
        if crate::cpu::avx2_fma() {
            // SAFETY: the CPU has AVX2 and FMA, the function's only requirement.
            unsafe { avx2(x, f) };
            return;
        }
    }
    body(x, f)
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
