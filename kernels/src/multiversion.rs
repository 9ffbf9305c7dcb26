//! Function multiversioning: one `#[inline(always)]` body compiled once per
//! instruction set, picked at run time by [`crate::cpu`].
//!
//! `multiversion!` writes the three functions every
//! point-wise kernel here had spelled out: the dispatcher, which calls the
//! AVX-512F form, else the AVX2 form, else the body itself, and the two
//! `#[target_feature]` wrappers around the body. The body's loops run over
//! contiguous slices with no calls or branches, so each wrapper is the body
//! vectorised for its feature set; the arithmetic is the body's on every
//! path, hence the same bits.

/// Defines the dispatcher `$name` and its wrappers `$avx512` (AVX-512F) and
/// `$avx2` (AVX2), each taking the arguments listed and calling
/// `$body(args...)`:
///
/// ```text
/// multiversion! {
///     /// Docs of the dispatcher.
///     fn forward_f32 / forward_f32_avx512 / forward_f32_avx2(pre: &[f32], h: &mut [f32])
///         => forward_f32_body;
/// }
/// ```
///
/// The wrappers take the same borrows as the body, so a call through either
/// aliases nothing the portable call would not.
macro_rules! multiversion {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident / $avx512:ident / $avx2:ident ($($arg:ident: $ty:ty),* $(,)?)
            => $body:ident;
    ) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if $crate::cpu::avx512f() {
                // SAFETY: the CPU supports AVX-512F (checked just above), the only
                // requirement of the target_feature function; it takes the same
                // borrows as the portable path, so aliasing is unchanged.
                unsafe { $avx512($($arg),*) };
                return;
            }
            #[cfg(target_arch = "x86_64")]
            if $crate::cpu::avx2() {
                // SAFETY: as above, with AVX2.
                unsafe { $avx2($($arg),*) };
                return;
            }
            $body($($arg),*);
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f")]
        fn $avx512($($arg: $ty),*) {
            $body($($arg),*);
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        fn $avx2($($arg: $ty),*) {
            $body($($arg),*);
        }
    };
}
