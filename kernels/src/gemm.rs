//! General matrix multiply over row-major views: the only place faer is called.
//!
//! Parallelism policy: every call here is sequential (`Par::Seq`). The engine
//! parallelises at a coarser grain (batch chunks, the two LSTM directions) with a
//! fixed reduction order, which keeps results bit-identical for any thread count.

use crate::Real;
use faer::{Accum, Par};

/// Whether an operand is used as stored (`N`) or transposed (`T`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    N,
    T,
}

/// A row-major matrix view: `rows x cols`, consecutive rows `ld` elements apart.
#[derive(Clone, Copy, Debug)]
pub struct Mat<'a, T> {
    pub data: &'a [T],
    pub rows: usize,
    pub cols: usize,
    pub ld: usize,
}

/// A mutable row-major matrix view: `rows x cols`, consecutive rows `ld` apart.
#[derive(Debug)]
pub struct MatMut<'a, T> {
    pub data: &'a mut [T],
    pub rows: usize,
    pub cols: usize,
    pub ld: usize,
}

impl<'a, T> Mat<'a, T> {
    /// A dense `rows x cols` view (row stride = `cols`).
    pub fn new(data: &'a [T], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols)
    }
    /// A view with an explicit row stride. A read-only view may have `ld < cols`
    /// (rows overlap): that is how Conv1D reads its im2col matrix straight out of
    /// the zero-padded input, row `t` being the window of input rows `t..t+K`.
    pub fn strided(data: &'a [T], rows: usize, cols: usize, ld: usize) -> Self {
        assert!(
            rows == 0 || cols == 0 || data.len() >= (rows - 1) * ld + cols,
            "matrix view {rows}x{cols} (ld {ld}) needs more than {} elements",
            data.len()
        );
        Self {
            data,
            rows,
            cols,
            ld,
        }
    }
    /// Shape after `op`.
    fn shape(&self, op: Op) -> (usize, usize) {
        match op {
            Op::N => (self.rows, self.cols),
            Op::T => (self.cols, self.rows),
        }
    }
}

impl<'a, T> MatMut<'a, T> {
    /// A dense `rows x cols` view (row stride = `cols`).
    pub fn new(data: &'a mut [T], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols)
    }
    /// A view with an explicit row stride.
    pub fn strided(data: &'a mut [T], rows: usize, cols: usize, ld: usize) -> Self {
        assert!(ld >= cols || rows <= 1, "row stride {ld} < cols {cols}");
        assert!(
            rows == 0 || cols == 0 || data.len() >= (rows - 1) * ld + cols,
            "matrix view {rows}x{cols} (ld {ld}) needs more than {} elements",
            data.len()
        );
        Self {
            data,
            rows,
            cols,
            ld,
        }
    }
}

/// `C = alpha * op(A) op(B)` (`accumulate = false`) or
/// `C += alpha * op(A) op(B)` (`accumulate = true`).
///
/// Panics if the shapes do not agree: shapes are the caller's invariant, checked
/// once here at the boundary.
pub fn gemm<T: Real>(
    c: MatMut<'_, T>,
    accumulate: bool,
    a: Mat<'_, T>,
    op_a: Op,
    b: Mat<'_, T>,
    op_b: Op,
    alpha: T,
) {
    let (m, k) = a.shape(op_a);
    let (k2, n) = b.shape(op_b);
    assert!(
        k == k2 && c.rows == m && c.cols == n,
        "gemm shapes: C {}x{} = op(A) {m}x{k} * op(B) {k2}x{n}",
        c.rows,
        c.cols
    );
    if m == 0 || n == 0 {
        return;
    }
    // Row-major = the transpose of column-major. (faer 0.24.4's own
    // `from_row_major_slice_with_stride_mut` swaps the strides, so it is not used.)
    let mut cv = faer::MatMut::from_column_major_slice_with_stride_mut(c.data, n, m, c.ld.max(1))
        .transpose_mut();
    if k == 0 {
        if !accumulate {
            cv.fill(T::ZERO);
        }
        return;
    }
    let av = faer::MatRef::from_row_major_slice_with_stride(a.data, a.rows, a.cols, a.ld.max(1));
    let bv = faer::MatRef::from_row_major_slice_with_stride(b.data, b.rows, b.cols, b.ld.max(1));
    let av = if op_a == Op::T { av.transpose() } else { av };
    let bv = if op_b == Op::T { bv.transpose() } else { bv };
    let beta = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    faer::linalg::matmul::matmul(cv, beta, av, bv, alpha, Par::Seq);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, n: usize, k: usize, a: &[f64], ta: Op, b: &[f64], tb: Op) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0;
                for p in 0..k {
                    let av = if ta == Op::N {
                        a[i * k + p]
                    } else {
                        a[p * m + i]
                    };
                    let bv = if tb == Op::N {
                        b[p * n + j]
                    } else {
                        b[j * k + p]
                    };
                    s += av * bv;
                }
                c[i * n + j] = s;
            }
        }
        c
    }

    #[test]
    fn matches_naive_across_block_edges() {
        for &(m, n, k) in &[
            (1, 1, 1),
            (15, 16, 17),
            (17, 3, 129),
            (6, 256, 64),
            (33, 1, 7),
        ] {
            let a: Vec<f64> = (0..m * k)
                .map(|i| ((i * 7919) % 101) as f64 / 50.0 - 1.0)
                .collect();
            let b: Vec<f64> = (0..k * n)
                .map(|i| ((i * 104729) % 97) as f64 / 48.0 - 1.0)
                .collect();
            for ta in [Op::N, Op::T] {
                for tb in [Op::N, Op::T] {
                    let (ar, ac) = if ta == Op::N { (m, k) } else { (k, m) };
                    let (br, bc) = if tb == Op::N { (k, n) } else { (n, k) };
                    let want = naive(m, n, k, &a, ta, &b, tb);
                    let mut c = vec![1.0; m * n];
                    gemm(
                        MatMut::new(&mut c, m, n),
                        true,
                        Mat::new(&a, ar, ac),
                        ta,
                        Mat::new(&b, br, bc),
                        tb,
                        2.0,
                    );
                    for (got, w) in c.iter().zip(&want) {
                        let tol = 1e-12 * (k as f64);
                        assert!(
                            (got - (1.0 + 2.0 * w)).abs() < tol,
                            "{m}x{n}x{k} {ta:?}{tb:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn strided_views_skip_padding() {
        // A is 2x2 stored with row stride 3; the third column is padding.
        let a = [1.0, 2.0, 99.0, 3.0, 4.0];
        let b = [1.0, 0.0, 0.0, 1.0];
        let mut c = [0.0; 4];
        gemm(
            MatMut::new(&mut c, 2, 2),
            false,
            Mat::strided(&a, 2, 2, 3),
            Op::N,
            Mat::new(&b, 2, 2),
            Op::N,
            1.0,
        );
        assert_eq!(c, [1.0, 2.0, 3.0, 4.0]);
    }
}
