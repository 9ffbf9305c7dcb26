//! AVX-512 forms of the f32 activations in [`crate::activation`] and of the LSTM
//! cell, operation for operation the same as the scalar formulas.
//!
//! Each function here performs exactly the IEEE operations of its scalar twin
//! (`exp_f32`, `sigmoid_f32`, `tanh_f32`, `lstm_cell::forward`), in the same order,
//! each `mul_add` there a fused multiply-add here, so 16 lanes give the bits the
//! scalar code gives element by element (tested in `lstm_cell`). What the explicit form buys is
//! code generation: the auto-vectorised scalar formulas kept their ~30 constants
//! in memory and re-broadcast them per use, and the cell ran as four passes; here
//! one pass over 16 hidden units keeps everything in registers.
//!
//! Every function needs AVX-512F: callers are `#[target_feature(enable =
//! "avx512f")]` functions entered only after `is_x86_feature_detected!`.

#![cfg(target_arch = "x86_64")]

use core::arch::x86_64::*;

#[inline]
#[target_feature(enable = "avx512f")]
fn splat(v: f32) -> __m512 {
    _mm512_set1_ps(v)
}

/// [`crate::activation::exp_parts`] on 16 lanes: `(e^r - 1, 2^n)`.
#[inline]
#[target_feature(enable = "avx512f")]
fn exp_parts(x: __m512) -> (__m512, __m512) {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const ROUND: f32 = 12_582_912.0;
    let v = _mm512_fmadd_ps(x, splat(LOG2E), splat(ROUND));
    let n = _mm512_sub_ps(v, splat(ROUND));
    // fnmadd(a, b, c) = c - a b in one rounding, the scalar (-n).mul_add(b, c).
    let r = _mm512_fnmadd_ps(n, splat(LN2_HI), x);
    let r = _mm512_fnmadd_ps(n, splat(LN2_LO), r);
    let z = _mm512_mul_ps(r, r);
    let mut p = _mm512_fmadd_ps(splat(1.987_569_1e-4), r, splat(1.398_199_9e-3));
    p = _mm512_fmadd_ps(p, r, splat(8.333_452e-3));
    p = _mm512_fmadd_ps(p, r, splat(4.166_579_6e-2));
    p = _mm512_fmadd_ps(p, r, splat(1.666_666_5e-1));
    p = _mm512_fmadd_ps(p, r, splat(0.5));
    let em1 = _mm512_fmadd_ps(p, z, r);
    // 2^n exactly (n is an integer in [-126, 127]): the scalar code builds the
    // same float from the exponent bits.
    (em1, _mm512_scalef_ps(splat(1.0), n))
}

/// [`crate::activation::exp_f32`] on 16 lanes.
#[inline]
#[target_feature(enable = "avx512f")]
pub(crate) fn exp(x: __m512) -> __m512 {
    // clamp(x, -87, 88) keeping NaN: max/min return their second operand when
    // either is NaN, so x goes second.
    let x = _mm512_min_ps(splat(88.0), _mm512_max_ps(splat(-87.0), x));
    let (em1, two_n) = exp_parts(x);
    _mm512_mul_ps(_mm512_add_ps(em1, splat(1.0)), two_n)
}

/// [`crate::activation::sigmoid_f32`] on 16 lanes: `1 / (1 + e^-x)`.
#[inline]
#[target_feature(enable = "avx512f")]
pub(crate) fn sigmoid(x: __m512) -> __m512 {
    let neg = _mm512_castsi512_ps(_mm512_xor_si512(
        _mm512_castps_si512(x),
        _mm512_set1_epi32(i32::MIN),
    ));
    _mm512_div_ps(splat(1.0), _mm512_add_ps(splat(1.0), exp(neg)))
}

/// [`crate::activation::tanh_f32`] on 16 lanes.
#[inline]
#[target_feature(enable = "avx512f")]
pub(crate) fn tanh(x: __m512) -> __m512 {
    let bits = _mm512_castps_si512(x);
    let a = _mm512_castsi512_ps(_mm512_and_si512(bits, _mm512_set1_epi32(i32::MAX)));
    // `if a > 10 { 10 } else { a }`: min returns its second operand for NaN.
    let a = _mm512_min_ps(splat(10.0), a);
    let (em1, two_n) = exp_parts(_mm512_add_ps(a, a));
    let m = _mm512_fmadd_ps(two_n, em1, _mm512_sub_ps(two_n, splat(1.0)));
    let t = _mm512_div_ps(m, _mm512_add_ps(m, splat(2.0)));
    // copysign(t, x): the sign bit of x, the other bits of t (ternary logic
    // 0xCA is `a ? b : c` bit by bit, with a = the sign-bit mask).
    _mm512_castsi512_ps(_mm512_ternarylogic_epi32::<0xCA>(
        _mm512_set1_epi32(i32::MIN),
        bits,
        _mm512_castps_si512(t),
    ))
}

/// The LSTM cell forward ([`crate::lstm_cell::forward`]) for one row of `hd`
/// hidden units, 16 at a time (the last block masked).
///
/// # Safety
/// `gates` must hold `4 hd` elements, `c_prev`, `c`, `tanh_c` and `h` `hd` each;
/// `c` may be neither `c_prev` nor overlap it (the caller passes distinct slots).
#[inline]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn cell_forward(
    gates: *mut f32,
    c_prev: *const f32,
    c: *mut f32,
    tanh_c: *mut f32,
    h: *mut f32,
    hd: usize,
) {
    let mut j = 0;
    while j < hd {
        let m = lanes(hd - j);
        // SAFETY: lanes j..j+16 masked to < hd of each gate block and state row,
        // inside the lengths the caller guarantees.
        unsafe {
            let pre = [0, 1, 2, 3].map(|q| _mm512_maskz_loadu_ps(m, gates.add(q * hd + j)));
            cell_block(
                pre,
                gates.add(j),
                hd,
                c_prev.add(j),
                c.add(j),
                tanh_c.add(j),
                h.add(j),
                m,
            );
        }
        j += 16;
    }
}

/// The mask of the first `left` (or all 16) lanes.
#[inline]
pub(crate) fn lanes(left: usize) -> u16 {
    if left >= 16 {
        u16::MAX
    } else {
        (1u16 << left) - 1
    }
}

/// The cell for 16 hidden units (the lanes of `m`) from their four
/// pre-activations `pre = [i, f, g, o]`: stores the activations at `gates + q
/// hd` (q = 0..4) and `c`, `tanh_c`, `h`, reading `c_prev`.
///
/// # Safety
/// The masked lanes of every pointer must be inside their buffers; `c` must
/// not overlap `c_prev`.
#[allow(clippy::too_many_arguments)]
#[inline]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn cell_block(
    pre: [__m512; 4],
    gates: *mut f32,
    hd: usize,
    c_prev: *const f32,
    c: *mut f32,
    tanh_c: *mut f32,
    h: *mut f32,
    m: u16,
) {
    let i = sigmoid(pre[0]);
    let f = sigmoid(pre[1]);
    let g = tanh(pre[2]);
    let o = sigmoid(pre[3]);
    // SAFETY: the caller's contract.
    unsafe {
        _mm512_mask_storeu_ps(gates, m, i);
        _mm512_mask_storeu_ps(gates.add(hd), m, f);
        _mm512_mask_storeu_ps(gates.add(2 * hd), m, g);
        _mm512_mask_storeu_ps(gates.add(3 * hd), m, o);
        let cp = _mm512_maskz_loadu_ps(m, c_prev);
        let cj = _mm512_fmadd_ps(f, cp, _mm512_mul_ps(i, g));
        let tc = tanh(cj);
        _mm512_mask_storeu_ps(c, m, cj);
        _mm512_mask_storeu_ps(tanh_c, m, tc);
        _mm512_mask_storeu_ps(h, m, _mm512_mul_ps(o, tc));
    }
}
