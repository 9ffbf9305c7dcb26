//! Learning-rate schedule: MATLAB's "piecewise" (ours: x0.5 every 25 epochs).

use serde::{Deserialize, Serialize};

/// `lr(epoch) = initial * drop_factor^(epoch / drop_period)` (epochs from 0).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Piecewise {
    /// Learning rate of the first period.
    pub initial: f64,
    /// Factor applied at each drop (0.5).
    pub drop_factor: f64,
    /// Epochs between drops; 0 means never drop.
    pub drop_period: usize,
}

impl Default for Piecewise {
    /// The paper's training: 3e-4, halved every 25 epochs.
    fn default() -> Self {
        Self {
            initial: 3e-4,
            drop_factor: 0.5,
            drop_period: 25,
        }
    }
}

impl Piecewise {
    /// Learning rate during `epoch` (0-based).
    pub fn lr(&self, epoch: usize) -> f64 {
        if self.drop_period == 0 {
            return self.initial;
        }
        self.initial * self.drop_factor.powi((epoch / self.drop_period) as i32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halves_every_25_epochs() {
        let s = Piecewise::default();
        assert_eq!(s.lr(0), 3e-4);
        assert_eq!(s.lr(24), 3e-4);
        assert_eq!(s.lr(25), 1.5e-4);
        assert_eq!(s.lr(99), 3e-4 / 8.0);
        assert_eq!(
            Piecewise {
                drop_period: 0,
                ..s
            }
            .lr(1000),
            3e-4
        );
    }
}
