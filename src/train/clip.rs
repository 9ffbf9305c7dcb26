//! Gradient clipping by L2 norm: per parameter tensor (MATLAB's default
//! `GradientThresholdMethod = "l2norm"`, the paper's) or over all parameters.
//!
//! Both use `torch.nn.utils.clip_grad_norm_`'s formula, `g *= min(1, thr /
//! (norm + 1e-6))`, so runs can be checked against the PyTorch reference (which
//! calls it per tensor); the 1e-6 makes no practical difference to MATLAB's.

use crate::kernels::reduce::{scale, sum_sq};
use crate::nn::layout::{Store, TensorInfo};
use crate::Real;
use serde::{Deserialize, Serialize};

/// How to clip.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ClipMethod {
    /// Each parameter tensor's gradient separately to norm <= threshold.
    PerTensorL2 { threshold: f64 },
    /// The whole gradient vector to norm <= threshold.
    GlobalL2 { threshold: f64 },
    /// No clipping.
    None,
}

/// `clip_grad_norm_`'s factor for a gradient of norm `norm`.
fn factor(norm: f64, threshold: f64) -> f64 {
    (threshold / (norm + 1e-6)).min(1.0)
}

/// Clips `grads` in place; `tensors` gives the layout (tensors whose store is
/// not `Store::Param` are ignored). Returns the global L2 norm before clipping.
pub fn clip<T: Real>(grads: &mut [T], tensors: &[TensorInfo], method: ClipMethod) -> f64 {
    let params = || tensors.iter().filter(|t| t.store == Store::Param);
    let mut total = 0.0;
    for t in params() {
        let s = sum_sq(&grads[t.range.clone()]);
        total += s;
        if let ClipMethod::PerTensorL2 { threshold } = method {
            let f = factor(s.sqrt(), threshold);
            if f < 1.0 {
                scale(&mut grads[t.range.clone()], T::from_f64(f));
            }
        }
    }
    let total = total.sqrt();
    if let ClipMethod::GlobalL2 { threshold } = method {
        let f = factor(total, threshold);
        if f < 1.0 {
            for t in params() {
                scale(&mut grads[t.range.clone()], T::from_f64(f));
            }
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::reduce::l2_norm;

    fn layout() -> Vec<TensorInfo> {
        let t = |name: &str, r: core::ops::Range<usize>, store| TensorInfo {
            name: name.into(),
            shape: vec![r.len()],
            range: r,
            store,
            init: crate::nn::Init::Const(0.0),
        };
        vec![
            t("a", 0..2, Store::Param),
            t("s", 0..2, Store::State),
            t("b", 2..4, Store::Param),
        ]
    }

    #[test]
    fn per_tensor_clips_each_tensor_alone() {
        let mut g = [3.0f64, 4.0, 0.3, 0.4];
        let norm = clip(
            &mut g,
            &layout(),
            ClipMethod::PerTensorL2 { threshold: 1.0 },
        );
        assert!((norm - (25.0f64 + 0.25).sqrt()).abs() < 1e-12);
        assert!((l2_norm(&g[..2]) - 1.0).abs() < 1e-6);
        assert_eq!(&g[2..], &[0.3, 0.4]);
    }

    #[test]
    fn global_scales_everything_by_one_factor() {
        let mut g = [3.0f64, 4.0, 0.0, 0.0];
        clip(&mut g, &layout(), ClipMethod::GlobalL2 { threshold: 0.5 });
        assert!((l2_norm(&g) - 0.5).abs() < 1e-6);
        assert!((g[0] / g[1] - 0.75).abs() < 1e-12);
        let mut h = [0.1f64, 0.0, 0.0, 0.1];
        clip(&mut h, &layout(), ClipMethod::GlobalL2 { threshold: 0.5 });
        assert_eq!(h, [0.1, 0.0, 0.0, 0.1]);
    }
}
