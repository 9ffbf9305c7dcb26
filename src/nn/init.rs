//! PyTorch's default initialisation, seeded (ChaCha8, portable across platforms
//! and rand versions).
//!
//! - Conv1d / Linear weight: `kaiming_uniform_(a = sqrt(5))`, i.e. gain
//!   `sqrt(2 / (1 + 5))` times `sqrt(3 / fan_in)` = `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`
//!   with `fan_in = C_in * K` (conv) or `in` (linear); the bias uses the same bound.
//! - LSTM, GRU, RNN: every tensor `U(-1/sqrt(H), 1/sqrt(H))`.
//! - BatchNorm: weight 1, bias 0, running mean 0, running var 1.
//!
//! Tensors are drawn in `state_dict` order from one stream, each value as
//! `-bound + 2 bound u` with `u` uniform in `[0, 1)` (an f64, then rounded to T).

use super::layout::Store;
use super::model::Model;
use crate::Real;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The `U(-bound, bound)` bound of a tensor, or `None` for BatchNorm tensors
/// (constants, set by [`Model::zeroed`]).
pub fn bound(name: &str, cfg: &super::model::ModelConfig) -> Option<f64> {
    let module = name.split('.').next().unwrap_or("");
    let index = |prefix: &str| -> Option<usize> {
        module
            .strip_prefix(prefix)?
            .parse::<usize>()
            .ok()?
            .checked_sub(1)
    };
    let fan_in = if let Some(i) = index("conv") {
        cfg.conv_in(i) * cfg.conv.get(i)?.kernel
    } else if let Some(i) = index("fc") {
        cfg.fc_dims().get(i)?.0
    } else if let Some(r) = cfg.recurrent.filter(|r| r.kind.module() == module) {
        r.hidden
    } else {
        return None;
    };
    Some(1.0 / (fan_in as f64).sqrt())
}

/// Overwrites the trainable parameters of `model` (except BatchNorm's) with
/// PyTorch-default draws from `seed`; BatchNorm tensors and state are reset.
pub fn pytorch_default<T: Real>(model: &mut Model<T>, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for info in model.tensors() {
        if info.store != Store::Param {
            continue;
        }
        let vals = &mut model.params[info.range.clone()];
        match bound(&info.name, &model.cfg) {
            Some(b) => {
                for v in vals {
                    *v = T::from_f64(-b + 2.0 * b * rng.gen::<f64>());
                }
            }
            None => {
                let one = if info.name.ends_with(".weight") {
                    T::ONE
                } else {
                    T::ZERO
                };
                vals.fill(one);
            }
        }
    }
    for info in model.tensors() {
        if info.store == Store::State {
            let v = if info.name.ends_with("running_var") {
                T::ONE
            } else {
                T::ZERO
            };
            model.state[info.range].fill(v);
        }
    }
    model.num_batches_tracked = 0;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::model::ModelConfig;

    #[test]
    fn draws_respect_pytorch_bounds_and_seed() {
        let cfg = ModelConfig::default();
        let a = Model::<f64>::new(cfg.clone(), 7);
        let b = Model::<f64>::new(cfg.clone(), 7);
        let c = Model::<f64>::new(cfg, 8);
        assert_eq!(a.params, b.params);
        assert_ne!(a.params, c.params);
        for info in a.tensor_infos().iter().filter(|t| t.store == Store::Param) {
            let v = a.values(info);
            let max = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            match bound(&info.name, &a.cfg) {
                Some(bd) => {
                    assert!(max <= bd, "{} exceeds {bd}", info.name);
                    // Enough draws to come near the bound: the range is really used.
                    if v.len() > 200 {
                        assert!(max > 0.9 * bd, "{}: max {max} vs bound {bd}", info.name);
                    }
                }
                None => assert!(v.iter().all(|&x| x
                    == if info.name.ends_with("weight") {
                        1.0
                    } else {
                        0.0
                    })),
            }
        }
        assert!((bound("conv1.weight", &a.cfg).unwrap() - 1.0 / 60f64.sqrt()).abs() < 1e-15);
        assert!((bound("lstm.bias_hh_l0", &a.cfg).unwrap() - 0.125).abs() < 1e-15);
    }
}
