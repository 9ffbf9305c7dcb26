//! One LSTM layer with PyTorch `nn.LSTM(c_in, hidden, batch_first=True,
//! bidirectional=..)` semantics: sequence output, `h0 = c0 = 0`, gate order
//! `i, f, g, o`, two bias vectors per direction.
//!
//! Per direction and time step (`W_ih` (4H, C), `W_hh` (4H, H)):
//! ```text
//! pre_t = x_t W_ih^T + b_ih + h_prev W_hh^T + b_hh          (4H) = [i f g o]
//! i, f, o = sigmoid(.), g = tanh(.)
//! c_t = f * c_prev + i * g,   h_t = o * tanh(c_t)
//! ```
//! The forward direction walks `t = 0..T` with `h_prev = h_{t-1}`; the reverse
//! direction really walks `t = T-1` down to `0` with `h_prev = h_{t+1}`.
//! The output `y` is `(B, T, D*H)` (`D` = 1 or 2 directions): at each step the
//! forward `h_t` fills columns `[0, H)` and the reverse `h_t` columns `[H, 2H)`.
//!
//! Parameter layout in the flat buffer, from `offset`, per direction (forward
//! first, then reverse), each tensor row-major in PyTorch's own layout:
//! `weight_ih (4H, C)`, `weight_hh (4H, H)`, `bias_ih (4H)`, `bias_hh (4H)`.
//!
//! Cost structure (what makes it fast): per direction, the input projection of
//! all `B*T` rows is one GEMM `(B*T, C) x (C, 4H)`; each step is one recurrent
//! GEMM `(B, H) x (H, 4H)` plus the fused cell. Backward runs the per-step
//! recurrence (cell backward and `dh_prev = d_pre W_hh`) and then does the weight
//! gradients in a few big GEMMs over all steps. The two directions are
//! independent and run side by side via [`crate::par::join`]; each writes only
//! its own gradient range and cache, and their input gradients are summed in a
//! fixed order (forward, then reverse), so the bits do not depend on the thread
//! count.

use core::ops::Range;

use crate::kernels::{gemm, gemm_bias, lstm_cell, lstm_seq, reduce, AlignedVec, Mat, MatMut, Op};
use crate::Real;

/// Sizes of one (optionally bidirectional) LSTM layer and where its parameters
/// start in the model's flat parameter buffer. Holds no data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lstm {
    /// Input channels C.
    pub c_in: usize,
    /// Hidden units H per direction.
    pub hidden: usize,
    /// Two directions (output `2H` wide) instead of one.
    pub bidirectional: bool,
    /// Index of the first parameter (forward `weight_ih`) in the flat buffer.
    pub offset: usize,
}

/// Which way a direction walks through time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Dir {
    Forward,
    Reverse,
}

impl Dir {
    /// The time index of the `step`-th step this direction takes.
    #[inline]
    fn time(self, step: usize, t: usize) -> usize {
        match self {
            Dir::Forward => step,
            Dir::Reverse => t - 1 - step,
        }
    }
    /// `prev_slot(ti) = ti + shift`: where `h_prev`/`c_prev` of time `ti` sit in
    /// the shifted `(B, T+1, H)` state buffers (see [`LstmDirCache`]).
    #[inline]
    fn shift(self) -> usize {
        match self {
            Dir::Forward => 0,
            Dir::Reverse => 1,
        }
    }
    /// The slot holding the state of time `ti` itself.
    #[inline]
    fn cur_slot(self, ti: usize) -> usize {
        ti + 1 - self.shift()
    }
    /// The slot holding the state this direction starts from (kept zero).
    #[inline]
    fn zero_slot(self, t: usize) -> usize {
        match self {
            Dir::Forward => 0,
            Dir::Reverse => t,
        }
    }
}

/// Views of one direction's parameters (or gradients), PyTorch layout.
struct DirParams<S> {
    w_ih: S, // (4H, C)
    w_hh: S, // (4H, H)
    b_ih: S, // (4H)
    b_hh: S, // (4H)
}

impl Lstm {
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

    /// Parameters of one direction: `4H*C + 4H*H + 4H + 4H`.
    pub fn params_per_direction(&self) -> usize {
        let g4 = 4 * self.hidden;
        g4 * self.c_in + g4 * self.hidden + 2 * g4
    }

    /// Parameters of the whole layer (all directions).
    pub fn num_params(&self) -> usize {
        self.directions() * self.params_per_direction()
    }

    /// Range of the whole layer in the flat parameter buffer.
    pub fn range(&self) -> Range<usize> {
        self.offset..self.offset + self.num_params()
    }

    /// PyTorch's initialisation bound: every LSTM parameter is drawn from
    /// `U(-k, k)` with `k = 1 / sqrt(H)`.
    pub fn init_bound(&self) -> f64 {
        1.0 / (self.hidden as f64).sqrt()
    }

    /// The parameter tensors as `(name suffix, shape, range in the flat buffer)`
    /// with PyTorch's `state_dict` names (`weight_ih_l0`, ..., `bias_hh_l0_reverse`);
    /// the model prefixes its module name (`lstm.`).
    pub fn tensors(&self) -> Vec<(String, Vec<usize>, Range<usize>)> {
        let (c, h, g4) = (self.c_in, self.hidden, 4 * self.hidden);
        let mut out = Vec::with_capacity(4 * self.directions());
        let mut at = self.offset;
        for d in 0..self.directions() {
            let suffix = if d == 0 { "" } else { "_reverse" };
            for (name, shape) in [
                ("weight_ih_l0", vec![g4, c]),
                ("weight_hh_l0", vec![g4, h]),
                ("bias_ih_l0", vec![g4]),
                ("bias_hh_l0", vec![g4]),
            ] {
                let n: usize = shape.iter().product();
                out.push((format!("{name}{suffix}"), shape, at..at + n));
                at += n;
            }
        }
        out
    }

    fn split_params<'a, T>(&self, p: &'a [T]) -> DirParams<&'a [T]> {
        let (c, h, g4) = (self.c_in, self.hidden, 4 * self.hidden);
        let (w_ih, rest) = p.split_at(g4 * c);
        let (w_hh, rest) = rest.split_at(g4 * h);
        let (b_ih, b_hh) = rest.split_at(g4);
        DirParams {
            w_ih,
            w_hh,
            b_ih,
            b_hh,
        }
    }

    fn split_grads<'a, T>(&self, g: &'a mut [T]) -> DirParams<&'a mut [T]> {
        let (c, h, g4) = (self.c_in, self.hidden, 4 * self.hidden);
        let (w_ih, rest) = g.split_at_mut(g4 * c);
        let (w_hh, rest) = rest.split_at_mut(g4 * h);
        let (b_ih, b_hh) = rest.split_at_mut(g4);
        DirParams {
            w_ih,
            w_hh,
            b_ih,
            b_hh,
        }
    }

    /// Shape preconditions, checked once at the boundary: they are the caller's
    /// invariants (the model allocates everything from the same sizes).
    fn check<T>(&self, p: &[T], x: &[T], cache: &LstmCache<T>, b: usize, t: usize) {
        assert!(
            p.len() >= self.offset + self.num_params(),
            "lstm: parameter buffer has {} elements, layer needs {}..{}",
            p.len(),
            self.offset,
            self.offset + self.num_params()
        );
        assert_eq!(x.len(), b * t * self.c_in, "lstm: x must be (B, T, C)");
        assert!(
            cache.b == b
                && cache.t == t
                && cache.hidden == self.hidden
                && cache.c_in == self.c_in
                && cache.dirs.len() == self.directions(),
            "lstm: cache was allocated for another layer or (B, T)"
        );
    }

    /// Forward pass. `x` (B, T, C); assigns `y` (B, T, D*H) and fills `cache`
    /// with what [`Lstm::backward`] needs (gate activations, cell states,
    /// `tanh(c)`, hidden states).
    pub fn forward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        y: &mut [T],
        cache: &mut LstmCache<T>,
        b: usize,
        t: usize,
    ) {
        self.check(p, x, cache, b, t);
        let (h, dh) = (self.hidden, self.out_dim());
        assert_eq!(y.len(), b * t * dh, "lstm: y must be (B, T, D*H)");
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
            let dir = if d == 0 { Dir::Forward } else { Dir::Reverse };
            for bi in 0..b {
                for ti in 0..t {
                    let src = (bi * (t + 1) + dir.cur_slot(ti)) * h;
                    let dst = (bi * t + ti) * dh + d * h;
                    y[dst..dst + h].copy_from_slice(&dc.h[src..src + h]);
                }
            }
        }
    }

    fn forward_dir<T: Real>(
        &self,
        dir: Dir,
        p: &[T],
        x: &[T],
        dc: &mut LstmDirCache<T>,
        b: usize,
        t: usize,
    ) {
        let (c, h, g4) = (self.c_in, self.hidden, 4 * self.hidden);
        let w = self.split_params(p);
        // Input projection for all steps at once: pre = (b_ih + b_hh) + x W_ih^T.
        for ((r, &bi), &bh) in dc.bias.iter_mut().zip(w.b_ih).zip(w.b_hh) {
            *r = bi + bh;
        }
        gemm_bias(
            MatMut::new(&mut dc.gates, b * t, g4),
            &dc.bias,
            Mat::new(x, b * t, c),
            Op::N,
            Mat::new(w.w_ih, g4, c),
            Op::T,
        );
        let z = dir.zero_slot(t);
        for bi in 0..b {
            let at = (bi * (t + 1) + z) * h;
            dc.h[at..at + h].fill(T::ZERO);
            dc.c[at..at + h].fill(T::ZERO);
        }
        // The whole recurrence in one kernel call where the CPU has it (same
        // bits as the per-step loop below, see `kernels::lstm_seq`).
        let shape = lstm_seq::Shape {
            b,
            t,
            hidden: h,
            reverse: dir == Dir::Reverse,
        };
        if lstm_seq::forward(
            w.w_hh,
            &mut dc.pack,
            &mut dc.gates,
            &mut dc.c,
            &mut dc.h,
            &mut dc.tanh_c,
            shape,
        ) {
            return;
        }
        // W_hh^T (H, 4H) row-major, once per call: as the right operand of the
        // per-step GEMM this is the layout faer reads without repacking it at
        // each of the T steps (repacking W_hh was 20% of forward).
        let w_hh_t = &mut dc.pack[..h * g4];
        for (k, row) in w_hh_t.chunks_exact_mut(g4).enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = w.w_hh[j * h + k];
            }
        }
        for step in 0..t {
            let ti = dir.time(step, t);
            let (prev, cur) = (ti + dir.shift(), dir.cur_slot(ti));
            // pre_t += h_prev W_hh^T; skipped on the first step where h_prev = 0.
            if step > 0 {
                gemm(
                    MatMut::strided(&mut dc.gates[ti * g4..], b, g4, /* ld = */ t * g4),
                    true,
                    Mat::strided(&dc.h[prev * h..], b, h, /* ld = */ (t + 1) * h),
                    Op::N,
                    Mat::new(&dc.pack[..h * g4], h, g4),
                    Op::N,
                    T::ONE,
                );
            }
            for bi in 0..b {
                let row = bi * (t + 1) * h;
                let (c_prev, c_cur) = prev_and_cur(&mut dc.c[row..row + (t + 1) * h], prev, cur, h);
                let gi = (bi * t + ti) * g4;
                let si = (bi * t + ti) * h;
                lstm_cell::forward(
                    &mut dc.gates[gi..gi + g4],
                    c_prev,
                    c_cur,
                    &mut dc.tanh_c[si..si + h],
                    &mut dc.h[row + cur * h..row + (cur + 1) * h],
                );
            }
        }
    }

    /// Backward pass after [`Lstm::forward`] with the same `p`, `x` and `cache`.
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
        cache: &mut LstmCache<T>,
        g: &mut [T],
        mut dx: Option<&mut [T]>,
        b: usize,
        t: usize,
    ) {
        self.check(p, x, cache, b, t);
        let (c, g4) = (self.c_in, 4 * self.hidden);
        assert_eq!(
            dy.len(),
            b * t * self.out_dim(),
            "lstm: dy must be (B, T, D*H)"
        );
        assert_eq!(
            g.len(),
            p.len(),
            "lstm: grads must have the layout of params"
        );
        if let Some(d) = dx.as_deref() {
            assert_eq!(d.len(), x.len(), "lstm: dx must be (B, T, C)");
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
        // dx += d_pre W_ih: (B*T, 4H) x (4H, C).
        let dx_gemm = |out: &mut [T], acc: bool, d_pre: &[T], w: &[T]| {
            gemm(
                MatMut::new(out, b * t, c),
                acc,
                Mat::new(d_pre, b * t, g4),
                Op::N,
                Mat::new(&w[..g4 * c], g4, c),
                Op::N,
                T::ONE,
            )
        };
        let forward_part = |dc: &mut LstmDirCache<T>, gf: &mut [T], dx: &mut Option<&mut [T]>| {
            self.backward_dir(Dir::Forward, &p[..pd], x, dy, dc, gf, b, t);
            if let Some(d) = dx.as_deref_mut() {
                dx_gemm(d, true, &dc.d_pre, &p[..pd]);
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
                            dx_gemm(&mut r.dx, false, &r.d_pre, &p[pd..]);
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

    /// The per-step backward recurrence (what [`lstm_seq::backward`] does in one
    /// call on AVX-512 CPUs, with the same bits): fills `dc.d_pre`.
    fn backward_steps<T: Real>(
        &self,
        dir: Dir,
        w_hh: &[T],
        dy: &[T],
        dc: &mut LstmDirCache<T>,
        b: usize,
        t: usize,
    ) {
        let (h, g4) = (self.hidden, 4 * self.hidden);
        let (dw, col) = (self.out_dim(), if dir == Dir::Forward { 0 } else { h });
        // Walk the steps in the opposite order of forward. dc carries dL/dc_t
        // from the later step (zero after the last one); dh_rec carries the
        // recurrent part of dL/dh_t, i.e. d_pre_{next} W_hh.
        dc.dc.fill(T::ZERO);
        dc.dh_rec.fill(T::ZERO);
        for step in (0..t).rev() {
            let ti = dir.time(step, t);
            let prev = ti + dir.shift();
            for bi in 0..b {
                let dh = &mut dc.dh[bi * h..(bi + 1) * h];
                let yo = (bi * t + ti) * dw + col;
                for ((d, &a), &r) in dh
                    .iter_mut()
                    .zip(&dy[yo..yo + h])
                    .zip(&dc.dh_rec[bi * h..(bi + 1) * h])
                {
                    *d = a + r;
                }
                let gi = (bi * t + ti) * g4;
                let si = (bi * t + ti) * h;
                let ci = (bi * (t + 1) + prev) * h;
                lstm_cell::backward(
                    &dc.gates[gi..gi + g4],
                    &dc.c[ci..ci + h],
                    &dc.tanh_c[si..si + h],
                    dh,
                    &mut dc.dc[bi * h..(bi + 1) * h],
                    &mut dc.d_pre[gi..gi + g4],
                );
            }
            // pre_t = .. + h_prev W_hh^T, so dh_prev = d_pre_t W_hh. Not needed
            // after the first forward step (h_prev = h0 is a constant).
            if step > 0 {
                gemm(
                    MatMut::new(&mut dc.dh_rec, b, h),
                    false,
                    Mat::strided(&dc.d_pre[ti * g4..], b, g4, /* ld = */ t * g4),
                    Op::N,
                    Mat::new(w_hh, g4, h),
                    Op::N,
                    T::ONE,
                );
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn backward_dir<T: Real>(
        &self,
        dir: Dir,
        p: &[T],
        x: &[T],
        dy: &[T],
        dc: &mut LstmDirCache<T>,
        g: &mut [T],
        b: usize,
        t: usize,
    ) {
        let (c, h, g4) = (self.c_in, self.hidden, 4 * self.hidden);
        let (dw, col) = (self.out_dim(), if dir == Dir::Forward { 0 } else { h });
        let w = self.split_params(p);
        let gw = self.split_grads(g);
        let shape = lstm_seq::Shape {
            b,
            t,
            hidden: h,
            reverse: dir == Dir::Reverse,
        };
        let fused = lstm_seq::backward(
            w.w_hh,
            &mut dc.pack,
            &dc.gates,
            &dc.c,
            &dc.tanh_c,
            dy,
            (dw, col),
            &mut dc.dh,
            &mut dc.dh_rec,
            &mut dc.dc,
            &mut dc.d_pre,
            shape,
        );
        if !fused {
            self.backward_steps(dir, w.w_hh, dy, dc, b, t);
        }
        // dW_ih += d_pre^T x over all steps, computed transposed: dW_ih^T (C, 4H)
        // = x^T d_pre has rows 4H = 256 wide, where (4H, C) rows of C = 36 fill
        // only 36 of the 48 lanes of three vectors. Each element is the same
        // chain over the B*T rows either way, so the bits are those of the
        // direct product.
        gemm(
            MatMut::new(&mut dc.dw_ih_t, c, g4),
            false,
            Mat::new(x, b * t, c),
            Op::T,
            Mat::new(&dc.d_pre, b * t, g4),
            Op::N,
            T::ONE,
        );
        for (j, row) in gw.w_ih.chunks_exact_mut(c).enumerate() {
            for (k, v) in row.iter_mut().enumerate() {
                *v += dc.dw_ih_t[k * g4 + j];
            }
        }
        // dW_hh += sum_t d_pre_t^T h_prev(t): per batch row the h_prev of all
        // steps are T consecutive rows of the shifted state buffer, so this is one
        // (4H, T) x (T, H) GEMM per batch row (the zero slot contributes nothing).
        for bi in 0..b {
            let hs = (bi * (t + 1) + dir.shift()) * h;
            gemm(
                MatMut::new(&mut *gw.w_hh, g4, h),
                true,
                Mat::new(&dc.d_pre[bi * t * g4..(bi + 1) * t * g4], t, g4),
                Op::T,
                Mat::new(&dc.h[hs..hs + t * h], t, h),
                Op::N,
                T::ONE,
            );
        }
        // Both biases enter pre additively: db_ih = db_hh = sum over rows of d_pre.
        reduce::col_sum(&dc.d_pre, g4, &mut dc.db);
        for ((a, b_), &s) in gw.b_ih.iter_mut().zip(gw.b_hh.iter_mut()).zip(&dc.db) {
            *a += s;
            *b_ += s;
        }
    }
}

/// `(c_prev, c_cur)` slices of the `prev` and `cur` slots (H each, distinct) of
/// one batch row `(T+1, H)` of a shifted state buffer.
fn prev_and_cur<T>(row: &mut [T], prev: usize, cur: usize, h: usize) -> (&[T], &mut [T]) {
    if prev < cur {
        let (a, b) = row.split_at_mut(cur * h);
        (&a[prev * h..(prev + 1) * h], &mut b[..h])
    } else {
        let (a, b) = row.split_at_mut(prev * h);
        (&b[..h], &mut a[cur * h..(cur + 1) * h])
    }
}

/// Everything one direction saves in forward and uses as scratch in backward.
///
/// The state buffers `c` and `h` are *shifted*: each batch row has `T+1` slots
/// so that the state a step starts from is stored like any other. Forward
/// direction: slot 0 is `h0 = c0 = 0` and slot `t+1` holds time `t`, so
/// `prev(t) = t`. Reverse direction: slot `t` holds time `t` and slot `T` is the
/// zero start, so `prev(t) = t + 1`. Either way the `h_prev` of all steps of a
/// batch row are `T` consecutive rows, which makes `dW_hh` one GEMM per row.
#[derive(Clone, Debug)]
pub struct LstmDirCache<T> {
    /// (B, T, 4H) `i f g o`: input projection plus biases, then the
    /// recurrent term, then (after the cell) the gate activations.
    pub gates: AlignedVec<T>,
    /// (B, T+1, H) shifted cell states.
    pub c: Vec<T>,
    /// (B, T, H) `tanh(c_t)`.
    pub tanh_c: Vec<T>,
    /// (B, T+1, H) shifted hidden states (this direction's outputs).
    pub h: Vec<T>,
    /// Scratch for `W_hh` in the layout the recurrence streams: transposed
    /// `(H, 4H)` forward, as is `(4H, H)` backward; padded and aligned for the
    /// fused kernels (`kernels::lstm_seq`), dense for the per-step path.
    pub pack: Vec<T>,
    /// (B, T, 4H) backward: gradient of the gate pre-activations.
    pub d_pre: AlignedVec<T>,
    /// (B, H) backward: total gradient reaching `h_t` at the current step.
    pub dh: Vec<T>,
    /// (B, H) backward: recurrent part of the gradient reaching `h_t`.
    pub dh_rec: Vec<T>,
    /// (B, H) backward: gradient reaching `c_t`, then `c_prev`.
    pub dc: Vec<T>,
    /// (4H) forward: `b_ih + b_hh`, the row every step's pre-activation starts from.
    pub bias: Vec<T>,
    /// (4H) backward: column sums of `d_pre` (the bias gradient).
    pub db: Vec<T>,
    /// (C, 4H) backward: `dW_ih` transposed, before it is added to the gradient.
    pub dw_ih_t: Vec<T>,
    /// (B, T, C) backward, reverse direction only (empty otherwise): its input
    /// gradient, kept apart so that the sum into `dx` has a fixed order.
    pub dx: Vec<T>,
}

/// Forward cache and backward scratch of an [`Lstm`] for one `(B, T)`:
/// allocated once, so forward and backward allocate nothing.
#[derive(Clone, Debug)]
pub struct LstmCache<T> {
    /// Batch size B it was allocated for.
    pub b: usize,
    /// Sequence length T it was allocated for.
    pub t: usize,
    hidden: usize,
    c_in: usize,
    /// One per direction: forward, then reverse.
    pub dirs: Vec<LstmDirCache<T>>,
}

impl<T: Real> LstmCache<T> {
    /// Allocates the cache of `lstm` for batches of `b` sequences of `t` steps.
    pub fn new(lstm: &Lstm, b: usize, t: usize) -> Self {
        let (c, h) = (lstm.c_in, lstm.hidden);
        let dirs = (0..lstm.directions())
            .map(|d| LstmDirCache {
                gates: AlignedVec::zeroed(b * t * 4 * h),
                c: vec![T::ZERO; b * (t + 1) * h],
                tanh_c: vec![T::ZERO; b * t * h],
                h: vec![T::ZERO; b * (t + 1) * h],
                pack: vec![
                    T::ZERO;
                    lstm_seq::forward_pack_len(h).max(lstm_seq::backward_pack_len(h))
                ],
                d_pre: AlignedVec::zeroed(b * t * 4 * h),
                dh: vec![T::ZERO; b * h],
                dh_rec: vec![T::ZERO; b * h],
                dc: vec![T::ZERO; b * h],
                bias: vec![T::ZERO; 4 * h],
                db: vec![T::ZERO; 4 * h],
                dw_ih_t: vec![T::ZERO; c * 4 * h],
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
        let l = Lstm::new(36, 64, true, 100);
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
        assert_eq!(ts[0].1, vec![256, 36]);
        assert_eq!(ts[1].1, vec![256, 64]);
        assert_eq!(ts[0].2.start, 100);
        for w in ts.windows(2) {
            assert_eq!(w[0].2.end, w[1].2.start);
        }
        assert_eq!(ts[7].2.end, l.range().end);
        // The paper's BiLSTM: 2 * (256*36 + 256*64 + 2*256) = 52,224.
        assert_eq!(l.num_params(), 52_224);
    }
}
