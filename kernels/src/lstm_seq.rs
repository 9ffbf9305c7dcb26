//! The serial part of one LSTM direction, every time step in one call: forward
//! (recurrent product, then the cell) and backward (cell backward, then the
//! recurrent product), f32 on x86-64 CPUs with AVX-512F, or AVX2 and FMA.
//!
//! These loops are the critical path of the model: 2 x 256 dependent steps per
//! pass, each a `(B, H) x (H, 4H)` product (`(B, 4H) x (4H, H)` backward) of a
//! few microseconds or less. Doing the whole loop in one call removes the
//! per-step dispatch, and the right operand gets a layout the loop can stream:
//!
//! - Packed once per call into a 64-byte aligned buffer: an unaligned 64-byte
//!   load touches two cache lines, and `W_hh^T` in a `Vec` is 16-byte aligned,
//!   so every load of the old per-step product split (0.66 -> 0.42 us per
//!   B = 1 step from alignment alone, `benches/README.md`).
//! - Swept in strips of 4 vectors (64 columns; with AVX2, 16 ymm registers:
//!   strips of 16 to 64 columns, fewer the more rows), and in alternating order
//!   on successive sweeps ("boustrophedon"): `W_hh^T` is 64 KiB for H = 64,
//!   more than L1 (32 or 48 KiB per core on the x86-64 server cores we ran on), so a
//!   sweep in the same order every step streams all of it from L2, while the
//!   reversed sweep starts with what the previous one left in L1. Rows are padded to an odd number of cache lines
//!   ([`packed_ld`]): with 16 lines (1 KiB) per row the 64 rows of one strip
//!   would fall into 4 of L1's 64 sets and evict each other.
//!
//! Bits: every product element is the fused multiply-add chain over `p = 0..k`
//! in order from zero that [`crate::small_gemm`] computes, added once to (or
//! stored into) its destination, and the cells are [`crate::lstm_cell`]'s
//! formulas, so the result is bit-identical to the per-step path (`gemm` then
//! `lstm_cell::forward` / `backward` per row) the layer uses elsewhere: only the
//! order in which independent elements are computed changes.
//!
//! State layout (the layer's, see `fivebar::nn::lstm`): `c` and `h` are
//! *shifted* `(B, T+1, H)` buffers: the forward direction keeps time `t` in slot
//! `t + 1` and its zero start in slot 0; the reverse direction keeps time `t`
//! in slot `t` and its zero start in slot `T`. `gates` and `d_pre` are
//! `(B, T, 4H)`, `tanh_c` is `(B, T, H)`.

use crate::activation::{as_f32, as_f32_mut};
use crate::Real;

/// Vectors of 16 columns per strip of the recurrent product (4 x 16 columns,
/// x 6 rows = 24 accumulators of AVX-512's 32 registers).
const STRIP: usize = 4;
/// Rows per register block.
const ROWS: usize = 6;

/// Row stride, in f32, of a packed right operand with `n` columns: see
/// [`crate::gemm::packed_ld`] (strips of `STRIP` vectors here too).
pub fn packed_ld(n: usize) -> usize {
    crate::gemm::packed_ld(n)
}

/// Elements of the scratch buffer [`forward`] needs for `hidden` units:
/// `H` rows of [`packed_ld`]`(4H)` plus room to align it.
pub fn forward_pack_len(hidden: usize) -> usize {
    hidden * packed_ld(4 * hidden) + 16
}

/// Elements of the scratch buffer [`backward`] needs for `hidden` units:
/// `4H` rows of [`packed_ld`]`(H)` plus room to align it.
pub fn backward_pack_len(hidden: usize) -> usize {
    4 * hidden * packed_ld(hidden) + 16
}

/// Sizes and direction of one call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Batch rows B.
    pub b: usize,
    /// Time steps T.
    pub t: usize,
    /// Hidden units H.
    pub hidden: usize,
    /// The reverse direction (walks `t = T-1` down to 0, `h_prev = h_{t+1}`).
    pub reverse: bool,
}

impl Shape {
    fn time(&self, step: usize) -> usize {
        if self.reverse {
            self.t - 1 - step
        } else {
            step
        }
    }
    /// Slot of `h_prev`/`c_prev` of time `ti` in the shifted state buffers.
    fn prev(&self, ti: usize) -> usize {
        ti + usize::from(self.reverse)
    }
    /// Slot of the state of time `ti` itself.
    fn cur(&self, ti: usize) -> usize {
        ti + 1 - usize::from(self.reverse)
    }
}

/// Whether [`forward`] and [`backward`] run on this CPU for `T`: they need
/// f32 and AVX-512F, or AVX2 and FMA, allowed by the `FIVEBAR_ISA` cap of
/// [`crate::cpu`] (under `FIVEBAR_ISA=portable` this is false and the layer
/// takes the per-step path).
pub fn available<T: Real>() -> bool {
    core::any::TypeId::of::<T>() == core::any::TypeId::of::<f32>() && best_isa().is_some()
}

/// The vector instruction sets the loops are written for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Isa {
    Avx512,
    Avx2,
}

/// The widest of them this CPU has and [`crate::cpu`] allows.
fn best_isa() -> Option<Isa> {
    match crate::cpu::level() {
        crate::cpu::Level::Avx512 => Some(Isa::Avx512),
        crate::cpu::Level::Avx2 => Some(Isa::Avx2),
        crate::cpu::Level::Portable => None,
    }
}

/// Every one this CPU has, widest first (the tests run each, whatever the cap).
#[cfg(test)]
fn supported() -> Vec<Isa> {
    #[allow(unused_mut)]
    let mut v = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            v.push(Isa::Avx512);
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            v.push(Isa::Avx2);
        }
    }
    v
}

/// The 64-byte aligned start of `buf` (in elements).
fn align_offset(buf: &[f32]) -> usize {
    (64 - buf.as_ptr() as usize % 64) % 64 / 4
}

/// The forward recurrence of one direction over all `T` steps.
///
/// On entry `gates` holds the input projection plus both biases; on exit the
/// gate activations `i, f, g, o`; `c`, `h` (shifted) and `tanh_c` are filled,
/// except the zero start slot, which the caller has set. `w_hh` is PyTorch's
/// `(4H, H)`; `pack` is scratch of [`forward_pack_len`] elements.
///
/// Returns `false`, touching nothing, when [`available`] says no: the caller
/// then runs the per-step path, which gives the same bits.
#[allow(clippy::too_many_arguments)]
pub fn forward<T: Real>(
    w_hh: &[T],
    pack: &mut [T],
    gates: &mut [T],
    c: &mut [T],
    h: &mut [T],
    tanh_c: &mut [T],
    s: Shape,
) -> bool {
    forward_on(best_isa(), w_hh, pack, gates, c, h, tanh_c, s)
}

/// [`forward`] with the instruction set `isa` (one this CPU has), or `false`.
#[allow(clippy::too_many_arguments)]
fn forward_on<T: Real>(
    isa: Option<Isa>,
    w_hh: &[T],
    pack: &mut [T],
    gates: &mut [T],
    c: &mut [T],
    h: &mut [T],
    tanh_c: &mut [T],
    s: Shape,
) -> bool {
    let Some(isa) = isa else {
        return false;
    };
    let (Some(w_hh), Some(pack), Some(gates), Some(c), Some(h), Some(tanh_c)) = (
        as_f32(w_hh),
        as_f32_mut(pack),
        as_f32_mut(gates),
        as_f32_mut(c),
        as_f32_mut(h),
        as_f32_mut(tanh_c),
    ) else {
        return false;
    };
    let (b, t, hd) = (s.b, s.t, s.hidden);
    let g4 = 4 * hd;
    assert!(
        w_hh.len() == g4 * hd
            && pack.len() >= forward_pack_len(hd)
            && gates.len() == b * t * g4
            && c.len() == b * (t + 1) * hd
            && h.len() == b * (t + 1) * hd
            && tanh_c.len() == b * t * hd,
        "lstm_seq::forward: buffer sizes do not match B={b}, T={t}, H={hd}"
    );
    if b == 0 || t == 0 || hd == 0 {
        return true;
    }
    let ld = packed_ld(g4);
    let off = align_offset(pack);
    let wt = &mut pack[off..off + hd * ld];
    // W_hh^T (H, 4H) with zero padding columns: row p holds column p of W_hh.
    for row in wt.chunks_exact_mut(ld) {
        row[g4..].fill(0.0);
    }
    crate::gemm::transpose(w_hh, hd, (g4, hd), wt, ld);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `isa` is one this CPU has (`supported`), the only requirement of
    // the target_feature functions; the sizes asserted above are the ones they
    // index with, and the buffers are distinct borrows.
    unsafe {
        match isa {
            Isa::Avx512 => avx512::forward(wt, ld, gates, c, h, tanh_c, s),
            Isa::Avx2 => avx2::forward(wt, ld, gates, c, h, tanh_c, s),
        }
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = isa;
    true
}

/// The backward recurrence of one direction over all `T` steps, after
/// [`forward`] (or the per-step path) filled `gates`, `c` and `tanh_c`.
///
/// `dy` is the layer's output gradient `(B, T, dy_ld)`, this direction's `H`
/// columns starting at `dy_col`. Overwrites `d_pre (B, T, 4H)` with the
/// gradient of the gate pre-activations; `dh`, `dh_rec` and `dc` (`B x H`
/// each) are scratch. `w_hh` is PyTorch's `(4H, H)`; `pack` is scratch of
/// [`backward_pack_len`] elements. Returns `false`, touching nothing, when
/// [`available`] says no.
#[allow(clippy::too_many_arguments)]
pub fn backward<T: Real>(
    w_hh: &[T],
    pack: &mut [T],
    gates: &[T],
    c: &[T],
    tanh_c: &[T],
    dy: &[T],
    dy_at: (usize, usize),
    dh: &mut [T],
    dh_rec: &mut [T],
    dc: &mut [T],
    d_pre: &mut [T],
    s: Shape,
) -> bool {
    let isa = best_isa();
    backward_on(
        isa, w_hh, pack, gates, c, tanh_c, dy, dy_at, dh, dh_rec, dc, d_pre, s,
    )
}

/// [`backward`] with the instruction set `isa` (one this CPU has), or `false`.
#[allow(clippy::too_many_arguments)]
fn backward_on<T: Real>(
    isa: Option<Isa>,
    w_hh: &[T],
    pack: &mut [T],
    gates: &[T],
    c: &[T],
    tanh_c: &[T],
    dy: &[T],
    (dy_ld, dy_col): (usize, usize),
    dh: &mut [T],
    dh_rec: &mut [T],
    dc: &mut [T],
    d_pre: &mut [T],
    s: Shape,
) -> bool {
    let Some(isa) = isa else {
        return false;
    };
    let (
        Some(w_hh),
        Some(pack),
        Some(gates),
        Some(c),
        Some(tanh_c),
        Some(dy),
        Some(dh),
        Some(dh_rec),
        Some(dc),
        Some(d_pre),
    ) = (
        as_f32(w_hh),
        as_f32_mut(pack),
        as_f32(gates),
        as_f32(c),
        as_f32(tanh_c),
        as_f32(dy),
        as_f32_mut(dh),
        as_f32_mut(dh_rec),
        as_f32_mut(dc),
        as_f32_mut(d_pre),
    )
    else {
        return false;
    };
    let (b, t, hd) = (s.b, s.t, s.hidden);
    let g4 = 4 * hd;
    assert!(
        w_hh.len() == g4 * hd
            && pack.len() >= backward_pack_len(hd)
            && gates.len() == b * t * g4
            && d_pre.len() == b * t * g4
            && c.len() == b * (t + 1) * hd
            && tanh_c.len() == b * t * hd
            && dy_col + hd <= dy_ld
            && dy.len() == b * t * dy_ld
            && dh.len() == b * hd
            && dh_rec.len() == b * hd
            && dc.len() == b * hd,
        "lstm_seq::backward: buffer sizes do not match B={b}, T={t}, H={hd}"
    );
    if b == 0 || t == 0 || hd == 0 {
        return true;
    }
    let ld = packed_ld(hd);
    let off = align_offset(pack);
    let w = &mut pack[off..off + g4 * ld];
    for (row, src) in w.chunks_exact_mut(ld).zip(w_hh.chunks_exact(hd)) {
        row[..hd].copy_from_slice(src);
        row[hd..].fill(0.0);
    }
    let dy_at = (dy_ld, dy_col);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `isa` is one this CPU has (`supported`); the sizes asserted above
    // are the ones they index with, and the buffers are distinct borrows.
    unsafe {
        match isa {
            Isa::Avx512 => {
                avx512::backward(w, ld, gates, c, tanh_c, dy, dy_at, dh, dh_rec, dc, d_pre, s)
            }
            Isa::Avx2 => {
                avx2::backward(w, ld, gates, c, tanh_c, dy, dy_at, dh, dh_rec, dc, d_pre, s)
            }
        }
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (isa, dy_at);
    true
}

/// `C (m x n) (+)= A (m x k) W (k x n)` for `m <= ROWS` rows: `(c, ldc, acc,
/// a, lda, cs, w, ldw, (m, k, n), reversed)` as each ISA's `product` takes them.
#[cfg(target_arch = "x86_64")]
type ProductArgs = (
    *mut f32,
    usize,
    bool,
    *const f32,
    usize,
    usize,
    *const f32,
    usize,
    (usize, usize, usize),
    bool,
);

/// The forward loop both ISAs run, with their `product` and `cell` (gates,
/// c_prev, c, tanh_c, h of one row, H units) inlined into the caller's
/// `target_feature` function.
///
/// # Safety
/// The buffers have the sizes [`forward_on`] asserts for `s`, `wt` is the
/// aligned `(H, ld)` packed `W_hh^T`, and `product` and `cell` may run here.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn forward_steps(
    wt: &[f32],
    ld: usize,
    gates: &mut [f32],
    c: &mut [f32],
    h: &mut [f32],
    tanh_c: &mut [f32],
    s: Shape,
    product: impl Fn(ProductArgs),
    cell: impl Fn(*mut f32, *const f32, *mut f32, *mut f32, *mut f32, usize),
) {
    let (b, t, hd) = (s.b, s.t, s.hidden);
    let g4 = 4 * hd;
    let (gp, cp, hp, tp) = (
        gates.as_mut_ptr(),
        c.as_mut_ptr(),
        h.as_mut_ptr(),
        tanh_c.as_mut_ptr(),
    );
    let mut reversed = false;
    for step in 0..t {
        let ti = s.time(step);
        let (prev, cur) = (s.prev(ti), s.cur(ti));
        // pre_t += h_prev W_hh^T; skipped on the first step (h_prev = 0).
        if step > 0 {
            let mut i0 = 0;
            while i0 < b {
                let mr = (b - i0).min(ROWS);
                // Rows i0..i0+mr of the gates at time ti (row stride T 4H) and
                // of h at slot prev (row stride (T+1) H), inside the asserted
                // lengths; wt is (H, ld) with ld >= 4H.
                // SAFETY: pointer offsets inside those buffers (the caller's contract).
                let (g, hprev) = unsafe {
                    (
                        gp.add((i0 * t + ti) * g4),
                        hp.add((i0 * (t + 1) + prev) * hd),
                    )
                };
                product((
                    g,
                    t * g4,
                    true,
                    hprev,
                    (t + 1) * hd,
                    1,
                    wt.as_ptr(),
                    ld,
                    (mr, hd, g4),
                    reversed,
                ));
                reversed = !reversed;
                i0 += mr;
            }
        }
        for bi in 0..b {
            let row = bi * (t + 1) * hd;
            // One gates row (4H), the prev and cur slots (H each, distinct
            // since prev != cur) of c, and H of tanh_c and h.
            // SAFETY: offsets inside the asserted lengths (the caller's contract).
            unsafe {
                cell(
                    gp.add((bi * t + ti) * g4),
                    cp.add(row + prev * hd),
                    cp.add(row + cur * hd),
                    tp.add((bi * t + ti) * hd),
                    hp.add(row + cur * hd),
                    hd,
                )
            };
        }
    }
}

/// The backward loop both ISAs run, with their `product` inlined into the
/// caller's `target_feature` function (the cell backward is
/// [`crate::lstm_cell`]'s body, compiled there).
///
/// # Safety
/// The buffers have the sizes [`backward_on`] asserts for `s`, `w` is the
/// aligned `(4H, ld)` copy of `W_hh`, and `product` may run here.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn backward_steps(
    w: &[f32],
    ld: usize,
    gates: &[f32],
    c: &[f32],
    tanh_c: &[f32],
    dy: &[f32],
    (dy_ld, dy_col): (usize, usize),
    dh: &mut [f32],
    dh_rec: &mut [f32],
    dc: &mut [f32],
    d_pre: &mut [f32],
    s: Shape,
    product: impl Fn(ProductArgs),
) {
    let (b, t, hd) = (s.b, s.t, s.hidden);
    let g4 = 4 * hd;
    // dc carries dL/dc_t from the later step (zero after the last one);
    // dh_rec the recurrent part of dL/dh_t, d_pre_{next} W_hh.
    dc.fill(0.0);
    dh_rec.fill(0.0);
    let mut reversed = false;
    for step in (0..t).rev() {
        let ti = s.time(step);
        let prev = s.prev(ti);
        for bi in 0..b {
            let dhr = &mut dh[bi * hd..(bi + 1) * hd];
            let yo = (bi * t + ti) * dy_ld + dy_col;
            for ((d, &a), &r) in dhr
                .iter_mut()
                .zip(&dy[yo..yo + hd])
                .zip(&dh_rec[bi * hd..(bi + 1) * hd])
            {
                *d = a + r;
            }
            let gi = (bi * t + ti) * g4;
            let si = (bi * t + ti) * hd;
            let ci = (bi * (t + 1) + prev) * hd;
            crate::lstm_cell::backward_body::<f32>(
                &gates[gi..gi + g4],
                &c[ci..ci + hd],
                &tanh_c[si..si + hd],
                dhr,
                &mut dc[bi * hd..(bi + 1) * hd],
                &mut d_pre[gi..gi + g4],
            );
        }
        // dh_prev = d_pre_t W_hh; not needed after the first forward step.
        if step > 0 {
            let mut i0 = 0;
            while i0 < b {
                let mr = (b - i0).min(ROWS);
                // Rows i0..i0+mr of dh_rec (B, H) and of d_pre at time ti (row
                // stride T 4H); w is (4H, ld) with ld >= H.
                // SAFETY: offsets inside the asserted lengths (the caller's contract).
                let (out, dp) = unsafe {
                    (
                        dh_rec.as_mut_ptr().add(i0 * hd),
                        d_pre.as_ptr().add((i0 * t + ti) * g4),
                    )
                };
                product((
                    out,
                    hd,
                    false,
                    dp,
                    t * g4,
                    1,
                    w.as_ptr(),
                    ld,
                    (mr, g4, hd),
                    reversed,
                ));
                reversed = !reversed;
                i0 += mr;
            }
        }
    }
}

/// The entry points of one ISA's module, `forward` and `backward` over
/// `forward_steps` and `backward_steps`, compiled for `$feature` with the
/// module's `product` and the cell forward `$cell` inlined.
#[cfg(target_arch = "x86_64")]
macro_rules! entry_points {
    ($feature:literal, $cell:expr $(,)?) => {
        /// See [`super::forward`]; `wt` is the aligned `(H, ld)` packed `W_hh^T`.
        #[target_feature(enable = $feature)]
        pub(super) unsafe fn forward(
            wt: &[f32],
            ld: usize,
            gates: &mut [f32],
            c: &mut [f32],
            h: &mut [f32],
            tanh_c: &mut [f32],
            s: Shape,
        ) {
            // SAFETY: the caller's contract (`forward_on`'s asserts) is
            // `forward_steps`' and `product`'s; the cell gets one row's disjoint
            // ranges of those buffers.
            unsafe {
                super::forward_steps(
                    wt,
                    ld,
                    gates,
                    c,
                    h,
                    tanh_c,
                    s,
                    |(c, ldc, acc, a, lda, cs, w, ldw, mkn, reversed)| {
                        product(c, ldc, acc, a, lda, cs, w, ldw, mkn, reversed)
                    },
                    $cell,
                )
            }
        }

        /// See [`super::backward`]; `w` is the aligned `(4H, ld)` copy of `W_hh`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = $feature)]
        pub(super) unsafe fn backward(
            w: &[f32],
            ld: usize,
            gates: &[f32],
            c: &[f32],
            tanh_c: &[f32],
            dy: &[f32],
            dy_at: (usize, usize),
            dh: &mut [f32],
            dh_rec: &mut [f32],
            dc: &mut [f32],
            d_pre: &mut [f32],
            s: Shape,
        ) {
            // SAFETY: the caller's contract (`backward_on`'s asserts) is
            // `backward_steps`' and `product`'s.
            unsafe {
                super::backward_steps(
                    w,
                    ld,
                    gates,
                    c,
                    tanh_c,
                    dy,
                    dy_at,
                    dh,
                    dh_rec,
                    dc,
                    d_pre,
                    s,
                    |(c, ldc, acc, a, lda, cs, w, ldw, mkn, reversed)| {
                        product(c, ldc, acc, a, lda, cs, w, ldw, mkn, reversed)
                    },
                )
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{Shape, STRIP};
    use core::arch::x86_64::*;

    entry_points!("avx512f", |g, cp, cn, tc, h, hd| crate::simd::cell_forward(
        g, cp, cn, tc, h, hd
    ));

    /// `C (m x n) (+)= A (m x k) W (k x n)` for `m <= ROWS` rows, `W` aligned
    /// with row stride `ldw` (a multiple of 16, zero-padded past `n`), swept in
    /// strips of [`STRIP`] vectors, last strip first when `reversed`. `A`'s
    /// element `(i, p)` is at `a + i lda + p cs`.
    ///
    /// # Safety
    /// Every index named above must be inside its buffer.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn product(
        c: *mut f32,
        ldc: usize,
        acc: bool,
        a: *const f32,
        lda: usize,
        cs: usize,
        w: *const f32,
        ldw: usize,
        (m, k, n): (usize, usize, usize),
        reversed: bool,
    ) {
        let vectors = n.div_ceil(16);
        let strips = vectors.div_ceil(STRIP);
        let tail = n - 16 * (vectors - 1);
        let last: u16 = if tail == 16 {
            u16::MAX
        } else {
            (1u16 << tail) - 1
        };
        for q in 0..strips {
            let sidx = if reversed { strips - 1 - q } else { q };
            let v0 = sidx * STRIP;
            let nv = (vectors - v0).min(STRIP);
            let mask = if v0 + nv == vectors { last } else { u16::MAX };
            let args = (c, ldc, acc, a, lda, cs, w, ldw, k, v0, mask);
            // SAFETY: strip columns 16 v0 .. 16 (v0 + nv) of rows 0..m, the
            // last vector masked to n; the caller's contract covers the rest.
            unsafe {
                match (m, nv) {
                    (6, 4) => strip::<6, 4>(args),
                    (6, 3) => strip::<6, 3>(args),
                    (6, 2) => strip::<6, 2>(args),
                    (6, _) => strip::<6, 1>(args),
                    (5, 4) => strip::<5, 4>(args),
                    (5, 3) => strip::<5, 3>(args),
                    (5, 2) => strip::<5, 2>(args),
                    (5, _) => strip::<5, 1>(args),
                    (4, 4) => strip::<4, 4>(args),
                    (4, 3) => strip::<4, 3>(args),
                    (4, 2) => strip::<4, 2>(args),
                    (4, _) => strip::<4, 1>(args),
                    (3, 4) => strip::<3, 4>(args),
                    (3, 3) => strip::<3, 3>(args),
                    (3, 2) => strip::<3, 2>(args),
                    (3, _) => strip::<3, 1>(args),
                    (2, 4) => strip::<2, 4>(args),
                    (2, 3) => strip::<2, 3>(args),
                    (2, 2) => strip::<2, 2>(args),
                    (2, _) => strip::<2, 1>(args),
                    (_, 4) => strip::<1, 4>(args),
                    (_, 3) => strip::<1, 3>(args),
                    (_, 2) => strip::<1, 2>(args),
                    (_, _) => strip::<1, 1>(args),
                }
            }
        }
    }

    type StripArgs = (
        *mut f32,
        usize,
        bool,
        *const f32,
        usize,
        usize,
        *const f32,
        usize,
        usize,
        usize,
        u16,
    );

    /// Columns `16 v0 .. 16 (v0 + NV)` of rows `0..M`: one fused chain over
    /// `p = 0..k` per element, then added to (or stored into) `C`, the last
    /// vector only in the lanes of `mask`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn strip<const M: usize, const NV: usize>(
        (c, ldc, acc, a, lda, cs, w, ldw, k, v0, mask): StripArgs,
    ) {
        let lanes = |v: usize| if v + 1 == NV { mask } else { u16::MAX };
        let mut sum = [[_mm512_setzero_ps(); NV]; M];
        for p in 0..k {
            // SAFETY: row p < k of W, columns inside its padded row (aligned:
            // ldw and 16 v0 are multiples of 16 and W starts aligned); A's rows
            // < M at column p.
            unsafe {
                let row = w.add(p * ldw + 16 * v0);
                let mut wv = [_mm512_setzero_ps(); NV];
                for (v, x) in wv.iter_mut().enumerate() {
                    *x = _mm512_load_ps(row.add(16 * v));
                }
                for (i, s) in sum.iter_mut().enumerate() {
                    let ai = _mm512_set1_ps(*a.add(i * lda + p * cs));
                    for (sv, &x) in s.iter_mut().zip(&wv) {
                        *sv = _mm512_fmadd_ps(ai, x, *sv);
                    }
                }
            }
        }
        for (i, s) in sum.iter().enumerate() {
            for (v, &x) in s.iter().enumerate() {
                // SAFETY: row i < M, unmasked columns < n of C.
                unsafe {
                    let out = c.add(i * ldc + 16 * (v0 + v));
                    let x = if acc {
                        _mm512_add_ps(_mm512_maskz_loadu_ps(lanes(v), out), x)
                    } else {
                        x
                    };
                    _mm512_mask_storeu_ps(out, lanes(v), x);
                }
            }
        }
    }
}

/// The same loops with 8-lane AVX2 registers, for x86-64 CPUs without AVX-512
/// (AMD before Zen 4, most Intel client parts): 16 ymm registers hold up to
/// 12 accumulators, so the strips narrow as the rows grow (1 row: 8 vectors,
/// 6 rows: 2), the tiles of [`crate::small_gemm`]'s AVX2 path. Bits as above:
/// the same fused chain per element, the same cell formulas
/// ([`crate::lstm_cell`]'s body, compiled here for AVX2 and FMA).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::Shape;
    use core::arch::x86_64::*;
    use core::slice::{from_raw_parts, from_raw_parts_mut};

    entry_points!("avx2,fma", |g, cp, cn, tc, h, hd| {
        crate::lstm_cell::forward_f32_body(
            from_raw_parts_mut(g, 4 * hd),
            from_raw_parts(cp, hd),
            from_raw_parts_mut(cn, hd),
            from_raw_parts_mut(tc, hd),
            from_raw_parts_mut(h, hd),
        )
    });

    /// `C (m x n) (+)= A (m x k) W (k x n)` for `m <= ROWS` rows, `W` aligned
    /// with row stride `ldw` (a multiple of 16, zero-padded past `n`), swept in
    /// strips of up to `NV` vectors (`m x NV <= 12` accumulators), last strip
    /// first when `reversed`. `A`'s element `(i, p)` is at `a + i lda + p cs`.
    ///
    /// # Safety
    /// Every index named above must be inside its buffer.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn product(
        c: *mut f32,
        ldc: usize,
        acc: bool,
        a: *const f32,
        lda: usize,
        cs: usize,
        w: *const f32,
        ldw: usize,
        mkn: (usize, usize, usize),
        reversed: bool,
    ) {
        let args = (c, ldc, acc, a, lda, cs, w, ldw);
        // SAFETY: the caller's contract, passed on.
        unsafe {
            match mkn.0 {
                6 => sweep::<6, 2>(args, mkn, reversed),
                5 => sweep::<5, 2>(args, mkn, reversed),
                4 => sweep::<4, 3>(args, mkn, reversed),
                3 => sweep::<3, 4>(args, mkn, reversed),
                2 => sweep::<2, 6>(args, mkn, reversed),
                _ => sweep::<1, 8>(args, mkn, reversed),
            }
        }
    }

    type Args = (
        *mut f32,
        usize,
        bool,
        *const f32,
        usize,
        usize,
        *const f32,
        usize,
    );

    /// [`product`] for `M` rows in strips of `NV` vectors; the last strip has
    /// the vectors left, its last vector masked to the columns left.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn sweep<const M: usize, const NV: usize>(
        args: Args,
        (_, k, n): (usize, usize, usize),
        reversed: bool,
    ) {
        let vectors = n.div_ceil(8);
        let strips = vectors.div_ceil(NV);
        let tail = n - 8 * (vectors - 1);
        for q in 0..strips {
            let sidx = if reversed { strips - 1 - q } else { q };
            let v0 = sidx * NV;
            let nv = (vectors - v0).min(NV);
            let lanes = if v0 + nv == vectors { tail } else { 8 };
            let at = (k, v0, lanes);
            // SAFETY: strip columns 8 v0 .. 8 (v0 + nv) of rows 0..M, the last
            // vector masked to n; the caller's contract covers the rest.
            unsafe {
                match nv {
                    8 => strip::<M, 8>(args, at),
                    7 => strip::<M, 7>(args, at),
                    6 => strip::<M, 6>(args, at),
                    5 => strip::<M, 5>(args, at),
                    4 => strip::<M, 4>(args, at),
                    3 => strip::<M, 3>(args, at),
                    2 => strip::<M, 2>(args, at),
                    _ => strip::<M, 1>(args, at),
                }
            }
        }
    }

    /// Columns `8 v0 .. 8 (v0 + NV)` of rows `0..M`: one fused chain over
    /// `p = 0..k` per element, then added to (or stored into) `C`, the last
    /// vector only in its first `lanes` lanes.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn strip<const M: usize, const NV: usize>(
        (c, ldc, acc, a, lda, cs, w, ldw): Args,
        (k, v0, lanes): (usize, usize, usize),
    ) {
        let mask = _mm256_cmpgt_epi32(
            _mm256_set1_epi32(lanes as i32),
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
        );
        let mut sum = [[_mm256_setzero_ps(); NV]; M];
        for p in 0..k {
            // SAFETY: row p < k of W, columns inside its padded row (aligned:
            // ldw and 8 v0 are multiples of 8 and W starts 64-byte aligned);
            // A's rows < M at column p.
            unsafe {
                let row = w.add(p * ldw + 8 * v0);
                let mut wv = [_mm256_setzero_ps(); NV];
                for (v, x) in wv.iter_mut().enumerate() {
                    *x = _mm256_load_ps(row.add(8 * v));
                }
                for (i, s) in sum.iter_mut().enumerate() {
                    let ai = _mm256_set1_ps(*a.add(i * lda + p * cs));
                    for (sv, &x) in s.iter_mut().zip(&wv) {
                        *sv = _mm256_fmadd_ps(ai, x, *sv);
                    }
                }
            }
        }
        for (i, s) in sum.iter().enumerate() {
            for (v, &x) in s.iter().enumerate() {
                // SAFETY: row i < M, columns < n of C (the last vector masked).
                unsafe {
                    let out = c.add(i * ldc + 8 * (v0 + v));
                    if v + 1 == NV && lanes < 8 {
                        let x = if acc {
                            _mm256_add_ps(_mm256_maskload_ps(out, mask), x)
                        } else {
                            x
                        };
                        _mm256_maskstore_ps(out, mask, x);
                    } else {
                        let x = if acc {
                            _mm256_add_ps(_mm256_loadu_ps(out), x)
                        } else {
                            x
                        };
                        _mm256_storeu_ps(out, x);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{gemm, lstm_cell, Mat, MatMut, Op};

    fn data(len: usize, seed: usize, scale: f32) -> Vec<f32> {
        (0..len)
            .map(|i| (((i * 7919 + seed * 104_729) % 2003) as f32 / 1001.0 - 1.0) * scale)
            .collect()
    }

    struct Bufs {
        gates: Vec<f32>,
        c: Vec<f32>,
        h: Vec<f32>,
        tanh_c: Vec<f32>,
    }

    fn inputs(s: Shape) -> (Vec<f32>, Bufs) {
        let (b, t, hd) = (s.b, s.t, s.hidden);
        let w = data(4 * hd * hd, 1, 0.5);
        let bufs = Bufs {
            gates: data(b * t * 4 * hd, 2, 3.0),
            c: vec![0.0; b * (t + 1) * hd],
            h: vec![0.0; b * (t + 1) * hd],
            tanh_c: vec![0.0; b * t * hd],
        };
        (w, bufs)
    }

    /// The per-step path the layer takes without this kernel.
    fn reference_forward(w_hh: &[f32], x: &mut Bufs, s: Shape) {
        let (b, t, hd) = (s.b, s.t, s.hidden);
        let g4 = 4 * hd;
        let mut wt = vec![0.0; hd * g4];
        for k in 0..hd {
            for j in 0..g4 {
                wt[k * g4 + j] = w_hh[j * hd + k];
            }
        }
        for step in 0..t {
            let ti = s.time(step);
            let (prev, cur) = (s.prev(ti), s.cur(ti));
            if step > 0 {
                gemm(
                    MatMut::strided(&mut x.gates[ti * g4..], b, g4, t * g4),
                    true,
                    Mat::strided(&x.h[prev * hd..], b, hd, (t + 1) * hd),
                    Op::N,
                    Mat::new(&wt, hd, g4),
                    Op::N,
                    1.0,
                );
            }
            for bi in 0..b {
                let row = bi * (t + 1) * hd;
                let cp = x.c[row + prev * hd..row + (prev + 1) * hd].to_vec();
                let gi = (bi * t + ti) * g4;
                let si = (bi * t + ti) * hd;
                lstm_cell::forward(
                    &mut x.gates[gi..gi + g4],
                    &cp,
                    &mut x.c[row + cur * hd..row + (cur + 1) * hd],
                    &mut x.tanh_c[si..si + hd],
                    &mut x.h[row + cur * hd..row + (cur + 1) * hd],
                );
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn reference_backward(
        w_hh: &[f32],
        x: &Bufs,
        dy: &[f32],
        (dy_ld, col): (usize, usize),
        dh: &mut [f32],
        dh_rec: &mut [f32],
        dc: &mut [f32],
        d_pre: &mut [f32],
        s: Shape,
    ) {
        let (b, t, hd) = (s.b, s.t, s.hidden);
        let g4 = 4 * hd;
        dc.fill(0.0);
        dh_rec.fill(0.0);
        for step in (0..t).rev() {
            let ti = s.time(step);
            let prev = s.prev(ti);
            for bi in 0..b {
                let yo = (bi * t + ti) * dy_ld + col;
                for j in 0..hd {
                    dh[bi * hd + j] = dy[yo + j] + dh_rec[bi * hd + j];
                }
                let gi = (bi * t + ti) * g4;
                let si = (bi * t + ti) * hd;
                let ci = (bi * (t + 1) + prev) * hd;
                lstm_cell::backward(
                    &x.gates[gi..gi + g4],
                    &x.c[ci..ci + hd],
                    &x.tanh_c[si..si + hd],
                    &dh[bi * hd..(bi + 1) * hd],
                    &mut dc[bi * hd..(bi + 1) * hd],
                    &mut d_pre[gi..gi + g4],
                );
            }
            if step > 0 {
                gemm(
                    MatMut::new(dh_rec, b, hd),
                    false,
                    Mat::strided(&d_pre[ti * g4..], b, g4, t * g4),
                    Op::N,
                    Mat::new(w_hh, g4, hd),
                    Op::N,
                    1.0,
                );
            }
        }
    }

    fn same(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    #[test]
    fn packed_rows_are_whole_lines_and_strips_spread_over_sets() {
        assert_eq!(packed_ld(256), 272);
        assert_eq!(packed_ld(64), 64);
        assert_eq!(packed_ld(28), 32);
        assert_eq!(packed_ld(100), 112);
        assert_eq!(packed_ld(160), 176);
    }

    #[test]
    fn same_bits_as_the_per_step_path() {
        // The per-step reference follows the FIVEBAR_ISA cap; capped to
        // portable code it rounds each multiply and add apart, not fused, so
        // it is no bit reference for the fused loops (nothing to compare).
        if !available::<f32>() {
            return;
        }
        let shapes = [
            (1, 6, 64),
            (6, 5, 64),
            (7, 4, 64),
            (3, 4, 7),
            (2, 3, 20),
            (13, 3, 33),
        ];
        for isa in supported() {
            for &(b, t, hd) in &shapes {
                for reverse in [false, true] {
                    let s = Shape {
                        b,
                        t,
                        hidden: hd,
                        reverse,
                    };
                    let (w, mut want) = inputs(s);
                    let (_, mut got) = inputs(s);
                    reference_forward(&w, &mut want, s);
                    // An odd offset into the scratch, so the kernel has to align it.
                    let mut pack = vec![0.0; forward_pack_len(hd) + 1];
                    assert!(forward_on(
                        Some(isa),
                        &w,
                        &mut pack[1..],
                        &mut got.gates,
                        &mut got.c,
                        &mut got.h,
                        &mut got.tanh_c,
                        s
                    ));
                    let what = format!("{isa:?}, B {b} T {t} H {hd} reverse {reverse}");
                    assert!(same(&got.gates, &want.gates), "gates, {what}");
                    assert!(same(&got.c, &want.c), "c, {what}");
                    assert!(same(&got.h, &want.h), "h, {what}");
                    assert!(same(&got.tanh_c, &want.tanh_c), "tanh c, {what}");

                    let (dy_ld, col) = (2 * hd + 3, if reverse { hd } else { 0 });
                    let dy = data(b * t * dy_ld, 5, 0.8);
                    let run = |fused: bool| {
                        let mut d_pre = vec![0.0; b * t * 4 * hd];
                        let (mut dh, mut dh_rec, mut dc) =
                            (vec![0.0; b * hd], vec![0.5; b * hd], vec![0.5; b * hd]);
                        if fused {
                            let mut pack = vec![0.0; backward_pack_len(hd) + 3];
                            assert!(backward_on(
                                Some(isa),
                                &w,
                                &mut pack[3..],
                                &got.gates,
                                &got.c,
                                &got.tanh_c,
                                &dy,
                                (dy_ld, col),
                                &mut dh,
                                &mut dh_rec,
                                &mut dc,
                                &mut d_pre,
                                s,
                            ));
                        } else {
                            reference_backward(
                                &w,
                                &want,
                                &dy,
                                (dy_ld, col),
                                &mut dh,
                                &mut dh_rec,
                                &mut dc,
                                &mut d_pre,
                                s,
                            );
                        }
                        (d_pre, dc)
                    };
                    let (got_d, got_dc) = run(true);
                    let (want_d, want_dc) = run(false);
                    assert!(same(&got_d, &want_d), "d_pre, {what}");
                    assert!(same(&got_dc, &want_dc), "dc, {what}");
                }
            }
        }
    }

    #[test]
    fn declines_f64() {
        let mut v = vec![0.0f64; 64];
        let s = Shape {
            b: 1,
            t: 1,
            hidden: 1,
            reverse: false,
        };
        let (a, rest) = v.split_at_mut(16);
        let (b, rest) = rest.split_at_mut(16);
        let (c, rest) = rest.split_at_mut(16);
        let (d, e) = rest.split_at_mut(8);
        assert!(!forward(&[0.0; 4], a, b, c, d, e, s));
    }
}
