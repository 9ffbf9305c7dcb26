//! The benches' inputs and the paper's training step at a model's shapes:
//! deterministic data, then forward in training mode, MSE, backward, per-tensor
//! L2 clipping at 1 and an Adam step at 3e-4 (what `fivebar train` does per
//! mini-batch). Each bench that includes this file uses a part of it, hence
//! the `dead_code` allowance.
#![allow(dead_code)]

use criterion::black_box;
use fivebar::nn::{mse_backward, mse_forward, Mode, Model, TensorInfo, Workspace};
use fivebar::train::{clip, Adam, ClipMethod};

/// Deterministic values in [-1, 1).
pub fn fill(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = fivebar::nn::gradcheck::SplitMix(seed);
    (0..n).map(|_| rng.uniform() as f32).collect()
}

/// A batch of `b` sequences of `t` steps and everything a training step of
/// the model needs beside the model.
pub struct TrainStep {
    /// (b, t, c_in): the inputs.
    pub x: Vec<f32>,
    /// (b, t, out): the targets.
    pub y: Vec<f32>,
    pub ws: Workspace<f32>,
    /// (b, t, out): the loss gradient.
    pub dout: Vec<f32>,
    pub adam: Adam<f32>,
    pub tensors: Vec<TensorInfo>,
    pub method: ClipMethod,
}

impl TrainStep {
    /// Inputs `fill(.., 2)`, targets `fill(.., 3)`, a fresh Adam.
    pub fn new(model: &Model<f32>, b: usize, t: usize) -> TrainStep {
        let cfg = &model.cfg;
        TrainStep {
            x: fill(b * t * cfg.c_in, 2),
            y: fill(b * t * cfg.out, 3),
            ws: model.workspace(b, t),
            dout: vec![0.0f32; b * t * cfg.out],
            adam: Adam::<f32>::new(model.num_params(), 3e-4),
            tensors: model.tensors(),
            method: ClipMethod::PerTensorL2 { threshold: 1.0 },
        }
    }

    /// One training step of `model`; returns the loss before it.
    pub fn run(&mut self, model: &mut Model<f32>) -> f32 {
        let out = model.forward(&mut self.ws, black_box(&self.x), Mode::Train);
        let loss = mse_forward(out, &self.y);
        mse_backward(out, &self.y, &mut self.dout);
        model.zero_grad();
        model.backward(&mut self.ws, &self.dout);
        clip(&mut model.grads, &self.tensors, self.method);
        self.adam.step(&mut model.params, &model.grads);
        loss
    }
}
