//! The flat parameter layout: every tensor of the model is a named range of one
//! buffer (trainable parameters) or of a second one (BatchNorm running
//! statistics). Names and shapes are PyTorch's `state_dict` ones, so the layout
//! is also the weight-file format.

use core::ops::Range;

/// Which flat buffer a tensor lives in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Store {
    /// `Model::params` (and `grads`, Adam moments, in the same layout).
    Param,
    /// `Model::state`: running statistics that Adam never touches.
    State,
}

/// One named tensor: PyTorch `state_dict` name, shape, range in its buffer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorInfo {
    /// PyTorch `state_dict` name, e.g. `lstm.weight_hh_l0_reverse`.
    pub name: String,
    /// PyTorch shape, e.g. `(C_out, C_in, K)` for a conv weight.
    pub shape: Vec<usize>,
    /// Elements in the buffer named by `store`.
    pub range: Range<usize>,
    /// Which buffer.
    pub store: Store,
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
pub struct LayoutBuilder {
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
    pub fn push(&mut self, name: &str, shape: &[usize], store: Store) -> usize {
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
        });
        start
    }
    /// Appends a trainable parameter tensor; returns its offset.
    pub fn param(&mut self, name: &str, shape: &[usize]) -> usize {
        self.push(name, shape, Store::Param)
    }
    /// Appends a running-statistics tensor; returns its offset.
    pub fn state(&mut self, name: &str, shape: &[usize]) -> usize {
        self.push(name, shape, Store::State)
    }
    /// Total trainable parameters so far.
    pub fn num_params(&self) -> usize {
        self.n_param
    }
    /// Total state elements so far.
    pub fn num_state(&self) -> usize {
        self.n_state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_consecutive_per_store() {
        let mut l = LayoutBuilder::new();
        assert_eq!(l.param("a", &[2, 3]), 0);
        assert_eq!(l.state("m", &[4]), 0);
        assert_eq!(l.param("b", &[5]), 6);
        assert_eq!(l.num_params(), 11);
        assert_eq!(l.num_state(), 4);
        assert_eq!(l.tensors[2].range, 6..11);
    }
}
