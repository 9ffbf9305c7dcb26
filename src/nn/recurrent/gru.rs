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
//! GEMM) and then the weight gradients in a few big GEMMs over all steps.

use super::{prev_and_cur, transpose_into, Cell, DirCache, Pass};
use crate::kernels::{gemm, gru_cell, Mat, MatMut, Op};
use crate::Real;

kind_types!(
    /// The GRU's gate math (gates `r, z, n`; the recurrent part of `n` scaled by `r`).
    GruCell,
    Gru,
    GruCache
);

/// What one GRU direction keeps besides the core's buffers, whose gate rows
/// `(B, T, 3H)` `r z n` hold the input projection plus biases and then (after
/// the cell) the gate activations.
#[derive(Clone, Debug)]
pub struct GruState<T> {
    /// (B, T, H) the recurrent part of `n`: `h_prev W_hn^T + b_hn`.
    pub hn: Vec<T>,
    /// (B, 3H) forward scratch: one step's `h_prev W_hh^T`.
    pub hg: Vec<T>,
    /// (B, T, 3H) backward: gradient of the recurrent pre-activations.
    pub d_rec: Vec<T>,
}

impl Cell for GruCell {
    const NAME: &'static str = "gru";
    const GATES: usize = 3;
    type State<T: Real> = GruState<T>;

    fn state<T: Real>(_c_in: usize, hidden: usize, b: usize, t: usize) -> GruState<T> {
        let h = hidden;
        GruState {
            hn: vec![T::ZERO; b * t * h],
            hg: vec![T::ZERO; b * 3 * h],
            d_rec: vec![T::ZERO; b * t * 3 * h],
        }
    }

    fn forward_dir<T: Real>(pass: &Pass<'_, Self, T>, x: &[T], dc: &mut DirCache<T, GruState<T>>) {
        let (w, b, t) = (&pass.w, pass.b, pass.t);
        let (c, h, g3) = (pass.layer.c_in, pass.layer.hidden, 3 * pass.layer.hidden);
        let s = &mut dc.cell;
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
        transpose_into(w.w_hh, g3, h, &mut dc.pack);
        let b_hn = &w.b_hh[2 * h..];
        for st in pass.steps() {
            // hg = h_prev W_hh^T, zero on the first step where h_prev = 0.
            if st.step > 0 {
                pass.step_gemm(MatMut::new(&mut s.hg, b, g3), false, &dc.h, st, &dc.pack);
            } else {
                s.hg.fill(T::ZERO);
            }
            for bi in 0..b {
                let (r, row) = (pass.row(st, bi), pass.slot(bi, 0));
                let states = &mut dc.h[row..row + (t + 1) * h];
                let (h_prev, h_cur) = prev_and_cur(states, st.prev, st.cur, h);
                gru_cell::forward(
                    &mut dc.gates[r * g3..(r + 1) * g3],
                    &s.hg[bi * g3..(bi + 1) * g3],
                    b_hn,
                    h_prev,
                    &mut s.hn[r * h..(r + 1) * h],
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
        let (dw, col) = pass.out_columns();
        let s = &mut dc.cell;
        // Walk the steps in the opposite order of forward. dh_rec carries the
        // recurrent part of dL/dh_t (zero after the last step): the cell turns
        // it into its direct share of dL/dh_prev (dh_total z), and the GEMM adds
        // the share through W_hh.
        dc.dh_rec.fill(T::ZERO);
        for st in pass.steps().rev() {
            for bi in 0..pass.b {
                let (r, hp) = (pass.row(st, bi), pass.slot(bi, st.prev));
                let yo = r * dw + col;
                gru_cell::backward(
                    &dc.gates[r * g3..(r + 1) * g3],
                    &s.hn[r * h..(r + 1) * h],
                    &dc.h[hp..hp + h],
                    &dy[yo..yo + h],
                    &mut dc.dh_rec[bi * h..(bi + 1) * h],
                    &mut dc.d_in[r * g3..(r + 1) * g3],
                    &mut s.d_rec[r * g3..(r + 1) * g3],
                );
            }
            // hg_t = h_prev W_hh^T + b_hh, so dh_prev += d_rec_t W_hh.
            pass.dh_prev_gemm(&mut dc.dh_rec, true, &s.d_rec, st);
        }
    }

    fn d_rec<T: Real>(s: &GruState<T>) -> Option<&[T]> {
        Some(&s.d_rec)
    }
}
