//! The flat parameter layout, the model's one registry of tensors: every
//! tensor is a named range of one buffer (trainable parameters) or of a second
//! one (BatchNorm running statistics), with how its values start ([`Init`]).
//! The layers fill it when the model is laid out; initialisation
//! (`crate::nn::init`) and the weight files walk it. Names and shapes are
//! PyTorch's `state_dict` ones, so the layout is also the weight-file format.

use core::ops::Range;

/// Which flat buffer a tensor lives in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Store {
    /// `Model::params` (and `grads`, Adam moments, in the same layout).
    Param,
    /// `Model::state`: running statistics that Adam never touches.
    State,
}

/// How a tensor's values start: PyTorch's default initialisation of its layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// Drawn from `U(-bound, bound)` (Conv1d, Linear, the recurrent layers).
    Uniform { bound: f64 },
    /// Every value the same (BatchNorm: weight and running variance 1, bias
    /// and running mean 0).
    Const(f64),
}

impl Init {
    /// PyTorch's `U(-1/sqrt(fan), 1/sqrt(fan))`: Conv1d and Linear weights and
    /// biases (`kaiming_uniform_(a = sqrt(5))`, fan = the weight's fan-in) and
    /// every recurrent tensor (fan = the hidden size).
    pub fn uniform(fan: usize) -> Init {
        Init::Uniform {
            bound: 1.0 / (fan as f64).sqrt(),
        }
    }
}

/// One named tensor: PyTorch `state_dict` name, shape, range in its buffer,
/// initialisation.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorInfo {
    /// PyTorch `state_dict` name, e.g. `lstm.weight_hh_l0_reverse`.
    pub name: String,
    /// PyTorch shape, e.g. `(C_out, C_in, K)` for a conv weight.
    pub shape: Vec<usize>,
    /// Elements in the buffer named by `store`.
    pub range: Range<usize>,
    /// Which buffer.
    pub store: Store,
    /// How its values start.
    pub init: Init,
}

impl TensorInfo {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.range.len()
    }
    /// True for a tensor with no elements.
    pub fn is_empty(&self) -> bool {
        self.range.is_empty()
    }
}

/// Builds a layout tensor by tensor, handing out consecutive ranges.
#[derive(Clone, Debug, Default)]
pub(crate) struct LayoutBuilder {
    /// The tensors so far, in push order.
    pub tensors: Vec<TensorInfo>,
    n_param: usize,
    n_state: usize,
}

impl LayoutBuilder {
    /// An empty layout.
    pub fn new() -> Self {
        Self::default()
    }
    /// Appends a tensor and returns the offset of its first element.
    pub fn push(&mut self, name: &str, shape: &[usize], store: Store, init: Init) -> usize {
        let n: usize = shape.iter().product();
        let next = match store {
            Store::Param => &mut self.n_param,
            Store::State => &mut self.n_state,
        };
        let start = *next;
        *next += n;
        self.tensors.push(TensorInfo {
            name: name.to_string(),
            shape: shape.to_vec(),
            range: start..start + n,
            store,
            init,
        });
        start
    }
    /// Appends a trainable parameter tensor; returns its offset.
    pub fn param(&mut self, name: &str, shape: &[usize], init: Init) -> usize {
        self.push(name, shape, Store::Param, init)
    }
    /// Appends a running-statistics tensor; returns its offset.
    pub fn state(&mut self, name: &str, shape: &[usize], init: Init) -> usize {
        self.push(name, shape, Store::State, init)
    }
    /// Total trainable parameters so far.
    pub fn num_params(&self) -> usize {
        self.n_param
    }
    /// Total state elements so far.
    pub(crate) fn num_state(&self) -> usize {
        self.n_state
    }
}

/// Buffers `(params, state)` of `tensors`' layout with every constant tensor
/// at its value and the drawn ones zero (to be drawn, or loaded from a file).
pub fn constants<T: crate::Real>(tensors: &[TensorInfo]) -> (Vec<T>, Vec<T>) {
    let len = |store| {
        tensors
            .iter()
            .filter(|t| t.store == store)
            .map(|t| t.range.end)
            .max()
            .unwrap_or(0)
    };
    let mut params = vec![T::ZERO; len(Store::Param)];
    let mut state = vec![T::ZERO; len(Store::State)];
    for t in tensors {
        if let Init::Const(v) = t.init {
            let buf = match t.store {
                Store::Param => &mut params,
                Store::State => &mut state,
            };
            buf[t.range.clone()].fill(T::from_f64(v));
        }
    }
    (params, state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_consecutive_per_store() {
        let mut l = LayoutBuilder::new();
        assert_eq!(l.param("a", &[2, 3], Init::uniform(4)), 0);
        assert_eq!(l.state("m", &[4], Init::Const(1.0)), 0);
        assert_eq!(l.param("b", &[5], Init::Const(0.5)), 6);
        assert_eq!(l.num_params(), 11);
        assert_eq!(l.num_state(), 4);
        assert_eq!(l.tensors[2].range, 6..11);
        assert_eq!(l.tensors[0].init, Init::Uniform { bound: 0.5 });
        let (p, s) = constants::<f64>(&l.tensors);
        assert_eq!(p, [&[0.0; 6][..], &[0.5; 5]].concat());
        assert_eq!(s, [1.0; 4]);
    }
}
