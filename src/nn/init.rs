//! PyTorch's default initialisation, seeded (ChaCha8, portable across platforms
//! and rand versions), walking the model's tensor registry
//! ([`crate::nn::layout`]): each tensor's [`Init`] was recorded by its layer.
//!
//! - Conv1d / Linear weight: `kaiming_uniform_(a = sqrt(5))`, i.e. gain
//!   `sqrt(2 / (1 + 5))` times `sqrt(3 / fan_in)` = `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`
//!   with `fan_in = C_in * K` (conv) or `in` (linear); the bias uses the same bound.
//! - LSTM, GRU, RNN: every tensor `U(-1/sqrt(H), 1/sqrt(H))`.
//! - BatchNorm: weight 1, bias 0, running mean 0, running var 1.
//!
//! Tensors are drawn in `state_dict` order from one stream, each value as
//! `-bound + 2 bound u` with `u` uniform in `[0, 1)` (an f64, then rounded to T).

use super::layout::{Init, Store, TensorInfo};
use crate::Real;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Overwrites every tensor of `tensors` in `params` and `state` (their
/// buffers) with its initial values: the uniform ones drawn from `seed`, in
/// order, the constant ones set.
pub(crate) fn pytorch_default<T: Real>(
    tensors: &[TensorInfo],
    params: &mut [T],
    state: &mut [T],
    seed: u64,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for info in tensors {
        let vals = match info.store {
            Store::Param => &mut params[info.range.clone()],
            Store::State => &mut state[info.range.clone()],
        };
        match info.init {
            Init::Uniform { bound: b } => {
                for v in vals {
                    *v = T::from_f64(-b + 2.0 * b * rng.gen::<f64>());
                }
            }
            Init::Const(c) => vals.fill(T::from_f64(c)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::layout::LayoutBuilder;

    #[test]
    fn draws_respect_the_bounds_and_the_seed() {
        let mut l = LayoutBuilder::new();
        l.param("w", &[300], Init::uniform(16));
        l.param("gamma", &[3], Init::Const(1.0));
        l.state("var", &[3], Init::Const(1.0));
        l.param("b", &[2], Init::uniform(4));
        let draw = |seed| {
            let (mut p, mut s) = (vec![0.0f64; l.num_params()], vec![0.0; l.num_state()]);
            pytorch_default(&l.tensors, &mut p, &mut s, seed);
            (p, s)
        };
        let (a, sa) = draw(7);
        assert_eq!((a.clone(), sa.clone()), draw(7));
        assert_ne!(a, draw(8).0);
        let max = a[..300].iter().fold(0.0f64, |m, x| m.max(x.abs()));
        // Enough draws to come near the bound: the range is really used.
        assert!(max <= 0.25 && max > 0.9 * 0.25, "{max}");
        assert_eq!(a[300..303], [1.0; 3]);
        assert!(a[303..].iter().all(|x| x.abs() <= 0.5));
        assert_eq!(sa, [1.0; 3]);
    }
}
