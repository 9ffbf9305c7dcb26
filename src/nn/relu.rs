//! ReLU: thin wrappers over the kernels, named like the other layers.

use crate::kernels::activation;
use crate::Real;

/// In place `y = max(y, 0)`: the model applies ReLU to the BatchNorm or Linear
/// output buffer and keeps only the result (it carries the mask).
pub fn forward_inplace<T: Real>(y: &mut [T]) {
    crate::par::for_each_chunk_mut(y, halves(y.len()), |_, y| activation::relu_inplace(y));
}

/// In place `dy *= [y > 0]` where `y` is the ReLU output saved by forward.
pub fn backward_inplace<T: Real>(y: &[T], dy: &mut [T]) {
    assert_eq!(
        y.len(),
        dy.len(),
        "relu backward: y and dy differ in length"
    );
    let chunk = halves(dy.len());
    crate::par::for_each_chunk_mut(dy, chunk, |e, dy| {
        activation::relu_backward_inplace(&y[e * chunk..e * chunk + dy.len()], dy)
    });
}

/// Chunk length that splits `n` elements in two for the two threads, or keeps
/// them whole when a half would be a few microseconds (less than a hand-off).
/// Element-wise, so the bits do not depend on the split.
pub(crate) fn halves(n: usize) -> usize {
    n.div_ceil(2).max(1 << 14)
}

/// `y = 0` on both threads (see [`halves`]).
pub(crate) fn zero<T: Real>(y: &mut [T]) {
    crate::par::for_each_chunk_mut(y, halves(y.len()), |_, y| y.fill(T::ZERO));
}

/// Adds `dx += dy [y > 0]`.
pub fn backward<T: Real>(y: &[T], dy: &[T], dx: &mut [T]) {
    activation::relu_backward(y, dy, dx);
}
