//! General matrix multiply over row-major views: the only place faer is called.
//!
//! Parallelism policy: every call here is sequential (`Par::Seq`). The engine
//! parallelises at a coarser grain (batch chunks, the two LSTM directions) with a
//! fixed reduction order, which keeps results bit-identical for any thread count.

use crate::activation::{as_f32, as_f32_mut};
use crate::small_gemm::Lhs;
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

thread_local! {
    /// This thread's buffer for transposed right operands (see [`reserve_scratch`]).
    static SCRATCH: core::cell::RefCell<Vec<f32>> = const { core::cell::RefCell::new(Vec::new()) };
}

/// Elements [`reserve_scratch`] gives each thread: more than any transposed
/// weight of the paper's model (the largest has 9,216), so once a thread has
/// reserved, its products allocate nothing.
pub const SCRATCH_MIN: usize = 1 << 16;

/// Allocates the calling thread's scratch for transposed right operands now
/// ([`SCRATCH_MIN`] f32, 256 KiB) rather than on its first such product. The
/// trainer calls it on every pool thread before the first step, so that no
/// training step allocates (`tests/alloc_free.rs`). Idempotent.
pub fn reserve_scratch() {
    SCRATCH.with(|s| {
        let mut buf = s.borrow_mut();
        if buf.len() < SCRATCH_MIN {
            buf.resize(SCRATCH_MIN, 0.0);
        }
    });
}

/// Runs `f` on `len` elements of this thread's scratch, growing it if needed.
/// Per thread, not pooled: a product never has to fall back to another path
/// (which would change its bits) because a buffer is busy.
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    SCRATCH.with(|s| {
        let mut buf = s.borrow_mut();
        if buf.len() < len {
            buf.resize(len.max(SCRATCH_MIN), 0.0);
        }
        f(&mut buf[..len])
    })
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
    // The register-tiled kernel where it takes the shape (few rows, or an
    // L2-sized right operand on AVX-512): faster than faer's packing here.
    if alpha == T::ONE && crate::small_gemm::takes(m, k, n) {
        if let (Some(cd), Some(ad), Some(bd)) =
            (as_f32_mut(&mut *c.data), as_f32(a.data), as_f32(b.data))
        {
            let lhs = match op_a {
                Op::N => Lhs {
                    data: ad,
                    rs: a.ld,
                    cs: 1,
                },
                Op::T => Lhs {
                    data: ad,
                    rs: 1,
                    cs: a.ld,
                },
            };
            let done = match op_b {
                Op::N => {
                    crate::small_gemm::gemm_f32(cd, c.ld, accumulate, lhs, bd, b.ld, (m, k, n))
                }
                // B is stored (n, k): the kernel wants its rows, so transpose it
                // into this thread's scratch buffer first (k n copies against m k n
                // multiply-adds).
                Op::T => with_scratch(k * n, |bt| {
                    for (p, row) in bt.chunks_exact_mut(n).enumerate() {
                        for (j, v) in row.iter_mut().enumerate() {
                            *v = bd[j * b.ld + p];
                        }
                    }
                    crate::small_gemm::gemm_f32(cd, c.ld, accumulate, lhs, bt, n, (m, k, n))
                }),
            };
            if done {
                return;
            }
        }
    }
    gemm_faer(c, accumulate, a, op_a, b, op_b, alpha);
}

/// [`gemm`] always through faer (no small-matrix kernel): what [`gemm`] does for
/// everything but few-row products. Public so benches can compare the two.
pub fn gemm_faer<T: Real>(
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

    /// Deterministic A (m x k values) and B (k x n values) in [-1, 1].
    fn operands<T: Real>(m: usize, n: usize, k: usize) -> (Vec<T>, Vec<T>) {
        let a = (0..m * k)
            .map(|i| T::from_f64(((i * 7919) % 101) as f64 / 50.0 - 1.0))
            .collect();
        let b = (0..k * n)
            .map(|i| T::from_f64(((i * 104729) % 97) as f64 / 48.0 - 1.0))
            .collect();
        (a, b)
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
            let (a, b) = operands::<f64>(m, n, k);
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

    type GemmFn = fn(MatMut<'_, f32>, bool, Mat<'_, f32>, Op, Mat<'_, f32>, Op, f32);

    /// f32 products that `gemm` sends to the register-tiled kernel (including
    /// the transposed-B copy) agree with faer, every op combination.
    #[test]
    fn f32_dispatch_agrees_with_faer() {
        for &(m, n, k) in &[
            (6, 256, 64),
            (6, 64, 256),
            (1, 256, 64),
            (300, 36, 180),
            (37, 5, 9),
        ] {
            let (a, b) = operands::<f32>(m, n, k);
            for ta in [Op::N, Op::T] {
                for tb in [Op::N, Op::T] {
                    let (ar, ac) = if ta == Op::N { (m, k) } else { (k, m) };
                    let (br, bc) = if tb == Op::N { (k, n) } else { (n, k) };
                    let run = |f: GemmFn| {
                        let mut c = vec![0.5f32; m * n];
                        f(
                            MatMut::new(&mut c, m, n),
                            true,
                            Mat::new(&a, ar, ac),
                            ta,
                            Mat::new(&b, br, bc),
                            tb,
                            1.0,
                        );
                        c
                    };
                    let (got, want) = (run(gemm), run(gemm_faer));
                    for (g, w) in got.iter().zip(&want) {
                        assert!(
                            (g - w).abs() <= 1e-5 * (k as f32),
                            "{m}x{n}x{k} {ta:?}{tb:?}: {g} vs {w}"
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
