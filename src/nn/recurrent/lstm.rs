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
//! Directions, parameter layout (`G = 4`) and API: [`super`], the core shared
//! with the GRU and the RNN; this file is the LSTM's [`Cell`].
//!
//! Cost structure (what makes it fast): per direction, the input projection of
//! all `B*T` rows is one GEMM `(B*T, C) x (C, 4H)`; each step is one recurrent
//! GEMM `(B, H) x (H, 4H)` plus the fused cell. Backward runs the per-step
//! recurrence (cell backward and `dh_prev = d_pre W_hh`) and then does the weight
//! gradients in a few big GEMMs over all steps. The whole recurrence is one
//! call of `kernels::lstm_seq` where the CPU has it, with the same bits as the
//! per-step loop here.

use super::{prev_and_cur, transpose_into, zero_start, Cell, Dir, DirCache, Pass};
use crate::kernels::{gemm, lstm_cell, lstm_seq, Mat, MatMut, Op};
use crate::Real;

kind_types!(
    /// The LSTM's gate math (gates `i, f, g, o`; cell state `c`).
    LstmCell,
    Lstm,
    LstmCache
);

/// What one LSTM direction keeps besides the core's buffers, whose gate rows
/// `(B, T, 4H)` `i f g o` hold the input projection plus biases, then the
/// recurrent term, then (after the cell) the gate activations. The cell
/// states `c` are shifted like `h` (see [`super`]): slot `prev(t)` holds
/// `c_prev` and the zero start is stored like any other slot.
#[derive(Clone, Debug)]
pub struct LstmState<T> {
    /// (B, T+1, H) shifted cell states.
    pub c: Vec<T>,
    /// (B, T, H) `tanh(c_t)`.
    pub tanh_c: Vec<T>,
    /// (B, H) backward: total gradient reaching `h_t` at the current step.
    pub dh: Vec<T>,
    /// (B, H) backward: gradient reaching `c_t`, then `c_prev`.
    pub dc: Vec<T>,
    /// (C, 4H) backward: `dW_ih` transposed, before it is added to the gradient.
    pub dw_ih_t: Vec<T>,
}

/// The pass as the fused kernels take it.
fn seq_shape<T>(pass: &Pass<'_, LstmCell, T>) -> lstm_seq::Shape {
    lstm_seq::Shape {
        b: pass.b,
        t: pass.t,
        hidden: pass.layer.hidden,
        reverse: pass.dir == Dir::Reverse,
    }
}

impl Cell for LstmCell {
    const NAME: &'static str = "lstm";
    const GATES: usize = 4;
    type State<T: Real> = LstmState<T>;

    fn state<T: Real>(c_in: usize, hidden: usize, b: usize, t: usize) -> LstmState<T> {
        let (c, h) = (c_in, hidden);
        LstmState {
            c: vec![T::ZERO; b * (t + 1) * h],
            tanh_c: vec![T::ZERO; b * t * h],
            dh: vec![T::ZERO; b * h],
            dc: vec![T::ZERO; b * h],
            dw_ih_t: vec![T::ZERO; c * 4 * h],
        }
    }

    /// `W_hh` in the layout the recurrence streams: transposed `(H, 4H)`
    /// forward, as is `(4H, H)` backward; padded and aligned for the fused
    /// kernels (`kernels::lstm_seq`), dense for the per-step path.
    fn pack_len(hidden: usize) -> usize {
        lstm_seq::forward_pack_len(hidden).max(lstm_seq::backward_pack_len(hidden))
    }

    fn forward_dir<T: Real>(pass: &Pass<'_, Self, T>, dc: &mut DirCache<T, LstmState<T>>) {
        let (w, b, t) = (&pass.w, pass.b, pass.t);
        let (h, g4) = (pass.layer.hidden, 4 * pass.layer.hidden);
        let s = &mut dc.cell;
        zero_start(&mut s.c, pass.dir, b, t, h);
        // The whole recurrence in one kernel call where the CPU has it (same
        // bits as the per-step loop below, see `kernels::lstm_seq`).
        if lstm_seq::forward(
            w.w_hh,
            &mut dc.pack,
            &mut dc.gates,
            &mut s.c,
            &mut dc.h,
            &mut s.tanh_c,
            seq_shape(pass),
        ) {
            return;
        }
        // W_hh^T (H, 4H) row-major, once per call: as the right operand of the
        // per-step GEMM this is the layout the GEMM reads without repacking it
        // at each of the T steps.
        transpose_into(w.w_hh, g4, h, &mut dc.pack[..h * g4]);
        let w_hh_t = &dc.pack[..h * g4];
        for st in pass.steps() {
            // pre_t += h_prev W_hh^T.
            pass.step_product(&mut dc.gates, true, &dc.h, st, w_hh_t);
            for bi in 0..b {
                let (r, row) = (pass.row(st, bi), pass.slot(bi, 0));
                let states = &mut s.c[row..row + (t + 1) * h];
                let (c_prev, c_cur) = prev_and_cur(states, st.prev, st.cur, h);
                let at = pass.slot(bi, st.cur);
                lstm_cell::forward(
                    &mut dc.gates[r * g4..(r + 1) * g4],
                    c_prev,
                    c_cur,
                    &mut s.tanh_c[r * h..(r + 1) * h],
                    &mut dc.h[at..at + h],
                );
            }
        }
    }

    /// The fused [`lstm_seq::backward`] where the CPU has it, else the per-step
    /// recurrence (same bits): fills `d_in`, the gradient of the gate
    /// pre-activations (`d_pre`).
    fn backward_steps<T: Real>(
        pass: &Pass<'_, Self, T>,
        dy: &[T],
        dc: &mut DirCache<T, LstmState<T>>,
    ) {
        let (h, g4) = (pass.layer.hidden, 4 * pass.layer.hidden);
        let s = &mut dc.cell;
        if lstm_seq::backward(
            pass.w.w_hh,
            &mut dc.pack,
            &dc.gates,
            &s.c,
            &s.tanh_c,
            dy,
            pass.out_columns(),
            &mut s.dh,
            &mut dc.dh_rec,
            &mut s.dc,
            &mut dc.d_in,
            seq_shape(pass),
        ) {
            return;
        }
        // dc carries dL/dc_t from the later step (zero after the last one);
        // pre_t = .. + h_prev W_hh^T, so dh_prev = d_pre_t W_hh.
        dc.cell.dc.fill(T::ZERO);
        pass.backward_walk(dy, dc, false, |dc, st, bi, dy_t| {
            let s = &mut dc.cell;
            let dh = &mut s.dh[bi * h..(bi + 1) * h];
            for ((d, &a), &rec) in dh
                .iter_mut()
                .zip(dy_t)
                .zip(&dc.dh_rec[bi * h..(bi + 1) * h])
            {
                *d = a + rec;
            }
            let (r, ci) = (pass.row(st, bi), pass.slot(bi, st.prev));
            lstm_cell::backward(
                &dc.gates[r * g4..(r + 1) * g4],
                &s.c[ci..ci + h],
                &s.tanh_c[r * h..(r + 1) * h],
                dh,
                &mut s.dc[bi * h..(bi + 1) * h],
                &mut dc.d_in[r * g4..(r + 1) * g4],
            );
        });
    }

    /// `dW_ih += d_pre^T x` over all steps, computed transposed: `dW_ih^T (C, 4H)
    /// = x^T d_pre` has rows 4H = 256 wide, where (4H, C) rows of C = 36 fill
    /// only 36 of the 48 lanes of three vectors. Each element is the same
    /// chain over the B*T rows either way, so the bits are those of the
    /// direct product.
    fn w_ih_grad<T: Real>(
        pass: &Pass<'_, Self, T>,
        x: &[T],
        dc: &mut DirCache<T, LstmState<T>>,
        dw_ih: &mut [T],
    ) {
        let (c, g4) = (pass.layer.c_in, 4 * pass.layer.hidden);
        let s = &mut dc.cell;
        gemm(
            MatMut::new(&mut s.dw_ih_t, c, g4),
            false,
            Mat::new(x, pass.b * pass.t, c),
            Op::T,
            Mat::new(&dc.d_in, pass.b * pass.t, g4),
            Op::N,
            T::ONE,
        );
        for (j, row) in dw_ih.chunks_exact_mut(c).enumerate() {
            for (k, v) in row.iter_mut().enumerate() {
                *v += s.dw_ih_t[k * g4 + j];
            }
        }
    }
}
