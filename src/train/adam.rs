//! Adam with PyTorch's semantics (`torch.optim.Adam`, no weight decay, no
//! amsgrad): bias-corrected moments, `eps` added after the square root of the
//! corrected second moment.

use crate::Real;

/// Optimiser state; `m` and `v` share the parameter buffer's layout.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam<T> {
    /// Learning rate of the next step (the trainer sets it from the schedule).
    pub lr: f64,
    /// First-moment decay (0.9).
    pub beta1: f64,
    /// Second-moment decay (0.999).
    pub beta2: f64,
    /// Added to the denominator after the square root (1e-8).
    pub eps: f64,
    /// First moment (n).
    pub m: Vec<T>,
    /// Second moment (n).
    pub v: Vec<T>,
    /// Steps taken.
    pub t: u64,
}

impl<T: Real> Adam<T> {
    /// PyTorch defaults: betas (0.9, 0.999), eps 1e-8, for `n` parameters.
    pub fn new(n: usize, lr: f64) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            m: vec![T::ZERO; n],
            v: vec![T::ZERO; n],
            t: 0,
        }
    }

    /// One step:
    /// `m = b1 m + (1-b1) g`, `v = b2 v + (1-b2) g^2`,
    /// `p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.
    pub fn step(&mut self, params: &mut [T], grads: &[T]) {
        assert!(
            params.len() == self.m.len() && grads.len() == self.m.len(),
            "Adam::step: params, grads and moments must have the same length"
        );
        self.t += 1;
        let t = self.t as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2_sqrt = T::from_f64((1.0 - self.beta2.powi(t)).sqrt());
        let step = T::from_f64(self.lr / bc1);
        let (b1, b2) = (T::from_f64(self.beta1), T::from_f64(self.beta2));
        let (c1, c2) = (T::from_f64(1.0 - self.beta1), T::from_f64(1.0 - self.beta2));
        let eps = T::from_f64(self.eps);
        for (((p, &g), m), v) in params
            .iter_mut()
            .zip(grads)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = b1 * *m + c1 * g;
            *v = b2 * *v + c2 * g * g;
            let denom = v.sqrt() / bc2_sqrt + eps;
            *p -= step * *m / denom;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_by_lr_times_sign() {
        // After one step m_hat = g and v_hat = g^2, so the update is lr g / (|g| + eps).
        let mut a = Adam::<f64>::new(3, 0.01);
        let mut p = [1.0, 1.0, 1.0];
        a.step(&mut p, &[2.0, -0.5, 0.0]);
        assert!((p[0] - (1.0 - 0.01 * 2.0 / (2.0 + 1e-8))).abs() < 1e-15);
        assert!((p[1] - (1.0 + 0.01 * 0.5 / (0.5 + 1e-8))).abs() < 1e-15);
        assert_eq!(p[2], 1.0);
        assert_eq!(a.t, 1);
    }

    #[test]
    fn second_step_matches_hand_computation() {
        let mut a = Adam::<f64>::new(1, 0.1);
        let mut p = [0.0];
        a.step(&mut p, &[1.0]);
        a.step(&mut p, &[3.0]);
        let m = 0.9 * 0.1 + 0.1 * 3.0;
        let v = 0.999 * 0.001 + 0.001 * 9.0;
        let first = 0.1 * 1.0 / (1.0 + 1e-8);
        let second = 0.1 / (1.0 - 0.81) * m / (f64::sqrt(v) / f64::sqrt(1.0 - 0.998001) + 1e-8);
        assert!((p[0] + first + second).abs() < 1e-12, "{}", p[0]);
    }
}
