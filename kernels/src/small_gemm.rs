//! `C (m x n) (+)= A (m x k) B (k x n)` in f32 with register tiles and no
//! packing, for the shapes of this model: the LSTM's per-step recurrences
//! (`(B, H) x (H, 4H)` forward, `(B, 4H) x (4H, H)` backward, B = 6 in training
//! and 1 in inference) and, on AVX-512 CPUs, every other product whose right
//! operand fits in L2 (conv im2col, input projections, fully connected layers,
//! weight gradients).
//!
//! faer is built for big matrices: on these shapes its packing and its 48/64-row
//! micro-kernels (our rows are its columns; C = 36 columns fill 36 of 48 lanes)
//! cost a few microseconds per call, 2 x 256 times per LSTM pass. Here a tile of
//! up to 6 rows x 64 columns (24 AVX-512 accumulators; 6 x 16 with AVX2) sweeps
//! `k`, reading each row of `B` as whole vectors and broadcasting `A`, which may
//! be stored transposed (any row and column stride), so weight gradients
//! `d^T x` need no copy either.
//!
//! Bits: every element is one fused multiply-add chain over `p = 0..k` in order,
//! starting from zero, then stored (or added to `C` once). Every tile shape,
//! edge, instruction set and the portable path compute exactly that, so the
//! result does not depend on the tile, the machine's vector width or the thread
//! count. x86-64 CPUs without FMA (before 2013) would need a software `fma` per
//! element; there [`gemm_f32`] declines and the caller uses faer.

/// Up to this many rows the kernel runs on every CPU; more rows only with
/// AVX-512 and a right operand of fewer than [`MAX_B_ELEMENTS`] elements.
pub const MAX_ROWS: usize = 8;
/// The largest right operand (`k n` elements, 2 MiB of f32, this machine's L2)
/// taken for tall products: beyond it a packed, cache-blocked GEMM (faer) wins.
/// The largest in the model is the LSTM's `d_pre` (1,536 x 256) in the
/// transposed weight gradient `dW_ih^T = x^T d_pre`.
pub const MAX_B_ELEMENTS: usize = 1 << 19;

/// The left operand: element `(i, p)` is `data[i * rs + p * cs]`, so a row-major
/// `A` is `rs = ld, cs = 1` and a transposed one `rs = 1, cs = ld`.
#[derive(Clone, Copy, Debug)]
pub struct Lhs<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

/// Whether [`gemm_f32`] takes an `m x k x n` product on this CPU.
pub fn takes(m: usize, k: usize, n: usize) -> bool {
    if m <= MAX_ROWS {
        return fma_path().is_some();
    }
    k.saturating_mul(n) < MAX_B_ELEMENTS && fma_path() == Some(Path::Avx512)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Path {
    Avx512,
    Avx2,
    Portable,
}

/// The fastest path this CPU has, `None` when `mul_add` would be software.
fn fma_path() -> Option<Path> {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::cpu::avx512f() {
            return Some(Path::Avx512);
        }
        if crate::cpu::avx2_fma() {
            return Some(Path::Avx2);
        }
        if !cfg!(target_feature = "fma") {
            return None;
        }
    }
    Some(Path::Portable)
}

/// What a product does with its destination: `C = A B` (`Store`), `C += A B`
/// (`Add`), or `C = bias + A B` with the same `bias` row (`n` elements) added to
/// every row (`Bias`: what filling `C` with the bias and then adding gives,
/// without the extra pass over `C`).
#[derive(Clone, Copy, Debug)]
pub enum Init<'a> {
    Store,
    Add,
    Bias(&'a [f32]),
}

/// `C = A B` (or `C += A B` with `accumulate`); `C` and `B` row-major with row
/// strides `ldc` and `ldb`. Returns `false` (and touches nothing) when
/// [`takes`] says no; the caller then uses the general GEMM.
///
/// Panics if a slice is shorter than its view (the caller's invariant).
pub fn gemm_f32(
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
    a: Lhs<'_>,
    b: &[f32],
    ldb: usize,
    mkn: (usize, usize, usize),
) -> bool {
    let init = if accumulate { Init::Add } else { Init::Store };
    gemm_f32_init(c, ldc, init, a, b, ldb, mkn)
}

/// [`gemm_f32`] with any [`Init`].
pub fn gemm_f32_init(
    c: &mut [f32],
    ldc: usize,
    init: Init<'_>,
    a: Lhs<'_>,
    b: &[f32],
    ldb: usize,
    (m, k, n): (usize, usize, usize),
) -> bool {
    if !takes(m, k, n) {
        return false;
    }
    if m == 0 || n == 0 {
        return true;
    }
    assert!(
        c.len() >= (m - 1) * ldc + n,
        "small gemm: C view is larger than its slice"
    );
    if let Init::Bias(bias) = init {
        assert!(bias.len() >= n, "small gemm: bias shorter than a row");
    }
    if k == 0 {
        for i in 0..m {
            let row = &mut c[i * ldc..i * ldc + n];
            match init {
                Init::Store => row.fill(0.0),
                Init::Add => {}
                Init::Bias(bias) => row.copy_from_slice(&bias[..n]),
            }
        }
        return true;
    }
    assert!(
        a.data.len() > (m - 1) * a.rs + (k - 1) * a.cs && b.len() >= (k - 1) * ldb + n,
        "small gemm: A or B view is larger than its slice"
    );
    match fma_path() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX-512F (`fma_path` checked), the only requirement
        // of the target_feature function; the slice lengths were checked against
        // every index the kernel forms.
        Some(Path::Avx512) => unsafe { avx512::gemm(c, ldc, init, a, b, ldb, m, k, n) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, with AVX2 and FMA.
        Some(Path::Avx2) => unsafe { avx2::gemm(c, ldc, init, a, b, ldb, m, k, n) },
        _ => columns(c, ldc, init, a, b, ldb, m, k, 0..n),
    }
    true
}

/// One output element: the fused chain over `p` that every path computes.
#[inline(always)]
fn dot(a: Lhs<'_>, i: usize, b: &[f32], ldb: usize, k: usize, j: usize) -> f32 {
    let mut s = 0.0f32;
    for p in 0..k {
        s = a.data[i * a.rs + p * a.cs].mul_add(b[p * ldb + j], s);
    }
    s
}

/// Element by element for the columns `cols` of rows `0..m`: the portable
/// path (where `mul_add` is a hardware instruction) and the AVX2 column edge.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn columns(
    c: &mut [f32],
    ldc: usize,
    init: Init<'_>,
    a: Lhs<'_>,
    b: &[f32],
    ldb: usize,
    m: usize,
    k: usize,
    cols: core::ops::Range<usize>,
) {
    for i in 0..m {
        for j in cols.clone() {
            let s = dot(a, i, b, ldb, k, j);
            let out = &mut c[i * ldc + j];
            *out = match init {
                Init::Store => s,
                Init::Add => *out + s,
                Init::Bias(bias) => bias[j] + s,
            };
        }
    }
}

/// Rows `i0..` of `a`.
#[inline(always)]
fn rows_from(a: Lhs<'_>, i0: usize) -> Lhs<'_> {
    Lhs {
        data: &a.data[i0 * a.rs..],
        ..a
    }
}

/// One ISA's `gemm`: the rows in blocks of at most 6, each block to that
/// module's `block::<M, NV>`, compiled for `$feature`; `$nvM` is the strip
/// width, in vectors, for a block of `M` rows.
#[cfg(target_arch = "x86_64")]
macro_rules! row_blocks {
    ($(#[$meta:meta])* $feature:literal, $nv6:literal, $nv5:literal, $nv4:literal, $nv3:literal, $nv2:literal, $nv1:literal $(,)?) => {
        $(#[$meta])*
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = $feature)]
        pub(super) unsafe fn gemm(
            c: &mut [f32],
            ldc: usize,
            acc: Init<'_>,
            a: Lhs<'_>,
            b: &[f32],
            ldb: usize,
            m: usize,
            k: usize,
            n: usize,
        ) {
            let mut i0 = 0;
            while i0 < m {
                let mr = (m - i0).min(6);
                let (cb, ab) = (&mut c[i0 * ldc..], rows_from(a, i0));
                // SAFETY (all arms): `block` reads rows i0..i0+mr of A and writes the
                // same rows of C, inside the lengths checked by the caller.
                unsafe {
                    match mr {
                        6 => block::<6, $nv6>(cb, ldc, acc, ab, b, ldb, k, n),
                        5 => block::<5, $nv5>(cb, ldc, acc, ab, b, ldb, k, n),
                        4 => block::<4, $nv4>(cb, ldc, acc, ab, b, ldb, k, n),
                        3 => block::<3, $nv3>(cb, ldc, acc, ab, b, ldb, k, n),
                        2 => block::<2, $nv2>(cb, ldc, acc, ab, b, ldb, k, n),
                        _ => block::<1, $nv1>(cb, ldc, acc, ab, b, ldb, k, n),
                    }
                }
                i0 += mr;
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{rows_from, Init, Lhs};
    use core::arch::x86_64::*;

    row_blocks!(
        /// Rows in blocks of at most 6; each block sweeps the columns in strips of
        /// `8 NV` with `M x NV <= 12` accumulators (of 16 registers, leaving room for
        /// `NV` loads of `B` and one broadcast of `A`), then strips of 8, then the
        /// last `n % 8` columns one by one.
        "avx2,fma",
        2,
        2,
        3,
        4,
        6,
        8,
    );

    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn block<const M: usize, const NV: usize>(
        c: &mut [f32],
        ldc: usize,
        acc: Init<'_>,
        a: Lhs<'_>,
        b: &[f32],
        ldb: usize,
        k: usize,
        n: usize,
    ) {
        let mut j = 0;
        while j + 8 * NV <= n {
            // SAFETY: columns j..j+8NV <= n of rows 0..M, inside the views.
            unsafe { strip::<M, NV>(c, ldc, acc, a, b, ldb, k, j) };
            j += 8 * NV;
        }
        while j + 8 <= n {
            // SAFETY: as above for 8 columns.
            unsafe { strip::<M, 1>(c, ldc, acc, a, b, ldb, k, j) };
            j += 8;
        }
        super::columns(c, ldc, acc, a, b, ldb, M, k, j..n);
    }

    /// Columns `j..j + 8 NV` of rows `0..M`.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn strip<const M: usize, const NV: usize>(
        c: &mut [f32],
        ldc: usize,
        init: Init<'_>,
        a: Lhs<'_>,
        b: &[f32],
        ldb: usize,
        k: usize,
        j: usize,
    ) {
        let mut acc = [[_mm256_setzero_ps(); NV]; M];
        let (ap, bp, cp) = (a.data.as_ptr(), b.as_ptr(), c.as_mut_ptr());
        for p in 0..k {
            // SAFETY: row p < k of B, columns j..j+8NV <= n: within
            // (k-1) ldb + n <= b.len(). A: rows < M, column p < k.
            unsafe {
                let row = bp.add(p * ldb + j);
                let mut bv = [_mm256_setzero_ps(); NV];
                for (v, x) in bv.iter_mut().enumerate() {
                    *x = _mm256_loadu_ps(row.add(8 * v));
                }
                for (i, acc_i) in acc.iter_mut().enumerate() {
                    let ai = _mm256_broadcast_ss(&*ap.add(i * a.rs + p * a.cs));
                    for (s, &x) in acc_i.iter_mut().zip(&bv) {
                        *s = _mm256_fmadd_ps(ai, x, *s);
                    }
                }
            }
        }
        for (i, acc_i) in acc.iter().enumerate() {
            for (v, &s) in acc_i.iter().enumerate() {
                // SAFETY: row i < M, columns j+8v..j+8v+8 <= n of C.
                unsafe {
                    let out = cp.add(i * ldc + j + 8 * v);
                    let s = match init {
                        Init::Store => s,
                        Init::Add => _mm256_add_ps(_mm256_loadu_ps(out), s),
                        Init::Bias(bias) => {
                            _mm256_add_ps(_mm256_loadu_ps(bias.as_ptr().add(j + 8 * v)), s)
                        }
                    };
                    _mm256_storeu_ps(out, s);
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{rows_from, Init, Lhs};
    use core::arch::x86_64::*;

    row_blocks!(
        /// As the AVX2 path with 16-lane registers: rows in blocks of at most 6,
        /// strips of `16 NV` columns with `M x NV <= 24` accumulators (16 for one
        /// row; of 32 registers); the last strip has the remaining vectors, its last vector
        /// masked to the columns left (masked lanes load zeros and are not stored).
        /// A last vector of at most 8 columns runs on a 256-bit register: a CPU
        /// that issues a 512-bit FMA as two 256-bit halves (AMD Zen 4) does it in
        /// half the time, and the model's 36-wide products (36 filters) leave 4 of
        /// 16 lanes in their last vector. Same lanes, same chains, same bits.
        "avx512f,avx512vl",
        4,
        4,
        4,
        4,
        // Few rows: more columns per strip, so that enough independent FMA
        // chains hide the FMA latency (one row: 256 columns, the whole B=1
        // recurrence, in one sweep).
        8,
        16,
    );

    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f,avx512vl")]
    unsafe fn block<const M: usize, const NV: usize>(
        c: &mut [f32],
        ldc: usize,
        acc: Init<'_>,
        a: Lhs<'_>,
        b: &[f32],
        ldb: usize,
        k: usize,
        n: usize,
    ) {
        let vectors = n.div_ceil(16);
        let tail = n - 16 * (vectors - 1);
        let last = if tail == 16 {
            u16::MAX
        } else {
            (1u16 << tail) - 1
        };
        let half = tail <= 8;
        let mut v0 = 0;
        // SAFETY (every call): columns 16 v0 .. min(16 (v0 + NV), n) of rows
        // 0..M, inside the views; lanes past n are masked off.
        while v0 + NV <= vectors {
            let j = 16 * v0;
            unsafe {
                if v0 + NV < vectors {
                    strip::<M, NV, false>(c, ldc, acc, a, b, ldb, k, j, u16::MAX)
                } else if half {
                    strip::<M, NV, true>(c, ldc, acc, a, b, ldb, k, j, last)
                } else {
                    strip::<M, NV, false>(c, ldc, acc, a, b, ldb, k, j, last)
                }
            };
            v0 += NV;
        }
        // The remaining vectors (fewer than NV), at most 8 per strip.
        while v0 < vectors {
            let r = (vectors - v0).min(8);
            let end = v0 + r == vectors;
            let mask = if end { last } else { u16::MAX };
            let j = 16 * v0;
            unsafe {
                if end && half {
                    narrow::<M, true>(r, c, ldc, acc, a, b, ldb, k, j, mask)
                } else {
                    narrow::<M, false>(r, c, ldc, acc, a, b, ldb, k, j, mask)
                }
            }
            v0 += r;
        }
    }

    /// [`strip`] of `r` (1 to 8) vectors.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f,avx512vl")]
    #[inline]
    unsafe fn narrow<const M: usize, const HALF: bool>(
        r: usize,
        c: &mut [f32],
        ldc: usize,
        acc: Init<'_>,
        a: Lhs<'_>,
        b: &[f32],
        ldb: usize,
        k: usize,
        j: usize,
        mask: u16,
    ) {
        // SAFETY: the caller's (`block`'s) contract for columns j..j+16r.
        unsafe {
            match r {
                1 => strip::<M, 1, HALF>(c, ldc, acc, a, b, ldb, k, j, mask),
                2 => strip::<M, 2, HALF>(c, ldc, acc, a, b, ldb, k, j, mask),
                3 => strip::<M, 3, HALF>(c, ldc, acc, a, b, ldb, k, j, mask),
                4 => strip::<M, 4, HALF>(c, ldc, acc, a, b, ldb, k, j, mask),
                5 => strip::<M, 5, HALF>(c, ldc, acc, a, b, ldb, k, j, mask),
                6 => strip::<M, 6, HALF>(c, ldc, acc, a, b, ldb, k, j, mask),
                7 => strip::<M, 7, HALF>(c, ldc, acc, a, b, ldb, k, j, mask),
                _ => strip::<M, 8, HALF>(c, ldc, acc, a, b, ldb, k, j, mask),
            }
        }
    }

    /// Columns `j..j + 16 NV` of rows `0..M`; the last vector only in the lanes
    /// of `mask`, and, when `HALF` (then `mask` has at most the low 8 lanes),
    /// on a 256-bit register.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f,avx512vl")]
    #[inline]
    unsafe fn strip<const M: usize, const NV: usize, const HALF: bool>(
        c: &mut [f32],
        ldc: usize,
        init: Init<'_>,
        a: Lhs<'_>,
        b: &[f32],
        ldb: usize,
        k: usize,
        j: usize,
        mask: u16,
    ) {
        let lanes = |v: usize| if v + 1 == NV { mask } else { u16::MAX };
        let half = |v: usize| HALF && v + 1 == NV;
        let (lo, hi) = (_mm512_castps512_ps256, _mm512_castps256_ps512);
        let mut acc = [[_mm512_setzero_ps(); NV]; M];
        let (ap, bp, cp) = (a.data.as_ptr(), b.as_ptr(), c.as_mut_ptr());
        for p in 0..k {
            // SAFETY: row p < k of B, unmasked columns < n: within
            // (k-1) ldb + n <= b.len(). A: rows < M, column p < k.
            unsafe {
                let row = bp.add(p * ldb + j);
                let mut bv = [_mm512_setzero_ps(); NV];
                for (v, x) in bv.iter_mut().enumerate() {
                    *x = if half(v) {
                        hi(_mm256_maskz_loadu_ps(lanes(v) as u8, row.add(16 * v)))
                    } else {
                        _mm512_maskz_loadu_ps(lanes(v), row.add(16 * v))
                    };
                }
                for (i, acc_i) in acc.iter_mut().enumerate() {
                    let ai = _mm512_set1_ps(*ap.add(i * a.rs + p * a.cs));
                    for (v, (s, &x)) in acc_i.iter_mut().zip(&bv).enumerate() {
                        *s = if half(v) {
                            hi(_mm256_fmadd_ps(lo(ai), lo(x), lo(*s)))
                        } else {
                            _mm512_fmadd_ps(ai, x, *s)
                        };
                    }
                }
            }
        }
        for (i, acc_i) in acc.iter().enumerate() {
            for (v, &s) in acc_i.iter().enumerate() {
                // SAFETY: row i < M, unmasked columns < n of C.
                unsafe {
                    let out = cp.add(i * ldc + j + 16 * v);
                    if half(v) {
                        let m8 = lanes(v) as u8;
                        let s = lo(s);
                        let s = match init {
                            Init::Store => s,
                            Init::Add => _mm256_add_ps(_mm256_maskz_loadu_ps(m8, out), s),
                            Init::Bias(bias) => _mm256_add_ps(
                                _mm256_maskz_loadu_ps(m8, bias.as_ptr().add(j + 16 * v)),
                                s,
                            ),
                        };
                        _mm256_mask_storeu_ps(out, m8, s);
                        continue;
                    }
                    let s = match init {
                        Init::Store => s,
                        Init::Add => _mm512_add_ps(_mm512_maskz_loadu_ps(lanes(v), out), s),
                        Init::Bias(bias) => _mm512_add_ps(
                            _mm512_maskz_loadu_ps(lanes(v), bias.as_ptr().add(j + 16 * v)),
                            s,
                        ),
                    };
                    _mm512_mask_storeu_ps(out, lanes(v), s);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(len: usize, seed: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (((i * 7919 + seed * 104_729) % 2003) as f32 / 1001.0 - 1.0) * 0.7)
            .collect()
    }

    /// The reference: the same fused chain, element by element.
    #[allow(clippy::too_many_arguments)]
    fn reference(
        c: &mut [f32],
        ldc: usize,
        acc: Init<'_>,
        a: Lhs<'_>,
        b: &[f32],
        ldb: usize,
        (m, k, n): (usize, usize, usize),
    ) {
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f32;
                for p in 0..k {
                    s = a.data[i * a.rs + p * a.cs].mul_add(b[p * ldb + j], s);
                }
                c[i * ldc + j] = match acc {
                    Init::Store => s,
                    Init::Add => c[i * ldc + j] + s,
                    Init::Bias(bias) => bias[j] + s,
                };
            }
        }
    }

    type Kernel = fn(&mut [f32], usize, Init<'_>, Lhs<'_>, &[f32], usize, (usize, usize, usize));

    /// Every code path this CPU can run, not only the one `gemm_f32` picks.
    fn paths() -> Vec<(&'static str, Kernel)> {
        let mut v: Vec<(&'static str, Kernel)> =
            vec![("portable", |c, ldc, acc, a, b, ldb, (m, k, n)| {
                columns(c, ldc, acc, a, b, ldb, m, k, 0..n)
            })];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                v.push(("avx2", |c, ldc, acc, a, b, ldb, (m, k, n)| {
                    // SAFETY: AVX2 and FMA detected; the test sizes its slices
                    // to the views.
                    unsafe { avx2::gemm(c, ldc, acc, a, b, ldb, m, k, n) }
                }));
            }
            if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512vl")
            {
                v.push(("avx512", |c, ldc, acc, a, b, ldb, (m, k, n)| {
                    // SAFETY: AVX-512F and VL detected; slices sized to the views.
                    unsafe { avx512::gemm(c, ldc, acc, a, b, ldb, m, k, n) }
                }));
            }
        }
        v
    }

    #[test]
    fn same_bits_as_the_fused_chain_for_every_path_tile_and_edge() {
        let shapes = [
            (64, 256),
            (256, 64),
            (1, 1),
            (3, 7),
            (17, 9),
            (5, 71),
            (2, 150),
            (9, 36),
        ];
        for (name, path) in paths() {
            for m in (1..=MAX_ROWS).chain([13, 37]) {
                for &(k, n) in &shapes {
                    let bias = data(n, 4);
                    let inits = [
                        (Init::Store, false),
                        (Init::Add, false),
                        (Init::Add, true),
                        (Init::Bias(&bias), false),
                    ];
                    for (acc, transposed) in inits {
                        // Strided views with padding, as the layers read them.
                        let (ldb, ldc) = (n + 5, n + 2);
                        let (rs, cs) = if transposed { (1, m + 3) } else { (k + 3, 1) };
                        let ad = data(m * k + (m + 3) * (k + 3), 1);
                        let a = Lhs { data: &ad, rs, cs };
                        let b = data(k * ldb, 2);
                        let mut got = data(m * ldc, 3);
                        let mut want = got.clone();
                        path(&mut got, ldc, acc, a, &b, ldb, (m, k, n));
                        reference(&mut want, ldc, acc, a, &b, ldb, (m, k, n));
                        let same = got
                            .iter()
                            .zip(&want)
                            .all(|(x, y)| x.to_bits() == y.to_bits());
                        assert!(same, "{name}: m {m} k {k} n {n} {acc:?} A^T {transposed}");
                    }
                }
            }
        }
    }

    #[test]
    fn empty_inner_dimension_gives_zero_or_keeps_c() {
        if !takes(2, 0, 3) {
            return;
        }
        let a = Lhs {
            data: &[],
            rs: 0,
            cs: 1,
        };
        let mut c = vec![5.0f32; 6];
        assert!(gemm_f32(&mut c, 3, true, a, &[], 3, (2, 0, 3)));
        assert_eq!(c, vec![5.0; 6]);
        assert!(gemm_f32(&mut c, 3, false, a, &[], 3, (2, 0, 3)));
        assert_eq!(c, vec![0.0; 6]);
    }

    #[test]
    fn declines_tall_products_with_a_big_right_operand() {
        let (m, k, n) = (600, 1024, 512);
        assert!(!takes(m, k, n));
        let (a, b) = (vec![1.0; m * k], vec![1.0; k * n]);
        let mut c = vec![7.0; m * n];
        let lhs = Lhs {
            data: &a,
            rs: k,
            cs: 1,
        };
        assert!(!gemm_f32(&mut c, n, false, lhs, &b, n, (m, k, n)));
        assert!(c.iter().all(|&v| v == 7.0));
    }
}
