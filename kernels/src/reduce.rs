//! Reductions: per-channel sums over `(N, C)` rows (BatchNorm) and norms (clipping).

use crate::Real;

/// `out[c] = sum_n x[n, c]` for `x` of shape (N, C). Overwrites `out` (C).
pub fn col_sum<T: Real>(x: &[T], c: usize, out: &mut [T]) {
    assert!(
        c > 0 && x.len().is_multiple_of(c) && out.len() == c,
        "col_sum: shape mismatch"
    );
    out.fill(T::ZERO);
    for row in x.chunks_exact(c) {
        for (o, &v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
}

/// `out[c] = sum_n (x[n, c] - mean[c])^2`. Overwrites `out` (C).
pub fn col_centered_sum_sq<T: Real>(x: &[T], mean: &[T], out: &mut [T]) {
    let c = mean.len();
    assert!(
        c > 0 && x.len().is_multiple_of(c) && out.len() == c,
        "col_centered_sum_sq: shape mismatch"
    );
    out.fill(T::ZERO);
    for row in x.chunks_exact(c) {
        for ((o, &v), &m) in out.iter_mut().zip(row).zip(mean) {
            let d = v - m;
            *o += d * d;
        }
    }
}

/// `out[c] = sum_n x[n, c] * y[n, c]`. Overwrites `out` (C).
pub fn col_dot<T: Real>(x: &[T], y: &[T], out: &mut [T]) {
    let c = out.len();
    assert!(
        c > 0 && x.len() == y.len() && x.len().is_multiple_of(c),
        "col_dot: shape mismatch"
    );
    out.fill(T::ZERO);
    for (rx, ry) in x.chunks_exact(c).zip(y.chunks_exact(c)) {
        for ((o, &a), &b) in out.iter_mut().zip(rx).zip(ry) {
            *o += a * b;
        }
    }
}

/// Sum of squares, accumulated in f64 whatever `T` is.
pub fn sum_sq<T: Real>(x: &[T]) -> f64 {
    x.iter()
        .map(|&v| {
            let v = v.to_f64();
            v * v
        })
        .sum()
}

/// Euclidean norm, accumulated in f64.
pub fn l2_norm<T: Real>(x: &[T]) -> f64 {
    sum_sq(x).sqrt()
}

/// x *= s.
pub fn scale<T: Real>(x: &mut [T], s: T) {
    for v in x {
        *v *= s;
    }
}

/// y += a * x.
pub fn axpy<T: Real>(a: T, x: &[T], y: &mut [T]) {
    assert_eq!(x.len(), y.len(), "axpy: length mismatch");
    for (yi, &xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_reductions() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]; // (3, 2)
        let mut s = [0.0; 2];
        col_sum(&x, 2, &mut s);
        assert_eq!(s, [9.0, 12.0]);
        let mut q = [0.0; 2];
        col_centered_sum_sq(&x, &[3.0, 4.0], &mut q);
        assert_eq!(q, [8.0, 8.0]);
        let mut d = [0.0; 2];
        col_dot(&x, &x, &mut d);
        assert_eq!(d, [35.0, 56.0]);
        assert_eq!(l2_norm(&[3.0f32, 4.0]), 5.0);
    }
}
