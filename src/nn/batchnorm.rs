//! BatchNorm1d over the channels of `(N, C)` rows (N = B*T), PyTorch semantics:
//! training mode normalises with the batch statistics (biased variance) and
//! updates the running statistics with momentum 0.1 and the *unbiased*
//! variance; eval mode normalises with the running statistics. eps = 1e-5.

use crate::Real;

/// PyTorch's default `eps`.
pub(crate) const EPS: f64 = 1e-5;
/// PyTorch's default `momentum`: `running = (1 - m) running + m batch`.
pub(crate) const MOMENTUM: f64 = 0.1;

/// Sizes and offsets of one BatchNorm1d layer; holds no data.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BatchNorm1d {
    /// Channels.
    pub c: usize,
    /// Offset of `weight` (gamma, C) in the parameter buffer.
    pub gamma: usize,
    /// Offset of `bias` (beta, C) in the parameter buffer.
    pub beta: usize,
    /// Offset of `running_mean` (C) in the state buffer.
    pub running_mean: usize,
    /// Offset of `running_var` (C) in the state buffer.
    pub running_var: usize,
}

impl BatchNorm1d {
    /// Training mode. Overwrites `y (N, C) = gamma (x - mean) rstd + beta` with the
    /// batch statistics, saves `mean (C)` and `rstd = 1/sqrt(var + eps) (C)` for
    /// backward, and updates the running statistics in `state`. `acc` (2C) is
    /// scratch: the per-channel sums are accumulated in f64, because in f32 their
    /// rounding error would not cancel (see [`Self::backward`]).
    #[allow(clippy::too_many_arguments)]
    pub fn forward_train<T: Real>(
        &self,
        p: &[T],
        state: &mut [T],
        x: &[T],
        y: &mut [T],
        mean: &mut [T],
        rstd: &mut [T],
        acc: &mut [f64],
        n: usize,
    ) {
        let c = self.c;
        let x = &x[..n * c];
        let (sum, sq) = acc[..2 * c].split_at_mut(c);
        by_channels(sum, |ch, sum| {
            for row in x.chunks_exact(c) {
                for (s, &v) in sum.iter_mut().zip(&row[ch.clone()]) {
                    *s += v.to_f64();
                }
            }
        });
        let inv_n = 1.0 / n.max(1) as f64;
        for s in sum.iter_mut() {
            *s *= inv_n;
        }
        // Two passes (mean, then centred squares): no cancellation.
        let mean64 = &*sum;
        by_channels(sq, |ch, sq| {
            for row in x.chunks_exact(c) {
                for ((q, &v), &m) in sq.iter_mut().zip(&row[ch.clone()]).zip(&mean64[ch.clone()]) {
                    let d = v.to_f64() - m;
                    *q += d * d;
                }
            }
        });
        // Unbiased variance for the running estimate; with one row it is undefined
        // (PyTorch refuses), so the biased one (zero) is used instead.
        let unbias = if n > 1 { 1.0 / (n - 1) as f64 } else { 1.0 };
        for ch in 0..c {
            let rm = &mut state[self.running_mean + ch];
            *rm = T::from_f64((1.0 - MOMENTUM) * rm.to_f64() + MOMENTUM * sum[ch]);
            let rv = &mut state[self.running_var + ch];
            *rv = T::from_f64((1.0 - MOMENTUM) * rv.to_f64() + MOMENTUM * sq[ch] * unbias);
            mean[ch] = T::from_f64(sum[ch]);
            rstd[ch] = T::from_f64(1.0 / (sq[ch] * inv_n + EPS).sqrt());
        }
        self.normalise(p, x, y, mean, rstd);
    }

    /// Eval mode: normalises with the running statistics. Saves them (as `mean`,
    /// `rstd`) for backward exactly like [`Self::forward_train`].
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn forward_eval<T: Real>(
        &self,
        p: &[T],
        state: &[T],
        x: &[T],
        y: &mut [T],
        mean: &mut [T],
        rstd: &mut [T],
        n: usize,
    ) {
        let c = self.c;
        mean.copy_from_slice(&state[self.running_mean..self.running_mean + c]);
        for (r, &v) in rstd
            .iter_mut()
            .zip(&state[self.running_var..self.running_var + c])
        {
            *r = T::ONE / (v + T::from_f64(EPS)).sqrt();
        }
        self.normalise(p, &x[..n * c], y, mean, rstd);
    }

    fn normalise<T: Real>(&self, p: &[T], x: &[T], y: &mut [T], mean: &[T], rstd: &[T]) {
        let c = self.c;
        let gamma = &p[self.gamma..self.gamma + c];
        let beta = &p[self.beta..self.beta + c];
        by_rows(&mut y[..x.len()], c, |r0, y| {
            for (yr, xr) in y.chunks_exact_mut(c).zip(x[r0 * c..].chunks_exact(c)) {
                for ch in 0..c {
                    yr[ch] = gamma[ch] * (xr[ch] - mean[ch]) * rstd[ch] + beta[ch];
                }
            }
        });
    }

    /// Backward; adds into `g` (gamma, beta) and `dx (N, C)`. `acc` (2C) is
    /// scratch. `train` must be the mode forward ran in.
    ///
    /// With `xhat = (x - mean) rstd`, `y = gamma xhat + beta`:
    /// `dbeta = sum dy`, `dgamma = sum dy xhat`. Eval (constant statistics):
    /// `dx = gamma rstd dy`. Training (mean and var depend on every row):
    /// `dx = gamma rstd / N (N dy - sum dy - xhat sum(dy xhat))`.
    /// The sums are accumulated in f64: an f32 error in `sum dy` enters every row
    /// of `dx` with the same sign, so it does not cancel in the conv bias gradient
    /// (exactly zero in training mode), which Adam would amplify to full steps.
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        mean: &[T],
        rstd: &[T],
        dy: &[T],
        g: &mut [T],
        dx: &mut [T],
        acc: &mut [f64],
        n: usize,
        train: bool,
    ) {
        let c = self.c;
        let (x, dy) = (&x[..n * c], &dy[..n * c]);
        let (dsum, dxhat_sum) = acc[..2 * c].split_at_mut(c);
        // Both sums of a channel in one pass over the rows.
        by_channel_pairs(dsum, dxhat_sum, |ch, dsum, dxhat_sum| {
            for (xr, dr) in x.chunks_exact(c).zip(dy.chunks_exact(c)) {
                for (j, k) in ch.clone().enumerate() {
                    let d = dr[k].to_f64();
                    dsum[j] += d;
                    dxhat_sum[j] += d * ((xr[k] - mean[k]) * rstd[k]).to_f64();
                }
            }
        });
        for ch in 0..c {
            g[self.beta + ch] += T::from_f64(dsum[ch]);
            g[self.gamma + ch] += T::from_f64(dxhat_sum[ch]);
        }
        let gamma = &p[self.gamma..self.gamma + c];
        if train {
            let inv_n = 1.0 / n.max(1) as f64;
            for ch in 0..c {
                dsum[ch] *= inv_n;
                dxhat_sum[ch] *= inv_n;
            }
            let (dsum, dxhat_sum) = (&*dsum, &*dxhat_sum);
            by_rows(&mut dx[..x.len()], c, |r0, dx| {
                let rows = x[r0 * c..]
                    .chunks_exact(c)
                    .zip(dy[r0 * c..].chunks_exact(c));
                for (dxr, (xr, dr)) in dx.chunks_exact_mut(c).zip(rows) {
                    for ch in 0..c {
                        let xhat = (xr[ch] - mean[ch]) * rstd[ch];
                        let (m1, m2) = (T::from_f64(dsum[ch]), T::from_f64(dxhat_sum[ch]));
                        dxr[ch] += gamma[ch] * rstd[ch] * (dr[ch] - m1 - xhat * m2);
                    }
                }
            });
        } else {
            by_rows(&mut dx[..x.len()], c, |r0, dx| {
                for (dxr, dr) in dx.chunks_exact_mut(c).zip(dy[r0 * c..].chunks_exact(c)) {
                    for ch in 0..c {
                        dxr[ch] += gamma[ch] * rstd[ch] * dr[ch];
                    }
                }
            });
        }
    }
}

/// Runs `f(channels, out)` over two halves of the channels (`out` is the
/// per-channel accumulator of `channels`, zeroed first), possibly in parallel.
/// Every channel's sum runs over all rows in order on one thread, so the bits
/// do not depend on the split or the thread count.
fn by_channels<F>(out: &mut [f64], f: F)
where
    F: Fn(core::ops::Range<usize>, &mut [f64]) + Sync,
{
    out.fill(0.0);
    let c = out.len();
    let h = c / 2;
    let (a, b) = out.split_at_mut(h);
    crate::par::join(|| f(0..h, a), || f(h..c, b));
}

/// [`by_channels`] with two accumulators per channel.
fn by_channel_pairs<F>(x: &mut [f64], y: &mut [f64], f: F)
where
    F: Fn(core::ops::Range<usize>, &mut [f64], &mut [f64]) + Sync,
{
    x.fill(0.0);
    y.fill(0.0);
    let c = x.len();
    let h = c / 2;
    let (x0, x1) = x.split_at_mut(h);
    let (y0, y1) = y.split_at_mut(h);
    crate::par::join(|| f(0..h, x0, y0), || f(h..c, x1, y1));
}

/// Runs `f(first_row, rows)` over chunks of whole rows (`c` wide) of `y`,
/// possibly in parallel: for passes where each element is computed on its own.
fn by_rows<T: Send, F>(y: &mut [T], c: usize, f: F)
where
    F: Fn(usize, &mut [T]) + Send + Sync,
{
    if y.is_empty() || c == 0 {
        return;
    }
    // Whole rows of at least the elements `par::halves` splits at.
    let chunk = crate::par::halves(y.len()).div_ceil(c);
    crate::par::for_each_chunk_mut(y, chunk * c, |e, y| f(e * chunk, y));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_normalises_and_updates_running_stats() {
        let bn = BatchNorm1d {
            c: 2,
            gamma: 0,
            beta: 2,
            running_mean: 0,
            running_var: 2,
        };
        let p = [1.0f64, 2.0, 0.0, 1.0];
        let mut state = [0.0, 0.0, 1.0, 1.0];
        let x = [1.0, 10.0, 3.0, 10.0, 5.0, 10.0]; // (3, 2)
        let (mut y, mut m, mut r) = ([0.0; 6], [0.0; 2], [0.0; 2]);
        bn.forward_train(&p, &mut state, &x, &mut y, &mut m, &mut r, &mut [0.0; 4], 3);
        assert_eq!(m, [3.0, 10.0]);
        // channel 0: biased var 8/3, unbiased 4.
        let s = 1.0 / (8.0f64 / 3.0 + EPS).sqrt();
        assert!((y[0] + 2.0 * s).abs() < 1e-12 && (y[4] - 2.0 * s).abs() < 1e-12);
        assert!((y[1] - 1.0).abs() < 1e-12);
        assert!((state[0] - 0.3).abs() < 1e-12 && (state[1] - 1.0).abs() < 1e-12);
        assert!((state[2] - (0.9 + 0.4)).abs() < 1e-12 && (state[3] - 0.9).abs() < 1e-12);
    }
}
