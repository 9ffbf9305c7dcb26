//! Which vector instruction sets the kernels may use: what the CPU has, capped
//! by the environment variable `FIVEBAR_ISA`.
//!
//! Every kernel picks its widest path at run time (AVX-512F with VL, else AVX2 with
//! FMA, else portable code) through the functions here, and every path gives
//! the same bits (each kernel's tests compare them). The cap lets one machine
//! run what a narrower one would:
//!
//! - `FIVEBAR_ISA=avx2`: no AVX-512 paths (what an AVX2 controller runs);
//! - `FIVEBAR_ISA=portable`: no explicit SIMD paths (what other CPUs run;
//!   the compiler may still vectorise the portable loops for the build target);
//! - unset, empty or `native`: everything the CPU has.
//!
//! It is read once, on the first kernel call. Another value is reported once on
//! standard error and ignored. The cap only lowers what is detected, so a path
//! never runs on a CPU without its instructions. faer, which computes the large
//! products, detects the CPU on its own and is not capped.

use std::sync::OnceLock;

/// Instruction-set levels, narrowest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// No explicit SIMD paths.
    Portable,
    /// AVX2 (with FMA where a path needs it).
    Avx2,
    /// AVX-512F (with VL).
    Avx512,
}

impl Level {
    /// Parses a `FIVEBAR_ISA` value; `None` for an unknown one.
    pub fn parse(s: &str) -> Option<Option<Level>> {
        match s.trim().to_ascii_lowercase().as_str() {
            "" | "native" => Some(None),
            "avx512" | "avx512f" | "avx-512" => Some(Some(Level::Avx512)),
            "avx2" => Some(Some(Level::Avx2)),
            "portable" | "scalar" | "none" => Some(Some(Level::Portable)),
            _ => None,
        }
    }
}

/// The cap set by `FIVEBAR_ISA`, if any.
pub fn cap() -> Option<Level> {
    static CAP: OnceLock<Option<Level>> = OnceLock::new();
    *CAP.get_or_init(|| {
        let Ok(v) = std::env::var("FIVEBAR_ISA") else {
            return None;
        };
        Level::parse(&v).unwrap_or_else(|| {
            eprintln!(
                "warning: FIVEBAR_ISA={v:?} is not one of native, avx512, avx2, portable; ignored"
            );
            None
        })
    })
}

fn allowed(level: Level) -> bool {
    cap().is_none_or(|c| level <= c)
}

/// AVX-512F and AVX-512VL are present and allowed. VL (the 512-bit
/// instructions' masks on 256-bit registers, which the small GEMM's narrow
/// last vector uses) is on every AVX-512 CPU but the Xeon Phi, which
/// therefore takes the AVX2 paths.
#[inline]
pub fn avx512f() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512vl")
            && allowed(Level::Avx512)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// AVX2 is present and allowed.
#[inline]
pub fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && allowed(Level::Avx2)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// AVX-512F and FMA are present and AVX-512 is allowed (code built with
/// `#[target_feature(enable = "avx512f,fma")]` may run).
#[inline]
pub fn avx512f_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        avx512f() && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// AVX2 and FMA are present and AVX2 is allowed.
#[inline]
pub fn avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        avx2() && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The widest level the kernels use here.
pub fn level() -> Level {
    if avx512f() {
        Level::Avx512
    } else if avx2_fma() {
        Level::Avx2
    } else {
        Level::Portable
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_documented_values() {
        assert_eq!(Level::parse("avx2"), Some(Some(Level::Avx2)));
        assert_eq!(Level::parse(" AVX512 "), Some(Some(Level::Avx512)));
        assert_eq!(Level::parse("portable"), Some(Some(Level::Portable)));
        assert_eq!(Level::parse("native"), Some(None));
        assert_eq!(Level::parse(""), Some(None));
        assert_eq!(Level::parse("sse9"), None);
    }

    #[test]
    fn levels_are_ordered_narrowest_first() {
        assert!(Level::Portable < Level::Avx2 && Level::Avx2 < Level::Avx512);
    }
}
