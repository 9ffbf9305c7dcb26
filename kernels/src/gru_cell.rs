//! The fused point-wise part of one GRU time step, for one batch row.
//!
//! Gate order is PyTorch's: `r, z, n`, each `H` wide, so a gate row is `3H`.
//! PyTorch's GRU (`nn.GRU`, per step, `xi = x W_ih^T + b_ih`, `hg = h_prev W_hh^T + b_hh`):
//! ```text
//! r = sigmoid(xi_r + hg_r),   z = sigmoid(xi_z + hg_z)
//! n = tanh(xi_n + r * hg_n)
//! h = (1 - z) * n + z * h_prev      computed as n + z * (h_prev - n), as ATen does
//! ```
//! Unlike the LSTM, the recurrent part of `n` is scaled by `r` before it meets the
//! input part, so the caller keeps the recurrent product `h_prev W_hh^T` in its own
//! row (`hg`) instead of adding it into the gate row. The caller folds both biases
//! of `r` and `z` and the input bias `b_in` into the gate row; `b_hn` is added
//! here, inside `r * (.)`.
//!
//! The f32 path uses the vectorisable activations of [`crate::activation`] and is
//! compiled for AVX-512 or AVX2 when the CPU has them; no FMA contraction happens
//! (Rust never fuses `a * b + c` on its own), so every path gives the same bits.

use crate::activation::{as_f32, as_f32_mut, sigmoid, sigmoid_f32, tanh_f32};
use crate::Real;

/// One step for one row.
///
/// On entry `gates` (3H) holds the input-side pre-activations
/// `[xi_r + b_hr, xi_z + b_hz, xi_n]`; on exit the activations `r, z, n`.
/// `hg` (3H) is `h_prev W_hh^T` without bias, `b_hn` (H) the recurrent bias of
/// `n`. Overwrites `hn` (H) with `hg_n + b_hn` (what backward needs for `dr`)
/// and `h` (H) with the new hidden state.
pub fn forward<T: Real>(
    gates: &mut [T],
    hg: &[T],
    b_hn: &[T],
    h_prev: &[T],
    hn: &mut [T],
    h: &mut [T],
) {
    let hd = h.len();
    assert!(
        gates.len() == 3 * hd
            && hg.len() == 3 * hd
            && b_hn.len() == hd
            && h_prev.len() == hd
            && hn.len() == hd,
        "gru_cell::forward: gates and hg must be 3H, the rest H"
    );
    if let (Some(gates), Some(hg), Some(b_hn), Some(h_prev), Some(hn), Some(h)) = (
        as_f32_mut(gates),
        as_f32(hg),
        as_f32(b_hn),
        as_f32(h_prev),
        as_f32_mut(hn),
        as_f32_mut(h),
    ) {
        forward_f32(gates, hg, b_hn, h_prev, hn, h);
        return;
    }
    let (gr, rest) = gates.split_at_mut(hd);
    let (gz, gn) = rest.split_at_mut(hd);
    for j in 0..hd {
        let r = sigmoid(gr[j] + hg[j]);
        let z = sigmoid(gz[j] + hg[hd + j]);
        let hnj = hg[2 * hd + j] + b_hn[j];
        let n = (gn[j] + r * hnj).tanh();
        gr[j] = r;
        gz[j] = z;
        gn[j] = n;
        hn[j] = hnj;
        h[j] = n + z * (h_prev[j] - n);
    }
}

multiversion! {
    fn forward_f32 / forward_f32_avx512 / forward_f32_avx2(
        gates: &mut [f32],
        hg: &[f32],
        b_hn: &[f32],
        h_prev: &[f32],
        hn: &mut [f32],
        h: &mut [f32],
    ) => forward_f32_body;
}

/// Each loop runs over contiguous slices with no calls or branches, so LLVM
/// emits SIMD code for whichever target features the caller enables.
#[inline(always)]
fn forward_f32_body(
    gates: &mut [f32],
    hg: &[f32],
    b_hn: &[f32],
    h_prev: &[f32],
    hn: &mut [f32],
    h: &mut [f32],
) {
    let hd = h.len();
    let (rz, gn) = gates.split_at_mut(2 * hd);
    let (hrz, hgn) = hg.split_at(2 * hd);
    for (v, &a) in rz.iter_mut().zip(hrz) {
        *v = sigmoid_f32(*v + a);
    }
    // Re-slice to H so the bounds checks fold away and the loop vectorises.
    let (r, z) = rz.split_at(hd);
    let (r, z, gn, hgn) = (&r[..hd], &z[..hd], &mut gn[..hd], &hgn[..hd]);
    let (b_hn, h_prev, hn) = (&b_hn[..hd], &h_prev[..hd], &mut hn[..hd]);
    for j in 0..hd {
        let hnj = hgn[j] + b_hn[j];
        let n = tanh_f32(gn[j] + r[j] * hnj);
        hn[j] = hnj;
        gn[j] = n;
        h[j] = n + z[j] * (h_prev[j] - n);
    }
}

/// Backward of [`forward`] for one row.
///
/// `gates` (3H): the activations `r, z, n` saved by forward; `hn` (H):
/// `hg_n + b_hn` saved by forward; `dy` (H): the gradient reaching `h` from
/// the layer's output; `dh` (H): on entry the gradient reaching `h` from step
/// t+1, on exit the part of the gradient for `h_prev` that does not pass
/// through `W_hh` (`dh_total z`; the caller adds `d_rec W_hh`). Overwrites
/// `d_in` (3H), the gradient of the input-side pre-activations (`xi + b_ih`),
/// and `d_rec` (3H), that of the recurrent ones (`hg + b_hh`).
///
/// Derivation from forward, with `dht = dy + dh`:
/// `h = n + z (h_prev - n)` gives `dn = dht (1 - z)`, `dz = dht (h_prev - n)`,
/// `dh_prev = dht z`; `n = tanh(a)`, `a = xi_n + r hn` gives
/// `da = dn (1 - n^2)`, so `d_in_n = da`, `dr = da hn` and `d_rec_n = da r`;
/// through the sigmoids `d_r = dr r (1 - r)`, `d_z = dz z (1 - z)`, which enter
/// both sides alike (`d_in_{r,z} = d_rec_{r,z}`).
pub fn backward<T: Real>(
    gates: &[T],
    hn: &[T],
    h_prev: &[T],
    dy: &[T],
    dh: &mut [T],
    d_in: &mut [T],
    d_rec: &mut [T],
) {
    let hd = dh.len();
    assert!(
        gates.len() == 3 * hd
            && hn.len() == hd
            && h_prev.len() == hd
            && dy.len() == hd
            && d_in.len() == 3 * hd
            && d_rec.len() == 3 * hd,
        "gru_cell::backward: gates, d_in and d_rec must be 3H, the rest H"
    );
    if let (Some(gates), Some(hn), Some(h_prev), Some(dy), Some(dh), Some(d_in), Some(d_rec)) = (
        as_f32(gates),
        as_f32(hn),
        as_f32(h_prev),
        as_f32(dy),
        as_f32_mut(dh),
        as_f32_mut(d_in),
        as_f32_mut(d_rec),
    ) {
        backward_f32(gates, hn, h_prev, dy, dh, d_in, d_rec);
        return;
    }
    backward_body(gates, hn, h_prev, dy, dh, d_in, d_rec);
}

multiversion! {
    fn backward_f32 / backward_f32_avx512 / backward_f32_avx2(
        gates: &[f32],
        hn: &[f32],
        h_prev: &[f32],
        dy: &[f32],
        dh: &mut [f32],
        d_in: &mut [f32],
        d_rec: &mut [f32],
    ) => backward_body;
}

/// The backward arithmetic (plain multiplies and adds, the same in every
/// precision and on every path), over slices re-cut to H so it vectorises.
#[inline(always)]
fn backward_body<T: Real>(
    gates: &[T],
    hn: &[T],
    h_prev: &[T],
    dy: &[T],
    dh: &mut [T],
    d_in: &mut [T],
    d_rec: &mut [T],
) {
    let hd = dh.len();
    let (r, rest) = gates.split_at(hd);
    let (z, n) = rest.split_at(hd);
    let (r, z, n) = (&r[..hd], &z[..hd], &n[..hd]);
    let (hn, h_prev, dy) = (&hn[..hd], &h_prev[..hd], &dy[..hd]);
    let (ir, rest) = d_in.split_at_mut(hd);
    let (iz, in_) = rest.split_at_mut(hd);
    let (ir, iz, in_) = (&mut ir[..hd], &mut iz[..hd], &mut in_[..hd]);
    let (hr, rest) = d_rec.split_at_mut(hd);
    let (hz, hn_) = rest.split_at_mut(hd);
    let (hr, hz, hn_) = (&mut hr[..hd], &mut hz[..hd], &mut hn_[..hd]);
    for j in 0..hd {
        let dht = dy[j] + dh[j];
        let (rj, zj, nj) = (r[j], z[j], n[j]);
        let da = dht * (T::ONE - zj) * (T::ONE - nj * nj);
        let dr = da * hn[j] * rj * (T::ONE - rj);
        let dz = dht * (h_prev[j] - nj) * zj * (T::ONE - zj);
        ir[j] = dr;
        iz[j] = dz;
        in_[j] = da;
        hr[j] = dr;
        hz[j] = dz;
        hn_[j] = da * rj;
        dh[j] = dht * zj;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pre-activations, recurrent products, `b_hn` and `h_prev` for `hd` units.
    fn inputs(hd: usize, scale: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
        let pre = (0..3 * hd)
            .map(|i| scale * (i as f64 * 0.37).sin())
            .collect();
        let hg = (0..3 * hd)
            .map(|i| scale * (i as f64 * 0.91 + 0.3).cos())
            .collect();
        let b_hn = (0..hd).map(|i| 0.5 * (i as f64 * 2.1).sin()).collect();
        let h_prev = (0..hd).map(|i| (i as f64 * 1.3).cos()).collect();
        (pre, hg, b_hn, h_prev)
    }

    fn run<T: Real>(pre: &[T], hg: &[T], b_hn: &[T], h_prev: &[T]) -> (Vec<T>, Vec<T>, Vec<T>) {
        let hd = h_prev.len();
        let mut g = pre.to_vec();
        let (mut hn, mut h) = (vec![T::ZERO; hd], vec![T::ZERO; hd]);
        forward(&mut g, hg, b_hn, h_prev, &mut hn, &mut h);
        (g, hn, h)
    }

    #[test]
    fn f64_forward_is_pytorch_formula() {
        let hd = 5;
        let (pre, hg, b_hn, h_prev) = inputs(hd, 2.0);
        let (g, hn, h) = run(&pre, &hg, &b_hn, &h_prev);
        let sg = |v: f64| 1.0 / (1.0 + (-v).exp());
        for j in 0..hd {
            let r = sg(pre[j] + hg[j]);
            let z = sg(pre[hd + j] + hg[hd + j]);
            let n = (pre[2 * hd + j] + r * (hg[2 * hd + j] + b_hn[j])).tanh();
            let want = (1.0 - z) * n + z * h_prev[j];
            assert!((h[j] - want).abs() < 1e-15, "h[{j}] {} vs {want}", h[j]);
            assert!((g[j] - r).abs() < 1e-15 && (g[hd + j] - z).abs() < 1e-15);
            assert!((g[2 * hd + j] - n).abs() < 1e-15);
            assert_eq!(hn[j], hg[2 * hd + j] + b_hn[j]);
        }
    }

    #[test]
    fn f32_forward_matches_f64_forward() {
        // H = 37 so the vector loops have a remainder.
        let hd = 37;
        let (pre, hg, b_hn, h_prev) = inputs(hd, 4.0);
        let (g64, hn64, h64) = run(&pre, &hg, &b_hn, &h_prev);
        let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let (g32, hn32, h32) = run(&f(&pre), &f(&hg), &f(&b_hn), &f(&h_prev));
        let pairs = g32.iter().zip(&g64).chain(hn32.iter().zip(&hn64));
        // Absolute on the scale of the O(1) terms: h = n + z (h_prev - n) may
        // cancel, and the f32 run starts from inputs rounded to f32.
        for (a, b) in pairs.chain(h32.iter().zip(&h64)) {
            assert!(
                (*a as f64 - b).abs() <= 1e-6 * b.abs().max(1.0),
                "{a} vs {b}"
            );
        }
    }

    /// The f32 bodies compiled for AVX-512, AVX2 and baseline SSE2 give the
    /// same bits (where the CPU has them), forward and backward.
    #[test]
    fn every_f32_path_gives_the_same_bits() {
        let hd = 37;
        let (pre, hg, b_hn, h_prev) = inputs(hd, 4.0);
        let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let (pre, hg, b_hn, h_prev) = (f(&pre), f(&hg), f(&b_hn), f(&h_prev));
        let dy: Vec<f32> = (0..hd).map(|i| (i as f32 * 0.7).sin()).collect();
        let dh0: Vec<f32> = (0..hd).map(|i| (i as f32 * 0.3).cos()).collect();
        type Fwd = fn(&mut [f32], &[f32], &[f32], &[f32], &mut [f32], &mut [f32]);
        type Bwd = fn(&[f32], &[f32], &[f32], &[f32], &mut [f32], &mut [f32], &mut [f32]);
        let mut paths: Vec<(&str, Fwd, Bwd)> =
            vec![("portable", forward_f32_body, backward_body::<f32>)];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: AVX2 is present (checked just above); same borrows.
                paths.push((
                    "avx2",
                    |a, b, c, d, e, f| unsafe { forward_f32_avx2(a, b, c, d, e, f) },
                    |a, b, c, d, e, f, g| unsafe { backward_f32_avx2(a, b, c, d, e, f, g) },
                ));
            }
            if std::is_x86_feature_detected!("avx512f") {
                // SAFETY: AVX-512F is present (checked just above); same borrows.
                paths.push((
                    "avx512",
                    |a, b, c, d, e, f| unsafe { forward_f32_avx512(a, b, c, d, e, f) },
                    |a, b, c, d, e, f, g| unsafe { backward_f32_avx512(a, b, c, d, e, f, g) },
                ));
            }
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
        let mut results = Vec::new();
        for (name, fwd, bwd) in &paths {
            let mut g = pre.clone();
            let (mut hn, mut h) = (vec![0.0f32; hd], vec![0.0f32; hd]);
            fwd(&mut g, &hg, &b_hn, &h_prev, &mut hn, &mut h);
            let mut dh = dh0.clone();
            let (mut di, mut dr) = (vec![0.0f32; 3 * hd], vec![0.0f32; 3 * hd]);
            bwd(&g, &hn, &h_prev, &dy, &mut dh, &mut di, &mut dr);
            let all = [g, hn, h, dh, di, dr].map(|v| bits(&v));
            results.push((name, all));
        }
        for (name, r) in &results[1..] {
            assert_eq!(r, &results[0].1, "{name} differs from portable");
        }
    }

    /// Scalar loss L = sum(wh * h) through one cell, in f64.
    fn loss(pre: &[f64], hg: &[f64], b_hn: &[f64], h_prev: &[f64], wh: &[f64]) -> f64 {
        let (_, _, h) = run(pre, hg, b_hn, h_prev);
        h.iter().zip(wh).map(|(a, b)| a * b).sum::<f64>()
    }

    #[test]
    fn backward_matches_central_differences() {
        let hd = 3;
        let (pre, hg, b_hn, h_prev) = inputs(hd, 1.0);
        // dy and the incoming recurrent gradient both reach h: their sum is wh.
        let dy = [0.3, -0.7, 1.1];
        let dh_next = [-0.2, 0.5, 0.9];
        let wh: Vec<f64> = dy.iter().zip(&dh_next).map(|(a, b)| a + b).collect();
        let (g, hn, _) = run(&pre, &hg, &b_hn, &h_prev);
        let mut dh = dh_next.to_vec();
        let (mut d_in, mut d_rec) = (vec![0.0; 3 * hd], vec![0.0; 3 * hd]);
        backward(&g, &hn, &h_prev, &dy, &mut dh, &mut d_in, &mut d_rec);
        let eps = 1e-6;
        let fd = |f: &dyn Fn(f64) -> f64| (f(eps) - f(-eps)) / (2.0 * eps);
        let tol = 1e-9;
        for k in 0..3 * hd {
            let di = fd(&|e| {
                let mut p = pre.clone();
                p[k] += e;
                loss(&p, &hg, &b_hn, &h_prev, &wh)
            });
            assert!(
                (di - d_in[k]).abs() < tol,
                "d_in {k}: fd {di} vs {}",
                d_in[k]
            );
            // hg and b_hh enter together (b_hn is added to hg_n, b_hr, b_hz to
            // the gate rows): d_rec is the gradient of hg.
            let dr = fd(&|e| {
                let mut q = hg.clone();
                q[k] += e;
                loss(&pre, &q, &b_hn, &h_prev, &wh)
            });
            assert!(
                (dr - d_rec[k]).abs() < tol,
                "d_rec {k}: fd {dr} vs {}",
                d_rec[k]
            );
        }
        for k in 0..hd {
            // Only the direct path: hg is held fixed, so W_hh's share is absent.
            let dp = fd(&|e| {
                let mut q = h_prev.clone();
                q[k] += e;
                loss(&pre, &hg, &b_hn, &q, &wh)
            });
            assert!((dp - dh[k]).abs() < tol, "h_prev {k}: fd {dp} vs {}", dh[k]);
            let db = fd(&|e| {
                let mut q = b_hn.clone();
                q[k] += e;
                loss(&pre, &hg, &q, &h_prev, &wh)
            });
            assert!((db - d_rec[2 * hd + k]).abs() < tol, "b_hn {k}");
        }
    }
}
