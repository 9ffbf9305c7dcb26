//! The hand-written engine (the paper's CNN-BiLSTM and the other networks a
//! [`ModelConfig`] describes): explicit forward and backward passes over flat
//! buffers, no autograd.
//!
//! Every layer is a small descriptor (sizes and offsets into the flat parameter
//! buffer, no data) with `forward` (assigns its output, fills its cache) and
//! `backward` (adds into the parameter gradients and the input gradient).

pub mod batchnorm;
pub mod config;
pub mod conv1d;
pub mod flops;
pub mod gradcheck;
#[cfg(feature = "full")]
pub mod init;
#[allow(clippy::needless_range_loop)]
pub mod kinematic;
pub mod layout;
pub mod linear;
pub mod loss;
pub mod model;
pub mod recurrent;
pub mod relu;
pub mod weights;
pub mod window;

pub use config::{ConfigError, ConvBlock, HeadKind, ModelConfig, Recurrent, RecurrentKind};
pub use kinematic::KinematicParams;
pub use layout::{Init, Store, TensorInfo};
pub use loss::{mse_backward, mse_forward};
pub use model::{Mode, Model, Workspace};
pub use recurrent::{gru, lstm, rnn};
