//! Conv1D over time, channels-last, "same" zero padding, odd kernel K.
//!
//! Per batch element: `y (T, C_out) = X (T, K*C_in) Wt^T + b`, where `X` is the
//! im2col matrix. With a zero-padded copy `xpad (T+K-1, C_in)` of the input, row
//! `t` of `X` is the contiguous window of rows `t..t+K` of `xpad`, so `X` is a
//! strided view with row stride `C_in` (rows overlap): no im2col copy.
//!
//! Weight layout: the flat parameter buffer holds PyTorch's `(C_out, C_in, K)`
//! (so tensors, weight files and gradients need no conversion); the GEMM wants
//! `Wt (C_out, K, C_in)`, which [`Conv1d::pack_weight`] builds once per forward
//! into the workspace (C_out*C_in*K elements: tiny next to the activations).
//! Backward computes `dWt` in the packed layout and adds it back transposed.

use crate::kernels::{gemm, gemm_bias, Mat, MatMut, Op};
use crate::Real;

/// Sizes and parameter offsets of one Conv1D layer; holds no data.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Conv1d {
    /// Input channels.
    pub c_in: usize,
    /// Output channels (filters).
    pub c_out: usize,
    /// Kernel width, odd.
    pub k: usize,
    /// Offset of the weight `(C_out, C_in, K)` in the parameter buffer.
    pub w: usize,
    /// Offset of the bias `(C_out)`.
    pub b: usize,
}

impl Conv1d {
    /// Number of weight elements (also the size of the packed weight).
    pub fn weight_len(&self) -> usize {
        self.c_out * self.c_in * self.k
    }
    /// Rows of the padded input for `t` time steps.
    pub fn padded_rows(&self, t: usize) -> usize {
        t + self.k - 1
    }
    /// Packs `wt[o][k][c] = W[o][c][k]` (overwrites `wt`, `C_out*K*C_in`).
    pub fn pack_weight<T: Real>(&self, p: &[T], wt: &mut [T]) {
        let (ci, k) = (self.c_in, self.k);
        let w = &p[self.w..self.w + self.weight_len()];
        for o in 0..self.c_out {
            for c in 0..ci {
                for j in 0..k {
                    wt[o * k * ci + j * ci + c] = w[o * ci * k + c * k + j];
                }
            }
        }
    }

    /// One batch element. Fills `xpad (T+K-1, C_in)` with the zero-padded `x
    /// (T, C_in)` (kept: backward needs it) and overwrites `y (T, C_out)` with
    /// `X Wt^T + b`. `wt` is the packed weight from [`Self::pack_weight`].
    pub fn forward<T: Real>(
        &self,
        p: &[T],
        wt: &[T],
        x: &[T],
        xpad: &mut [T],
        y: &mut [T],
        t: usize,
    ) {
        self.pad(x, xpad, t);
        self.forward_rows(p, wt, xpad, &mut y[..t * self.c_out], 0);
    }

    /// [`Self::forward_rows`] of all `T = y.len() / C_out` rows in two halves
    /// that may run in parallel (`crate::par::join`), with the bits of one
    /// call: after [`Self::pad`], inference uses it so that one sequence
    /// (B = 1) keeps both threads busy outside the recurrence too.
    pub(crate) fn forward_rows_in_halves<T: Real>(
        &self,
        p: &[T],
        wt: &[T],
        xpad: &[T],
        y: &mut [T],
    ) {
        let h = (y.len() / self.c_out).div_ceil(2);
        let (y0, y1) = y.split_at_mut(h * self.c_out);
        crate::par::join(
            || self.forward_rows(p, wt, xpad, y0, 0),
            || {
                if !y1.is_empty() {
                    self.forward_rows(p, wt, xpad, y1, h)
                }
            },
        );
    }

    /// Fills `xpad (T+K-1, C_in)` with the zero-padded `x (T, C_in)`.
    pub(crate) fn pad<T: Real>(&self, x: &[T], xpad: &mut [T], t: usize) {
        let ci = self.c_in;
        let pad = (self.k - 1) / 2;
        xpad[..pad * ci].fill(T::ZERO);
        xpad[pad * ci..(pad + t) * ci].copy_from_slice(&x[..t * ci]);
        xpad[(pad + t) * ci..self.padded_rows(t) * ci].fill(T::ZERO);
    }

    /// Output rows `t0..t0 + y.len() / C_out` of one batch element from its
    /// padded input `xpad` (see [`Self::pad`]): each row is its own chain of
    /// multiply-adds, so rows computed apart have the bits of one call.
    pub(crate) fn forward_rows<T: Real>(
        &self,
        p: &[T],
        wt: &[T],
        xpad: &[T],
        y: &mut [T],
        t0: usize,
    ) {
        let (ci, co, k) = (self.c_in, self.c_out, self.k);
        let rows = y.len() / co;
        gemm_bias(
            MatMut::new(y, rows, co),
            &p[self.b..self.b + co],
            Mat::strided(&xpad[t0 * ci..], rows, k * ci, /* ld = */ ci),
            Op::N,
            Mat::new(wt, co, k * ci),
            Op::T,
        );
    }

    /// Backward for one batch element; adds into `g` (parameter-buffer layout)
    /// and `dx (T, C_in)`. `dwt` (C_out*K*C_in) is scratch.
    ///
    /// From forward `y[t,o] = b[o] + sum_{j,c} Wt[o,j,c] xpad[t+j,c]`:
    /// `db[o] += sum_t dy[t,o]`; `dWt = dy^T X`; and since `xpad[s] = x[s-pad]`,
    /// `dx[t+j-pad] += dy[t] Wt[:, j, :]` for each tap `j`, over the `t` that land
    /// inside `0..T` (the padding rows have no gradient).
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        wt: &[T],
        xpad: &[T],
        dy: &[T],
        g: &mut [T],
        dwt: &mut [T],
        dx: Option<&mut [T]>,
        t: usize,
    ) {
        let (ci, co, k) = (self.c_in, self.c_out, self.k);
        let pad = (k - 1) / 2;
        let dy = &dy[..t * co];
        let db = &mut g[self.b..self.b + co];
        for row in dy.chunks_exact(co) {
            for (d, &v) in db.iter_mut().zip(row) {
                *d += v;
            }
        }
        gemm(
            MatMut::new(&mut dwt[..co * k * ci], co, k * ci),
            false,
            Mat::new(dy, t, co),
            Op::T,
            Mat::strided(xpad, t, k * ci, /* ld = */ ci),
            Op::N,
            T::ONE,
        );
        let gw = &mut g[self.w..self.w + self.weight_len()];
        for o in 0..co {
            for c in 0..ci {
                for j in 0..k {
                    gw[o * ci * k + c * k + j] += dwt[o * k * ci + j * ci + c];
                }
            }
        }
        if let Some(dx) = dx {
            for j in 0..k {
                // Output rows t with 0 <= t + j - pad < T.
                let t0 = pad.saturating_sub(j);
                let t1 = (t + pad).saturating_sub(j).min(t);
                if t1 <= t0 {
                    continue;
                }
                let s0 = t0 + j - pad;
                let n = t1 - t0;
                gemm(
                    MatMut::new(&mut dx[s0 * ci..(s0 + n) * ci], n, ci),
                    true,
                    Mat::new(&dy[t0 * co..t1 * co], n, co),
                    Op::N,
                    Mat::strided(&wt[j * ci..], co, ci, /* ld = */ k * ci),
                    Op::N,
                    T::ONE,
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct definition of the convolution, for comparison.
    fn naive(c: &Conv1d, p: &[f64], x: &[f64], t: usize) -> Vec<f64> {
        let pad = (c.k - 1) as isize / 2;
        let mut y = vec![0.0; t * c.c_out];
        for s in 0..t {
            for o in 0..c.c_out {
                let mut acc = p[c.b + o];
                for ch in 0..c.c_in {
                    for j in 0..c.k {
                        let src = s as isize + j as isize - pad;
                        if src >= 0 && (src as usize) < t {
                            acc += p[c.w + o * c.c_in * c.k + ch * c.k + j]
                                * x[src as usize * c.c_in + ch];
                        }
                    }
                }
                y[s * c.c_out + o] = acc;
            }
        }
        y
    }

    #[test]
    fn matches_direct_convolution() {
        for &(ci, co, k, t) in &[(1, 1, 1, 1), (3, 2, 5, 4), (2, 4, 7, 3), (5, 3, 3, 17)] {
            let c = Conv1d {
                c_in: ci,
                c_out: co,
                k,
                w: 3,
                b: 3 + co * ci * k,
            };
            let p: Vec<f64> = (0..c.b + co)
                .map(|i| ((i * 37) % 11) as f64 / 5.0 - 1.0)
                .collect();
            let x: Vec<f64> = (0..t * ci)
                .map(|i| ((i * 13) % 7) as f64 / 3.0 - 1.0)
                .collect();
            let mut wt = vec![0.0; c.weight_len()];
            c.pack_weight(&p, &mut wt);
            let mut xpad = vec![f64::NAN; c.padded_rows(t) * ci];
            let mut y = vec![0.0; t * co];
            c.forward(&p, &wt, &x, &mut xpad, &mut y, t);
            let want = naive(&c, &p, &x, t);
            for (a, b) in y.iter().zip(&want) {
                assert!((a - b).abs() < 1e-12, "{ci} {co} {k} {t}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn rows_in_halves_have_the_bits_of_one_call() {
        for &(ci, co, k, t) in &[(3, 5, 5, 1), (12, 36, 5, 17), (36, 36, 5, 256)] {
            let c = Conv1d {
                c_in: ci,
                c_out: co,
                k,
                w: 0,
                b: co * ci * k,
            };
            let p: Vec<f32> = (0..co * ci * k + co)
                .map(|i| ((i * 37 % 101) as f32 - 50.0) / 70.0)
                .collect();
            let x: Vec<f32> = (0..t * ci)
                .map(|i| ((i * 53 % 97) as f32 - 48.0) / 40.0)
                .collect();
            let mut wt = vec![0.0; c.weight_len()];
            c.pack_weight(&p, &mut wt);
            let mut xpad = vec![0.0; c.padded_rows(t) * ci];
            let (mut one, mut halves) = (vec![0.0; t * co], vec![0.0; t * co]);
            c.forward(&p, &wt, &x, &mut xpad, &mut one, t);
            c.pad(&x, &mut xpad, t);
            c.forward_rows_in_halves(&p, &wt, &xpad, &mut halves);
            assert!(
                one.iter()
                    .zip(&halves)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "ci={ci} co={co} t={t}"
            );
        }
    }
}
