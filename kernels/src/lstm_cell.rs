//! The fused point-wise part of one LSTM time step, for one batch row.
//!
//! Gate order is PyTorch's: `i, f, g, o`, each `H` wide, so a gate row is `4H`.
//! The caller adds the input projection, the recurrent projection and both
//! biases into the gate row before calling [`forward`].

use crate::activation::{as_f32, as_f32_mut, sigmoid, sigmoid_f32, tanh_f32};
use crate::Real;

/// One step for one row. On entry `gates` (4H) holds the pre-activations; on exit
/// the activations `i, f, g, o` (what backward needs). Overwrites `c` (H),
/// `tanh_c` (H) and `h` (H):
/// `c = f * c_prev + i * g`, `h = o * tanh(c)`.
pub fn forward<T: Real>(gates: &mut [T], c_prev: &[T], c: &mut [T], tanh_c: &mut [T], h: &mut [T]) {
    let hd = c.len();
    assert!(
        gates.len() == 4 * hd && c_prev.len() == hd && tanh_c.len() == hd && h.len() == hd,
        "lstm_cell::forward: gates must be 4H and states H"
    );
    if let (Some(gates), Some(c_prev), Some(c), Some(tanh_c), Some(h)) = (
        as_f32_mut(gates),
        as_f32(c_prev),
        as_f32_mut(c),
        as_f32_mut(tanh_c),
        as_f32_mut(h),
    ) {
        forward_f32(gates, c_prev, c, tanh_c, h);
        return;
    }
    let (gi, rest) = gates.split_at_mut(hd);
    let (gf, rest) = rest.split_at_mut(hd);
    let (gg, go) = rest.split_at_mut(hd);
    for j in 0..hd {
        let i = sigmoid(gi[j]);
        let f = sigmoid(gf[j]);
        let g = gg[j].tanh();
        let o = sigmoid(go[j]);
        gi[j] = i;
        gf[j] = f;
        gg[j] = g;
        go[j] = o;
        let cj = f * c_prev[j] + i * g;
        let tc = cj.tanh();
        c[j] = cj;
        tanh_c[j] = tc;
        h[j] = o * tc;
    }
}

/// [`forward`] in f32 with the vectorisable activations: on AVX-512 CPUs the
/// explicit 16-lane form ([`crate::simd::cell_forward`]), else the same formulas
/// auto-vectorised for AVX2 + FMA (8 lanes) or scalar. Each `mul_add` is one
/// fused multiply-add on every path (a libm call without FMA hardware) and Rust
/// never fuses `a * b + c` on its own, so every path gives the same bits.
fn forward_f32(
    gates: &mut [f32],
    c_prev: &[f32],
    c: &mut [f32],
    tanh_c: &mut [f32],
    h: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::avx512f() {
        // SAFETY: the CPU supports AVX-512F (checked just above), the only
        // requirement of the target_feature function; the lengths were checked
        // by `forward` (4H gates, H per state) and the slices are distinct
        // borrows, so `c` does not overlap `c_prev`.
        unsafe {
            crate::simd::cell_forward(
                gates.as_mut_ptr(),
                c_prev.as_ptr(),
                c.as_mut_ptr(),
                tanh_c.as_mut_ptr(),
                h.as_mut_ptr(),
                c.len(),
            )
        };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::avx2_fma() {
        // SAFETY: the CPU supports AVX2 and FMA (checked just above), the only
        // requirement of the target_feature function; it takes the same
        // borrows as the portable path, so aliasing is unchanged.
        unsafe { forward_f32_avx2(gates, c_prev, c, tanh_c, h) };
        return;
    }
    forward_f32_body(gates, c_prev, c, tanh_c, h);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn forward_f32_avx2(
    gates: &mut [f32],
    c_prev: &[f32],
    c: &mut [f32],
    tanh_c: &mut [f32],
    h: &mut [f32],
) {
    forward_f32_body(gates, c_prev, c, tanh_c, h);
}

/// Each loop runs over contiguous slices with no calls or branches, so LLVM
/// emits SIMD code for whichever target features the caller enables.
#[inline(always)]
pub(crate) fn forward_f32_body(
    gates: &mut [f32],
    c_prev: &[f32],
    c: &mut [f32],
    tanh_c: &mut [f32],
    h: &mut [f32],
) {
    let hd = c.len();
    let (if_, rest) = gates.split_at_mut(2 * hd);
    let (gg, go) = rest.split_at_mut(hd);
    for v in if_.iter_mut() {
        *v = sigmoid_f32(*v);
    }
    for v in go.iter_mut() {
        *v = sigmoid_f32(*v);
    }
    for v in gg.iter_mut() {
        *v = tanh_f32(*v);
    }
    // Re-slice to H so the bounds checks fold away and the loop vectorises.
    let (gi, gf) = if_.split_at(hd);
    let (gi, gf, gg, go) = (&gi[..hd], &gf[..hd], &gg[..hd], &go[..hd]);
    let (c_prev, tanh_c, h) = (&c_prev[..hd], &mut tanh_c[..hd], &mut h[..hd]);
    for j in 0..hd {
        let cj = gf[j].mul_add(c_prev[j], gi[j] * gg[j]);
        let tc = tanh_f32(cj);
        c[j] = cj;
        tanh_c[j] = tc;
        h[j] = go[j] * tc;
    }
}

/// Backward of [`forward`] for one row.
///
/// `gates` (4H): the activations saved by forward; `dh` (H): the whole gradient
/// reaching `h` (from the output and from step t+1); `dc` (H): on entry the
/// gradient reaching `c` from step t+1, on exit the gradient for `c_prev`.
/// Overwrites `d_pre` (4H) with the gradient of the gate pre-activations.
///
/// Derivation from forward: `h = o tanh(c)` gives `dc += dh o (1 - tanh(c)^2)` and
/// `do = dh tanh(c)`; `c = f c_prev + i g` gives `di = dc g`, `df = dc c_prev`,
/// `dg = dc i`, `dc_prev = dc f`; then through sigmoid (`s (1 - s)`) and tanh
/// (`1 - g^2`).
pub fn backward<T: Real>(
    gates: &[T],
    c_prev: &[T],
    tanh_c: &[T],
    dh: &[T],
    dc: &mut [T],
    d_pre: &mut [T],
) {
    backward_body(gates, c_prev, tanh_c, dh, dc, d_pre);
}

/// [`backward`]'s arithmetic, also inlined (in f32) into the fused
/// recurrence's loops (`lstm_seq`): the same expressions, so the same bits.
#[inline(always)]
pub(crate) fn backward_body<T: Real>(
    gates: &[T],
    c_prev: &[T],
    tanh_c: &[T],
    dh: &[T],
    dc: &mut [T],
    d_pre: &mut [T],
) {
    let hd = dh.len();
    assert!(
        gates.len() == 4 * hd
            && c_prev.len() == hd
            && tanh_c.len() == hd
            && dc.len() == hd
            && d_pre.len() == 4 * hd,
        "lstm_cell::backward: gates must be 4H and states H"
    );
    let (gi, rest) = gates.split_at(hd);
    let (gf, rest) = rest.split_at(hd);
    let (gg, go) = rest.split_at(hd);
    let (di, rest) = d_pre.split_at_mut(hd);
    let (df, rest) = rest.split_at_mut(hd);
    let (dg, dout) = rest.split_at_mut(hd);
    let (gf, gg, go, c_prev, tanh_c, dc) = (
        &gf[..hd],
        &gg[..hd],
        &go[..hd],
        &c_prev[..hd],
        &tanh_c[..hd],
        &mut dc[..hd],
    );
    let (df, dg, dout) = (&mut df[..hd], &mut dg[..hd], &mut dout[..hd]);
    for j in 0..hd {
        let i = gi[j];
        let f = gf[j];
        let g = gg[j];
        let o = go[j];
        let tc = tanh_c[j];
        let dct = dc[j] + dh[j] * o * (T::ONE - tc * tc);
        dout[j] = dh[j] * tc * o * (T::ONE - o);
        di[j] = dct * g * i * (T::ONE - i);
        df[j] = dct * c_prev[j] * f * (T::ONE - f);
        dg[j] = dct * i * (T::ONE - g * g);
        dc[j] = dct * f;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Scalar loss L = sum(w_h * h) + sum(w_c * c) through one cell, in f64.
    fn loss(pre: &[f64], c_prev: &[f64], wh: &[f64], wc: &[f64]) -> f64 {
        let hd = c_prev.len();
        let mut g = pre.to_vec();
        let (mut c, mut tc, mut h) = (vec![0.0; hd], vec![0.0; hd], vec![0.0; hd]);
        forward(&mut g, c_prev, &mut c, &mut tc, &mut h);
        h.iter().zip(wh).map(|(a, b)| a * b).sum::<f64>()
            + c.iter().zip(wc).map(|(a, b)| a * b).sum::<f64>()
    }

    #[test]
    fn f32_forward_matches_f64_forward() {
        // H = 37 so the vector loops have a remainder.
        let hd = 37;
        let pre: Vec<f64> = (0..4 * hd).map(|i| 4.0 * (i as f64 * 0.37).sin()).collect();
        let c_prev: Vec<f64> = (0..hd).map(|i| 2.0 * (i as f64 * 1.3).cos()).collect();
        let mut g64 = pre.clone();
        let (mut c, mut tc, mut h) = (vec![0.0; hd], vec![0.0; hd], vec![0.0; hd]);
        forward(&mut g64, &c_prev, &mut c, &mut tc, &mut h);
        let mut g32: Vec<f32> = pre.iter().map(|&v| v as f32).collect();
        let cp32: Vec<f32> = c_prev.iter().map(|&v| v as f32).collect();
        let (mut c3, mut tc3, mut h3) = (vec![0.0f32; hd], vec![0.0f32; hd], vec![0.0f32; hd]);
        forward(&mut g32, &cp32, &mut c3, &mut tc3, &mut h3);
        let pairs = g32.iter().zip(&g64).chain(c3.iter().zip(&c));
        for (a, b) in pairs.chain(tc3.iter().zip(&tc)).chain(h3.iter().zip(&h)) {
            assert!(
                (*a as f64 - b).abs() <= 1e-6 * b.abs().max(1e-2),
                "{a} vs {b}"
            );
        }
    }

    /// The explicit AVX-512 cell and the scalar formulas (what AVX2 and SSE2
    /// machines run) agree bit for bit, over a dense sweep of pre-activations
    /// and cell states, the clamps and both tanh branches, and non-finite input.
    #[test]
    fn avx512_cell_has_the_bits_of_the_scalar_formulas() {
        #[cfg(target_arch = "x86_64")]
        {
            if !std::is_x86_feature_detected!("avx512f") {
                return;
            }
            let special = [
                0.0f32,
                -0.0,
                0.625,
                -0.625,
                0.624_999_9,
                10.0,
                -10.0,
                10.000_001,
                87.0,
                -87.0,
                88.0,
                89.0,
                -100.0,
                1e-30,
                -1e-30,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::NAN,
            ];
            // H = 37: two full vectors and a masked remainder.
            let hd = 37;
            let mut k = 0usize;
            for round in 0..4000 {
                let mut pre = vec![0.0f32; 4 * hd];
                let mut cp = vec![0.0f32; hd];
                for v in pre.iter_mut().chain(cp.iter_mut()) {
                    k += 1;
                    *v = if round % 10 == 0 {
                        special[k % special.len()]
                    } else {
                        // Spread over [-24, 24] with a fine, irregular step.
                        ((k.wrapping_mul(2_654_435_761) % 1_000_003) as f32 / 1_000_003.0 - 0.5)
                            * 48.0
                            / (1 + k % 7) as f32
                    };
                }
                let run = |avx: bool| {
                    let mut g = pre.clone();
                    let (mut c, mut tc, mut h) = (vec![0.0; hd], vec![0.0; hd], vec![0.0; hd]);
                    if avx {
                        // SAFETY: AVX-512F detected; 4H gates and H per state.
                        unsafe {
                            crate::simd::cell_forward(
                                g.as_mut_ptr(),
                                cp.as_ptr(),
                                c.as_mut_ptr(),
                                tc.as_mut_ptr(),
                                h.as_mut_ptr(),
                                hd,
                            )
                        };
                    } else {
                        forward_f32_body(&mut g, &cp, &mut c, &mut tc, &mut h);
                    }
                    [g, c, tc, h]
                };
                let (a, b) = (run(true), run(false));
                for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
                    assert!(
                        x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
                        "round {round}: {x} vs {y}"
                    );
                }
            }
        }
    }

    #[test]
    fn backward_matches_central_differences() {
        let hd = 3;
        let pre: Vec<f64> = (0..4 * hd).map(|i| (i as f64 * 0.37).sin()).collect();
        let c_prev: Vec<f64> = (0..hd).map(|i| (i as f64 * 1.3).cos()).collect();
        let wh = [0.3, -0.7, 1.1];
        let wc = [-0.2, 0.5, 0.9];
        let mut g = pre.clone();
        let (mut c, mut tc, mut h) = (vec![0.0; hd], vec![0.0; hd], vec![0.0; hd]);
        forward(&mut g, &c_prev, &mut c, &mut tc, &mut h);
        let mut dc = wc.to_vec();
        let mut d_pre = vec![0.0; 4 * hd];
        backward(&g, &c_prev, &tc, &wh, &mut dc, &mut d_pre);
        let eps = 1e-6;
        for k in 0..4 * hd {
            let (mut p, mut m) = (pre.clone(), pre.clone());
            p[k] += eps;
            m[k] -= eps;
            let fd = (loss(&p, &c_prev, &wh, &wc) - loss(&m, &c_prev, &wh, &wc)) / (2.0 * eps);
            assert!(
                (fd - d_pre[k]).abs() < 1e-9,
                "gate {k}: fd {fd} vs {}",
                d_pre[k]
            );
        }
        for k in 0..hd {
            let (mut p, mut m) = (c_prev.clone(), c_prev.clone());
            p[k] += eps;
            m[k] -= eps;
            let fd = (loss(&pre, &p, &wh, &wc) - loss(&pre, &m, &wh, &wc)) / (2.0 * eps);
            assert!(
                (fd - dc[k]).abs() < 1e-9,
                "c_prev {k}: fd {fd} vs {}",
                dc[k]
            );
        }
    }
}
