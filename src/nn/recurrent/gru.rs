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
//! Directions, parameter layout (`G = 3`, rows `r | z | n`) and API: [`super`],
//! the core shared with the LSTM and the RNN; this file is the GRU's [`Cell`].
//!
//! Where it differs from the LSTM: the recurrent part of `n` is multiplied by `r`,
//! so it cannot be summed into the gate row before the cell. Each step's recurrent
//! product `h_prev W_hh^T` (all three gates) goes into its own `(B, 3H)` rows of the
//! core's `rec` buffer and the cell combines it (adding `b_hn` inside `r * (.)`);
//! `b_hr` and `b_hz` are folded into the input projection like the LSTM's biases.
//! In backward the gradient of the input-side pre-activations (`d_in`, feeding
//! `W_ih`, `b_ih`, `dx`) and of the recurrent ones (`d_rec`, feeding `W_hh`, `b_hh`,
//! `dh_prev`) differ in the `n` rows by the factor `r`, so both are kept (`d_rec`
//! over the recurrent products, which backward no longer needs).
//!
//! Cost structure: per direction, the input projection of all `B*T` rows is one
//! GEMM `(B*T, C) x (C, 3H)`; each step is one recurrent GEMM `(B, H) x (H, 3H)`
//! plus the fused cell (`fivebar_kernels::gru_cell`). Backward runs the per-step
//! recurrence (cell backward and `dh_prev += d_rec W_hh`, one `(B, 3H) x (3H, H)`
//! GEMM) and then the weight gradients in a few big GEMMs over all steps.

use super::{prev_and_cur, transpose_into, Cell, DirCache, Pass};
use crate::kernels::gru_cell;
use crate::Real;

kind_types!(
    /// The GRU's gate math (gates `r, z, n`; the recurrent part of `n` scaled by `r`).
    GruCell,
    Gru,
    GruCache
);

/// What one GRU direction keeps besides the core's buffers: its gate rows
/// `(B, T, 3H)` `r z n` hold the input projection plus biases and then (after
/// the cell) the gate activations; its `rec` each step's `h_prev W_hh^T`.
#[derive(Clone, Debug)]
pub struct GruState<T> {
    /// (B, T, H) the recurrent part of `n`: `h_prev W_hn^T + b_hn`.
    pub hn: Vec<T>,
}

impl Cell for GruCell {
    const NAME: &'static str = "gru";
    const GATES: usize = 3;
    const SEPARATE_REC: bool = true;
    type State<T: Real> = GruState<T>;

    fn state<T: Real>(_c_in: usize, hidden: usize, b: usize, t: usize) -> GruState<T> {
        GruState {
            hn: vec![T::ZERO; b * t * hidden],
        }
    }

    /// `b_hr` and `b_hz` enter r and z additively; `b_hn` is added in the
    /// cell, inside `r * (.)`.
    fn folded_hh_bias(hidden: usize) -> usize {
        2 * hidden
    }

    fn forward_dir<T: Real>(pass: &Pass<'_, Self, T>, dc: &mut DirCache<T, GruState<T>>) {
        let (t, h, g3) = (pass.t, pass.layer.hidden, 3 * pass.layer.hidden);
        transpose_into(pass.w.w_hh, g3, h, &mut dc.pack);
        let b_hn = &pass.w.b_hh[2 * h..];
        for st in pass.steps() {
            // hg_t = h_prev W_hh^T into the rec rows.
            pass.step_product(&mut dc.rec, false, &dc.h, st, &dc.pack);
            for bi in 0..pass.b {
                let (r, row) = (pass.row(st, bi), pass.slot(bi, 0));
                let states = &mut dc.h[row..row + (t + 1) * h];
                let (h_prev, h_cur) = prev_and_cur(states, st.prev, st.cur, h);
                gru_cell::forward(
                    &mut dc.gates[r * g3..(r + 1) * g3],
                    &dc.rec[r * g3..(r + 1) * g3],
                    b_hn,
                    h_prev,
                    &mut dc.cell.hn[r * h..(r + 1) * h],
                    h_cur,
                );
            }
        }
    }

    fn backward_steps<T: Real>(
        pass: &Pass<'_, Self, T>,
        dy: &[T],
        dc: &mut DirCache<T, GruState<T>>,
    ) {
        let (h, g3) = (pass.layer.hidden, 3 * pass.layer.hidden);
        // The cell turns dh_rec into its direct share of dL/dh_prev (dh_total
        // z); hg_t = h_prev W_hh^T + b_hh adds the share through W_hh.
        pass.backward_walk(dy, dc, true, |dc, st, bi, dy_t| {
            let (r, hp) = (pass.row(st, bi), pass.slot(bi, st.prev));
            gru_cell::backward(
                &dc.gates[r * g3..(r + 1) * g3],
                &dc.cell.hn[r * h..(r + 1) * h],
                &dc.h[hp..hp + h],
                dy_t,
                &mut dc.dh_rec[bi * h..(bi + 1) * h],
                &mut dc.d_in[r * g3..(r + 1) * g3],
                &mut dc.rec[r * g3..(r + 1) * g3],
            );
        });
    }
}
