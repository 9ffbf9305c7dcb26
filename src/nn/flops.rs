//! FLOP counts of a described model, for benches to report GFLOP/s.
//!
//! Convention: one multiply-add = 2 FLOPs. Only the GEMMs are counted; they are
//! the model's arithmetic. Per forward pass over a `(B, T)` batch:
//! - each Conv1D block, as the im2col GEMM `(T, K C_in) x (K C_in, C_out)` per
//!   batch element: `2 B T K C_in C_out` (zero padding rows included, as the
//!   GEMM computes them);
//! - each recurrent layer, per direction: input projection `(B T, C) x (C, G H)`
//!   = `2 B T C G H`, recurrence `(B, H) x (H, G H)` per step = `2 B T H G H`
//!   (`G` = 4 gate blocks for the LSTM, 3 for the GRU, 1 for the RNN);
//! - each FC layer `(B T, in) x (in, out)`.
//!
//! Backward counts 2x the forward GEMM FLOPs: one GEMM for the weight gradient
//! and one for the input gradient per forward GEMM (the first conv's input
//! gradient is computed too, see `Workspace::dx`).
//!
//! Excluded (point-wise, O(B T C) each, a few percent of the total): biases,
//! BatchNorm, ReLU, the window copy, the cells' gates (sigmoid/tanh), MSE, clipping and
//! Adam (O(params) per step).

use super::model::ModelConfig;

/// Multiply-adds of the forward pass, before the factor 2.
fn forward_macs(cfg: &ModelConfig, b: usize, t: usize) -> u64 {
    let rows = (b * t) as u64;
    let mut macs = 0u64;
    let mut c = (cfg.c_in * cfg.window) as u64;
    for block in &cfg.conv {
        let (k, f) = (block.kernel as u64, block.filters as u64);
        macs += rows * k * c * f;
        c = f;
    }
    if let Some(r) = &cfg.recurrent {
        // Per layer and direction: input projection + recurrence, G gate blocks.
        let (h, g, d) = (
            r.hidden as u64,
            r.kind.gates() as u64,
            r.directions() as u64,
        );
        for _ in 0..r.layers {
            macs += d * (rows * c * g * h + rows * h * g * h);
            c = d * h;
        }
    }
    for (d_in, d_out) in cfg.fc_dims() {
        macs += rows * d_in as u64 * d_out as u64;
    }
    macs
}

/// GEMM FLOPs of one forward pass (inference or the forward half of training)
/// over `b` sequences of `t` steps.
pub fn forward_flops(cfg: &ModelConfig, b: usize, t: usize) -> u64 {
    2 * forward_macs(cfg, b, t)
}

/// GEMM FLOPs of one training step: forward + backward = 3x forward.
pub fn train_step_flops(cfg: &ModelConfig, b: usize, t: usize) -> u64 {
    3 * forward_flops(cfg, b, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiny_config_by_hand() {
        let cfg = ModelConfig {
            c_in: 1,
            conv: crate::nn::ConvBlock::repeat(1, 2, 3),
            recurrent: Some(crate::nn::Recurrent::bilstm(1)),
            fc: vec![1],
            out: 1,
            ..ModelConfig::default()
        };
        // conv 3*1*2 = 6 MAC; LSTM 2 dirs x (2*4 + 1*4) = 24; fc1 2*1 = 2; fc2 1.
        // 33 MAC = 66 FLOPs per step, B=1 T=1.
        assert_eq!(forward_flops(&cfg, 1, 1), 66);
        assert_eq!(forward_flops(&cfg, 2, 3), 66 * 6);
        assert_eq!(train_step_flops(&cfg, 1, 1), 198);
    }

    #[test]
    fn paper_shapes() {
        // conv1 2*1536*60*36 = 6,635,520; conv2 2*1536*180*36 = 19,906,560;
        // LSTM 2 dirs x 2*1536*(36*256 + 64*256) = 157,286,400;
        // fc1 2*1536*128*64 = 25,165,824; fc2 2*1536*64*2 = 393,216.
        let cfg = ModelConfig::default();
        assert_eq!(forward_flops(&cfg, 6, 256), 209_387_520);
        assert_eq!(train_step_flops(&cfg, 6, 256), 628_162_560);
    }
}
