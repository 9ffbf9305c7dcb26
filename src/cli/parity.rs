//! `fivebar parity`: one forward and backward pass of any weight file (a `Net`
//! state_dict of any model kind, or a fivebar model file) on a user's batch,
//! written as safetensors so it can be compared tensor by tensor with what
//! PyTorch computes for the same module (`fixtures/pytorch/model.py`).

use crate::nn::layout::Store;
use crate::nn::loss::{mse_backward, mse_forward};
use crate::nn::model::{Mode, Model};
use crate::nn::weights::load_model;
use crate::nn::Workspace;
use anyhow::{bail, Context};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// What `fivebar parity` computes of one batch: the forward pass in `mode`, the
/// mean squared error against `y` and the backward pass from it, with the
/// gradients zeroed first. Returns the output `(B, T, out)` and the loss; the
/// parameter gradients are in `model.grads`, the input's in `ws.dx()`.
pub fn forward_backward(
    model: &mut Model<f32>,
    ws: &mut Workspace<f32>,
    x: &[f32],
    y: &[f32],
    mode: Mode,
) -> (Vec<f32>, f32) {
    model.forward(ws, x, mode);
    let out = ws.out().to_vec();
    let loss = mse_forward(&out, y);
    let mut dout = vec![0.0f32; out.len()];
    mse_backward(&out, y, &mut dout);
    model.zero_grad();
    model.backward(ws, &dout);
    (out, loss)
}

/// Arguments of `fivebar parity`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar parity --weights paper.safetensors --input batch.safetensors --out ours.safetensors --train\n\n\
Any model kind (CNN-BiLSTM, stacked or one-way LSTM, no conv blocks, no recurrence, the MLP)\n\
loads; an MLP over a window needs its description as metadata `model_config`\n\
(`save(net, path)` in fixtures/pytorch/model.py writes it).\n\n\
The output holds `out` (B, T, out), `loss` (scalar, mean squared error), `grad.x` (B, T, c_in)\n\
and `grad.<name>` for every trainable tensor of the state_dict, all F32. In PyTorch:\n  \
model.train() (or model.eval()); out = model(x.requires_grad_()); loss = nn.MSELoss()(out, y);\n  loss.backward()"
)]
pub struct ParityArgs {
    /// Weights: a `Net` state_dict (safetensors) of any kind and sizes, described by
    /// its `model_config` metadata or, without it, read from the shapes.
    #[arg(long)]
    pub weights: PathBuf,
    /// safetensors file with `x` (B, T, c_in) and `y` (B, T, out), F32 or F64.
    #[arg(long)]
    pub input: PathBuf,
    /// Where to write the results (safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// BatchNorm in training mode (batch statistics); without it, running statistics.
    #[arg(long)]
    pub train: bool,
}

/// Reads tensor `name` of `st` (from `path`) as f32 with `rank` dimensions.
fn tensor_f32(
    st: &SafeTensors<'_>,
    path: &Path,
    name: &str,
    rank: usize,
) -> anyhow::Result<(Vec<usize>, Vec<f32>)> {
    let t = st
        .tensor(name)
        .map_err(|e| anyhow::anyhow!("{}: tensor `{name}`: {e:?}", path.display()))?;
    let shape = t.shape().to_vec();
    if shape.len() != rank {
        bail!(
            "{}: tensor `{name}` must have {rank} dimensions, has shape {shape:?}",
            path.display()
        );
    }
    let v = match t.dtype() {
        Dtype::F32 => t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        Dtype::F64 => t
            .data()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32)
            .collect(),
        d => bail!(
            "{}: tensor `{name}` must be F32 or F64, is {d:?}",
            path.display()
        ),
    };
    Ok((shape, v))
}

/// Runs the command.
pub fn run(args: ParityArgs) -> anyhow::Result<()> {
    let (mut model, meta) = load_model(&args.weights).context("loading the weights")?;
    let bytes = crate::fsio::read(&args.input)?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: not a safetensors file: {e:?}", args.input.display()))?;
    let (xs, x) = tensor_f32(&st, &args.input, "x", 3)?;
    let (ys, y) = tensor_f32(&st, &args.input, "y", 3)?;
    let cfg = model.cfg.clone();
    if xs[2] != cfg.c_in {
        let hint = if !meta.contains_key(crate::nn::weights::CONFIG_KEY)
            && cfg.conv.is_empty()
            && cfg.recurrent.is_none()
            && xs[2] > 0
            && cfg.c_in.is_multiple_of(xs[2])
        {
            " (an MLP over a window? its window cannot be read from the shapes: store the \
             description as metadata `model_config`, see fixtures/pytorch/README.md)"
        } else {
            ""
        };
        bail!(
            "{}: tensor `x` has {} channels (shape {xs:?}), the weights {} expect c_in = {}{hint}",
            args.input.display(),
            xs[2],
            args.weights.display(),
            cfg.c_in
        );
    }
    if ys != [xs[0], xs[1], cfg.out] {
        bail!(
            "{}: tensor `y` must be (B, T, out) = {:?} for x {xs:?} and these weights, is {ys:?}",
            args.input.display(),
            [xs[0], xs[1], cfg.out]
        );
    }
    if xs[0] == 0 || xs[1] == 0 {
        bail!(
            "{}: tensor `x` is empty (shape {xs:?})",
            args.input.display()
        );
    }
    if args.train && !cfg.conv.is_empty() && xs[0] * xs[1] < 2 {
        bail!(
            "{}: training-mode BatchNorm needs B*T >= 2 values per channel, `x` has shape {xs:?}",
            args.input.display()
        );
    }
    if let Some(i) = x.iter().chain(&y).position(|v| !v.is_finite()) {
        let name = if i < x.len() { "x" } else { "y" };
        bail!(
            "{}: tensor `{name}` holds a non-finite value",
            args.input.display()
        );
    }
    let mode = if args.train { Mode::Train } else { Mode::Eval };
    let mut ws = model.workspace(xs[0], xs[1]);
    let (out, loss) = forward_backward(&mut model, &mut ws, &x, &y, mode);

    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = vec![
        ("out".into(), ys.clone(), le_bytes(&out)),
        ("loss".into(), vec![], le_bytes(&[loss])),
        ("grad.x".into(), xs.clone(), le_bytes(ws.dx())),
    ];
    for info in model.tensors() {
        if info.store == Store::Param {
            tensors.push((
                format!("grad.{}", info.name),
                info.shape.clone(),
                le_bytes(&model.grads[info.range.clone()]),
            ));
        }
    }
    let views = tensors
        .iter()
        .map(|(name, shape, data)| {
            TensorView::new(Dtype::F32, shape.clone(), data)
                .map(|v| (name.clone(), v))
                .map_err(|e| anyhow::anyhow!("tensor `{name}`: {e:?}"))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mode_name = if args.train { "train" } else { "eval" };
    let meta: HashMap<String, String> = [
        ("format".to_string(), "fivebar-parity".to_string()),
        ("mode".to_string(), mode_name.to_string()),
        ("weights".to_string(), args.weights.display().to_string()),
        ("input".to_string(), args.input.display().to_string()),
        ("config".to_string(), serde_json::to_string(&cfg)?),
    ]
    .into_iter()
    .collect();
    let bytes = safetensors::serialize(views, &Some(meta))
        .map_err(|e| anyhow::anyhow!("serialising results: {e:?}"))?;
    crate::fsio::write_atomic(&args.out, &bytes)?;
    println!(
        "{} ({mode_name} mode, B={}, T={}): loss {loss:.9}, {} tensors written to {}",
        args.weights.display(),
        xs[0],
        xs[1],
        tensors.len(),
        args.out.display()
    );
    Ok(())
}

fn le_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
