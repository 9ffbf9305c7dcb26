//! The training configuration (TOML). Every default is the paper's setting
//! (MATLAB `trainingOptions` vocabulary in the comments) or, where the paper
//! is silent, a named choice of ours; `fixtures/train.toml` spells them all
//! out and a test checks that file equals `TrainConfig::default()`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::data::dataset::Preprocess;

/// Why a configuration could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error(transparent)]
    Io(#[from] crate::fsio::FileError),
    #[error("{path}: not valid UTF-8")]
    Utf8 { path: String },
    #[error("{path}")]
    Toml {
        path: String,
        #[source]
        source: toml::de::Error,
    },
    #[error("{path}: {field} {problem}")]
    Invalid {
        path: String,
        field: &'static str,
        problem: String,
    },
}

/// How gradients are clipped before each Adam step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClipMode {
    /// MATLAB's default `GradientThresholdMethod = "l2norm"`: each parameter
    /// tensor's gradient is rescaled to L2 norm <= threshold on its own.
    PerTensor,
    /// `"global-l2norm"`: all gradients together rescaled to norm <= threshold.
    Global,
    /// No clipping.
    None,
}

/// When the training order is reshuffled.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Shuffle {
    /// MATLAB `Shuffle = "every-epoch"` (the paper).
    EveryEpoch,
    /// One shuffle (epoch 0's order) reused every epoch.
    Once,
    /// The data-set order.
    Never,
}

/// Optimiser and schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Optim {
    /// `InitialLearnRate` 3e-4 (paper).
    pub learning_rate: f64,
    /// Adam `GradientDecayFactor` 0.9 (MATLAB default).
    pub beta1: f64,
    /// Adam `SquaredGradientDecayFactor` 0.999 (MATLAB default).
    pub beta2: f64,
    /// Adam `Epsilon` 1e-8 (MATLAB default).
    pub epsilon: f64,
    /// `GradientThreshold` 1 (paper).
    pub gradient_threshold: f64,
    /// `GradientThresholdMethod` (MATLAB default "l2norm" = per tensor).
    pub clip: ClipMode,
    /// `LearnRateDropFactor` **(ours: 0.5)**; the paper names a decay schedule only.
    pub lr_drop_factor: f64,
    /// `LearnRateDropPeriod` in epochs **(ours: 25)**.
    pub lr_drop_period: usize,
}

impl Default for Optim {
    fn default() -> Self {
        Optim {
            learning_rate: 3e-4,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            gradient_threshold: 1.0,
            clip: ClipMode::PerTensor,
            lr_drop_factor: 0.5,
            lr_drop_period: 25,
        }
    }
}

/// The network's sizes (the input width follows from the feature set).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Arch {
    /// Conv1D + BatchNorm + ReLU blocks (paper: 2).
    pub conv_layers: usize,
    /// Filters per convolution (paper: 36).
    pub filters: usize,
    /// Kernel width (paper: 5, padding "same").
    pub kernel: usize,
    /// BiLSTM hidden units per direction (paper: 64).
    pub hidden: usize,
    /// Width of the first fully connected layer **(ours: 64)**.
    pub fc: usize,
}

impl Default for Arch {
    fn default() -> Self {
        Arch {
            conv_layers: 2,
            filters: 36,
            kernel: 5,
            hidden: 64,
            fc: 64,
        }
    }
}

/// A whole training run's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Base seed: model initialisation and every epoch's shuffle derive from it.
    pub seed: u64,
    /// `MaxEpochs` 100 (paper).
    pub epochs: usize,
    /// `MiniBatchSize` 6 (paper).
    pub batch_size: usize,
    /// `Shuffle` "every-epoch" (paper).
    pub shuffle: Shuffle,
    /// Resampling and input channels.
    pub data: Preprocess,
    /// Optimiser, clipping and learning-rate schedule.
    pub optim: Optim,
    /// Network sizes.
    pub model: Arch,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            seed: 2026,
            epochs: 100,
            batch_size: 6,
            shuffle: Shuffle::EveryEpoch,
            data: Preprocess::default(),
            optim: Optim::default(),
            model: Arch::default(),
        }
    }
}

impl TrainConfig {
    /// Parses TOML text; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: TrainConfig = toml::from_str(text).map_err(|source| ConfigError::Toml {
            path: origin.to_string(),
            source,
        })?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    /// Reads a TOML file.
    pub fn from_toml_file(path: &Path) -> Result<Self, ConfigError> {
        let bytes = crate::fsio::read(path)?;
        let origin = path.display().to_string();
        let text = String::from_utf8(bytes).map_err(|_| ConfigError::Utf8 {
            path: origin.clone(),
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// The configuration as TOML (what `fixtures/train.toml` holds, minus comments).
    pub fn to_toml(&self) -> String {
        // Serialising plain structs of numbers, strings and enums cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks the values make sense together.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |field: &'static str, problem: &str| {
            Err(ConfigError::Invalid {
                path: origin.to_string(),
                field,
                problem: problem.to_string(),
            })
        };
        let o = &self.optim;
        if self.epochs == 0 {
            return bad("epochs", "must be at least 1");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1");
        }
        if !(o.learning_rate > 0.0 && o.learning_rate.is_finite()) {
            return bad("optim.learning_rate", "must be positive");
        }
        if !(0.0..1.0).contains(&o.beta1) || !(0.0..1.0).contains(&o.beta2) {
            return bad("optim.beta1/beta2", "must be in [0, 1)");
        }
        if o.epsilon.is_nan() || o.epsilon <= 0.0 {
            return bad("optim.epsilon", "must be positive");
        }
        if o.gradient_threshold.is_nan() || o.gradient_threshold <= 0.0 {
            return bad("optim.gradient_threshold", "must be positive");
        }
        if !(o.lr_drop_factor > 0.0 && o.lr_drop_factor <= 1.0) {
            return bad("optim.lr_drop_factor", "must be in (0, 1]");
        }
        if o.lr_drop_period == 0 {
            return bad("optim.lr_drop_period", "must be at least 1 epoch");
        }
        if self.data.seq_len < 2 {
            return bad("data.seq_len", "must be at least 2");
        }
        if self.data.ma_window == 0 {
            return bad("data.ma_window", "must be at least 1");
        }
        let m = &self.model;
        if m.conv_layers == 0 || m.filters == 0 || m.hidden == 0 || m.fc == 0 {
            return bad(
                "model",
                "conv_layers, filters, hidden and fc must be at least 1",
            );
        }
        if m.kernel.is_multiple_of(2) {
            return bad("model.kernel", "must be odd (padding \"same\")");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixture_is_the_documented_default() {
        let text = include_str!("../../fixtures/train.toml");
        let cfg = TrainConfig::from_toml_str(text, "fixtures/train.toml").unwrap();
        assert_eq!(cfg, TrainConfig::default());
        assert_eq!(cfg.optim.learning_rate, 3e-4);
        assert_eq!(
            (cfg.batch_size, cfg.epochs, cfg.optim.lr_drop_period),
            (6, 100, 25)
        );
        assert_eq!(cfg.data.seq_len, 256);
    }

    #[test]
    fn partial_files_take_defaults_and_typos_are_refused() {
        let cfg =
            TrainConfig::from_toml_str("epochs = 3\n[optim]\nclip = \"global\"\n", "t").unwrap();
        assert_eq!(cfg.epochs, 3);
        assert_eq!(cfg.optim.clip, ClipMode::Global);
        assert_eq!(cfg.optim.learning_rate, 3e-4);
        let e = TrainConfig::from_toml_str("epoch = 3\n", "t.toml").unwrap_err();
        let e = crate::error_chain(&e);
        assert!(e.contains("t.toml") && e.contains("epoch"), "{e}");
        let e = TrainConfig::from_toml_str("[optim]\nlearning_rat = 1\n", "t").unwrap_err();
        let e = crate::error_chain(&e);
        assert!(e.contains("learning_rat"), "{e}");
        let e = TrainConfig::from_toml_str("batch_size = 0\n", "t").unwrap_err();
        let e = crate::error_chain(&e);
        assert!(e.contains("batch_size"), "{e}");
        let e = TrainConfig::from_toml_str("[data]\nfeatures = 5\n", "t").unwrap_err();
        let e = crate::error_chain(&e);
        assert!(e.contains("2, 4 or 12"), "{e}");
    }

    #[test]
    fn round_trips_through_toml() {
        let cfg = TrainConfig::default();
        assert_eq!(
            TrainConfig::from_toml_str(&cfg.to_toml(), "x").unwrap(),
            cfg
        );
    }
}
