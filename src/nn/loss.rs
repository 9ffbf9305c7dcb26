//! Mean squared error over all elements (PyTorch `MSELoss(reduction="mean")`).

use crate::Real;

/// `L = mean((pred - target)^2)` over all elements, accumulated in f64.
pub fn mse_forward<T: Real>(pred: &[T], target: &[T]) -> T {
    assert_eq!(
        pred.len(),
        target.len(),
        "mse_forward: pred and target differ in length"
    );
    let s: f64 = pred
        .iter()
        .zip(target)
        .map(|(&p, &t)| {
            let d = (p - t).to_f64();
            d * d
        })
        .sum();
    T::from_f64(s / pred.len().max(1) as f64)
}

/// Assigns `dpred = dL/dpred = 2 (pred - target) / n`.
pub fn mse_backward<T: Real>(pred: &[T], target: &[T], dpred: &mut [T]) {
    assert!(
        pred.len() == target.len() && pred.len() == dpred.len(),
        "mse_backward: length mismatch"
    );
    let s = T::from_f64(2.0 / pred.len().max(1) as f64);
    for ((d, &p), &t) in dpred.iter_mut().zip(pred).zip(target) {
        *d = s * (p - t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mse_value_and_gradient() {
        let p = [1.0f64, 2.0, 4.0];
        let t = [0.0, 2.0, 1.0];
        assert!((mse_forward(&p, &t) - 10.0 / 3.0).abs() < 1e-15);
        let mut d = [0.0; 3];
        mse_backward(&p, &t, &mut d);
        assert_eq!(d, [2.0 / 3.0, 0.0, 2.0]);
    }
}
