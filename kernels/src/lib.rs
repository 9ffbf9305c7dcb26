//! Numeric primitives of fivebar, generic over `f32` (training) and `f64`
//! (gradient checks): no model knowledge lives here.
//!
//! Legend: B batch, T time steps, C channels, H hidden units, K kernel width.
//! All matrices are row-major slices with an explicit row stride.
//!
//! - [`gemm`](mod@gemm): the one place that calls faer; f32 products of few rows (and,
//!   on AVX-512, those with an L2-sized right operand) go to [`small_gemm`],
//!   a register-tiled AVX-512/AVX2 kernel.
//! - [`activation`]: sigmoid, tanh, ReLU forward and backward.
//! - [`lstm_cell`]: the fused point-wise part of one LSTM time step.
//! - [`gru_cell`], [`rnn_cell`]: the same for the GRU and the Elman RNN.
//! - [`lstm_seq`]: the serial recurrence of one LSTM direction, all steps in one
//!   call (AVX-512 or AVX2), bit-identical to the per-step path.
//! - [`cpu`]: which instruction sets the kernels use (capped by `FIVEBAR_ISA`).
//! - [`reduce`]: per-channel sums (BatchNorm) and norms (gradient clipping).
//! - [`aligned`]: 64-byte aligned buffers for operands the kernels stream.

#[macro_use]
mod multiversion;

pub mod activation;
pub mod aligned;
pub mod cpu;
pub mod gemm;
pub mod gru_cell;
pub mod lstm_cell;
pub mod lstm_seq;
pub mod real;
pub mod reduce;
pub mod rnn_cell;
#[cfg(target_arch = "x86_64")]
mod simd;
pub mod small_gemm;

pub use aligned::AlignedVec;
pub use gemm::{gemm, gemm_bias, gemm_faer, reserve_scratch, Mat, MatMut, Op};
pub use real::Real;
