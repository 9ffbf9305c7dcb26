//! The centred input window of the per-step MLP baseline: a parameter-free layer
//! that gives every time step the features of its `W` neighbours, so a dense
//! layer after it sees a window of the sequence instead of one step.
//!
//! `y (B, T, C*W)`: `y[b, t, c*W + j] = x[b, t + j - W/2, c]`, zero where
//! `t + j - W/2` falls outside `[0, T)` (the "same" padding of a convolution).
//! The order `c*W + j` (channel-major) is what PyTorch's
//! `F.pad(x.transpose(1, 2), (W/2, W/2)).unfold(2, W, 1)` followed by
//! `permute(0, 2, 1, 3).reshape(B, T, C*W)` produces (`fixtures/pytorch/model.py`),
//! so the dense layer's weight `(out, C*W)` is PyTorch's as is.

use crate::Real;

/// Sizes of one window layer; holds no data and no parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// Input channels C.
    pub c: usize,
    /// Window width W (odd: `W/2` steps on each side of the centre).
    pub w: usize,
}

impl Window {
    /// Output width per step: `C*W`.
    pub fn out_dim(&self) -> usize {
        self.c * self.w
    }

    /// `x (B, T, C)`; overwrites `y (B, T, C*W)` (see the module docs). Backward
    /// needs nothing from forward: the layer is linear with fixed weights.
    pub fn forward<T: Real>(&self, x: &[T], y: &mut [T], b: usize, t: usize) {
        let (c, w, half) = (self.c, self.w, self.w / 2);
        assert_eq!(x.len(), b * t * c, "window: x must be (B, T, C)");
        assert_eq!(y.len(), b * t * c * w, "window: y must be (B, T, C*W)");
        for bi in 0..b {
            for ti in 0..t {
                let row = &mut y[(bi * t + ti) * c * w..(bi * t + ti + 1) * c * w];
                for j in 0..w {
                    // Source step s = ti + j - half, if it lies in [0, T).
                    let src = (ti + j).checked_sub(half).filter(|&s| s < t);
                    for ci in 0..c {
                        row[ci * w + j] = match src {
                            Some(s) => x[(bi * t + s) * c + ci],
                            None => T::ZERO,
                        };
                    }
                }
            }
        }
    }

    /// Adds into `dx (B, T, C)`: forward copies `x[b, s, c]` to every
    /// `y[b, s - j + W/2, c*W + j]`, so `dx[b, s, c] += sum_j` of those `dy`.
    /// Summed in a fixed order (steps, then window positions).
    pub fn backward<T: Real>(&self, dy: &[T], dx: &mut [T], b: usize, t: usize) {
        let (c, w, half) = (self.c, self.w, self.w / 2);
        assert_eq!(dx.len(), b * t * c, "window: dx must be (B, T, C)");
        assert_eq!(dy.len(), b * t * c * w, "window: dy must be (B, T, C*W)");
        for bi in 0..b {
            for ti in 0..t {
                let row = &dy[(bi * t + ti) * c * w..(bi * t + ti + 1) * c * w];
                for j in 0..w {
                    let Some(s) = (ti + j).checked_sub(half).filter(|&s| s < t) else {
                        continue;
                    };
                    let d = &mut dx[(bi * t + s) * c..(bi * t + s + 1) * c];
                    for (ci, v) in d.iter_mut().enumerate() {
                        *v += row[ci * w + j];
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_is_pytorch_unfold_order_with_zero_ends() {
        // B 1, T 3, C 2, W 3: x[t][c] = 10 t + c.
        let x = [0.0, 1.0, 10.0, 11.0, 20.0, 21.0];
        let win = Window { c: 2, w: 3 };
        let mut y = [f64::NAN; 18];
        win.forward(&x, &mut y, 1, 3);
        // t = 0: channel 0 sees (pad, 0, 10), channel 1 (pad, 1, 11).
        assert_eq!(y[..6], [0.0, 0.0, 10.0, 0.0, 1.0, 11.0]);
        assert_eq!(y[6..12], [0.0, 10.0, 20.0, 1.0, 11.0, 21.0]);
        assert_eq!(y[12..], [10.0, 20.0, 0.0, 11.0, 21.0, 0.0]);
        // Backward with dy = 1 counts how many windows hold each input value.
        let mut dx = [0.5; 6];
        win.backward(&[1.0; 18], &mut dx, 1, 3);
        assert_eq!(dx, [2.5, 2.5, 3.5, 3.5, 2.5, 2.5]);
    }
}
