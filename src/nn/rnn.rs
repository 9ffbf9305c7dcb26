//! One Elman RNN layer with PyTorch `nn.RNN(c_in, hidden, nonlinearity="tanh",
//! batch_first=True, bidirectional=..)` semantics: sequence output, `h0 = 0`,
//! two bias vectors per direction.
//!
//! Per direction and time step (`W_ih` (H, C), `W_hh` (H, H)):
//! ```text
//! h_t = tanh(x_t W_ih^T + b_ih + h_prev W_hh^T + b_hh)
//! ```
//! The forward direction walks `t = 0..T` with `h_prev = h_{t-1}`; the reverse
//! direction really walks `t = T-1` down to `0` with `h_prev = h_{t+1}`.
//! The output `y` is `(B, T, D*H)` (`D` = 1 or 2 directions): at each step the
//! forward `h_t` fills columns `[0, H)` and the reverse `h_t` columns `[H, 2H)`.
//!
//! Parameter layout in the flat buffer, from `offset`, per direction (forward
//! first, then reverse), each tensor row-major in PyTorch's own layout:
//! `weight_ih (H, C)`, `weight_hh (H, H)`, `bias_ih (H)`, `bias_hh (H)`.
//!
//! API (the same shape as [`crate::nn::lstm::Lstm`], so a model swaps one for the
//! other): `Rnn::new(c_in, hidden, bidirectional, offset)` describes the layer;
//! `tensors()` gives the PyTorch names, shapes and ranges; `RnnCache::new(&rnn, b, t)`
//! allocates everything a `(B, T)` batch needs once; `forward(p, x, y, cache, b, t)`
//! assigns `y`; `backward(p, x, dy, cache, g, dx, b, t)` adds into `g` and `dx`.
//!
//! Cost structure: per direction, the input projection of all `B*T` rows is one
//! GEMM `(B*T, C) x (C, H)`; each step is one recurrent GEMM `(B, H) x (H, H)`
//! accumulated into the pre-activations, then `tanh`
//! (`fivebar_kernels::rnn_cell`). Backward runs the per-step recurrence (cell
//! backward and `dh_prev = d_pre W_hh`) and then the weight gradients in a few
//! big GEMMs over all steps. The two directions run side by side via
//! [`crate::par::join`], each writing only its own gradient range and cache;
//! their input gradients are summed in a fixed order (forward, then reverse), so
//! the bits do not depend on the thread count.

use core::ops::Range;

use super::recurrent::{transpose_into, write_output, Dir};
use crate::kernels::{gemm, reduce, rnn_cell, Mat, MatMut, Op};
use crate::Real;

/// Sizes of one (optionally bidirectional) Elman RNN layer and where its
/// parameters start in the model's flat parameter buffer. Holds no data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rnn {
    /// Input channels C.
    pub c_in: usize,
    /// Hidden units H per direction.
    pub hidden: usize,
    /// Two directions (output `2H` wide) instead of one.
    pub bidirectional: bool,
    /// Index of the first parameter (forward `weight_ih`) in the flat buffer.
    pub offset: usize,
}

/// Views of one direction's parameters (or gradients), PyTorch layout.
struct DirParams<S> {
    w_ih: S, // (H, C)
    w_hh: S, // (H, H)
    b_ih: S, // (H)
    b_hh: S, // (H)
}

impl Rnn {
    /// A layer reading `c_in` channels with `hidden` units per direction whose
    /// parameters start at `offset`.
    pub fn new(c_in: usize, hidden: usize, bidirectional: bool, offset: usize) -> Self {
        Self {
            c_in,
            hidden,
            bidirectional,
            offset,
        }
    }

    /// Number of directions D (1 or 2).
    pub fn directions(&self) -> usize {
        if self.bidirectional {
            2
        } else {
            1
        }
    }

    /// Output width per time step: `D * H`.
    pub fn out_dim(&self) -> usize {
        self.directions() * self.hidden
    }

    /// Parameters of one direction: `H*C + H*H + H + H`.
    pub fn params_per_direction(&self) -> usize {
        let h = self.hidden;
        h * self.c_in + h * h + 2 * h
    }

    /// Parameters of the whole layer (all directions).
    pub fn num_params(&self) -> usize {
        self.directions() * self.params_per_direction()
    }

    /// Range of the whole layer in the flat parameter buffer.
    pub fn range(&self) -> Range<usize> {
        self.offset..self.offset + self.num_params()
    }

    /// PyTorch's initialisation bound: every RNN parameter is drawn from
    /// `U(-k, k)` with `k = 1 / sqrt(H)`.
    pub fn init_bound(&self) -> f64 {
        1.0 / (self.hidden as f64).sqrt()
    }

    /// The parameter tensors as `(name suffix, shape, range in the flat buffer)`
    /// with PyTorch's `state_dict` names (`weight_ih_l0`, ..., `bias_hh_l0_reverse`);
    /// the model prefixes its module name (`rnn.`).
    pub fn tensors(&self) -> Vec<(String, Vec<usize>, Range<usize>)> {
        let (c, h) = (self.c_in, self.hidden);
        let mut out = Vec::with_capacity(4 * self.directions());
        let mut at = self.offset;
        for d in 0..self.directions() {
            let suffix = if d == 0 { "" } else { "_reverse" };
            for (name, shape) in [
                ("weight_ih_l0", vec![h, c]),
                ("weight_hh_l0", vec![h, h]),
                ("bias_ih_l0", vec![h]),
                ("bias_hh_l0", vec![h]),
            ] {
                let n: usize = shape.iter().product();
                out.push((format!("{name}{suffix}"), shape, at..at + n));
                at += n;
            }
        }
        out
    }

    fn split_params<'a, T>(&self, p: &'a [T]) -> DirParams<&'a [T]> {
        let (c, h) = (self.c_in, self.hidden);
        let (w_ih, rest) = p.split_at(h * c);
        let (w_hh, rest) = rest.split_at(h * h);
        let (b_ih, b_hh) = rest.split_at(h);
        DirParams {
            w_ih,
            w_hh,
            b_ih,
            b_hh,
        }
    }

    fn split_grads<'a, T>(&self, g: &'a mut [T]) -> DirParams<&'a mut [T]> {
        let (c, h) = (self.c_in, self.hidden);
        let (w_ih, rest) = g.split_at_mut(h * c);
        let (w_hh, rest) = rest.split_at_mut(h * h);
        let (b_ih, b_hh) = rest.split_at_mut(h);
        DirParams {
            w_ih,
            w_hh,
            b_ih,
            b_hh,
        }
    }

    /// Shape preconditions, checked once at the boundary: they are the caller's
    /// invariants (the model allocates everything from the same sizes).
    fn check<T>(&self, p: &[T], x: &[T], cache: &RnnCache<T>, b: usize, t: usize) {
        assert!(
            p.len() >= self.offset + self.num_params(),
            "rnn: parameter buffer has {} elements, layer needs {}..{}",
            p.len(),
            self.offset,
            self.offset + self.num_params()
        );
        assert_eq!(x.len(), b * t * self.c_in, "rnn: x must be (B, T, C)");
        assert!(
            cache.b == b
                && cache.t == t
                && cache.hidden == self.hidden
                && cache.c_in == self.c_in
                && cache.dirs.len() == self.directions(),
            "rnn: cache was allocated for another layer or (B, T)"
        );
    }

    /// Forward pass. `x` (B, T, C); assigns `y` (B, T, D*H) and fills `cache`
    /// with what [`Rnn::backward`] needs: the hidden states (`tanh' = 1 - h^2`
    /// needs nothing else).
    pub fn forward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        y: &mut [T],
        cache: &mut RnnCache<T>,
        b: usize,
        t: usize,
    ) {
        self.check(p, x, cache, b, t);
        assert_eq!(
            y.len(),
            b * t * self.out_dim(),
            "rnn: y must be (B, T, D*H)"
        );
        if b == 0 || t == 0 {
            return;
        }
        let pd = self.params_per_direction();
        let p = &p[self.offset..self.offset + self.num_params()];
        let (fwd, rev) = cache.dirs.split_at_mut(1);
        match rev.first_mut() {
            Some(r) => {
                crate::par::join(
                    || self.forward_dir(Dir::Forward, &p[..pd], x, &mut fwd[0], b, t),
                    || self.forward_dir(Dir::Reverse, &p[pd..], x, r, b, t),
                );
            }
            None => self.forward_dir(Dir::Forward, p, x, &mut fwd[0], b, t),
        }
        for (d, dc) in cache.dirs.iter().enumerate() {
            write_output(&dc.h, d, y, b, t, self.hidden);
        }
    }

    fn forward_dir<T: Real>(
        &self,
        dir: Dir,
        p: &[T],
        x: &[T],
        dc: &mut RnnDirCache<T>,
        b: usize,
        t: usize,
    ) {
        let (c, h) = (self.c_in, self.hidden);
        let w = self.split_params(p);
        // Input projection for all steps at once: pre = (b_ih + b_hh) + x W_ih^T.
        for row in dc.pre.chunks_exact_mut(h) {
            for ((v, &bi), &bh) in row.iter_mut().zip(w.b_ih).zip(w.b_hh) {
                *v = bi + bh;
            }
        }
        gemm(
            MatMut::new(&mut dc.pre, b * t, h),
            true,
            Mat::new(x, b * t, c),
            Op::N,
            Mat::new(w.w_ih, h, c),
            Op::T,
            T::ONE,
        );
        transpose_into(w.w_hh, h, h, &mut dc.w_hh_t);
        let z = dir.zero_slot(t);
        for bi in 0..b {
            let at = (bi * (t + 1) + z) * h;
            dc.h[at..at + h].fill(T::ZERO);
        }
        for step in 0..t {
            let ti = dir.time(step, t);
            let (prev, cur) = (ti + dir.shift(), dir.cur_slot(ti));
            // pre_t += h_prev W_hh^T; skipped on the first step where h_prev = 0.
            if step > 0 {
                gemm(
                    MatMut::strided(&mut dc.pre[ti * h..], b, h, /* ld = */ t * h),
                    true,
                    Mat::strided(&dc.h[prev * h..], b, h, /* ld = */ (t + 1) * h),
                    Op::N,
                    Mat::new(&dc.w_hh_t, h, h),
                    Op::N,
                    T::ONE,
                );
            }
            for bi in 0..b {
                let si = (bi * t + ti) * h;
                let at = (bi * (t + 1) + cur) * h;
                rnn_cell::forward(&dc.pre[si..si + h], &mut dc.h[at..at + h]);
            }
        }
    }

    /// Backward pass after [`Rnn::forward`] with the same `p`, `x` and `cache`.
    /// `dy` (B, T, D*H) is the gradient of the loss w.r.t. `y`.
    ///
    /// Adds into `g` (same layout as `p`): `dW_ih += d_pre^T x`,
    /// `dW_hh += sum_t d_pre_t^T h_prev`, `db_ih += sum d_pre`, `db_hh += sum d_pre`;
    /// and, if given, `dx (B, T, C) += sum over directions of d_pre W_ih`
    /// (forward direction first, then reverse). Uses `cache` as scratch.
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        dy: &[T],
        cache: &mut RnnCache<T>,
        g: &mut [T],
        mut dx: Option<&mut [T]>,
        b: usize,
        t: usize,
    ) {
        self.check(p, x, cache, b, t);
        let (c, h) = (self.c_in, self.hidden);
        assert_eq!(
            dy.len(),
            b * t * self.out_dim(),
            "rnn: dy must be (B, T, D*H)"
        );
        assert_eq!(
            g.len(),
            p.len(),
            "rnn: grads must have the layout of params"
        );
        if let Some(d) = dx.as_deref() {
            assert_eq!(d.len(), x.len(), "rnn: dx must be (B, T, C)");
        }
        if b == 0 || t == 0 {
            return;
        }
        let pd = self.params_per_direction();
        let p = &p[self.offset..self.offset + self.num_params()];
        let g = &mut g[self.offset..self.offset + self.num_params()];
        let (gf, gr) = g.split_at_mut(pd);
        let (cf, cr) = cache.dirs.split_at_mut(1);
        let want_dx = dx.is_some();
        // dx += d_pre W_ih: (B*T, H) x (H, C).
        let dx_gemm = |out: &mut [T], acc: bool, d_pre: &[T], w: &[T]| {
            gemm(
                MatMut::new(out, b * t, c),
                acc,
                Mat::new(d_pre, b * t, h),
                Op::N,
                Mat::new(&w[..h * c], h, c),
                Op::N,
                T::ONE,
            )
        };
        let forward_part = |dc: &mut RnnDirCache<T>, gf: &mut [T], dx: &mut Option<&mut [T]>| {
            self.backward_dir(Dir::Forward, &p[..pd], x, dy, dc, gf, b, t);
            if let Some(d) = dx.as_deref_mut() {
                dx_gemm(d, true, &dc.pre, &p[..pd]);
            }
        };
        match cr.first_mut() {
            Some(r) => {
                crate::par::join(
                    || forward_part(&mut cf[0], gf, &mut dx),
                    || {
                        self.backward_dir(Dir::Reverse, &p[pd..], x, dy, r, gr, b, t);
                        // Into scratch, so the sum into dx has a fixed order.
                        if want_dx {
                            dx_gemm(&mut r.dx, false, &r.pre, &p[pd..]);
                        }
                    },
                );
                if let Some(d) = dx.as_deref_mut() {
                    for (o, &v) in d.iter_mut().zip(&cr[0].dx) {
                        *o += v;
                    }
                }
            }
            None => forward_part(&mut cf[0], gf, &mut dx),
        }
    }

    /// One direction's backward; leaves `d_pre` in `dc.pre` for the caller's
    /// input-gradient GEMM.
    #[allow(clippy::too_many_arguments)]
    fn backward_dir<T: Real>(
        &self,
        dir: Dir,
        p: &[T],
        x: &[T],
        dy: &[T],
        dc: &mut RnnDirCache<T>,
        g: &mut [T],
        b: usize,
        t: usize,
    ) {
        let (c, h) = (self.c_in, self.hidden);
        let (dw, col) = (self.out_dim(), if dir == Dir::Forward { 0 } else { h });
        let w = self.split_params(p);
        let gw = self.split_grads(g);
        // Walk the steps in the opposite order of forward; dh_rec carries the
        // recurrent part of dL/dh_t, i.e. d_pre_{next} W_hh (zero after the last
        // step). The pre-activations are not needed (tanh' = 1 - h^2), so their
        // buffer takes their gradient.
        dc.dh_rec.fill(T::ZERO);
        for step in (0..t).rev() {
            let ti = dir.time(step, t);
            let cur = dir.cur_slot(ti);
            for bi in 0..b {
                let yo = (bi * t + ti) * dw + col;
                let si = (bi * t + ti) * h;
                let at = (bi * (t + 1) + cur) * h;
                rnn_cell::backward(
                    &dc.h[at..at + h],
                    &dy[yo..yo + h],
                    &dc.dh_rec[bi * h..(bi + 1) * h],
                    &mut dc.pre[si..si + h],
                );
            }
            // pre_t = .. + h_prev W_hh^T, so dh_prev = d_pre_t W_hh. Not needed
            // after the first forward step (h_prev = h0 is a constant).
            if step > 0 {
                gemm(
                    MatMut::new(&mut dc.dh_rec, b, h),
                    false,
                    Mat::strided(&dc.pre[ti * h..], b, h, /* ld = */ t * h),
                    Op::N,
                    Mat::new(w.w_hh, h, h),
                    Op::N,
                    T::ONE,
                );
            }
        }
        let d_pre = &dc.pre;
        // dW_ih += d_pre^T x: one (H, B*T) x (B*T, C) GEMM over all steps.
        gemm(
            MatMut::new(gw.w_ih, h, c),
            true,
            Mat::new(d_pre, b * t, h),
            Op::T,
            Mat::new(x, b * t, c),
            Op::N,
            T::ONE,
        );
        // dW_hh += sum_t d_pre_t^T h_prev(t): one (H, T) x (T, H) GEMM per batch
        // row over its T consecutive h_prev slots (the zero slot adds nothing).
        for bi in 0..b {
            let hs = (bi * (t + 1) + dir.shift()) * h;
            gemm(
                MatMut::new(&mut *gw.w_hh, h, h),
                true,
                Mat::new(&d_pre[bi * t * h..(bi + 1) * t * h], t, h),
                Op::T,
                Mat::new(&dc.h[hs..hs + t * h], t, h),
                Op::N,
                T::ONE,
            );
        }
        // Both biases enter pre additively: db_ih = db_hh = sum over rows of d_pre.
        reduce::col_sum(d_pre, h, &mut dc.db);
        for ((a, b_), &s) in gw.b_ih.iter_mut().zip(gw.b_hh.iter_mut()).zip(&dc.db) {
            *a += s;
            *b_ += s;
        }
    }
}

/// Everything one direction saves in forward and uses as scratch in backward.
/// `h` is a shifted state buffer (see `src/nn/recurrent.rs`): `T+1` slots
/// per batch row, the zero start included.
#[derive(Clone, Debug)]
pub struct RnnDirCache<T> {
    /// (B, T, H): in forward the pre-activations (scratch: backward does not
    /// need them); in backward their gradient `d_pre`.
    pub pre: Vec<T>,
    /// (B, T+1, H) shifted hidden states (this direction's outputs).
    pub h: Vec<T>,
    /// (H, H) forward scratch: `W_hh` transposed.
    pub w_hh_t: Vec<T>,
    /// (B, H) backward: recurrent part of the gradient reaching `h_t`.
    pub dh_rec: Vec<T>,
    /// (H) backward: column sums of `d_pre` (the bias gradient).
    pub db: Vec<T>,
    /// (B, T, C) backward, reverse direction only (empty otherwise): its input
    /// gradient, kept apart so that the sum into `dx` has a fixed order.
    pub dx: Vec<T>,
}

/// Forward cache and backward scratch of an [`Rnn`] for one `(B, T)`:
/// allocated once, so forward and backward allocate nothing.
#[derive(Clone, Debug)]
pub struct RnnCache<T> {
    /// Batch size B it was allocated for.
    pub b: usize,
    /// Sequence length T it was allocated for.
    pub t: usize,
    hidden: usize,
    c_in: usize,
    /// One per direction: forward, then reverse.
    pub dirs: Vec<RnnDirCache<T>>,
}

impl<T: Real> RnnCache<T> {
    /// Allocates the cache of `rnn` for batches of `b` sequences of `t` steps.
    pub fn new(rnn: &Rnn, b: usize, t: usize) -> Self {
        let (c, h) = (rnn.c_in, rnn.hidden);
        let dirs = (0..rnn.directions())
            .map(|d| RnnDirCache {
                pre: vec![T::ZERO; b * t * h],
                h: vec![T::ZERO; b * (t + 1) * h],
                w_hh_t: vec![T::ZERO; h * h],
                dh_rec: vec![T::ZERO; b * h],
                db: vec![T::ZERO; h],
                dx: if d == 1 {
                    vec![T::ZERO; b * t * c]
                } else {
                    Vec::new()
                },
            })
            .collect();
        Self {
            b,
            t,
            hidden: h,
            c_in: c,
            dirs,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tensors_tile_the_range_with_pytorch_names() {
        let l = Rnn::new(36, 64, true, 7);
        let ts = l.tensors();
        let names: Vec<&str> = ts.iter().map(|(n, _, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "weight_ih_l0",
                "weight_hh_l0",
                "bias_ih_l0",
                "bias_hh_l0",
                "weight_ih_l0_reverse",
                "weight_hh_l0_reverse",
                "bias_ih_l0_reverse",
                "bias_hh_l0_reverse"
            ]
        );
        assert_eq!(ts[0].1, vec![64, 36]);
        assert_eq!(ts[1].1, vec![64, 64]);
        assert_eq!(ts[0].2.start, 7);
        for w in ts.windows(2) {
            assert_eq!(w[0].2.end, w[1].2.start);
        }
        assert_eq!(ts[7].2.end, l.range().end);
        // nn.RNN(36, 64, bidirectional=True): 2 * (64*36 + 64*64 + 2*64) = 13,056.
        assert_eq!(l.num_params(), 13_056);
    }
}
