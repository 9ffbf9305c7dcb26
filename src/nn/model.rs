//! The model as a description: a [`ModelConfig`] (`src/nn/config.rs`) says
//! which layers a network has, and [`Model`] builds them over one flat
//! parameter buffer. In order:
//!
//! ```text
//! x (B, T, c_in)
//!  -> [window W]                      centred window per step, (B, T, c_in*W)   (W > 1)
//!  -> [Conv1D -> BatchNorm -> ReLU]*  one per conv block, (B, T, filters)
//!  -> [recurrent layer]*              LSTM / GRU / RNN, layers stacked, (B, T, D*H)
//!  -> [FC -> ReLU]* -> FC             one FC per width, then one to `out`
//!  -> head                            direct (identity) or kinematic, (B, T, out)
//! ```
//!
//! Every stage but the last FC is optional, so the paper's CNN-BiLSTM
//! ([`ModelConfig::default`], `PaperNet` in `fixtures/pytorch/model.py`), a
//! BiLSTM without conv blocks, a CNN without recurrence and the per-step MLP
//! over a window are all descriptions of this one network. Channels-last
//! `(B, T, C)` throughout, sequence output `(B, T, out)`.
//!
//! Tensor names are PyTorch's `state_dict` of the same module
//! (`fixtures/pytorch/model.py`, `Net`): `conv{i}` / `bn{i}` for block `i`
//! (from 1), `lstm.` / `gru.` / `rnn.` + `weight_ih_l{k}[_reverse]` for layer `k`
//! (from 0), `fc{i}` for the FC layers (from 1, the last maps to the outputs).
//!
//! Buffers: `params`, `grads` (and the optimiser's moments) share one flat
//! layout, PyTorch's `state_dict` order and tensor layouts ([`Model::tensors`]);
//! BatchNorm running statistics live in `state`. All activations, caches and
//! scratch live in a [`Workspace`] allocated once per `(B, T)`, so
//! forward + backward allocate nothing.
//!
//! The head receives the last FC's per-step output and a per-sequence *side
//! input* `(B, T, side_channels)` that is not a network feature (the kinematic
//! head takes the trial's relative encoder angles; the direct head none), see
//! [`Model::forward_with_side`].
//!
//! Parallelism: Conv1D and Linear run per batch element through
//! `par::join`; each element adds its parameter gradients into its own
//! slot of `Workspace::part`, and the slots are summed into `grads` in batch
//! order afterwards, so 1 and 2 threads give the same bits. BatchNorm couples the
//! batch and is sequential (it is cheap); a recurrent layer runs its two
//! directions side by side (see [`crate::nn::lstm`]).

use super::batchnorm::BatchNorm1d;
pub use super::config::{ConfigError, ConvBlock, HeadKind, ModelConfig, Recurrent, RecurrentKind};
use super::conv1d::Conv1d;
use super::kinematic::{KinematicCache, KinematicHead};
use super::layout::{Init, LayoutBuilder, Store, TensorInfo};
use super::linear::Linear;
use super::relu;
use super::window::Window;
use crate::Real;
use core::ops::Range;
use serde::{Deserialize, Serialize};

/// BatchNorm behaviour of a forward pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// Batch statistics, and the running statistics are updated.
    Train,
    /// Running statistics.
    Eval,
}

/// One recurrent layer of the stack, whatever its kind: the shared core
/// [`crate::nn::recurrent::RecurrentLayer`] over the kind's cell, one dynamic
/// call per pass.
type RecLayer<T> = std::sync::Arc<dyn super::recurrent::DynRecurrent<T>>;

/// The layer of `kind` reading `c_in` channels whose parameters start at `offset`.
fn rec_layer<T: Real>(
    kind: RecurrentKind,
    c_in: usize,
    hidden: usize,
    bidirectional: bool,
    offset: usize,
) -> RecLayer<T> {
    use super::{gru::Gru, lstm::Lstm, rnn::Rnn};
    match kind {
        RecurrentKind::Lstm => std::sync::Arc::new(Lstm::new(c_in, hidden, bidirectional, offset)),
        RecurrentKind::Gru => std::sync::Arc::new(Gru::new(c_in, hidden, bidirectional, offset)),
        RecurrentKind::Rnn => std::sync::Arc::new(Rnn::new(c_in, hidden, bidirectional, offset)),
    }
}

/// The output head (see [`HeadKind`]). A head plugs in with a variant here
/// and in [`HeadCache`]: `forward` maps the last FC's output `y (B, T, out)`
/// and the side input `(B, T, side_channels)` to the prediction `(B, T, out)`
/// (assigning it), `backward` adds the gradient at `y` given the gradient at
/// the prediction. It may keep what backward needs in its cache.
#[derive(Clone, Debug)]
enum Head {
    Direct,
    Kinematic(KinematicHead),
}

/// What a head keeps between forward and backward, for one `(B, T)`.
#[derive(Clone, Debug)]
enum HeadCache<T> {
    /// The direct head keeps nothing.
    Direct(core::marker::PhantomData<T>),
    /// Start estimates and the IK / FK Jacobians.
    Kinematic(KinematicCache<T>),
}

impl Head {
    fn cache<T: Real>(&self, b: usize, t: usize) -> HeadCache<T> {
        match self {
            Head::Direct => HeadCache::Direct(core::marker::PhantomData),
            Head::Kinematic(_) => HeadCache::Kinematic(KinematicCache::new(b, t)),
        }
    }

    /// Assigns `out (B, T, out)` from `y (B, T, out)` and `side (B, T, side_channels)`.
    fn forward<T: Real>(
        &self,
        y: &[T],
        side: &[T],
        out: &mut [T],
        cache: &mut HeadCache<T>,
        b: usize,
        t: usize,
    ) {
        match (self, cache) {
            (Head::Direct, HeadCache::Direct(_)) => out.copy_from_slice(y),
            (Head::Kinematic(h), HeadCache::Kinematic(c)) => h.forward(y, side, out, c, b, t),
            _ => unreachable!("a head's cache is made by its own `cache`"),
        }
    }

    /// Adds `dL/dy` into `dy (B, T, out)` given `dout = dL/dout (B, T, out)`.
    fn backward<T: Real>(
        &self,
        dout: &[T],
        cache: &mut HeadCache<T>,
        dy: &mut [T],
        b: usize,
        t: usize,
    ) {
        match (self, cache) {
            (Head::Direct, HeadCache::Direct(_)) => {
                for (d, &g) in dy.iter_mut().zip(dout) {
                    *d += g;
                }
            }
            (Head::Kinematic(h), HeadCache::Kinematic(c)) => h.backward(dout, c, dy, b, t),
            _ => unreachable!("a head's cache is made by its own `cache`"),
        }
    }
}

/// The model: its description, layer descriptors and the three flat buffers.
#[derive(Clone, Debug)]
pub struct Model<T: Real> {
    /// The description it was built from.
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
    window: Option<Window>,
    convs: Vec<Conv1d>,
    bns: Vec<BatchNorm1d>,
    rec: Vec<RecLayer<T>>,
    fcs: Vec<Linear>,
    head: Head,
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

/// Per-recurrent-layer output, its gradient and the layer's cache.
#[derive(Clone, Debug)]
struct RecWs<T> {
    cache: Box<dyn super::recurrent::DynCache<T>>,
    y: Vec<T>,  // (B, T, D*H)
    dy: Vec<T>, // (B, T, D*H)
}

/// A hidden FC layer's output and its gradient.
#[derive(Clone, Debug)]
struct FcWs<T> {
    h: Vec<T>,  // (B, T, width) after ReLU (in place)
    dh: Vec<T>, // (B, T, width)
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
    xin: Vec<T>,  // (B, T, c_in) copy of x, kept when a recurrent or FC layer reads it
    win: Vec<T>,  // (B, T, c_in*W) window output (empty without a window)
    dwin: Vec<T>, // (B, T, c_in*W)
    convs: Vec<ConvWs<T>>,
    rec: Vec<RecWs<T>>,
    fc: Vec<FcWs<T>>, // the hidden FC layers (all but the last)
    head_in: Vec<T>,  // (B, T, out) last FC output
    dhead_in: Vec<T>, // (B, T, out)
    head: HeadCache<T>,
    out: Vec<T>, // (B, T, out)
    dx: Vec<T>,  // (B, T, c_in)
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
    pub(crate) fn relu_fingerprint(&self) -> u64
    where
        T: Real,
    {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let bufs = self
            .convs
            .iter()
            .map(|c| &c.h)
            .chain(self.fc.iter().map(|f| &f.h));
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
    /// The kinematic head's start estimates of the last forward (`None` for
    /// another head).
    pub fn kinematic(&self) -> Option<&KinematicCache<T>> {
        match &self.head {
            HeadCache::Kinematic(c) => Some(c),
            HeadCache::Direct(_) => None,
        }
    }
}

/// Where a layer's input comes from: the output of an earlier stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    /// The model input `x`.
    Input,
    /// The window layer.
    Window,
    /// Conv block `i` (0-based).
    Conv(usize),
    /// Recurrent layer `k` (0-based).
    Rec(usize),
}

/// The output of `stage` in the forward pass.
fn stage_out<'a, T>(
    stage: Stage,
    x: &'a [T],
    win: &'a [T],
    convs: &'a [ConvWs<T>],
    rec: &'a [RecWs<T>],
) -> &'a [T] {
    match stage {
        Stage::Input => x,
        Stage::Window => win,
        Stage::Conv(i) => &convs[i].h,
        Stage::Rec(k) => &rec[k].y,
    }
}

/// The output of `stage` and the buffer its gradient is added into.
fn stage_io<'a, T>(
    stage: Stage,
    x: &'a [T],
    dx: &'a mut [T],
    win: (&'a [T], &'a mut [T]),
    convs: &'a mut [ConvWs<T>],
    rec: &'a mut [RecWs<T>],
) -> (&'a [T], &'a mut [T]) {
    match stage {
        Stage::Input => (x, dx),
        Stage::Window => win,
        Stage::Conv(i) => {
            let c = &mut convs[i];
            (&c.h, &mut c.dh)
        }
        Stage::Rec(k) => {
            let r = &mut rec[k];
            (&r.y, &mut r.dy)
        }
    }
}

/// Calls `f(i, a_i, c_i)` for the `n` consecutive chunks `a_i` (`la` long) of
/// `a` and `c_i` (`lc` long) of `c`, splitting the range in halves through
/// `par::join`. Each call writes only its own chunks, so the result does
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
    fcs: &'a [Linear],
) -> impl Iterator<Item = Range<usize>> + 'a {
    let conv = convs
        .iter()
        .flat_map(|c| [c.w..c.w + c.weight_len(), c.b..c.b + c.c_out]);
    let fc = fcs
        .iter()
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
        super::init::pytorch_default(&m.layout, &mut m.params, &mut m.state, seed);
        Ok(m)
    }

    /// A model whose drawn tensors (weights and biases) are zero and whose
    /// constant ones are at their initial values (BatchNorm weight 1, running
    /// mean 0, var 1): the shell a weight file is loaded into.
    pub fn zeroed(cfg: ModelConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let mut l = LayoutBuilder::new();
        let window = (cfg.window > 1).then_some(Window {
            c: cfg.c_in,
            w: cfg.window,
        });
        let mut convs = Vec::new();
        let mut bns = Vec::new();
        for (i, block) in cfg.conv.iter().enumerate() {
            let (c_in, f, k) = (cfg.conv_in(i), block.filters, block.kernel);
            let fan_in = Init::uniform(c_in * k);
            let w = l.param(&format!("conv{}.weight", i + 1), &[f, c_in, k], fan_in);
            let b = l.param(&format!("conv{}.bias", i + 1), &[f], fan_in);
            convs.push(Conv1d {
                c_in,
                c_out: f,
                k,
                w,
                b,
            });
            let (zero, one) = (Init::Const(0.0), Init::Const(1.0));
            let gamma = l.param(&format!("bn{}.weight", i + 1), &[f], one);
            let beta = l.param(&format!("bn{}.bias", i + 1), &[f], zero);
            let running_mean = l.state(&format!("bn{}.running_mean", i + 1), &[f], zero);
            let running_var = l.state(&format!("bn{}.running_var", i + 1), &[f], one);
            bns.push(BatchNorm1d {
                c: f,
                gamma,
                beta,
                running_mean,
                running_var,
            });
        }
        let mut rec = Vec::new();
        if let Some(r) = &cfg.recurrent {
            let mut c_in = cfg.trunk_width();
            for k in 0..r.layers {
                let layer = rec_layer(r.kind, c_in, r.hidden, r.bidirectional, l.num_params());
                for (name, shape, range) in layer.tensors() {
                    // The layer names itself as layer 0; PyTorch numbers the stack.
                    let name = name.replacen("_l0", &format!("_l{k}"), 1);
                    let name = format!("{}.{name}", r.kind.module());
                    let at = l.param(&name, &shape, Init::uniform(r.hidden));
                    debug_assert_eq!(at, range.start);
                }
                c_in = layer.out_dim();
                rec.push(layer);
            }
        }
        let fcs: Vec<Linear> = cfg
            .fc_dims()
            .into_iter()
            .enumerate()
            .map(|(i, (d_in, d_out))| Linear {
                d_in,
                d_out,
                w: l.param(
                    &format!("fc{}.weight", i + 1),
                    &[d_out, d_in],
                    Init::uniform(d_in),
                ),
                b: l.param(&format!("fc{}.bias", i + 1), &[d_out], Init::uniform(d_in)),
            })
            .collect();
        let head = match cfg.head {
            HeadKind::Direct => Head::Direct,
            HeadKind::Kinematic => Head::Kinematic(KinematicHead {
                params: cfg
                    .kinematic
                    .expect("validated: the kinematic head has its description"),
            }),
        };
        let (params, state) = super::layout::constants::<T>(&l.tensors);
        debug_assert_eq!((params.len(), state.len()), (l.num_params(), l.num_state()));
        let grads = vec![T::ZERO; params.len()];
        Ok(Self {
            cfg,
            params,
            grads,
            state,
            num_batches_tracked: 0,
            window,
            convs,
            bns,
            rec,
            fcs,
            head,
            layout: l.tensors,
        })
    }

    /// Number of trainable parameters.
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// Channels per step of the side input [`Model::forward_with_side`] needs.
    pub fn side_channels(&self) -> usize {
        self.cfg.side_channels()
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

    /// The stage whose output enters conv block 0 (or whatever comes next).
    fn pre_conv(&self) -> Stage {
        if self.window.is_some() {
            Stage::Window
        } else {
            Stage::Input
        }
    }

    /// The stage whose output enters the recurrent stack.
    fn trunk(&self) -> Stage {
        match self.convs.len() {
            0 => self.pre_conv(),
            n => Stage::Conv(n - 1),
        }
    }

    /// The stage whose output enters the FC layers.
    fn features(&self) -> Stage {
        match self.rec.len() {
            0 => self.trunk(),
            n => Stage::Rec(n - 1),
        }
    }

    /// Allocates the workspace for batches of `b` sequences of `t` steps.
    pub fn workspace(&self, b: usize, t: usize) -> Workspace<T> {
        let cfg = &self.cfg;
        let n = b * t;
        let z = |len: usize| vec![T::ZERO; len];
        let win_len = self.window.map_or(0, |w| n * w.out_dim());
        // A conv block keeps its own padded input and the window needs none;
        // any other first layer needs x again in backward.
        let keep_x = self.pre_conv() == Stage::Input && self.convs.is_empty();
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
        let rec = self
            .rec
            .iter()
            .map(|r| RecWs {
                cache: r.cache(b, t),
                y: z(n * r.out_dim()),
                dy: z(n * r.out_dim()),
            })
            .collect();
        let hidden = &self.fcs[..self.fcs.len() - 1];
        let fc = hidden
            .iter()
            .map(|f| FcWs {
                h: z(n * f.d_out),
                dh: z(n * f.d_out),
            })
            .collect();
        let scratch = self.convs.iter().map(Conv1d::weight_len).max().unwrap_or(0);
        let part_len = self.num_params() + scratch;
        Workspace {
            b,
            t,
            mode: Mode::Eval,
            xin: z(if keep_x { n * cfg.c_in } else { 0 }),
            win: z(win_len),
            dwin: z(win_len),
            convs,
            rec,
            fc,
            head_in: z(n * cfg.out),
            dhead_in: z(n * cfg.out),
            head: self.head.cache(b, t),
            out: z(n * cfg.out),
            dx: z(n * cfg.c_in),
            part: z(b * part_len),
            part_len,
        }
    }

    /// Forward pass of a model whose head needs no side input (the direct
    /// head): [`Model::forward_with_side`] with an empty side input.
    pub fn forward<'w>(&mut self, ws: &'w mut Workspace<T>, x: &[T], mode: Mode) -> &'w [T] {
        self.forward_with_side(ws, x, &[], mode)
    }

    /// Forward pass: `x (B, T, c_in)` and the head's side input `side (B, T,
    /// side_channels)` (empty for the direct head; for the kinematic head the
    /// relative encoder angles `dq` in rad, not normalised) `-> (B, T, out)`,
    /// filling the workspace with what backward needs. `Mode::Train` uses batch
    /// statistics and updates the running statistics. Panics if the workspace,
    /// `x` or `side` has another shape.
    pub fn forward_with_side<'w>(
        &mut self,
        ws: &'w mut Workspace<T>,
        x: &[T],
        side: &[T],
        mode: Mode,
    ) -> &'w [T] {
        crate::par::in_pool(|| self.forward_in_pool(ws, x, side, mode))
    }

    /// [`Model::forward_with_side`] on the calling thread.
    fn forward_in_pool<'w>(
        &mut self,
        ws: &'w mut Workspace<T>,
        x: &[T],
        side: &[T],
        mode: Mode,
    ) -> &'w [T] {
        let (b, t) = (ws.b, ws.t);
        assert_eq!(
            x.len(),
            b * t * self.cfg.c_in,
            "forward: x must be (B={b}, T={t}, c_in={})",
            self.cfg.c_in
        );
        assert_eq!(
            side.len(),
            b * t * self.side_channels(),
            "forward: the side input must be (B={b}, T={t}, {})",
            self.side_channels()
        );
        assert!(
            ws.part_len >= self.num_params()
                && ws.part.len() == b * ws.part_len
                && ws.out.len() == b * t * self.cfg.out
                && ws.convs.len() == self.convs.len()
                && ws.rec.len() == self.rec.len()
                && ws.fc.len() + 1 == self.fcs.len(),
            "forward: workspace was made for another model"
        );
        ws.mode = mode;
        let p = &self.params;
        if !ws.xin.is_empty() {
            ws.xin.copy_from_slice(x);
        }
        if let Some(win) = &self.window {
            win.forward(x, &mut ws.win, b, t);
        }
        let pre_conv = self.pre_conv();
        for i in 0..self.convs.len() {
            let conv = &self.convs[i];
            let (before, rest) = ws.convs.split_at_mut(i);
            let cw = &mut rest[0];
            let input = match i {
                0 => stage_out(pre_conv, x, &ws.win, &[], &[]),
                _ => &before[i - 1].h,
            };
            conv.pack_weight(p, &mut cw.wt);
            let wt = &cw.wt;
            let (li, lp, lo) = (
                t * conv.c_in,
                conv.padded_rows(t) * conv.c_in,
                t * conv.c_out,
            );
            // Inference splits each sequence's rows in two halves (same bits),
            // so that B = 1 uses both threads; a training batch fills them already.
            for_each_pair(&mut cw.xpad, lp, &mut cw.z, lo, b, 0, &|e, xpad, z| {
                let x = &input[e * li..(e + 1) * li];
                match mode {
                    Mode::Train => conv.forward(p, wt, x, xpad, z, t),
                    Mode::Eval => {
                        conv.pad(x, xpad, t);
                        conv.forward_rows_in_halves(p, wt, xpad, &mut z[..t * conv.c_out]);
                    }
                }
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
        let trunk = self.trunk();
        for k in 0..self.rec.len() {
            let (before, rest) = ws.rec.split_at_mut(k);
            let rw = &mut rest[0];
            let input = match k {
                0 => stage_out(trunk, x, &ws.win, &ws.convs, &[]),
                _ => &before[k - 1].y,
            };
            self.rec[k].forward(p, input, &mut rw.y, &mut *rw.cache, b, t);
        }
        let features = self.features();
        let nfc = self.fcs.len();
        for i in 0..nfc {
            let fc = &self.fcs[i];
            let (before, rest) = ws.fc.split_at_mut(i);
            let input = match i {
                0 => stage_out(features, x, &ws.win, &ws.convs, &ws.rec),
                _ => &before[i - 1].h,
            };
            let last = i + 1 == nfc;
            let y: &mut [T] = if last {
                &mut ws.head_in
            } else {
                &mut rest[0].h
            };
            // Rows are independent: training takes a sequence per chunk,
            // inference half of one (as the convolutions above).
            let rows = match mode {
                Mode::Train => t,
                Mode::Eval => t.div_ceil(2),
            };
            crate::par::for_each_chunk_mut(y, rows * fc.d_out, |e, y| {
                fc.forward(p, &input[e * rows * fc.d_in..], y, y.len() / fc.d_out)
            });
            if !last {
                relu::forward_inplace(y);
            }
        }
        self.head
            .forward(&ws.head_in, side, &mut ws.out, &mut ws.head, b, t);
        &ws.out
    }

    /// Backward pass after [`Model::forward`] on the same workspace: `dout (B,
    /// T, out)` is the gradient of the loss at the output. Adds into
    /// `self.grads`; the input gradient is assigned to `ws.dx()`.
    pub fn backward(&mut self, ws: &mut Workspace<T>, dout: &[T]) {
        crate::par::in_pool(|| self.backward_in_pool(ws, dout))
    }

    /// [`Model::backward`] on the calling thread.
    fn backward_in_pool(&mut self, ws: &mut Workspace<T>, dout: &[T]) {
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
            for r in part_ranges(&self.convs, &self.fcs) {
                slot[r].fill(T::ZERO);
            }
        }
        // 2 MB at the paper's shapes: on both threads.
        crate::par::fill(&mut ws.dx, T::ZERO);
        crate::par::fill(&mut ws.dwin, T::ZERO);
        crate::par::fill(&mut ws.dhead_in, T::ZERO);
        for r in &mut ws.rec {
            crate::par::fill(&mut r.dy, T::ZERO);
        }
        for f in &mut ws.fc {
            crate::par::fill(&mut f.dh, T::ZERO);
        }
        for cw in &mut ws.convs {
            crate::par::fill(&mut cw.dz, T::ZERO);
            crate::par::fill(&mut cw.dh, T::ZERO);
        }
        let p = &self.params;
        self.head
            .backward(dout, &mut ws.head, &mut ws.dhead_in, b, t);
        let features = self.features();
        let nfc = self.fcs.len();
        for i in (0..nfc).rev() {
            let fc = &self.fcs[i];
            let (before, rest) = ws.fc.split_at_mut(i);
            let dy: &[T] = if i + 1 == nfc {
                &ws.dhead_in
            } else {
                // Forward: h = relu(fc(..)) in place, so the gradient at the
                // FC output is dh masked by h > 0.
                let FcWs { h, dh } = &mut rest[0];
                relu::backward_inplace(h, dh);
                dh
            };
            let (input, dinput) = match i {
                0 => stage_io(
                    features,
                    &ws.xin,
                    &mut ws.dx,
                    (&ws.win, &mut ws.dwin),
                    &mut ws.convs,
                    &mut ws.rec,
                ),
                _ => {
                    let FcWs { h, dh } = &mut before[i - 1];
                    (&h[..], &mut dh[..])
                }
            };
            for_each_pair(
                &mut ws.part,
                pl,
                dinput,
                t * fc.d_in,
                b,
                0,
                &|e, part, dx| {
                    let dy = &dy[e * t * fc.d_out..(e + 1) * t * fc.d_out];
                    fc.backward(
                        p,
                        &input[e * t * fc.d_in..],
                        dy,
                        &mut part[..np],
                        Some(dx),
                        t,
                    )
                },
            );
        }
        let trunk = self.trunk();
        for k in (0..self.rec.len()).rev() {
            let (before, rest) = ws.rec.split_at_mut(k);
            let RecWs { cache, dy, .. } = &mut rest[0];
            let (input, dinput) = match k {
                0 => stage_io(
                    trunk,
                    &ws.xin,
                    &mut ws.dx,
                    (&ws.win, &mut ws.dwin),
                    &mut ws.convs,
                    &mut [],
                ),
                _ => {
                    let RecWs { y, dy, .. } = &mut before[k - 1];
                    (&y[..], &mut dy[..])
                }
            };
            self.rec[k].backward(
                p,
                input,
                dy,
                &mut **cache,
                &mut self.grads,
                Some(dinput),
                b,
                t,
            );
        }
        let train = ws.mode == Mode::Train;
        let pre_conv = self.pre_conv();
        for i in (0..self.convs.len()).rev() {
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
            // The conv's own input is in xpad; only the gradient buffer is needed.
            let dx: &mut [T] = match i {
                0 => match pre_conv {
                    Stage::Window => &mut ws.dwin,
                    _ => &mut ws.dx,
                },
                _ => &mut before[i - 1].dh,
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
        if let Some(win) = &self.window {
            win.backward(&ws.dwin, &mut ws.dx, b, t);
        }
        for e in 0..b {
            let slot = &ws.part[e * pl..e * pl + np];
            for r in part_ranges(&self.convs, &self.fcs) {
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
        assert_eq!(ModelConfig::default().num_values(), Some(69_466 + 4 * 36));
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
    fn stacked_layers_take_pytorch_names_and_widths() {
        let cfg = ModelConfig {
            recurrent: Some(Recurrent {
                layers: 3,
                ..Recurrent::bilstm(8)
            }),
            ..ModelConfig::default()
        };
        let m = Model::<f32>::zeroed(cfg.clone()).unwrap();
        assert_eq!(m.tensor("lstm.weight_ih_l0").unwrap().shape, vec![32, 36]);
        assert_eq!(m.tensor("lstm.weight_ih_l1").unwrap().shape, vec![32, 16]);
        assert_eq!(m.tensor("lstm.bias_hh_l2_reverse").unwrap().shape, vec![32]);
        assert!(m.tensor("lstm.weight_ih_l3").is_none());
        assert_eq!(cfg.num_values(), Some(m.num_params() + m.state.len()));
    }

    #[test]
    fn every_stage_is_optional_but_the_last_fc() {
        // The MLP over a window: no conv, no recurrence, two hidden FC layers.
        let mlp = ModelConfig {
            window: 9,
            conv: vec![],
            recurrent: None,
            fc: vec![256, 128],
            ..ModelConfig::default()
        };
        let m = Model::<f32>::zeroed(mlp.clone()).unwrap();
        let names: Vec<&str> = m.tensor_infos().iter().map(|t| t.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "fc1.weight",
                "fc1.bias",
                "fc2.weight",
                "fc2.bias",
                "fc3.weight",
                "fc3.bias"
            ]
        );
        assert_eq!(m.tensor("fc1.weight").unwrap().shape, vec![256, 108]);
        assert_eq!(m.num_params(), 61_058);
        assert_eq!(mlp.num_values(), Some(61_058));
        let bare = ModelConfig {
            conv: vec![],
            recurrent: None,
            fc: vec![],
            ..ModelConfig::default()
        };
        assert_eq!(Model::<f32>::zeroed(bare).unwrap().num_params(), 12 * 2 + 2);
    }

    #[test]
    fn initial_values_follow_the_registry() {
        let cfg = ModelConfig::default();
        let a = Model::<f64>::new(cfg.clone(), 7);
        let b = Model::<f64>::new(cfg.clone(), 7);
        let c = Model::<f64>::new(cfg, 8);
        assert_eq!(a.params, b.params);
        assert_ne!(a.params, c.params);
        for info in a.tensor_infos() {
            let v = a.values(info);
            match info.init {
                Init::Uniform { bound } => {
                    let max = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                    assert!(max <= bound, "{} exceeds {bound}", info.name);
                    // Enough draws to come near the bound: the range is really used.
                    if v.len() > 200 {
                        assert!(max > 0.9 * bound, "{}: max {max} vs {bound}", info.name);
                    }
                }
                Init::Const(k) => assert!(v.iter().all(|&x| x == k), "{}", info.name),
            }
        }
        let init = |name: &str| a.tensor(name).unwrap().init;
        assert_eq!(init("conv1.weight"), Init::uniform(60));
        assert_eq!(init("lstm.bias_hh_l0"), Init::Uniform { bound: 0.125 });
        assert_eq!(init("fc2.bias"), Init::uniform(64));
        assert_eq!(init("bn2.weight"), Init::Const(1.0));
        assert_eq!(init("bn2.running_mean"), Init::Const(0.0));
    }
}
