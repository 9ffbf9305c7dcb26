//! Linear layer over `(N, in)` rows: `y = x W^T + b`, W in PyTorch layout `(out, in)`.

use crate::kernels::{gemm, gemm_bias, Mat, MatMut, Op};
use crate::Real;

/// Sizes and parameter offsets of one Linear layer; holds no data.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Linear {
    /// Input features.
    pub d_in: usize,
    /// Output features.
    pub d_out: usize,
    /// Offset of the weight `(out, in)`.
    pub w: usize,
    /// Offset of the bias `(out)`.
    pub b: usize,
}

impl Linear {
    /// `y (n, out) = x (n, in) W^T + b`. Overwrites y.
    pub fn forward<T: Real>(&self, p: &[T], x: &[T], y: &mut [T], n: usize) {
        let (di, dout) = (self.d_in, self.d_out);
        gemm_bias(
            MatMut::new(&mut y[..n * dout], n, dout),
            &p[self.b..self.b + dout],
            Mat::new(&x[..n * di], n, di),
            Op::N,
            Mat::new(&p[self.w..self.w + dout * di], dout, di),
            Op::T,
        );
    }

    /// Adds: `dW += dy^T x`, `db += sum_n dy`, `dx += dy W` (dx is None when the
    /// input needs no gradient).
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        dy: &[T],
        g: &mut [T],
        dx: Option<&mut [T]>,
        n: usize,
    ) {
        let (di, dout) = (self.d_in, self.d_out);
        let dy = &dy[..n * dout];
        for row in dy.chunks_exact(dout) {
            for (d, &v) in g[self.b..self.b + dout].iter_mut().zip(row) {
                *d += v;
            }
        }
        gemm(
            MatMut::new(&mut g[self.w..self.w + dout * di], dout, di),
            true,
            Mat::new(dy, n, dout),
            Op::T,
            Mat::new(&x[..n * di], n, di),
            Op::N,
            T::ONE,
        );
        if let Some(dx) = dx {
            gemm(
                MatMut::new(&mut dx[..n * di], n, di),
                true,
                Mat::new(dy, n, dout),
                Op::N,
                Mat::new(&p[self.w..self.w + dout * di], dout, di),
                Op::N,
                T::ONE,
            );
        }
    }
}
