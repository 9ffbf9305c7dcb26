//! The paper's CNN-BiLSTM (`PaperNet` in `fixtures/pytorch/model.py`):
//! `[Conv1D -> BatchNorm -> ReLU] x conv_layers -> BiLSTM -> FC -> ReLU -> FC`,
//! channels-last `(B, T, C)` throughout, sequence output `(B, T, out)`.
//!
//! Buffers: `params`, `grads` (and the optimiser's moments) share one flat
//! layout, PyTorch's `state_dict` order and tensor layouts ([`Model::tensors`]);
//! BatchNorm running statistics live in `state`. All activations, caches and
//! scratch live in a [`Workspace`] allocated once per `(B, T)`, so
//! forward + backward allocate nothing.
//!
//! Parallelism: Conv1D and Linear run per batch element through
//! [`crate::par::join`]; each element adds its parameter gradients into its own
//! slot of `Workspace::part`, and the slots are summed into `grads` in batch
//! order afterwards, so 1 and 2 threads give the same bits. BatchNorm couples the
//! batch and is sequential (it is cheap); the LSTM runs its two directions side by
//! side (see [`crate::nn::lstm`]).

use super::batchnorm::BatchNorm1d;
use super::conv1d::Conv1d;
use super::layout::{LayoutBuilder, Store, TensorInfo};
use super::linear::Linear;
use super::lstm::{Lstm, LstmCache};
use super::relu;
use crate::Real;
use core::ops::Range;
use serde::{Deserialize, Serialize};

/// Sizes of the model. `Default` is the paper's: 69,466 parameters.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Input channels (the paper's 12 features).
    pub c_in: usize,
    /// Number of Conv1D -> BatchNorm -> ReLU blocks.
    pub conv_layers: usize,
    /// Conv1D output channels.
    pub filters: usize,
    /// Conv1D kernel width K (odd, "same" padding K/2).
    pub kernel: usize,
    /// LSTM hidden units per direction.
    pub hidden: usize,
    /// Width of the first fully connected layer.
    pub fc: usize,
    /// Outputs per time step (x, y).
    pub out: usize,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            c_in: 12,
            conv_layers: 2,
            filters: 36,
            kernel: 5,
            hidden: 64,
            fc: 64,
            out: 2,
        }
    }
}

/// A configuration the model cannot be built from.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// A size that must be positive is zero.
    #[error("model config: {field} must be at least 1 (got 0)")]
    Zero { field: &'static str },
    /// "same" padding needs an odd kernel.
    #[error("model config: kernel must be odd for \"same\" padding (got {kernel})")]
    EvenKernel { kernel: usize },
}

impl ModelConfig {
    /// Checks that every size is usable.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (field, v) in [
            ("c_in", self.c_in),
            ("conv_layers", self.conv_layers),
            ("filters", self.filters),
            ("kernel", self.kernel),
            ("hidden", self.hidden),
            ("fc", self.fc),
            ("out", self.out),
        ] {
            if v == 0 {
                return Err(ConfigError::Zero { field });
            }
        }
        if self.kernel.is_multiple_of(2) {
            return Err(ConfigError::EvenKernel {
                kernel: self.kernel,
            });
        }
        Ok(())
    }
}

/// BatchNorm behaviour of a forward pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// Batch statistics, and the running statistics are updated.
    Train,
    /// Running statistics.
    Eval,
}

/// The model: sizes, layer descriptors and the three flat buffers.
#[derive(Clone, Debug)]
pub struct Model<T: Real> {
    /// The sizes it was built from.
    pub cfg: ModelConfig,
    /// Trainable parameters, [`Model::tensors`] layout (`Store::Param`).
    pub params: Vec<T>,
    /// Gradients, same layout as `params`; backward adds into them.
    pub grads: Vec<T>,
    /// BatchNorm running mean and variance (`Store::State`).
    pub state: Vec<T>,
    /// Training-mode forward passes so far (every BatchNorm's
    /// `num_batches_tracked`; they always advance together).
    pub num_batches_tracked: u64,
    convs: Vec<Conv1d>,
    bns: Vec<BatchNorm1d>,
    lstm: Lstm,
    fc1: Linear,
    fc2: Linear,
    layout: Vec<TensorInfo>,
}

/// Per-conv-block activations and scratch, for one `(B, T)`.
#[derive(Clone, Debug)]
struct ConvWs<T> {
    wt: Vec<T>,    // (C_out, K, C_in) packed weight
    xpad: Vec<T>,  // (B, T+K-1, C_in) zero-padded input
    z: Vec<T>,     // (B, T, F) conv output = BatchNorm input
    h: Vec<T>,     // (B, T, F) BatchNorm output after ReLU (in place)
    mean: Vec<T>,  // (F) statistics used by BatchNorm
    rstd: Vec<T>,  // (F) 1/sqrt(var + eps)
    dz: Vec<T>,    // (B, T, F) gradient at the conv output
    dh: Vec<T>,    // (B, T, F) gradient at the block output
    acc: Vec<f64>, // (2F) BatchNorm f64 accumulators
}

/// Activations, caches and gradient scratch of one `(B, T)`: allocate once with
/// [`Model::workspace`], reuse for every step.
#[derive(Clone, Debug)]
pub struct Workspace<T> {
    /// Batch size.
    pub b: usize,
    /// Time steps.
    pub t: usize,
    mode: Mode,
    convs: Vec<ConvWs<T>>,
    lstm: LstmCache<T>,
    lstm_out: Vec<T>,  // (B, T, 2H)
    dlstm_out: Vec<T>, // (B, T, 2H)
    fc1_out: Vec<T>,   // (B, T, fc) after ReLU (in place)
    dfc1: Vec<T>,      // (B, T, fc)
    out: Vec<T>,       // (B, T, out)
    dx: Vec<T>,        // (B, T, c_in)
    /// (B, part_len): per batch element, a gradient in the parameter layout
    /// (only the Conv1D and Linear ranges are used) followed by conv scratch.
    part: Vec<T>,
    part_len: usize,
}

impl<T> Workspace<T> {
    /// Gradient of the loss with respect to the input `(B, T, c_in)` after
    /// [`Model::backward`].
    pub fn dx(&self) -> &[T] {
        &self.dx
    }
    /// A fingerprint of which ReLU outputs of the last forward are positive
    /// (for finite-difference checks: a perturbation that changes it crossed a
    /// kink).
    pub fn relu_fingerprint(&self) -> u64
    where
        T: Real,
    {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let bufs = self
            .convs
            .iter()
            .map(|c| &c.h)
            .chain(core::iter::once(&self.fc1_out));
        for (k, buf) in bufs.enumerate() {
            for (i, &v) in buf.iter().enumerate() {
                if v > T::ZERO {
                    h = (h ^ (i as u64).wrapping_add((k as u64) << 48))
                        .wrapping_mul(0x100_0000_01b3);
                }
            }
        }
        h
    }
    /// Output `(B, T, out)` of the last forward.
    pub fn out(&self) -> &[T] {
        &self.out
    }
}

/// Calls `f(i, a_i, c_i)` for the `n` consecutive chunks `a_i` (`la` long) of
/// `a` and `c_i` (`lc` long) of `c`, splitting the range in halves through
/// [`crate::par::join`]. Each call writes only its own chunks, so the result does
/// not depend on how many threads ran it.
fn for_each_pair<A: Send, C: Send, F>(
    a: &mut [A],
    la: usize,
    c: &mut [C],
    lc: usize,
    n: usize,
    first: usize,
    f: &F,
) where
    F: Fn(usize, &mut [A], &mut [C]) + Sync,
{
    match n {
        0 => {}
        1 => f(first, &mut a[..la], &mut c[..lc]),
        _ => {
            let h = n / 2;
            let (a0, a1) = a.split_at_mut(h * la);
            let (c0, c1) = c.split_at_mut(h * lc);
            crate::par::join(
                || for_each_pair(a0, la, c0, lc, h, first, f),
                || for_each_pair(a1, la, c1, lc, n - h, first + h, f),
            );
        }
    }
}

/// Parameter ranges whose gradients go through `Workspace::part`.
fn part_ranges<'a>(
    convs: &'a [Conv1d],
    fc1: &'a Linear,
    fc2: &'a Linear,
) -> impl Iterator<Item = Range<usize>> + 'a {
    let conv = convs
        .iter()
        .flat_map(|c| [c.w..c.w + c.weight_len(), c.b..c.b + c.c_out]);
    let fc = [fc1, fc2]
        .into_iter()
        .flat_map(|f| [f.w..f.w + f.d_in * f.d_out, f.b..f.b + f.d_out]);
    conv.chain(fc)
}

impl<T: Real> Model<T> {
    /// A model with PyTorch's default initialisation drawn from `seed`
    /// (see [`crate::nn::init`]). Panics if `cfg` is invalid; use
    /// [`Model::try_new`] for configurations from users.
    #[cfg(feature = "full")]
    pub fn new(cfg: ModelConfig, seed: u64) -> Self {
        match Self::try_new(cfg, seed) {
            Ok(m) => m,
            Err(e) => panic!("Model::new: {e}"),
        }
    }

    /// [`Model::new`] for a configuration that may be invalid.
    #[cfg(feature = "full")]
    pub fn try_new(cfg: ModelConfig, seed: u64) -> Result<Self, ConfigError> {
        let mut m = Self::zeroed(cfg)?;
        super::init::pytorch_default(&mut m, seed);
        Ok(m)
    }

    /// A model with all weights and biases zero, BatchNorm weights one and the
    /// running statistics at PyTorch's initial values (mean 0, var 1): the shell
    /// a weight file is loaded into.
    pub fn zeroed(cfg: ModelConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let mut l = LayoutBuilder::new();
        let mut convs = Vec::new();
        let mut bns = Vec::new();
        for i in 0..cfg.conv_layers {
            let c_in = if i == 0 { cfg.c_in } else { cfg.filters };
            let (f, k) = (cfg.filters, cfg.kernel);
            let w = l.param(&format!("conv{}.weight", i + 1), &[f, c_in, k]);
            let b = l.param(&format!("conv{}.bias", i + 1), &[f]);
            convs.push(Conv1d {
                c_in,
                c_out: f,
                k,
                w,
                b,
            });
            let gamma = l.param(&format!("bn{}.weight", i + 1), &[f]);
            let beta = l.param(&format!("bn{}.bias", i + 1), &[f]);
            let running_mean = l.state(&format!("bn{}.running_mean", i + 1), &[f]);
            let running_var = l.state(&format!("bn{}.running_var", i + 1), &[f]);
            bns.push(BatchNorm1d {
                c: f,
                gamma,
                beta,
                running_mean,
                running_var,
            });
        }
        let lstm = Lstm::new(cfg.filters, cfg.hidden, true, l.num_params());
        for (name, shape, range) in lstm.tensors() {
            let at = l.param(&format!("lstm.{name}"), &shape);
            debug_assert_eq!(at, range.start);
        }
        let fc1 = Linear {
            d_in: 2 * cfg.hidden,
            d_out: cfg.fc,
            w: 0,
            b: 0,
        };
        let fc1 = Linear {
            w: l.param("fc1.weight", &[fc1.d_out, fc1.d_in]),
            b: l.param("fc1.bias", &[fc1.d_out]),
            ..fc1
        };
        let fc2 = Linear {
            d_in: cfg.fc,
            d_out: cfg.out,
            w: 0,
            b: 0,
        };
        let fc2 = Linear {
            w: l.param("fc2.weight", &[fc2.d_out, fc2.d_in]),
            b: l.param("fc2.bias", &[fc2.d_out]),
            ..fc2
        };
        let mut params = vec![T::ZERO; l.num_params()];
        let mut state = vec![T::ZERO; l.num_state()];
        for bn in &bns {
            params[bn.gamma..bn.gamma + bn.c].fill(T::ONE);
            state[bn.running_var..bn.running_var + bn.c].fill(T::ONE);
        }
        let grads = vec![T::ZERO; params.len()];
        Ok(Self {
            cfg,
            params,
            grads,
            state,
            num_batches_tracked: 0,
            convs,
            bns,
            lstm,
            fc1,
            fc2,
            layout: l.tensors,
        })
    }

    /// Number of trainable parameters.
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// Every tensor in PyTorch `state_dict` order (without `num_batches_tracked`,
    /// which is [`Model::num_batches_tracked`]): name, shape, range in `params`
    /// (`Store::Param`) or `state` (`Store::State`).
    pub fn tensors(&self) -> Vec<TensorInfo> {
        self.layout.clone()
    }

    /// The tensors without cloning.
    pub fn tensor_infos(&self) -> &[TensorInfo] {
        &self.layout
    }

    /// Allocates the workspace for batches of `b` sequences of `t` steps.
    pub fn workspace(&self, b: usize, t: usize) -> Workspace<T> {
        let cfg = &self.cfg;
        let n = b * t;
        let z = |len: usize| vec![T::ZERO; len];
        let convs = self
            .convs
            .iter()
            .map(|c| ConvWs {
                wt: z(c.weight_len()),
                xpad: z(b * c.padded_rows(t) * c.c_in),
                z: z(n * c.c_out),
                h: z(n * c.c_out),
                mean: z(c.c_out),
                rstd: z(c.c_out),
                dz: z(n * c.c_out),
                dh: z(n * c.c_out),
                acc: vec![0.0; 2 * c.c_out],
            })
            .collect();
        let scratch = self.convs.iter().map(Conv1d::weight_len).max().unwrap_or(0);
        let part_len = self.num_params() + scratch;
        Workspace {
            b,
            t,
            mode: Mode::Eval,
            convs,
            lstm: LstmCache::new(&self.lstm, b, t),
            lstm_out: z(n * 2 * cfg.hidden),
            dlstm_out: z(n * 2 * cfg.hidden),
            fc1_out: z(n * cfg.fc),
            dfc1: z(n * cfg.fc),
            out: z(n * cfg.out),
            dx: z(n * cfg.c_in),
            part: z(b * part_len),
            part_len,
        }
    }

    /// Forward pass: `x (B, T, c_in) -> (B, T, out)`, filling the workspace with
    /// what backward needs. `Mode::Train` uses batch statistics and updates the
    /// running statistics. Panics if the workspace or `x` has another shape.
    pub fn forward<'w>(&mut self, ws: &'w mut Workspace<T>, x: &[T], mode: Mode) -> &'w [T] {
        let (b, t) = (ws.b, ws.t);
        assert_eq!(
            x.len(),
            b * t * self.cfg.c_in,
            "forward: x must be (B={b}, T={t}, c_in={})",
            self.cfg.c_in
        );
        assert!(
            ws.part_len >= self.num_params()
                && ws.part.len() == b * ws.part_len
                && ws.out.len() == b * t * self.cfg.out,
            "forward: workspace was made for another model"
        );
        ws.mode = mode;
        let p = &self.params;
        for i in 0..self.convs.len() {
            let conv = &self.convs[i];
            let (before, rest) = ws.convs.split_at_mut(i);
            let cw = &mut rest[0];
            let input: &[T] = if i == 0 { x } else { &before[i - 1].h };
            conv.pack_weight(p, &mut cw.wt);
            let wt = &cw.wt;
            let (li, lp, lo) = (
                t * conv.c_in,
                conv.padded_rows(t) * conv.c_in,
                t * conv.c_out,
            );
            for_each_pair(&mut cw.xpad, lp, &mut cw.z, lo, b, 0, &|e, xpad, z| {
                conv.forward(p, wt, &input[e * li..(e + 1) * li], xpad, z, t)
            });
            let bn = &self.bns[i];
            match mode {
                Mode::Train => bn.forward_train(
                    p,
                    &mut self.state,
                    &cw.z,
                    &mut cw.h,
                    &mut cw.mean,
                    &mut cw.rstd,
                    &mut cw.acc,
                    b * t,
                ),
                Mode::Eval => bn.forward_eval(
                    p,
                    &self.state,
                    &cw.z,
                    &mut cw.h,
                    &mut cw.mean,
                    &mut cw.rstd,
                    b * t,
                ),
            }
            relu::forward_inplace(&mut cw.h);
        }
        if mode == Mode::Train {
            self.num_batches_tracked += 1;
        }
        let last = &ws.convs[self.convs.len() - 1].h;
        self.lstm
            .forward(p, last, &mut ws.lstm_out, &mut ws.lstm, b, t);
        let (fc1, fc2) = (&self.fc1, &self.fc2);
        let lstm_out = &ws.lstm_out;
        crate::par::for_each_chunk_mut(&mut ws.fc1_out, t * fc1.d_out, |e, y| {
            fc1.forward(p, &lstm_out[e * t * fc1.d_in..], y, t)
        });
        relu::forward_inplace(&mut ws.fc1_out);
        let fc1_out = &ws.fc1_out;
        crate::par::for_each_chunk_mut(&mut ws.out, t * fc2.d_out, |e, y| {
            fc2.forward(p, &fc1_out[e * t * fc2.d_in..], y, t)
        });
        &ws.out
    }

    /// Backward pass after [`Model::forward`] on the same workspace: `dout (B,
    /// T, out)` is the gradient of the loss at the output. Adds into
    /// `self.grads`; the input gradient is assigned to `ws.dx()`.
    pub fn backward(&mut self, ws: &mut Workspace<T>, dout: &[T]) {
        let (b, t) = (ws.b, ws.t);
        assert_eq!(
            dout.len(),
            ws.out.len(),
            "backward: dout must be (B={b}, T={t}, out={})",
            self.cfg.out
        );
        let np = self.num_params();
        let pl = ws.part_len;
        for e in 0..b {
            let slot = &mut ws.part[e * pl..e * pl + np];
            for r in part_ranges(&self.convs, &self.fc1, &self.fc2) {
                slot[r].fill(T::ZERO);
            }
        }
        ws.dx.fill(T::ZERO);
        ws.dlstm_out.fill(T::ZERO);
        ws.dfc1.fill(T::ZERO);
        for cw in &mut ws.convs {
            cw.dz.fill(T::ZERO);
            cw.dh.fill(T::ZERO);
        }
        let p = &self.params;
        let (fc1, fc2) = (&self.fc1, &self.fc2);
        {
            let fc1_out = &ws.fc1_out;
            for_each_pair(
                &mut ws.part,
                pl,
                &mut ws.dfc1,
                t * fc2.d_in,
                b,
                0,
                &|e, part, dx| {
                    let dy = &dout[e * t * fc2.d_out..(e + 1) * t * fc2.d_out];
                    fc2.backward(
                        p,
                        &fc1_out[e * t * fc2.d_in..],
                        dy,
                        &mut part[..np],
                        Some(dx),
                        t,
                    )
                },
            );
        }
        relu::backward_inplace(&ws.fc1_out, &mut ws.dfc1);
        {
            let (lstm_out, dfc1) = (&ws.lstm_out, &ws.dfc1);
            for_each_pair(
                &mut ws.part,
                pl,
                &mut ws.dlstm_out,
                t * fc1.d_in,
                b,
                0,
                &|e, part, dx| {
                    let dy = &dfc1[e * t * fc1.d_out..(e + 1) * t * fc1.d_out];
                    fc1.backward(
                        p,
                        &lstm_out[e * t * fc1.d_in..],
                        dy,
                        &mut part[..np],
                        Some(dx),
                        t,
                    )
                },
            );
        }
        let nc = self.convs.len();
        {
            let lc = &mut ws.convs[nc - 1];
            self.lstm.backward(
                p,
                &lc.h,
                &ws.dlstm_out,
                &mut ws.lstm,
                &mut self.grads,
                Some(&mut lc.dh),
                b,
                t,
            );
        }
        let train = ws.mode == Mode::Train;
        for i in (0..nc).rev() {
            let (conv, bn) = (&self.convs[i], &self.bns[i]);
            let (before, rest) = ws.convs.split_at_mut(i);
            let cw = &mut rest[0];
            relu::backward_inplace(&cw.h, &mut cw.dh);
            bn.backward(
                p,
                &cw.z,
                &cw.mean,
                &cw.rstd,
                &cw.dh,
                &mut self.grads,
                &mut cw.dz,
                &mut cw.acc,
                b * t,
                train,
            );
            let dx: &mut [T] = if i == 0 {
                &mut ws.dx
            } else {
                &mut before[i - 1].dh
            };
            let (wt, xpad, dz) = (&cw.wt, &cw.xpad, &cw.dz);
            let (lp, lo) = (conv.padded_rows(t) * conv.c_in, t * conv.c_out);
            for_each_pair(&mut ws.part, pl, dx, t * conv.c_in, b, 0, &|e, part, dx| {
                let (g, scratch) = part.split_at_mut(np);
                conv.backward(
                    wt,
                    &xpad[e * lp..(e + 1) * lp],
                    &dz[e * lo..(e + 1) * lo],
                    g,
                    scratch,
                    Some(dx),
                    t,
                )
            });
        }
        for e in 0..b {
            let slot = &ws.part[e * pl..e * pl + np];
            for r in part_ranges(&self.convs, &self.fc1, &self.fc2) {
                for (g, &v) in self.grads[r.clone()].iter_mut().zip(&slot[r]) {
                    *g += v;
                }
            }
        }
    }

    /// Sets every gradient to zero.
    pub fn zero_grad(&mut self) {
        self.grads.fill(T::ZERO);
    }

    /// The tensor called `name`, if any.
    pub fn tensor(&self, name: &str) -> Option<&TensorInfo> {
        self.layout.iter().find(|t| t.name == name)
    }

    /// The values of tensor `info` (from `params` or `state`).
    pub fn values(&self, info: &TensorInfo) -> &[T] {
        match info.store {
            Store::Param => &self.params[info.range.clone()],
            Store::State => &self.state[info.range.clone()],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_config_has_69466_parameters() {
        let m = Model::<f32>::zeroed(ModelConfig::default()).unwrap();
        assert_eq!(m.num_params(), 69_466);
        assert_eq!(m.state.len(), 4 * 36);
        let names: Vec<&str> = m.tensor_infos().iter().map(|t| t.name.as_str()).collect();
        assert_eq!(
            names[..7],
            [
                "conv1.weight",
                "conv1.bias",
                "bn1.weight",
                "bn1.bias",
                "bn1.running_mean",
                "bn1.running_var",
                "conv2.weight"
            ]
        );
        assert_eq!(m.tensor("conv1.weight").unwrap().shape, vec![36, 12, 5]);
        assert_eq!(m.tensor("fc1.weight").unwrap().shape, vec![64, 128]);
        assert_eq!(
            m.tensor("lstm.weight_hh_l0_reverse").unwrap().shape,
            vec![256, 64]
        );
    }

    #[test]
    fn invalid_configs_are_named() {
        let cfg = ModelConfig {
            kernel: 4,
            ..ModelConfig::default()
        };
        assert_eq!(
            Model::<f32>::zeroed(cfg).unwrap_err(),
            ConfigError::EvenKernel { kernel: 4 }
        );
        let cfg = ModelConfig {
            hidden: 0,
            ..ModelConfig::default()
        };
        assert!(Model::<f32>::zeroed(cfg)
            .unwrap_err()
            .to_string()
            .contains("hidden"));
    }
}
