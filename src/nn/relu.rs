//! ReLU: thin wrappers over the kernels, named like the other layers.

use crate::kernels::activation;
use crate::Real;

/// In place `y = max(y, 0)`: the model applies ReLU to the BatchNorm or Linear
/// output buffer and keeps only the result (it carries the mask).
pub(crate) fn forward_inplace<T: Real>(y: &mut [T]) {
    crate::par::for_each_chunk_mut(y, crate::par::halves(y.len()), |_, y| {
        activation::relu_inplace(y)
    });
}

/// In place `dy *= [y > 0]` where `y` is the ReLU output saved by forward.
pub(crate) fn backward_inplace<T: Real>(y: &[T], dy: &mut [T]) {
    assert_eq!(
        y.len(),
        dy.len(),
        "relu backward: y and dy differ in length"
    );
    let chunk = crate::par::halves(dy.len());
    crate::par::for_each_chunk_mut(dy, chunk, |e, dy| {
        activation::relu_backward_inplace(&y[e * chunk..e * chunk + dy.len()], dy)
    });
}

/// Adds `dx += dy [y > 0]`.
pub fn backward<T: Real>(y: &[T], dy: &[T], dx: &mut [T]) {
    activation::relu_backward(y, dy, dx);
}
