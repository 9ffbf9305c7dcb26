//! The recurrent core shared by the LSTM, the GRU and the Elman RNN: a layer's
//! shape ([`RecurrentLayer`]: `c_in`, `hidden`, directions, `offset`, and the
//! cell's gate count), its PyTorch tensors, the parameter split, the shape
//! checks, the buffers every kind has ([`DirCache`]), the input projection of
//! all steps, the walk through time ([`Pass`]), the two directions run side by
//! side and joined, the output interleave and the weight gradients that do not
//! depend on the gate math. What a kind computes per step is its [`Cell`]
//! (`lstm.rs`, `gru.rs`, `rnn.rs`): a new kind is one file implementing the
//! trait.
//!
//! PyTorch semantics for every kind (`batch_first=True`, sequence output,
//! zero initial state): the forward direction walks `t = 0..T` with
//! `h_prev = h_{t-1}`; the reverse direction really walks `t = T-1` down to `0`
//! with `h_prev = h_{t+1}`. The output `y` is `(B, T, D*H)` (`D` = 1 or 2
//! directions): at each step the forward `h_t` fills columns `[0, H)` and the
//! reverse `h_t` columns `[H, 2H)`.
//!
//! Parameter layout in the flat buffer, from `offset`, per direction (forward
//! first, then reverse), each tensor row-major in PyTorch's own layout, with
//! `G` the cell's gate blocks: `weight_ih (G H, C)`, `weight_hh (G H, H)`,
//! `bias_ih (G H)`, `bias_hh (G H)`.
//!
//! API: `RecurrentLayer::new(c_in, hidden, bidirectional, offset)` describes the
//! layer; `tensors()` gives the PyTorch names, shapes and ranges;
//! `RecurrentCache::new(&layer, b, t)` allocates everything a `(B, T)` batch
//! needs once; `forward(p, x, y, cache, b, t)` assigns `y`;
//! `backward(p, x, dy, cache, g, dx, b, t)` adds into `g` and `dx`.
//!
//! The two directions are independent and run side by side via
//! `par::join`; each writes only its own gradient range and cache, and
//! their input gradients are summed in a fixed order (forward, then reverse), so
//! the bits do not depend on the thread count.
//!
//! Shifted state buffer: each batch row has `T+1` slots of `H`, so that the state
//! a step starts from (`h0 = 0`) is stored like any other. Forward direction:
//! slot 0 is `h0` and slot `t+1` holds time `t`, so `prev(t) = t`. Reverse
//! direction: slot `t` holds time `t` and slot `T` is the zero start, so
//! `prev(t) = t + 1`. Either way the `h_prev` of all steps of a batch row are `T`
//! consecutive rows, which makes `dW_hh` one GEMM per batch row.

use core::fmt::Debug;
use core::marker::PhantomData;
use core::ops::Range;
use std::any::Any;

use crate::kernels::{gemm, gemm_bias, reduce, AlignedVec, Mat, MatMut, Op};
use crate::Real;

/// Declares a kind's marker type `$cell` (its [`Cell`] impl is the kind's
/// file) and the aliases `$layer` for its [`RecurrentLayer`] and `$cache` for
/// its [`RecurrentCache`].
macro_rules! kind_types {
    ($(#[$doc:meta])* $cell:ident, $layer:ident, $cache:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub struct $cell;

        #[doc = concat!("A layer of [`", stringify!($cell), "`]s: sizes and parameter offset.")]
        pub type $layer = super::RecurrentLayer<$cell>;

        #[doc = concat!("Forward cache and backward scratch of a [`", stringify!($layer), "`].")]
        pub type $cache<T> = super::RecurrentCache<$cell, T>;
    };
}

pub mod gru;
pub mod lstm;
pub mod rnn;

/// The gate math of one recurrent kind, plugged into [`RecurrentLayer`].
///
/// The core owns the buffers every kind has (see [`DirCache`]) and does what
/// does not depend on the gate math: the input projection of all steps into
/// the gate rows, the weight and bias gradients, `dx`; the cell keeps only its
/// own buffers in [`Cell::State`] and runs the recurrence. Backward leaves two
/// gradients: of the input-side pre-activations (`DirCache::d_in`, feeding
/// `W_ih`, `b_ih` and `dx`) and of the recurrent ones (`d_rec`, feeding `W_hh`
/// and `b_hh`); both are `(B, T, G H)` and the same buffer unless
/// [`Cell::SEPARATE_REC`].
pub trait Cell: Copy + Debug + PartialEq + Eq + Send + Sync + 'static {
    /// The PyTorch module name (`lstm`), which starts every panic message.
    const NAME: &'static str;
    /// Gate blocks G per direction: `weight_ih` is `(G H, C)`.
    const GATES: usize;
    /// Whether the recurrent pre-activations stay apart from the gate rows
    /// (the GRU scales part of them by a gate): then [`DirCache::rec`] holds
    /// each step's `h_prev W_hh^T` in forward and their gradient `d_rec` in
    /// backward, and `b_hh` gets its own column sum.
    const SEPARATE_REC: bool = false;

    /// What one direction keeps besides the core's buffers.
    type State<T: Real>: Clone + Debug + Send + Sync;

    /// Allocates one direction's state for `(B, T)` batches.
    fn state<T: Real>(c_in: usize, hidden: usize, b: usize, t: usize) -> Self::State<T>;

    /// Leading gate rows into which the input projection folds `b_hh` (it
    /// starts from `b_ih + b_hh` there, from `b_ih` after): all `G H` unless
    /// the cell adds the rest of `b_hh` itself.
    fn folded_hh_bias(hidden: usize) -> usize {
        Self::GATES * hidden
    }

    /// Length of [`DirCache::pack`]: `W_hh^T (H, G H)` unless the kind streams
    /// `W_hh` in another layout.
    fn pack_len(hidden: usize) -> usize {
        Self::GATES * hidden * hidden
    }

    /// One direction's recurrence in forward: fills `dc` (its gate rows, its
    /// state and the shifted hidden states `dc.h`) from the input projection
    /// the core has put into the gate rows and the zero slots it has cleared.
    fn forward_dir<T: Real>(pass: &Pass<'_, Self, T>, dc: &mut DirCache<T, Self::State<T>>);

    /// One direction's backward recurrence through time, from `dy (B, T, D*H)`:
    /// fills `dc.d_in` and, if [`Cell::SEPARATE_REC`], `dc.rec` with `d_rec`.
    fn backward_steps<T: Real>(
        pass: &Pass<'_, Self, T>,
        dy: &[T],
        dc: &mut DirCache<T, Self::State<T>>,
    );

    /// `dW_ih (G H, C) += d_in^T x`: one `(G H, B*T) x (B*T, C)` GEMM over all steps.
    fn w_ih_grad<T: Real>(
        pass: &Pass<'_, Self, T>,
        x: &[T],
        dc: &mut DirCache<T, Self::State<T>>,
        dw_ih: &mut [T],
    ) {
        let (c, gh, bt) = (pass.layer.c_in, pass.layer.gate_rows(), pass.b * pass.t);
        gemm(
            MatMut::new(dw_ih, gh, c),
            true,
            Mat::new(&dc.d_in, bt, gh),
            Op::T,
            Mat::new(x, bt, c),
            Op::N,
            T::ONE,
        );
    }
}

/// Sizes of one (optionally bidirectional) recurrent layer of cell kind `C` and
/// where its parameters start in the model's flat parameter buffer. Holds no data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecurrentLayer<C> {
    /// Input channels C.
    pub c_in: usize,
    /// Hidden units H per direction.
    pub hidden: usize,
    /// Two directions (output `2H` wide) instead of one.
    pub bidirectional: bool,
    /// Index of the first parameter (forward `weight_ih`) in the flat buffer.
    pub offset: usize,
    cell: PhantomData<C>,
}

/// Views of one direction's parameters (or gradients), PyTorch layout.
pub struct DirParams<S> {
    /// (G H, C)
    pub w_ih: S,
    /// (G H, H)
    pub w_hh: S,
    /// (G H)
    pub b_ih: S,
    /// (G H)
    pub b_hh: S,
}

/// One direction's pass over a `(B, T)` batch: what a [`Cell`] reads at every
/// step besides its buffers.
pub struct Pass<'a, C, T> {
    /// The layer.
    pub layer: &'a RecurrentLayer<C>,
    /// Which way the pass walks through time.
    pub dir: Dir,
    /// This direction's parameters.
    pub w: DirParams<&'a [T]>,
    /// Batch size B.
    pub b: usize,
    /// Sequence length T.
    pub t: usize,
}

impl<C: Cell, T: Real> Pass<'_, C, T> {
    /// The `T` steps in the order forward takes them (backward walks them
    /// `.rev()`).
    pub(crate) fn steps(&self) -> impl DoubleEndedIterator<Item = Step> {
        self.dir.steps(self.t)
    }

    /// Row of step `st`'s time of batch row `bi` in a `(B, T, ..)` buffer.
    #[inline]
    pub(crate) fn row(&self, st: Step, bi: usize) -> usize {
        bi * self.t + st.ti
    }

    /// Offset of `slot` of batch row `bi` in a shifted `(B, T+1, H)` buffer.
    #[inline]
    pub(crate) fn slot(&self, bi: usize, slot: usize) -> usize {
        (bi * (self.t + 1) + slot) * self.layer.hidden
    }

    /// `(row width, first column)` of this direction's share of `y` or `dy`
    /// `(B, T, D*H)`.
    pub(crate) fn out_columns(&self) -> (usize, usize) {
        let col = match self.dir {
            Dir::Forward => 0,
            Dir::Reverse => self.layer.hidden,
        };
        (self.layer.out_dim(), col)
    }

    /// One forward step's recurrent product `h_prev W_hh^T` (B, G H) into the
    /// rows of step `st`'s time of `out (B, T, G H)`: added if `acc`, else
    /// assigned. `h_prev` is the `st.prev` slot of every batch row of the
    /// shifted states `hs`, `w_hh_t` the transposed `W_hh (H, G H)`. At the
    /// first step `h_prev = 0`: nothing to add, zeros to assign.
    pub(crate) fn step_product(&self, out: &mut [T], acc: bool, hs: &[T], st: Step, w_hh_t: &[T]) {
        let (b, t, h, gh) = (self.b, self.t, self.layer.hidden, self.layer.gate_rows());
        if st.step == 0 {
            if !acc {
                for bi in 0..b {
                    let r = self.row(st, bi);
                    out[r * gh..(r + 1) * gh].fill(T::ZERO);
                }
            }
            return;
        }
        gemm(
            MatMut::strided(&mut out[st.ti * gh..], b, gh, /* ld = */ t * gh),
            acc,
            Mat::strided(&hs[st.prev * h..], b, h, /* ld = */ (t + 1) * h),
            Op::N,
            Mat::new(w_hh_t, h, gh),
            Op::N,
            T::ONE,
        );
    }

    /// The backward recurrence: the steps in the opposite order of forward,
    /// with `dc.dh_rec` (the recurrent part of `dL/dh_t`) zero after the last
    /// one. At each step `cell(dc, st, bi, dy_t)` runs the cell backward of
    /// every batch row `bi` (`dy_t` its `(H)` share of `dy (B, T, D*H)`), then
    /// `dh_rec (+)= d_rec_t W_hh` carries the gradient to the step before
    /// (added if `acc`: the cell has left its direct share of `dL/dh_prev`
    /// there).
    pub(crate) fn backward_walk<S>(
        &self,
        dy: &[T],
        dc: &mut DirCache<T, S>,
        acc: bool,
        mut cell: impl FnMut(&mut DirCache<T, S>, Step, usize, &[T]),
    ) {
        let h = self.layer.hidden;
        let (dw, col) = self.out_columns();
        dc.dh_rec.fill(T::ZERO);
        for st in self.steps().rev() {
            for bi in 0..self.b {
                let yo = self.row(st, bi) * dw + col;
                cell(dc, st, bi, &dy[yo..yo + h]);
            }
            let d_rec: &[T] = if C::SEPARATE_REC { &dc.rec } else { &dc.d_in };
            self.dh_prev_gemm(&mut dc.dh_rec, acc, d_rec, st);
        }
    }

    /// One backward step's share through `W_hh`: `dh (B, H) (+)= d_rec_t W_hh`,
    /// `d_rec_t` the rows of step `st`'s time of `d_rec (B, T, G H)`. Nothing
    /// at the first forward step: its `h_prev = h0` is a constant.
    pub(crate) fn dh_prev_gemm(&self, dh: &mut [T], acc: bool, d_rec: &[T], st: Step) {
        if st.step == 0 {
            return;
        }
        let (h, gh) = (self.layer.hidden, self.layer.gate_rows());
        gemm(
            MatMut::new(dh, self.b, h),
            acc,
            Mat::strided(
                &d_rec[st.ti * gh..],
                self.b,
                gh,
                /* ld = */ self.t * gh,
            ),
            Op::N,
            Mat::new(self.w.w_hh, gh, h),
            Op::N,
            T::ONE,
        );
    }
}

/// Everything one direction saves in forward and uses as scratch in backward:
/// the buffers every kind has, and the cell's own `cell`.
#[derive(Clone, Debug)]
pub struct DirCache<T, S> {
    /// (B, T+1, H) shifted hidden states (this direction's outputs).
    pub h: Vec<T>,
    /// (B, T, G H) the gate rows: input projection plus biases, then what the
    /// cell leaves there (the kind's docs say what).
    pub gates: AlignedVec<T>,
    /// (G H) forward: the row every step's gate rows start from (`b_ih`, plus
    /// `b_hh` where [`Cell::folded_hh_bias`]).
    pub bias: Vec<T>,
    /// (B, T, G H) if [`Cell::SEPARATE_REC`] (empty otherwise): forward, each
    /// step's recurrent product `h_prev W_hh^T`; backward, its gradient `d_rec`.
    pub rec: Vec<T>,
    /// ([`Cell::pack_len`]) scratch for `W_hh` in the layout the recurrence
    /// streams; `W_hh^T (H, G H)` for the per-step GEMM.
    pub pack: Vec<T>,
    /// (B, T, G H) backward: gradient of the input-side pre-activations.
    pub d_in: AlignedVec<T>,
    /// (B, H) backward: recurrent part of the gradient reaching `h_t`.
    pub dh_rec: Vec<T>,
    /// (G H) backward: column sums of `d_in` or `d_rec` (a bias gradient).
    pub db: Vec<T>,
    /// (B, T, C) backward, reverse direction only (empty otherwise): its input
    /// gradient, kept apart so that the sum into `dx` has a fixed order.
    pub dx: Vec<T>,
    /// The cell's own buffers.
    pub cell: S,
}

/// Forward cache and backward scratch of a [`RecurrentLayer`] for one `(B, T)`:
/// allocated once, so forward and backward allocate nothing.
#[derive(Clone, Debug)]
pub struct RecurrentCache<C: Cell, T: Real> {
    /// Batch size B it was allocated for.
    pub b: usize,
    /// Sequence length T it was allocated for.
    pub t: usize,
    hidden: usize,
    c_in: usize,
    /// One per direction: forward, then reverse.
    pub dirs: Vec<DirCache<T, C::State<T>>>,
}

impl<C: Cell, T: Real> RecurrentCache<C, T> {
    /// Allocates the cache of `layer` for batches of `b` sequences of `t` steps.
    pub fn new(layer: &RecurrentLayer<C>, b: usize, t: usize) -> Self {
        let (c, h, gh) = (layer.c_in, layer.hidden, layer.gate_rows());
        let dirs = (0..layer.directions())
            .map(|d| DirCache {
                h: vec![T::ZERO; b * (t + 1) * h],
                gates: AlignedVec::zeroed(b * t * gh),
                bias: vec![T::ZERO; gh],
                rec: if C::SEPARATE_REC {
                    vec![T::ZERO; b * t * gh]
                } else {
                    Vec::new()
                },
                pack: vec![T::ZERO; C::pack_len(h)],
                d_in: AlignedVec::zeroed(b * t * gh),
                dh_rec: vec![T::ZERO; b * h],
                db: vec![T::ZERO; gh],
                dx: if d == 1 {
                    vec![T::ZERO; b * t * c]
                } else {
                    Vec::new()
                },
                cell: C::state(c, h, b, t),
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

impl<C: Cell> RecurrentLayer<C> {
    /// A layer reading `c_in` channels with `hidden` units per direction whose
    /// parameters start at `offset`.
    pub fn new(c_in: usize, hidden: usize, bidirectional: bool, offset: usize) -> Self {
        Self {
            c_in,
            hidden,
            bidirectional,
            offset,
            cell: PhantomData,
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

    /// Rows of `weight_ih` and `weight_hh`: `G H`.
    pub(crate) fn gate_rows(&self) -> usize {
        C::GATES * self.hidden
    }

    /// Parameters of one direction: `G H*C + G H*H + G H + G H`.
    pub(crate) fn params_per_direction(&self) -> usize {
        let gh = self.gate_rows();
        gh * self.c_in + gh * self.hidden + 2 * gh
    }

    /// Parameters of the whole layer (all directions).
    pub fn num_params(&self) -> usize {
        self.directions() * self.params_per_direction()
    }

    /// Range of the whole layer in the flat parameter buffer.
    pub fn range(&self) -> Range<usize> {
        self.offset..self.offset + self.num_params()
    }

    /// PyTorch's initialisation bound: every parameter is drawn from
    /// `U(-k, k)` with `k = 1 / sqrt(H)`.
    pub fn init_bound(&self) -> f64 {
        1.0 / (self.hidden as f64).sqrt()
    }

    /// The parameter tensors as `(name suffix, shape, range in the flat buffer)`
    /// with PyTorch's `state_dict` names (`weight_ih_l0`, ..., `bias_hh_l0_reverse`);
    /// the model prefixes its module name (`lstm.`).
    pub fn tensors(&self) -> Vec<(String, Vec<usize>, Range<usize>)> {
        let (c, h, gh) = (self.c_in, self.hidden, self.gate_rows());
        let mut out = Vec::with_capacity(4 * self.directions());
        let mut at = self.offset;
        for d in 0..self.directions() {
            let suffix = if d == 0 { "" } else { "_reverse" };
            for (name, shape) in [
                ("weight_ih_l0", vec![gh, c]),
                ("weight_hh_l0", vec![gh, h]),
                ("bias_ih_l0", vec![gh]),
                ("bias_hh_l0", vec![gh]),
            ] {
                let n: usize = shape.iter().product();
                out.push((format!("{name}{suffix}"), shape, at..at + n));
                at += n;
            }
        }
        out
    }

    fn split_params<'a, T>(&self, p: &'a [T]) -> DirParams<&'a [T]> {
        let (c, h, gh) = (self.c_in, self.hidden, self.gate_rows());
        let (w_ih, rest) = p.split_at(gh * c);
        let (w_hh, rest) = rest.split_at(gh * h);
        let (b_ih, b_hh) = rest.split_at(gh);
        DirParams {
            w_ih,
            w_hh,
            b_ih,
            b_hh,
        }
    }

    fn split_grads<'a, T>(&self, g: &'a mut [T]) -> DirParams<&'a mut [T]> {
        let (c, h, gh) = (self.c_in, self.hidden, self.gate_rows());
        let (w_ih, rest) = g.split_at_mut(gh * c);
        let (w_hh, rest) = rest.split_at_mut(gh * h);
        let (b_ih, b_hh) = rest.split_at_mut(gh);
        DirParams {
            w_ih,
            w_hh,
            b_ih,
            b_hh,
        }
    }

    /// Shape preconditions, checked once at the boundary: they are the caller's
    /// invariants (the model allocates everything from the same sizes).
    fn check<T: Real>(&self, p: &[T], x: &[T], cache: &RecurrentCache<C, T>, b: usize, t: usize) {
        let name = C::NAME;
        assert!(
            p.len() >= self.offset + self.num_params(),
            "{name}: parameter buffer has {} elements, layer needs {}..{}",
            p.len(),
            self.offset,
            self.offset + self.num_params()
        );
        assert_eq!(x.len(), b * t * self.c_in, "{name}: x must be (B, T, C)");
        assert!(
            cache.b == b
                && cache.t == t
                && cache.hidden == self.hidden
                && cache.c_in == self.c_in
                && cache.dirs.len() == self.directions(),
            "{name}: cache was allocated for another layer or (B, T)"
        );
    }

    /// Forward pass. `x` (B, T, C); assigns `y` (B, T, D*H) and fills `cache`
    /// with what [`RecurrentLayer::backward`] needs.
    pub fn forward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        y: &mut [T],
        cache: &mut RecurrentCache<C, T>,
        b: usize,
        t: usize,
    ) {
        self.check(p, x, cache, b, t);
        assert_eq!(
            y.len(),
            b * t * self.out_dim(),
            "{}: y must be (B, T, D*H)",
            C::NAME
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
        dc: &mut DirCache<T, C::State<T>>,
        b: usize,
        t: usize,
    ) {
        zero_start(&mut dc.h, dir, b, t, self.hidden);
        let (c, gh) = (self.c_in, self.gate_rows());
        let w = self.split_params(p);
        // Input projection for all steps at once: gates = bias + x W_ih^T.
        let folded = C::folded_hh_bias(self.hidden);
        for (i, r) in dc.bias.iter_mut().enumerate() {
            *r = if i < folded {
                w.b_ih[i] + w.b_hh[i]
            } else {
                w.b_ih[i]
            };
        }
        gemm_bias(
            MatMut::new(&mut dc.gates, b * t, gh),
            &dc.bias,
            Mat::new(x, b * t, c),
            Op::N,
            Mat::new(w.w_ih, gh, c),
            Op::T,
        );
        let pass = Pass {
            layer: self,
            dir,
            w,
            b,
            t,
        };
        C::forward_dir(&pass, dc);
    }

    /// Backward pass after [`RecurrentLayer::forward`] with the same `p`, `x`
    /// and `cache`. `dy` (B, T, D*H) is the gradient of the loss w.r.t. `y`.
    ///
    /// Adds into `g` (same layout as `p`): `dW_ih += d_in^T x`,
    /// `dW_hh += sum_t d_rec_t^T h_prev`, `db_ih += sum d_in`,
    /// `db_hh += sum d_rec`; and, if given, `dx (B, T, C) += sum over directions
    /// of d_in W_ih` (forward direction first, then reverse), with `d_in` /
    /// `d_rec` the gradients of the input-side / recurrent pre-activations
    /// (see [`Cell`]). Uses `cache` as scratch.
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        dy: &[T],
        cache: &mut RecurrentCache<C, T>,
        g: &mut [T],
        mut dx: Option<&mut [T]>,
        b: usize,
        t: usize,
    ) {
        self.check(p, x, cache, b, t);
        let (c, gh) = (self.c_in, self.gate_rows());
        let name = C::NAME;
        assert_eq!(
            dy.len(),
            b * t * self.out_dim(),
            "{name}: dy must be (B, T, D*H)"
        );
        assert_eq!(
            g.len(),
            p.len(),
            "{name}: grads must have the layout of params"
        );
        if let Some(d) = dx.as_deref() {
            assert_eq!(d.len(), x.len(), "{name}: dx must be (B, T, C)");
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
        // dx += d_in W_ih: (B*T, G H) x (G H, C).
        let dx_gemm = |out: &mut [T], acc: bool, d_in: &[T], w: &[T]| {
            gemm(
                MatMut::new(out, b * t, c),
                acc,
                Mat::new(d_in, b * t, gh),
                Op::N,
                Mat::new(&w[..gh * c], gh, c),
                Op::N,
                T::ONE,
            )
        };
        let forward_part =
            |dc: &mut DirCache<T, C::State<T>>, gf: &mut [T], dx: &mut Option<&mut [T]>| {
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
        dc: &mut DirCache<T, C::State<T>>,
        g: &mut [T],
        b: usize,
        t: usize,
    ) {
        let (h, gh) = (self.hidden, self.gate_rows());
        let gw = self.split_grads(g);
        let pass = Pass {
            layer: self,
            dir,
            w: self.split_params(p),
            b,
            t,
        };
        C::backward_steps(&pass, dy, dc);
        C::w_ih_grad(&pass, x, dc, gw.w_ih);
        // dW_hh += sum_t d_rec_t^T h_prev(t): per batch row the h_prev of all
        // steps are T consecutive rows of the shifted state buffer, so this is one
        // (G H, T) x (T, H) GEMM per batch row (the zero slot contributes nothing).
        let d_rec: &[T] = if C::SEPARATE_REC { &dc.rec } else { &dc.d_in };
        for bi in 0..b {
            let hs = (bi * (t + 1) + dir.shift()) * h;
            gemm(
                MatMut::new(&mut *gw.w_hh, gh, h),
                true,
                Mat::new(&d_rec[bi * t * gh..(bi + 1) * t * gh], t, gh),
                Op::T,
                Mat::new(&dc.h[hs..hs + t * h], t, h),
                Op::N,
                T::ONE,
            );
        }
        // The biases enter the pre-activations additively: db_ih = sum d_in,
        // db_hh = sum d_rec (one column sum when they are the same).
        reduce::col_sum(&dc.d_in, gh, &mut dc.db);
        if C::SEPARATE_REC {
            for (a, &s) in gw.b_ih.iter_mut().zip(&dc.db) {
                *a += s;
            }
            reduce::col_sum(d_rec, gh, &mut dc.db);
            for (a, &s) in gw.b_hh.iter_mut().zip(&dc.db) {
                *a += s;
            }
        } else {
            for ((a, b_), &s) in gw.b_ih.iter_mut().zip(gw.b_hh.iter_mut()).zip(&dc.db) {
                *a += s;
                *b_ += s;
            }
        }
    }
}

/// A recurrent layer of any cell kind behind one object interface, so that a
/// model holds a stack of them without naming the kinds. Implemented by every
/// [`RecurrentLayer`]; the cache it makes is the layer's own
/// [`RecurrentCache`], which `forward` and `backward` expect back.
pub(crate) trait DynRecurrent<T: Real>: Debug + Send + Sync {
    /// `(name suffix as for layer 0, shape, range)` of every tensor.
    fn tensors(&self) -> Vec<(String, Vec<usize>, Range<usize>)>;
    /// Output width per time step: `D * H`.
    fn out_dim(&self) -> usize;
    /// Allocates the layer's cache for `(B, T)` batches.
    fn cache(&self, b: usize, t: usize) -> Box<dyn DynCache<T>>;
    /// [`RecurrentLayer::forward`].
    fn forward(
        &self,
        p: &[T],
        x: &[T],
        y: &mut [T],
        cache: &mut dyn DynCache<T>,
        b: usize,
        t: usize,
    );
    /// [`RecurrentLayer::backward`].
    #[allow(clippy::too_many_arguments)]
    fn backward(
        &self,
        p: &[T],
        x: &[T],
        dy: &[T],
        cache: &mut dyn DynCache<T>,
        g: &mut [T],
        dx: Option<&mut [T]>,
        b: usize,
        t: usize,
    );
}

/// The cache of a [`DynRecurrent`] layer, whatever its kind.
pub(crate) trait DynCache<T>: Debug + Send + Sync {
    /// A deep copy.
    fn boxed_clone(&self) -> Box<dyn DynCache<T>>;
    /// The concrete cache, for the layer that made it.
    fn as_any_mut(&mut self) -> &mut dyn Any;
}

impl<C: Cell, T: Real> DynCache<T> for RecurrentCache<C, T> {
    fn boxed_clone(&self) -> Box<dyn DynCache<T>> {
        Box::new(self.clone())
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
}

impl<T> Clone for Box<dyn DynCache<T>> {
    fn clone(&self) -> Self {
        self.boxed_clone()
    }
}

/// The concrete cache of `layer`.
fn own_cache<'a, C: Cell, T: Real>(
    _layer: &RecurrentLayer<C>,
    cache: &'a mut dyn DynCache<T>,
) -> &'a mut RecurrentCache<C, T> {
    cache
        .as_any_mut()
        .downcast_mut()
        .expect("a recurrent layer's cache is made by its own `cache`")
}

impl<C: Cell, T: Real> DynRecurrent<T> for RecurrentLayer<C> {
    fn tensors(&self) -> Vec<(String, Vec<usize>, Range<usize>)> {
        RecurrentLayer::tensors(self)
    }
    fn out_dim(&self) -> usize {
        RecurrentLayer::out_dim(self)
    }
    fn cache(&self, b: usize, t: usize) -> Box<dyn DynCache<T>> {
        Box::new(RecurrentCache::<C, T>::new(self, b, t))
    }
    fn forward(
        &self,
        p: &[T],
        x: &[T],
        y: &mut [T],
        cache: &mut dyn DynCache<T>,
        b: usize,
        t: usize,
    ) {
        RecurrentLayer::forward(self, p, x, y, own_cache(self, cache), b, t)
    }
    fn backward(
        &self,
        p: &[T],
        x: &[T],
        dy: &[T],
        cache: &mut dyn DynCache<T>,
        g: &mut [T],
        dx: Option<&mut [T]>,
        b: usize,
        t: usize,
    ) {
        RecurrentLayer::backward(self, p, x, dy, own_cache(self, cache), g, dx, b, t)
    }
}

/// Which way a direction walks through time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dir {
    Forward,
    Reverse,
}

impl Dir {
    /// Direction `d` of a layer: 0 forward, 1 reverse.
    pub fn of(d: usize) -> Self {
        if d == 0 {
            Dir::Forward
        } else {
            Dir::Reverse
        }
    }
    /// The time index of the `step`-th step this direction takes.
    #[inline]
    pub fn time(self, step: usize, t: usize) -> usize {
        match self {
            Dir::Forward => step,
            Dir::Reverse => t - 1 - step,
        }
    }
    /// `prev_slot(ti) = ti + shift`: where `h_prev` of time `ti` sits.
    #[inline]
    pub(crate) fn shift(self) -> usize {
        match self {
            Dir::Forward => 0,
            Dir::Reverse => 1,
        }
    }
    /// The slot holding the state of time `ti` itself.
    #[inline]
    pub(crate) fn cur_slot(self, ti: usize) -> usize {
        ti + 1 - self.shift()
    }
    /// The slot holding the state this direction starts from (kept zero).
    #[inline]
    pub(crate) fn zero_slot(self, t: usize) -> usize {
        match self {
            Dir::Forward => 0,
            Dir::Reverse => t,
        }
    }
}

/// One step of a direction's walk through time: the `step`-th step it takes
/// (counted from its start), at time `ti`, reading the state slot `prev` and
/// writing `cur` of the shifted buffers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Step {
    pub step: usize,
    pub ti: usize,
    pub prev: usize,
    pub cur: usize,
}

impl Dir {
    /// The `t` steps of this direction in the order forward takes them
    /// (backward walks them `.rev()`).
    pub(crate) fn steps(self, t: usize) -> impl DoubleEndedIterator<Item = Step> {
        (0..t).map(move |step| {
            let ti = self.time(step, t);
            Step {
                step,
                ti,
                prev: ti + self.shift(),
                cur: self.cur_slot(ti),
            }
        })
    }
}

/// `(h_prev, h_cur)` slices of the `prev` and `cur` slots (H each, distinct) of
/// one batch row `(T+1, H)` of a shifted state buffer.
pub(crate) fn prev_and_cur<T>(
    row: &mut [T],
    prev: usize,
    cur: usize,
    h: usize,
) -> (&[T], &mut [T]) {
    if prev < cur {
        let (a, b) = row.split_at_mut(cur * h);
        (&a[prev * h..(prev + 1) * h], &mut b[..h])
    } else {
        let (a, b) = row.split_at_mut(prev * h);
        (&b[..h], &mut a[cur * h..(cur + 1) * h])
    }
}

/// `out (cols, rows) = w^T` for a row-major `w (rows, cols)`: `W_hh^T` as the
/// right operand of the per-step GEMM, in the layout the small GEMM reads
/// without a copy at each of the T steps.
pub(crate) fn transpose_into<T: Real>(w: &[T], rows: usize, cols: usize, out: &mut [T]) {
    for (k, row) in out.chunks_exact_mut(rows).enumerate().take(cols) {
        for (j, v) in row.iter_mut().enumerate() {
            *v = w[j * cols + k];
        }
    }
}

/// Zeroes the slot each batch row of the shifted state buffer `s (B, T+1, H)`
/// starts direction `dir` from.
pub(crate) fn zero_start<T: Real>(s: &mut [T], dir: Dir, b: usize, t: usize, h: usize) {
    let z = dir.zero_slot(t);
    for bi in 0..b {
        let at = (bi * (t + 1) + z) * h;
        s[at..at + h].fill(T::ZERO);
    }
}

/// Copies direction `d`'s hidden states (shifted `(B, T+1, H)`) into its
/// columns `[d H, (d+1) H)` of `y (B, T, D*H)`.
pub(crate) fn write_output<T: Real>(
    states: &[T],
    d: usize,
    y: &mut [T],
    b: usize,
    t: usize,
    h: usize,
) {
    let dir = Dir::of(d);
    let dh = y.len() / (b * t);
    for bi in 0..b {
        for ti in 0..t {
            let src = (bi * (t + 1) + dir.cur_slot(ti)) * h;
            let dst = (bi * t + ti) * dh + d * h;
            y[dst..dst + h].copy_from_slice(&states[src..src + h]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_of_both_directions() {
        let t = 4;
        // Forward: starts from slot 0, time ti in slot ti + 1.
        assert_eq!(Dir::Forward.zero_slot(t), 0);
        assert_eq!((Dir::Forward.time(0, t), Dir::Forward.cur_slot(0)), (0, 1));
        // Reverse: starts from slot T, walks T-1 down to 0, time ti in slot ti.
        assert_eq!(Dir::Reverse.zero_slot(t), t);
        assert_eq!(Dir::Reverse.time(0, t), t - 1);
        assert_eq!(Dir::Reverse.time(t - 1, t), 0);
        for ti in 0..t {
            for dir in [Dir::Forward, Dir::Reverse] {
                let prev = ti + dir.shift();
                // The previous step's own slot is this step's prev slot.
                let step = (0..t).find(|&s| dir.time(s, t) == ti).unwrap();
                let expect_prev = if step == 0 {
                    dir.zero_slot(t)
                } else {
                    dir.cur_slot(dir.time(step - 1, t))
                };
                assert_eq!(prev, expect_prev, "{dir:?} t={ti}");
            }
        }
        // The walk names the same times and slots, in forward's order.
        for dir in [Dir::Forward, Dir::Reverse] {
            let walk: Vec<Step> = dir.steps(t).collect();
            assert_eq!(walk.len(), t);
            for (i, st) in walk.iter().enumerate() {
                assert_eq!((st.step, st.ti), (i, dir.time(i, t)));
                assert_eq!(
                    (st.prev, st.cur),
                    (st.ti + dir.shift(), dir.cur_slot(st.ti))
                );
            }
        }
    }

    /// PyTorch's names, shapes and counts for every kind: the tensors tile the
    /// layer's range from its offset.
    #[test]
    fn tensors_tile_the_range_with_pytorch_names() {
        fn case<C: Cell>(offset: usize, params_bi: usize, params_uni: usize) {
            let l = RecurrentLayer::<C>::new(36, 64, true, offset);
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
            let gh = C::GATES * 64;
            assert_eq!(ts[0].1, vec![gh, 36], "{}", C::NAME);
            assert_eq!(ts[1].1, vec![gh, 64]);
            assert_eq!(ts[2].1, vec![gh]);
            assert_eq!(ts[0].2.start, offset);
            for w in ts.windows(2) {
                assert_eq!(w[0].2.end, w[1].2.start);
            }
            assert_eq!(ts[7].2.end, l.range().end);
            assert_eq!(l.num_params(), params_bi);
            assert_eq!(
                RecurrentLayer::<C>::new(36, 64, false, 0).num_params(),
                params_uni
            );
        }
        // The paper's BiLSTM: 2 * (256*36 + 256*64 + 2*256) = 52,224.
        case::<lstm::LstmCell>(100, 52_224, 26_112);
        // nn.GRU(36, 64, bidirectional=True): 2 * (192*36 + 192*64 + 2*192) = 39,168.
        case::<gru::GruCell>(100, 39_168, 19_584);
        // nn.RNN(36, 64, bidirectional=True): 2 * (64*36 + 64*64 + 2*64) = 13,056.
        case::<rnn::RnnCell>(7, 13_056, 6_528);
    }

    #[test]
    fn transpose_into_transposes() {
        let w = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]; // (2, 3)
        let mut out = [0.0; 6];
        transpose_into(&w, 2, 3, &mut out);
        assert_eq!(out, [1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
    }
}
