//! What the GRU and the Elman RNN share: how a direction walks through time and
//! where its states sit in the shifted `(B, T+1, H)` state buffer.
//!
//! Shifted state buffer: each batch row has `T+1` slots of `H`, so that the state
//! a step starts from (`h0 = 0`) is stored like any other. Forward direction:
//! slot 0 is `h0` and slot `t+1` holds time `t`, so `prev(t) = t`. Reverse
//! direction: slot `t` holds time `t` and slot `T` is the zero start, so
//! `prev(t) = t + 1`. Either way the `h_prev` of all steps of a batch row are `T`
//! consecutive rows, which makes `dW_hh` one GEMM per batch row.

use crate::Real;

/// Which way a direction walks through time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Dir {
    Forward,
    Reverse,
}

impl Dir {
    /// Direction `d` of a layer: 0 forward, 1 reverse.
    pub(crate) fn of(d: usize) -> Self {
        if d == 0 {
            Dir::Forward
        } else {
            Dir::Reverse
        }
    }
    /// The time index of the `step`-th step this direction takes.
    #[inline]
    pub(crate) fn time(self, step: usize, t: usize) -> usize {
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
    }

    #[test]
    fn transpose_into_transposes() {
        let w = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]; // (2, 3)
        let mut out = [0.0; 6];
        transpose_into(&w, 2, 3, &mut out);
        assert_eq!(out, [1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
    }
}
