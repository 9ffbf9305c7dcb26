//! General matrix multiply over row-major views: the only place faer is called.
//!
//! Parallelism policy: every call here is sequential (`Par::Seq`). The engine
//! parallelises at a coarser grain (batch chunks, the two LSTM directions) with a
//! fixed reduction order, which keeps results bit-identical for any thread count.

use crate::activation::{as_f32, as_f32_mut};
use crate::small_gemm::{Init, Lhs};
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
/// weight of the paper's model needs (the largest, `W_ih^T`, takes 36 x 272 + 16
/// = 9,808 padded), so once a thread has reserved, its products allocate
/// nothing; right operands stored as is are copied only when they fit.
pub const SCRATCH_MIN: usize = 1 << 16;

/// Products of at least this many rows copy a right operand stored as is into
/// the aligned scratch (fewer rows reuse it too little to pay for the copy).
const COPY_ROWS: usize = 32;

/// Row stride, in f32, of a right operand with `n` columns in the aligned
/// scratch: whole 64-byte lines, so that every row starts aligned; and, when a
/// row is wider than one strip of the kernel (4 vectors), an odd number of
/// lines, so that the rows of one strip spread over all of L1's sets (rows of
/// 16 lines map 64 rows onto 4 of the 64 sets, which then evict each other).
pub fn packed_ld(n: usize) -> usize {
    let lines = n.div_ceil(16);
    if lines > 4 && lines.is_multiple_of(2) {
        16 * (lines + 1)
    } else {
        16 * lines
    }
}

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
    let init = if accumulate { Dest::Add } else { Dest::Store };
    gemm_dest(c, init, a, op_a, b, op_b, alpha);
}

/// `C = bias + op(A) op(B)` with the row `bias` (`n` elements, one per column)
/// added to every row: the bits of filling each row of `C` with `bias` and then
/// [`gemm`] with `accumulate`, without that extra pass over `C` (which, for the
/// LSTM's 256-wide gate rows, was a write of the whole gate buffer).
pub fn gemm_bias<T: Real>(
    c: MatMut<'_, T>,
    bias: &[T],
    a: Mat<'_, T>,
    op_a: Op,
    b: Mat<'_, T>,
    op_b: Op,
) {
    assert!(
        bias.len() == c.cols,
        "gemm_bias: bias has {} elements, C has {} columns",
        bias.len(),
        c.cols
    );
    gemm_dest(c, Dest::Bias(bias), a, op_a, b, op_b, T::ONE);
}

/// What a product does with `C` (see [`crate::small_gemm::Init`]).
#[derive(Clone, Copy)]
enum Dest<'a, T> {
    Store,
    Add,
    Bias(&'a [T]),
}

fn gemm_dest<T: Real>(
    c: MatMut<'_, T>,
    dest: Dest<'_, T>,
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
        let init = match dest {
            Dest::Store => Some(Init::Store),
            Dest::Add => Some(Init::Add),
            Dest::Bias(bias) => as_f32(bias).map(Init::Bias),
        };
        if let (Some(cd), Some(ad), Some(bd), Some(init)) = (
            as_f32_mut(&mut *c.data),
            as_f32(a.data),
            as_f32(b.data),
            init,
        ) {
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
            // B goes through this thread's scratch buffer, 64-byte aligned with
            // rows of whole cache lines ([`packed_ld`]): when stored transposed
            // (the kernel wants its rows: k n copies against m k n
            // multiply-adds), and, for products of many rows, also when stored
            // as is, since an unaligned 64-byte load touches two cache lines.
            let ldp = packed_ld(n);
            let len = k * ldp + 16;
            let copy = op_b == Op::T || (m >= COPY_ROWS && len <= SCRATCH_MIN);
            let done = if copy {
                with_scratch(len, |buf| {
                    let off = (64 - buf.as_ptr() as usize % 64) % 64 / 4;
                    let bt = &mut buf[off..off + k * ldp];
                    match op_b {
                        Op::N => {
                            for (p, row) in bt.chunks_exact_mut(ldp).enumerate() {
                                row[..n].copy_from_slice(&bd[p * b.ld..p * b.ld + n]);
                            }
                        }
                        Op::T => transpose(bd, b.ld, (n, k), bt, ldp),
                    }
                    crate::small_gemm::gemm_f32_init(cd, c.ld, init, lhs, bt, ldp, (m, k, n))
                })
            } else {
                crate::small_gemm::gemm_f32_init(cd, c.ld, init, lhs, bd, b.ld, (m, k, n))
            };
            if done {
                return;
            }
        }
    }
    let accumulate = match dest {
        Dest::Store => false,
        Dest::Add => true,
        Dest::Bias(bias) => {
            for i in 0..m {
                c.data[i * c.ld..i * c.ld + n].copy_from_slice(bias);
            }
            true
        }
    };
    gemm_faer(c, accumulate, a, op_a, b, op_b, alpha);
}

/// `dst[j][i] = src[i][j]` for the `rows x cols` matrix `src` (row stride
/// `lds`) into `dst` (row stride `ldd`), in 16 x 16 tiles: reading a column of
/// `src` element by element touches a new cache line per element, and for a
/// 64 KiB matrix those lines do not stay in L1 until the next column needs them.
/// With AVX-512 each whole tile is transposed in registers (16 loads, 64
/// shuffles, 16 stores; the element-wise tile loop was 7.7 % of a B = 1
/// inference); edge tiles, and other CPUs, take the element-wise loop. A copy
/// either way: the same values land in the same places.
pub(crate) fn transpose(
    src: &[f32],
    lds: usize,
    (rows, cols): (usize, usize),
    dst: &mut [f32],
    ldd: usize,
) {
    const TILE: usize = 16;
    if rows == 0 || cols == 0 {
        return;
    }
    assert!(
        src.len() >= (rows - 1) * lds + cols && dst.len() >= (cols - 1) * ldd + rows,
        "transpose: {rows}x{cols} does not fit the buffers"
    );
    #[cfg(target_arch = "x86_64")]
    let simd = crate::cpu::avx512f();
    #[cfg(not(target_arch = "x86_64"))]
    let simd = false;
    for i0 in (0..rows).step_by(TILE) {
        let i1 = (i0 + TILE).min(rows);
        for j0 in (0..cols).step_by(TILE) {
            let j1 = (j0 + TILE).min(cols);
            if simd && i1 - i0 == TILE && j1 - j0 == TILE {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: AVX-512F is present (`simd`); rows i0..i0+16 and
                // columns j0..j0+16 of `src`, and rows j0..j0+16 and columns
                // i0..i0+16 of `dst`, lie inside the lengths asserted above.
                unsafe {
                    tile16_avx512(
                        src.as_ptr().add(i0 * lds + j0),
                        lds,
                        dst.as_mut_ptr().add(j0 * ldd + i0),
                        ldd,
                    )
                };
                continue;
            }
            for i in i0..i1 {
                let row = &src[i * lds + j0..i * lds + j1];
                for (j, &v) in (j0..j1).zip(row) {
                    dst[j * ldd + i] = v;
                }
            }
        }
    }
}

/// One 16 x 16 tile: `d[j * ldd + i] = s[i * lds + j]`, the classic
/// unpack / shuffle network (32-bit, 64-bit, then 128-bit lane pairs twice).
///
/// # Safety
/// AVX-512F; 16 rows of 16 elements readable at `s` (stride `lds`) and
/// writable at `d` (stride `ldd`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn tile16_avx512(s: *const f32, lds: usize, d: *mut f32, ldd: usize) {
    use core::arch::x86_64::*;
    // SAFETY: the caller's contract covers every load and store below.
    unsafe {
        let mut r = [_mm512_setzero_ps(); 16];
        for (i, v) in r.iter_mut().enumerate() {
            *v = _mm512_loadu_ps(s.add(i * lds));
        }
        let mut t = [_mm512_setzero_ps(); 16];
        for i in 0..8 {
            t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
            t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
        }
        let pd = _mm512_castps_pd;
        let ps = _mm512_castpd_ps;
        for q in 0..4 {
            let b = 4 * q;
            r[b] = ps(_mm512_unpacklo_pd(pd(t[b]), pd(t[b + 2])));
            r[b + 1] = ps(_mm512_unpackhi_pd(pd(t[b]), pd(t[b + 2])));
            r[b + 2] = ps(_mm512_unpacklo_pd(pd(t[b + 1]), pd(t[b + 3])));
            r[b + 3] = ps(_mm512_unpackhi_pd(pd(t[b + 1]), pd(t[b + 3])));
        }
        // r[4q + c] holds, in each 128-bit lane l, column 4l + c of rows 4q..4q+4.
        for h in 0..2 {
            let b = 8 * h;
            for c in 0..4 {
                t[b + c] = _mm512_shuffle_f32x4::<0x88>(r[b + c], r[b + 4 + c]);
                t[b + 4 + c] = _mm512_shuffle_f32x4::<0xdd>(r[b + c], r[b + 4 + c]);
            }
        }
        for c in 0..8 {
            r[c] = _mm512_shuffle_f32x4::<0x88>(t[c], t[8 + c]);
            r[8 + c] = _mm512_shuffle_f32x4::<0xdd>(t[c], t[8 + c]);
        }
        for (j, v) in r.iter().enumerate() {
            _mm512_storeu_ps(d.add(j * ldd), *v);
        }
    }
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

    /// `gemm_bias` has the bits of filling C with the bias and accumulating,
    /// on the kernel path (f32) and on faer's (f64), every op combination.
    #[test]
    fn bias_rows_give_the_bits_of_fill_then_accumulate() {
        fn check<T: Real>() {
            for &(m, n, k) in &[(6, 256, 36), (300, 36, 60), (1, 5, 3), (37, 70, 9)] {
                let (a, b) = operands::<T>(m, n, k);
                let bias: Vec<T> = (0..n).map(|j| T::from_f64(j as f64 * 0.01 - 0.3)).collect();
                for ta in [Op::N, Op::T] {
                    for tb in [Op::N, Op::T] {
                        let (ar, ac) = if ta == Op::N { (m, k) } else { (k, m) };
                        let (br, bc) = if tb == Op::N { (k, n) } else { (n, k) };
                        let (am, bm) = (Mat::new(&a, ar, ac), Mat::new(&b, br, bc));
                        let mut got = vec![T::ZERO; m * n];
                        gemm_bias(MatMut::new(&mut got, m, n), &bias, am, ta, bm, tb);
                        let mut want: Vec<T> = (0..m * n).map(|i| bias[i % n]).collect();
                        gemm(MatMut::new(&mut want, m, n), true, am, ta, bm, tb, T::ONE);
                        assert!(got == want, "{m}x{n}x{k} {ta:?}{tb:?}");
                    }
                }
            }
        }
        check::<f32>();
        check::<f64>();
    }

    #[test]
    fn tiled_transpose_moves_every_element() {
        // Whole 16 x 16 tiles (the AVX-512 network where the CPU has it) and
        // edge tiles, with padded strides on both sides.
        for (rows, cols) in [(37, 21), (16, 16), (64, 256), (256, 64), (33, 48), (1, 17)] {
            let (lds, ldd) = (cols + 3, rows + 13);
            let src: Vec<f32> = (0..rows * lds).map(|i| i as f32).collect();
            let mut dst = vec![-1.0; cols * ldd];
            transpose(&src, lds, (rows, cols), &mut dst, ldd);
            for i in 0..rows {
                for j in 0..cols {
                    assert_eq!(
                        dst[j * ldd + i],
                        src[i * lds + j],
                        "{rows}x{cols} ({i}, {j})"
                    );
                }
            }
            assert!(
                dst.iter()
                    .enumerate()
                    .all(|(x, &v)| x % ldd < rows || v == -1.0),
                "{rows}x{cols}: wrote padding"
            );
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
