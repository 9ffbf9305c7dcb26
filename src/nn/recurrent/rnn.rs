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
use crate::kernels::rnn_cell;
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

    fn forward_dir<T: Real>(pass: &Pass<'_, Self, T>, dc: &mut DirCache<T, ()>) {
        let h = pass.layer.hidden;
        transpose_into(pass.w.w_hh, h, h, &mut dc.pack);
        for st in pass.steps() {
            // pre_t += h_prev W_hh^T.
            pass.step_product(&mut dc.gates, true, &dc.h, st, &dc.pack);
            for bi in 0..pass.b {
                let (r, at) = (pass.row(st, bi), pass.slot(bi, st.cur));
                rnn_cell::forward(&dc.gates[r * h..(r + 1) * h], &mut dc.h[at..at + h]);
            }
        }
    }

    /// Fills `d_in = d_pre` from the hidden states alone (`tanh' = 1 - h^2`).
    fn backward_steps<T: Real>(pass: &Pass<'_, Self, T>, dy: &[T], dc: &mut DirCache<T, ()>) {
        let h = pass.layer.hidden;
        // pre_t = .. + h_prev W_hh^T, so dh_prev = d_pre_t W_hh.
        pass.backward_walk(dy, dc, false, |dc, st, bi, dy_t| {
            let (r, at) = (pass.row(st, bi), pass.slot(bi, st.cur));
            rnn_cell::backward(
                &dc.h[at..at + h],
                dy_t,
                &dc.dh_rec[bi * h..(bi + 1) * h],
                &mut dc.d_in[r * h..(r + 1) * h],
            );
        });
    }
}
