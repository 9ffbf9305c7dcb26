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

use super::{transpose_into, Cell, DirCache, Pass};
use crate::kernels::{gemm, rnn_cell, Mat, MatMut, Op};
use crate::Real;

kind_types!(
    /// The Elman RNN's gate math (`tanh`, one gate block).
    RnnCell,
    Rnn,
    RnnCache
);

/// The RNN keeps nothing besides the core's buffers: `tanh' = 1 - h^2` needs
/// only the hidden states, and its gate rows (`G = 1`) are the
/// pre-activations, forward scratch that backward does not read.
impl Cell for RnnCell {
    const NAME: &'static str = "rnn";
    const GATES: usize = 1;
    type State<T: Real> = ();

    fn state<T: Real>(_c_in: usize, _hidden: usize, _b: usize, _t: usize) {}

    fn forward_dir<T: Real>(pass: &Pass<'_, Self, T>, x: &[T], dc: &mut DirCache<T, ()>) {
        let (w, b, t) = (&pass.w, pass.b, pass.t);
        let (c, h) = (pass.layer.c_in, pass.layer.hidden);
        // Input projection for all steps at once: pre = (b_ih + b_hh) + x W_ih^T.
        for row in dc.gates.chunks_exact_mut(h) {
            for ((v, &bi), &bh) in row.iter_mut().zip(w.b_ih).zip(w.b_hh) {
                *v = bi + bh;
            }
        }
        gemm(
            MatMut::new(&mut dc.gates, b * t, h),
            true,
            Mat::new(x, b * t, c),
            Op::N,
            Mat::new(w.w_ih, h, c),
            Op::T,
            T::ONE,
        );
        transpose_into(w.w_hh, h, h, &mut dc.pack);
        for st in pass.steps() {
            pass.add_step_product(&mut dc.gates, &dc.h, st, &dc.pack);
            for bi in 0..b {
                let (r, at) = (pass.row(st, bi), pass.slot(bi, st.cur));
                rnn_cell::forward(&dc.gates[r * h..(r + 1) * h], &mut dc.h[at..at + h]);
            }
        }
    }

    /// Fills `d_in = d_pre` from the hidden states alone (`tanh' = 1 - h^2`).
    fn backward_steps<T: Real>(pass: &Pass<'_, Self, T>, dy: &[T], dc: &mut DirCache<T, ()>) {
        let h = pass.layer.hidden;
        let (dw, col) = pass.out_columns();
        // Walk the steps in the opposite order of forward; dh_rec carries the
        // recurrent part of dL/dh_t, i.e. d_pre_{next} W_hh (zero after the last
        // step).
        dc.dh_rec.fill(T::ZERO);
        for st in pass.steps().rev() {
            for bi in 0..pass.b {
                let (r, at) = (pass.row(st, bi), pass.slot(bi, st.cur));
                let yo = r * dw + col;
                rnn_cell::backward(
                    &dc.h[at..at + h],
                    &dy[yo..yo + h],
                    &dc.dh_rec[bi * h..(bi + 1) * h],
                    &mut dc.d_in[r * h..(r + 1) * h],
                );
            }
            // pre_t = .. + h_prev W_hh^T, so dh_prev = d_pre_t W_hh.
            pass.dh_prev_gemm(&mut dc.dh_rec, false, &dc.d_in, st);
        }
    }
}
