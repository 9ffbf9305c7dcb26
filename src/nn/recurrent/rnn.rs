//! One Elman RNN layer with PyTorch `nn.RNN(c_in, hidden, nonlinearity="tanh",
//! batch_first=True, bidirectional=..)` semantics: sequence output, `h0 = 0`,
//! two bias vectors per direction.
//!
//! Per direction and time step (`W_ih` (H, C), `W_hh` (H, H)):
//! ```text
//! h_t = tanh(x_t W_ih^T + b_ih + h_prev W_hh^T + b_hh)
//! ```
//! Directions, parameter layout (`G = 1`) and API: [`super`], the core shared
//! with the LSTM and the GRU; this file is the RNN's [`Cell`].
//!
//! Cost structure: per direction, the input projection of all `B*T` rows is one
//! GEMM `(B*T, C) x (C, H)`; each step is one recurrent GEMM `(B, H) x (H, H)`
//! accumulated into the pre-activations, then `tanh`
//! (`fivebar_kernels::rnn_cell`). Backward runs the per-step recurrence (cell
//! backward and `dh_prev = d_pre W_hh`) and then the weight gradients in a few
//! big GEMMs over all steps.

use super::{transpose_into, Cell, Dir, DirCache, DirParams};
use crate::kernels::{gemm, rnn_cell, Mat, MatMut, Op};
use crate::Real;

kind_types!(
    /// The Elman RNN's gate math (`tanh`, one gate block).
    RnnCell,
    Rnn,
    RnnCache
);

/// What one RNN direction keeps besides the shifted hidden states (`tanh' =
/// 1 - h^2` needs nothing else).
#[derive(Clone, Debug)]
pub struct RnnState<T> {
    /// (B, T, H): in forward the pre-activations (scratch: backward does not
    /// need them); in backward their gradient `d_pre`.
    pub pre: Vec<T>,
    /// (H, H) forward scratch: `W_hh` transposed.
    pub w_hh_t: Vec<T>,
    /// (B, H) backward: recurrent part of the gradient reaching `h_t`.
    pub dh_rec: Vec<T>,
}

impl Cell for RnnCell {
    const NAME: &'static str = "rnn";
    const GATES: usize = 1;
    type State<T: Real> = RnnState<T>;

    fn state<T: Real>(_c_in: usize, hidden: usize, b: usize, t: usize) -> RnnState<T> {
        let h = hidden;
        RnnState {
            pre: vec![T::ZERO; b * t * h],
            w_hh_t: vec![T::ZERO; h * h],
            dh_rec: vec![T::ZERO; b * h],
        }
    }

    fn forward_dir<T: Real>(
        l: &Rnn,
        dir: Dir,
        w: &DirParams<&[T]>,
        x: &[T],
        dc: &mut DirCache<T, RnnState<T>>,
        b: usize,
        t: usize,
    ) {
        let (c, h) = (l.c_in, l.hidden);
        let DirCache { h: hs, cell: s, .. } = dc;
        // Input projection for all steps at once: pre = (b_ih + b_hh) + x W_ih^T.
        for row in s.pre.chunks_exact_mut(h) {
            for ((v, &bi), &bh) in row.iter_mut().zip(w.b_ih).zip(w.b_hh) {
                *v = bi + bh;
            }
        }
        gemm(
            MatMut::new(&mut s.pre, b * t, h),
            true,
            Mat::new(x, b * t, c),
            Op::N,
            Mat::new(w.w_ih, h, c),
            Op::T,
            T::ONE,
        );
        transpose_into(w.w_hh, h, h, &mut s.w_hh_t);
        for step in 0..t {
            let ti = dir.time(step, t);
            let (prev, cur) = (ti + dir.shift(), dir.cur_slot(ti));
            // pre_t += h_prev W_hh^T; skipped on the first step where h_prev = 0.
            if step > 0 {
                let out = MatMut::strided(&mut s.pre[ti * h..], b, h, /* ld = */ t * h);
                l.step_gemm(out, true, hs, prev, &s.w_hh_t, b, t);
            }
            for bi in 0..b {
                let si = (bi * t + ti) * h;
                let at = (bi * (t + 1) + cur) * h;
                rnn_cell::forward(&s.pre[si..si + h], &mut hs[at..at + h]);
            }
        }
    }

    /// Leaves `d_pre` in `pre` (the pre-activations are not needed: `tanh' =
    /// 1 - h^2`).
    fn backward_steps<T: Real>(
        l: &Rnn,
        dir: Dir,
        w: &DirParams<&[T]>,
        dy: &[T],
        dc: &mut DirCache<T, RnnState<T>>,
        b: usize,
        t: usize,
    ) {
        let h = l.hidden;
        let (dw, col) = l.out_columns(dir);
        let DirCache { h: hs, cell: s, .. } = dc;
        // Walk the steps in the opposite order of forward; dh_rec carries the
        // recurrent part of dL/dh_t, i.e. d_pre_{next} W_hh (zero after the last
        // step).
        s.dh_rec.fill(T::ZERO);
        for step in (0..t).rev() {
            let ti = dir.time(step, t);
            let cur = dir.cur_slot(ti);
            for bi in 0..b {
                let yo = (bi * t + ti) * dw + col;
                let si = (bi * t + ti) * h;
                let at = (bi * (t + 1) + cur) * h;
                rnn_cell::backward(
                    &hs[at..at + h],
                    &dy[yo..yo + h],
                    &s.dh_rec[bi * h..(bi + 1) * h],
                    &mut s.pre[si..si + h],
                );
            }
            // pre_t = .. + h_prev W_hh^T, so dh_prev = d_pre_t W_hh. Not needed
            // after the first forward step (h_prev = h0 is a constant).
            if step > 0 {
                l.dh_prev_gemm(&mut s.dh_rec, false, &s.pre, w.w_hh, ti, b, t);
            }
        }
    }

    fn d_in<T: Real>(s: &RnnState<T>) -> &[T] {
        &s.pre
    }
}
