//! One GRU layer with PyTorch `nn.GRU(c_in, hidden, batch_first=True,
//! bidirectional=..)` semantics: sequence output, `h0 = 0`, gate order
//! `r, z, n`, two bias vectors per direction.
//!
//! Per direction and time step (`W_ih` (3H, C), `W_hh` (3H, H), rows `r | z | n`):
//! ```text
//! xi = x_t W_ih^T + b_ih,   hg = h_prev W_hh^T + b_hh          (3H each)
//! r = sigmoid(xi_r + hg_r),  z = sigmoid(xi_z + hg_z)
//! n = tanh(xi_n + r * hg_n)                 (PyTorch: W_in x + b_in + r * (W_hn h + b_hn))
//! h_t = (1 - z) * n + z * h_prev
//! ```
//! The forward direction walks `t = 0..T` with `h_prev = h_{t-1}`; the reverse
//! direction really walks `t = T-1` down to `0` with `h_prev = h_{t+1}`.
//! The output `y` is `(B, T, D*H)` (`D` = 1 or 2 directions): at each step the
//! forward `h_t` fills columns `[0, H)` and the reverse `h_t` columns `[H, 2H)`.
//!
//! Parameter layout in the flat buffer, from `offset`, per direction (forward
//! first, then reverse), each tensor row-major in PyTorch's own layout:
//! `weight_ih (3H, C)`, `weight_hh (3H, H)`, `bias_ih (3H)`, `bias_hh (3H)`.
//!
//! API (the same shape as [`crate::nn::lstm::Lstm`], so a model swaps one for the
//! other): `Gru::new(c_in, hidden, bidirectional, offset)` describes the layer;
//! `tensors()` gives the PyTorch names, shapes and ranges; `GruCache::new(&gru, b, t)`
//! allocates everything a `(B, T)` batch needs once; `forward(p, x, y, cache, b, t)`
//! assigns `y`; `backward(p, x, dy, cache, g, dx, b, t)` adds into `g` and `dx`.
//!
//! Where it differs from the LSTM: the recurrent part of `n` is multiplied by `r`,
//! so it cannot be summed into the gate row before the cell. Each step's recurrent
//! product `h_prev W_hh^T` (all three gates) goes into its own `(B, 3H)` row and the
//! cell combines it (adding `b_hn` inside `r * (.)`); `b_hr` and `b_hz` are folded
//! into the input projection like the LSTM's biases. In backward the gradient of
//! the input-side pre-activations (`d_in`, feeding `W_ih`, `b_ih`, `dx`) and of the
//! recurrent ones (`d_rec`, feeding `W_hh`, `b_hh`, `dh_prev`) differ in the `n`
//! rows by the factor `r`, so both are kept.
//!
//! Cost structure: per direction, the input projection of all `B*T` rows is one
//! GEMM `(B*T, C) x (C, 3H)`; each step is one recurrent GEMM `(B, H) x (H, 3H)`
//! plus the fused cell (`fivebar_kernels::gru_cell`). Backward runs the per-step
//! recurrence (cell backward and `dh_prev += d_rec W_hh`, one `(B, 3H) x (3H, H)`
//! GEMM) and then the weight gradients in a few big GEMMs over all steps. The two
//! directions are independent and run side by side via [`crate::par::join`]; each
//! writes only its own gradient range and cache, and their input gradients are
//! summed in a fixed order (forward, then reverse), so the bits do not depend on
//! the thread count.

use core::ops::Range;

use super::recurrent::{prev_and_cur, transpose_into, write_output, Dir};
use crate::kernels::{gemm, gru_cell, reduce, Mat, MatMut, Op};
use crate::Real;

/// Sizes of one (optionally bidirectional) GRU layer and where its parameters
/// start in the model's flat parameter buffer. Holds no data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Gru {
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
    w_ih: S, // (3H, C)
    w_hh: S, // (3H, H)
    b_ih: S, // (3H)
    b_hh: S, // (3H)
}

impl Gru {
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

    /// Parameters of one direction: `3H*C + 3H*H + 3H + 3H`.
    pub fn params_per_direction(&self) -> usize {
        let g3 = 3 * self.hidden;
        g3 * self.c_in + g3 * self.hidden + 2 * g3
    }

    /// Parameters of the whole layer (all directions).
    pub fn num_params(&self) -> usize {
        self.directions() * self.params_per_direction()
    }

    /// Range of the whole layer in the flat parameter buffer.
    pub fn range(&self) -> Range<usize> {
        self.offset..self.offset + self.num_params()
    }

    /// PyTorch's initialisation bound: every GRU parameter is drawn from
    /// `U(-k, k)` with `k = 1 / sqrt(H)`.
    pub fn init_bound(&self) -> f64 {
        1.0 / (self.hidden as f64).sqrt()
    }

    /// The parameter tensors as `(name suffix, shape, range in the flat buffer)`
    /// with PyTorch's `state_dict` names (`weight_ih_l0`, ..., `bias_hh_l0_reverse`);
    /// the model prefixes its module name (`gru.`).
    pub fn tensors(&self) -> Vec<(String, Vec<usize>, Range<usize>)> {
        let (c, h, g3) = (self.c_in, self.hidden, 3 * self.hidden);
        let mut out = Vec::with_capacity(4 * self.directions());
        let mut at = self.offset;
        for d in 0..self.directions() {
            let suffix = if d == 0 { "" } else { "_reverse" };
            for (name, shape) in [
                ("weight_ih_l0", vec![g3, c]),
                ("weight_hh_l0", vec![g3, h]),
                ("bias_ih_l0", vec![g3]),
                ("bias_hh_l0", vec![g3]),
            ] {
                let n: usize = shape.iter().product();
                out.push((format!("{name}{suffix}"), shape, at..at + n));
                at += n;
            }
        }
        out
    }

    fn split_params<'a, T>(&self, p: &'a [T]) -> DirParams<&'a [T]> {
        let (c, h, g3) = (self.c_in, self.hidden, 3 * self.hidden);
        let (w_ih, rest) = p.split_at(g3 * c);
        let (w_hh, rest) = rest.split_at(g3 * h);
        let (b_ih, b_hh) = rest.split_at(g3);
        DirParams {
            w_ih,
            w_hh,
            b_ih,
            b_hh,
        }
    }

    fn split_grads<'a, T>(&self, g: &'a mut [T]) -> DirParams<&'a mut [T]> {
        let (c, h, g3) = (self.c_in, self.hidden, 3 * self.hidden);
        let (w_ih, rest) = g.split_at_mut(g3 * c);
        let (w_hh, rest) = rest.split_at_mut(g3 * h);
        let (b_ih, b_hh) = rest.split_at_mut(g3);
        DirParams {
            w_ih,
            w_hh,
            b_ih,
            b_hh,
        }
    }

    /// Shape preconditions, checked once at the boundary: they are the caller's
    /// invariants (the model allocates everything from the same sizes).
    fn check<T>(&self, p: &[T], x: &[T], cache: &GruCache<T>, b: usize, t: usize) {
        assert!(
            p.len() >= self.offset + self.num_params(),
            "gru: parameter buffer has {} elements, layer needs {}..{}",
            p.len(),
            self.offset,
            self.offset + self.num_params()
        );
        assert_eq!(x.len(), b * t * self.c_in, "gru: x must be (B, T, C)");
        assert!(
            cache.b == b
                && cache.t == t
                && cache.hidden == self.hidden
                && cache.c_in == self.c_in
                && cache.dirs.len() == self.directions(),
            "gru: cache was allocated for another layer or (B, T)"
        );
    }

    /// Forward pass. `x` (B, T, C); assigns `y` (B, T, D*H) and fills `cache`
    /// with what [`Gru::backward`] needs: the gate activations `r, z, n`, the
    /// recurrent part of `n` (`W_hn h_prev + b_hn`) and the hidden states.
    pub fn forward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        y: &mut [T],
        cache: &mut GruCache<T>,
        b: usize,
        t: usize,
    ) {
        self.check(p, x, cache, b, t);
        assert_eq!(
            y.len(),
            b * t * self.out_dim(),
            "gru: y must be (B, T, D*H)"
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
        // Interleave the directions into y: a cheap copy that lets each direction
        // own its state buffer while they run in parallel.
        for (d, dc) in cache.dirs.iter().enumerate() {
            write_output(&dc.h, d, y, b, t, self.hidden);
        }
    }

    fn forward_dir<T: Real>(
        &self,
        dir: Dir,
        p: &[T],
        x: &[T],
        dc: &mut GruDirCache<T>,
        b: usize,
        t: usize,
    ) {
        let (c, h, g3) = (self.c_in, self.hidden, 3 * self.hidden);
        let w = self.split_params(p);
        // Input projection for all steps at once: gates = x W_ih^T + b_ih, with
        // b_hr and b_hz folded in (they enter r and z additively); b_hn is added
        // in the cell, inside r * (.).
        for row in dc.gates.chunks_exact_mut(g3) {
            let (rz, n) = row.split_at_mut(2 * h);
            for ((v, &bi), &bh) in rz.iter_mut().zip(w.b_ih).zip(w.b_hh) {
                *v = bi + bh;
            }
            n.copy_from_slice(&w.b_ih[2 * h..]);
        }
        gemm(
            MatMut::new(&mut dc.gates, b * t, g3),
            true,
            Mat::new(x, b * t, c),
            Op::N,
            Mat::new(w.w_ih, g3, c),
            Op::T,
            T::ONE,
        );
        transpose_into(w.w_hh, g3, h, &mut dc.w_hh_t);
        let b_hn = &w.b_hh[2 * h..];
        let z = dir.zero_slot(t);
        for bi in 0..b {
            let at = (bi * (t + 1) + z) * h;
            dc.h[at..at + h].fill(T::ZERO);
        }
        for step in 0..t {
            let ti = dir.time(step, t);
            let (prev, cur) = (ti + dir.shift(), dir.cur_slot(ti));
            // hg = h_prev W_hh^T, zero on the first step where h_prev = 0.
            if step > 0 {
                gemm(
                    MatMut::new(&mut dc.hg, b, g3),
                    false,
                    Mat::strided(&dc.h[prev * h..], b, h, /* ld = */ (t + 1) * h),
                    Op::N,
                    Mat::new(&dc.w_hh_t, h, g3),
                    Op::N,
                    T::ONE,
                );
            } else {
                dc.hg.fill(T::ZERO);
            }
            for bi in 0..b {
                let row = bi * (t + 1) * h;
                let (h_prev, h_cur) = prev_and_cur(&mut dc.h[row..row + (t + 1) * h], prev, cur, h);
                let gi = (bi * t + ti) * g3;
                let si = (bi * t + ti) * h;
                gru_cell::forward(
                    &mut dc.gates[gi..gi + g3],
                    &dc.hg[bi * g3..(bi + 1) * g3],
                    b_hn,
                    h_prev,
                    &mut dc.hn[si..si + h],
                    h_cur,
                );
            }
        }
    }

    /// Backward pass after [`Gru::forward`] with the same `p`, `x` and `cache`.
    /// `dy` (B, T, D*H) is the gradient of the loss w.r.t. `y`.
    ///
    /// Adds into `g` (same layout as `p`), with `d_in` / `d_rec` the gradients of
    /// the input-side / recurrent pre-activations (`xi`, `hg` in the module docs):
    /// `dW_ih += d_in^T x`, `db_ih += sum d_in`, `dW_hh += sum_t d_rec_t^T h_prev`,
    /// `db_hh += sum d_rec`; and, if given, `dx (B, T, C) += sum over directions of
    /// d_in W_ih` (forward direction first, then reverse). Uses `cache` as scratch.
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        dy: &[T],
        cache: &mut GruCache<T>,
        g: &mut [T],
        mut dx: Option<&mut [T]>,
        b: usize,
        t: usize,
    ) {
        self.check(p, x, cache, b, t);
        let (c, g3) = (self.c_in, 3 * self.hidden);
        assert_eq!(
            dy.len(),
            b * t * self.out_dim(),
            "gru: dy must be (B, T, D*H)"
        );
        assert_eq!(
            g.len(),
            p.len(),
            "gru: grads must have the layout of params"
        );
        if let Some(d) = dx.as_deref() {
            assert_eq!(d.len(), x.len(), "gru: dx must be (B, T, C)");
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
        // dx += d_in W_ih: (B*T, 3H) x (3H, C).
        let dx_gemm = |out: &mut [T], acc: bool, d_in: &[T], w: &[T]| {
            gemm(
                MatMut::new(out, b * t, c),
                acc,
                Mat::new(d_in, b * t, g3),
                Op::N,
                Mat::new(&w[..g3 * c], g3, c),
                Op::N,
                T::ONE,
            )
        };
        let forward_part = |dc: &mut GruDirCache<T>, gf: &mut [T], dx: &mut Option<&mut [T]>| {
            self.backward_dir(Dir::Forward, &p[..pd], x, dy, dc, gf, b, t);
            if let Some(d) = dx.as_deref_mut() {
                dx_gemm(d, true, &dc.d_in, &p[..pd]);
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
                            dx_gemm(&mut r.dx, false, &r.d_in, &p[pd..]);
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

    #[allow(clippy::too_many_arguments)]
    fn backward_dir<T: Real>(
        &self,
        dir: Dir,
        p: &[T],
        x: &[T],
        dy: &[T],
        dc: &mut GruDirCache<T>,
        g: &mut [T],
        b: usize,
        t: usize,
    ) {
        let (c, h, g3) = (self.c_in, self.hidden, 3 * self.hidden);
        let (dw, col) = (self.out_dim(), if dir == Dir::Forward { 0 } else { h });
        let w = self.split_params(p);
        let gw = self.split_grads(g);
        // Walk the steps in the opposite order of forward. dh carries the
        // recurrent part of dL/dh_t (zero after the last step): the cell turns
        // it into its direct share of dL/dh_prev (dh_total z), and the GEMM adds
        // the share through W_hh.
        dc.dh.fill(T::ZERO);
        for step in (0..t).rev() {
            let ti = dir.time(step, t);
            let prev = ti + dir.shift();
            for bi in 0..b {
                let yo = (bi * t + ti) * dw + col;
                let gi = (bi * t + ti) * g3;
                let si = (bi * t + ti) * h;
                let hp = (bi * (t + 1) + prev) * h;
                gru_cell::backward(
                    &dc.gates[gi..gi + g3],
                    &dc.hn[si..si + h],
                    &dc.h[hp..hp + h],
                    &dy[yo..yo + h],
                    &mut dc.dh[bi * h..(bi + 1) * h],
                    &mut dc.d_in[gi..gi + g3],
                    &mut dc.d_rec[gi..gi + g3],
                );
            }
            // hg_t = h_prev W_hh^T + b_hh, so dh_prev += d_rec_t W_hh. Not needed
            // after the first forward step (h_prev = h0 is a constant).
            if step > 0 {
                gemm(
                    MatMut::new(&mut dc.dh, b, h),
                    true,
                    Mat::strided(&dc.d_rec[ti * g3..], b, g3, /* ld = */ t * g3),
                    Op::N,
                    Mat::new(w.w_hh, g3, h),
                    Op::N,
                    T::ONE,
                );
            }
        }
        // dW_ih += d_in^T x: one (3H, B*T) x (B*T, C) GEMM over all steps.
        gemm(
            MatMut::new(gw.w_ih, g3, c),
            true,
            Mat::new(&dc.d_in, b * t, g3),
            Op::T,
            Mat::new(x, b * t, c),
            Op::N,
            T::ONE,
        );
        // dW_hh += sum_t d_rec_t^T h_prev(t): per batch row the h_prev of all
        // steps are T consecutive rows of the shifted state buffer, so this is one
        // (3H, T) x (T, H) GEMM per batch row (the zero slot contributes nothing).
        for bi in 0..b {
            let hs = (bi * (t + 1) + dir.shift()) * h;
            gemm(
                MatMut::new(&mut *gw.w_hh, g3, h),
                true,
                Mat::new(&dc.d_rec[bi * t * g3..(bi + 1) * t * g3], t, g3),
                Op::T,
                Mat::new(&dc.h[hs..hs + t * h], t, h),
                Op::N,
                T::ONE,
            );
        }
        // The biases enter xi and hg additively: db_ih = sum d_in, db_hh = sum d_rec.
        reduce::col_sum(&dc.d_in, g3, &mut dc.db);
        for (a, &s) in gw.b_ih.iter_mut().zip(&dc.db) {
            *a += s;
        }
        reduce::col_sum(&dc.d_rec, g3, &mut dc.db);
        for (a, &s) in gw.b_hh.iter_mut().zip(&dc.db) {
            *a += s;
        }
    }
}

/// Everything one direction saves in forward and uses as scratch in backward.
/// `h` is a shifted state buffer (see `src/nn/recurrent.rs`): `T+1` slots
/// per batch row, the zero start included.
#[derive(Clone, Debug)]
pub struct GruDirCache<T> {
    /// (B, T, 3H) `r z n`: input projection plus biases, then (after the
    /// cell) the gate activations.
    pub gates: Vec<T>,
    /// (B, T, H) the recurrent part of `n`: `h_prev W_hn^T + b_hn`.
    pub hn: Vec<T>,
    /// (B, T+1, H) shifted hidden states (this direction's outputs).
    pub h: Vec<T>,
    /// (H, 3H) forward scratch: `W_hh` transposed.
    pub w_hh_t: Vec<T>,
    /// (B, 3H) forward scratch: one step's `h_prev W_hh^T`.
    pub hg: Vec<T>,
    /// (B, T, 3H) backward: gradient of the input-side pre-activations.
    pub d_in: Vec<T>,
    /// (B, T, 3H) backward: gradient of the recurrent pre-activations.
    pub d_rec: Vec<T>,
    /// (B, H) backward: recurrent part of the gradient reaching `h_t`.
    pub dh: Vec<T>,
    /// (3H) backward: column sums of `d_in` or `d_rec` (a bias gradient).
    pub db: Vec<T>,
    /// (B, T, C) backward, reverse direction only (empty otherwise): its input
    /// gradient, kept apart so that the sum into `dx` has a fixed order.
    pub dx: Vec<T>,
}

/// Forward cache and backward scratch of a [`Gru`] for one `(B, T)`:
/// allocated once, so forward and backward allocate nothing.
#[derive(Clone, Debug)]
pub struct GruCache<T> {
    /// Batch size B it was allocated for.
    pub b: usize,
    /// Sequence length T it was allocated for.
    pub t: usize,
    hidden: usize,
    c_in: usize,
    /// One per direction: forward, then reverse.
    pub dirs: Vec<GruDirCache<T>>,
}

impl<T: Real> GruCache<T> {
    /// Allocates the cache of `gru` for batches of `b` sequences of `t` steps.
    pub fn new(gru: &Gru, b: usize, t: usize) -> Self {
        let (c, h) = (gru.c_in, gru.hidden);
        let dirs = (0..gru.directions())
            .map(|d| GruDirCache {
                gates: vec![T::ZERO; b * t * 3 * h],
                hn: vec![T::ZERO; b * t * h],
                h: vec![T::ZERO; b * (t + 1) * h],
                w_hh_t: vec![T::ZERO; 3 * h * h],
                hg: vec![T::ZERO; b * 3 * h],
                d_in: vec![T::ZERO; b * t * 3 * h],
                d_rec: vec![T::ZERO; b * t * 3 * h],
                dh: vec![T::ZERO; b * h],
                db: vec![T::ZERO; 3 * h],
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
        let l = Gru::new(36, 64, true, 100);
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
        assert_eq!(ts[0].1, vec![192, 36]);
        assert_eq!(ts[1].1, vec![192, 64]);
        assert_eq!(ts[2].1, vec![192]);
        assert_eq!(ts[0].2.start, 100);
        for w in ts.windows(2) {
            assert_eq!(w[0].2.end, w[1].2.start);
        }
        assert_eq!(ts[7].2.end, l.range().end);
        // nn.GRU(36, 64, bidirectional=True): 2 * (192*36 + 192*64 + 2*192) = 39,168.
        assert_eq!(l.num_params(), 39_168);
        assert_eq!(Gru::new(36, 64, false, 0).num_params(), 19_584);
    }
}
