//! Point-wise activations, forward and backward, over slices.

use crate::Real;

/// Logistic sigmoid, written to stay finite for large |x|.
#[inline(always)]
pub fn sigmoid<T: Real>(x: T) -> T {
    if x >= T::ZERO {
        T::ONE / (T::ONE + (-x).exp())
    } else {
        let e = x.exp();
        e / (T::ONE + e)
    }
}

/// y = sigmoid(x), in place.
pub fn sigmoid_inplace<T: Real>(x: &mut [T]) {
    for v in x {
        *v = sigmoid(*v);
    }
}

/// y = tanh(x), in place.
pub fn tanh_inplace<T: Real>(x: &mut [T]) {
    for v in x {
        *v = v.tanh();
    }
}

/// y = max(x, 0). Overwrites y.
pub fn relu_forward<T: Real>(x: &[T], y: &mut [T]) {
    assert_eq!(x.len(), y.len(), "relu_forward: x and y differ in length");
    for (yi, &xi) in y.iter_mut().zip(x) {
        *yi = if xi > T::ZERO { xi } else { T::ZERO };
    }
}

/// y = max(y, 0), in place.
pub fn relu_inplace<T: Real>(y: &mut [T]) {
    for v in y {
        if *v <= T::ZERO {
            *v = T::ZERO;
        }
    }
}

/// Adds dx += dy * [y > 0]. `y` may be the output or the input of the ReLU
/// (they are positive at the same places).
pub fn relu_backward<T: Real>(y: &[T], dy: &[T], dx: &mut [T]) {
    assert!(
        y.len() == dy.len() && dy.len() == dx.len(),
        "relu_backward: length mismatch"
    );
    for ((d, &g), &v) in dx.iter_mut().zip(dy).zip(y) {
        if v > T::ZERO {
            *d += g;
        }
    }
}

/// In place dy *= [y > 0] (the ReLU backward when dx aliases dy).
pub fn relu_backward_inplace<T: Real>(y: &[T], dy: &mut [T]) {
    assert_eq!(y.len(), dy.len(), "relu_backward_inplace: length mismatch");
    for (g, &v) in dy.iter_mut().zip(y) {
        if v <= T::ZERO {
            *g = T::ZERO;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_is_stable_and_symmetric() {
        for &x in &[-800.0f64, -20.0, -1.0, 0.0, 0.5, 30.0, 800.0] {
            let s = sigmoid(x);
            assert!(s.is_finite() && (0.0..=1.0).contains(&s));
            assert!((s + sigmoid(-x) - 1.0).abs() < 1e-15);
        }
        assert_eq!(sigmoid(0.0f32), 0.5);
    }

    #[test]
    fn relu_backward_masks() {
        let y = [0.0, 2.0, -1.0, 3.0];
        let dy = [1.0, 1.0, 1.0, 1.0];
        let mut dx = [10.0; 4];
        relu_backward(&y, &dy, &mut dx);
        assert_eq!(dx, [10.0, 11.0, 10.0, 11.0]);
    }
}
