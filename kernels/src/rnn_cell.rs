//! The point-wise part of one Elman RNN (tanh) time step, for one batch row:
//! PyTorch's `nn.RNN(nonlinearity="tanh")`, `h = tanh(x W_ih^T + b_ih + h_prev W_hh^T + b_hh)`.
//! The caller adds both projections and both biases into the pre-activation row.
//!
//! The f32 path uses the vectorisable [`crate::activation::tanh_f32`] and is
//! compiled for AVX-512 or AVX2 when the CPU has them; there is no FMA
//! contraction, so every path gives the same bits.

use crate::activation::{as_f32, as_f32_mut, tanh_f32};
use crate::Real;

/// One step for one row: `h = tanh(pre)`. Overwrites `h` (H), which is all
/// backward needs.
pub fn forward<T: Real>(pre: &[T], h: &mut [T]) {
    assert_eq!(pre.len(), h.len(), "rnn_cell::forward: pre and h must be H");
    if let (Some(pre), Some(h)) = (as_f32(pre), as_f32_mut(h)) {
        forward_f32(pre, h);
        return;
    }
    for (o, &v) in h.iter_mut().zip(pre) {
        *o = v.tanh();
    }
}

multiversion! {
    fn forward_f32 / forward_f32_avx512 / forward_f32_avx2(
        pre: &[f32],
        h: &mut [f32],
    ) => forward_f32_body;
}

/// A branch-free loop over contiguous slices: SIMD for whatever features the
/// caller enables.
#[inline(always)]
fn forward_f32_body(pre: &[f32], h: &mut [f32]) {
    for (o, &v) in h.iter_mut().zip(pre) {
        *o = tanh_f32(v);
    }
}

/// Backward of [`forward`] for one row: `h` (H) saved by forward, `dy` (H) the
/// gradient reaching `h` from the layer's output, `dh` (H) the gradient
/// reaching it from step t+1. Overwrites `d_pre` (H) with the gradient of the
/// pre-activation. From `h = tanh(pre)`: `d_pre = (dy + dh) (1 - h^2)`.
pub fn backward<T: Real>(h: &[T], dy: &[T], dh: &[T], d_pre: &mut [T]) {
    let hd = h.len();
    assert!(
        dy.len() == hd && dh.len() == hd && d_pre.len() == hd,
        "rnn_cell::backward: every row must be H"
    );
    if let (Some(h), Some(dy), Some(dh), Some(d_pre)) =
        (as_f32(h), as_f32(dy), as_f32(dh), as_f32_mut(d_pre))
    {
        backward_f32(h, dy, dh, d_pre);
        return;
    }
    backward_body(h, dy, dh, d_pre);
}

multiversion! {
    fn backward_f32 / backward_f32_avx512 / backward_f32_avx2(
        h: &[f32],
        dy: &[f32],
        dh: &[f32],
        d_pre: &mut [f32],
    ) => backward_body;
}

#[inline(always)]
fn backward_body<T: Real>(h: &[T], dy: &[T], dh: &[T], d_pre: &mut [T]) {
    let hd = d_pre.len();
    let (h, dy, dh) = (&h[..hd], &dy[..hd], &dh[..hd]);
    for j in 0..hd {
        d_pre[j] = (dy[j] + dh[j]) * (T::ONE - h[j] * h[j]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_is_tanh_in_both_precisions() {
        let pre: Vec<f64> = (0..37).map(|i| 4.0 * (i as f64 * 0.37).sin()).collect();
        let mut h = vec![0.0; 37];
        forward(&pre, &mut h);
        let p32: Vec<f32> = pre.iter().map(|&v| v as f32).collect();
        let mut h32 = vec![0.0f32; 37];
        forward(&p32, &mut h32);
        for ((&p, &a), &b) in pre.iter().zip(&h).zip(&h32) {
            assert_eq!(a, p.tanh());
            assert!(
                (b as f64 - a).abs() <= 3e-7 * a.abs().max(1e-2),
                "{b} vs {a}"
            );
        }
    }

    #[test]
    fn backward_matches_central_differences() {
        let pre = [0.3, -1.2, 2.5, 0.0];
        let (dy, dh) = ([0.5, -0.4, 1.5, 0.2], [0.1, 0.7, -0.3, 1.0]);
        let mut h = [0.0; 4];
        forward(&pre, &mut h);
        let mut d = [0.0; 4];
        backward(&h, &dy, &dh, &mut d);
        let eps = 1e-6;
        for k in 0..4 {
            let w = dy[k] + dh[k];
            let fd = w * ((pre[k] + eps).tanh() - (pre[k] - eps).tanh()) / (2.0 * eps);
            assert!((fd - d[k]).abs() < 1e-9, "{k}: fd {fd} vs {}", d[k]);
        }
    }

    /// The f32 bodies for AVX-512, AVX2 and baseline SSE2 give the same bits.
    #[test]
    fn every_f32_path_gives_the_same_bits() {
        let hd = 37;
        let pre: Vec<f32> = (0..hd).map(|i| 4.0 * (i as f32 * 0.37).sin()).collect();
        let dy: Vec<f32> = (0..hd).map(|i| (i as f32 * 0.7).sin()).collect();
        let dh: Vec<f32> = (0..hd).map(|i| (i as f32 * 0.3).cos()).collect();
        type Fwd = fn(&[f32], &mut [f32]);
        type Bwd = fn(&[f32], &[f32], &[f32], &mut [f32]);
        let mut paths: Vec<(&str, Fwd, Bwd)> =
            vec![("portable", forward_f32_body, backward_body::<f32>)];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: AVX2 is present (checked just above); same borrows.
                paths.push((
                    "avx2",
                    |a, b| unsafe { forward_f32_avx2(a, b) },
                    |a, b, c, d| unsafe { backward_f32_avx2(a, b, c, d) },
                ));
            }
            if std::is_x86_feature_detected!("avx512f") {
                // SAFETY: AVX-512F is present (checked just above); same borrows.
                paths.push((
                    "avx512",
                    |a, b| unsafe { forward_f32_avx512(a, b) },
                    |a, b, c, d| unsafe { backward_f32_avx512(a, b, c, d) },
                ));
            }
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
        let mut results = Vec::new();
        for (name, fwd, bwd) in &paths {
            let mut h = vec![0.0f32; hd];
            fwd(&pre, &mut h);
            let mut d = vec![0.0f32; hd];
            bwd(&h, &dy, &dh, &mut d);
            results.push((name, [bits(&h), bits(&d)]));
        }
        for (name, r) in &results[1..] {
            assert_eq!(r, &results[0].1, "{name} differs from portable");
        }
    }
}
