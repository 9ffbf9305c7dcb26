//! A zero-initialised buffer whose first element sits on a 64-byte boundary.
//!
//! A 64-byte (one AVX-512 vector) load from an address that is not a multiple
//! of 64 touches two cache lines; on this project's machine a product streaming
//! its right operand from unaligned rows ran at two thirds of the speed of the
//! same product on aligned ones. `Vec<f32>` is only guaranteed 4-byte aligned
//! (the allocator gives 16), so buffers the kernels stream (the LSTM's gates
//! and gate gradients) use this instead. Safe code only: the buffer is a `Vec`
//! with room for the alignment, and the aligned start is recomputed from its
//! address on every access. A clone allocates anew, where the aligned start
//! may be at another offset, so it copies the aligned view, not the raw `Vec`.

use core::ops::{Deref, DerefMut};

/// Bytes of alignment.
const ALIGN: usize = 64;

/// `len` elements, zero-initialised, starting on a 64-byte boundary; derefs to
/// a slice.
#[derive(Debug, Default)]
pub struct AlignedVec<T> {
    raw: Vec<T>,
    len: usize,
}

impl<T: Copy + Default> AlignedVec<T> {
    /// `len` copies of `T::default()`.
    pub fn zeroed(len: usize) -> Self {
        let pad = if len == 0 {
            0
        } else {
            ALIGN / core::mem::size_of::<T>().max(1)
        };
        Self {
            raw: vec![T::default(); len + pad],
            len,
        }
    }
}

impl<T: Clone> Clone for AlignedVec<T> {
    fn clone(&self) -> Self {
        let mut out = Self {
            raw: self.raw.clone(),
            len: self.len,
        };
        // Move the data from where it was aligned to where the copy aligns
        // (the rest of the buffer is padding).
        let (from, to) = (self.offset(), out.offset());
        if to > from {
            out.raw.rotate_right(to - from);
        } else {
            out.raw.rotate_left(from - to);
        }
        out
    }
}

impl<T> AlignedVec<T> {
    fn offset(&self) -> usize {
        let size = core::mem::size_of::<T>().max(1);
        if self.len == 0 || size > ALIGN {
            return 0;
        }
        (ALIGN - self.raw.as_ptr() as usize % ALIGN) % ALIGN / size
    }
}

impl<T> Deref for AlignedVec<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        let off = self.offset();
        &self.raw[off..off + self.len]
    }
}

impl<T> DerefMut for AlignedVec<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        let off = self.offset();
        &mut self.raw[off..off + self.len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_on_a_cache_line_and_survives_clones() {
        for len in [0usize, 1, 15, 16, 1000, 65_536] {
            let mut a = AlignedVec::<f32>::zeroed(len);
            assert_eq!(a.len(), len);
            assert!(len == 0 || (a.as_ptr() as usize).is_multiple_of(64));
            assert!(a.iter().all(|&v| v == 0.0));
            if len > 0 {
                a[len - 1] = 3.0;
            }
            let b = a.clone();
            assert!(len == 0 || (b.as_ptr() as usize).is_multiple_of(64));
            assert_eq!(&a[..], &b[..]);
            // Clones of clones land at other offsets of their allocation.
            let clones: Vec<AlignedVec<f32>> = (0..8).map(|_| b.clone()).collect();
            assert!(clones.iter().all(|c| c[..] == a[..]));
            let d = AlignedVec::<f64>::zeroed(len);
            assert!(len == 0 || (d.as_ptr() as usize).is_multiple_of(64));
        }
    }
}
