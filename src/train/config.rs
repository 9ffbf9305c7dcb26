//! The training configuration (TOML). Every default is the paper's setting
//! (MATLAB `trainingOptions` vocabulary in the comments) or, where the paper
//! is silent, a named choice of ours; `fixtures/train.toml` spells them all
//! out and a test checks that file equals `TrainConfig::default()`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::data::dataset::{Preprocess, OUTPUTS};
use crate::data::features::FeatureSet;
use crate::data::timing::LoggerRanges;
/// The `[model]` section and the errors of a configuration live with the
/// model's description.
pub use crate::nn::config::{Arch, ConfigError, PRESETS};
use crate::nn::HeadKind;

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

/// A whole training run's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Base seed: model initialisation and every epoch's shuffle derive from it.
    /// Any u64: TOML integers stop at 2^63 - 1, so a larger seed (half of the
    /// derived training seeds) is written as a string of digits ([`seed_serde`]).
    #[serde(with = "seed_serde")]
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
    /// Logger variations drawn per training trial (`[augment]`,
    /// [`crate::train::augment`]); `None` (the paper): the trials as recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augment: Option<LoggerRanges>,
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
            augment: None,
        }
    }
}

/// A u64 seed in TOML and JSON: an integer up to `i64::MAX`, above it a
/// string of decimal digits (TOML has no larger integers); either form reads.
pub mod seed_serde {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &u64, s: S) -> Result<S::Ok, S::Error> {
        if *v <= i64::MAX as u64 {
            s.serialize_u64(*v)
        } else {
            s.serialize_str(&v.to_string())
        }
    }

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Seed {
        Int(u64),
        Digits(String),
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
        match Seed::deserialize(d)? {
            Seed::Int(v) => Ok(v),
            Seed::Digits(t) => t.trim().parse().map_err(|_| {
                serde::de::Error::custom(format!(
                    "seed {t:?}: expected an integer from 0 to 18446744073709551615"
                ))
            }),
        }
    }
}

impl TrainConfig {
    /// Parses TOML text; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: TrainConfig = toml::from_str(text).map_err(|source| ConfigError::Toml {
            path: origin.to_string(),
            source: Box::new(source),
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

    /// The configuration as TOML (what `fixtures/train.toml` holds, minus
    /// comments). An error, not an empty text, if a value has no TOML form
    /// (as seeds above `i64::MAX` once had, before [`seed_serde`]).
    pub(crate) fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    /// Checks the values make sense together.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, problem: &str| Err(ConfigError::invalid(field, problem).at(origin));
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
        if let Some(a) = &self.augment {
            if let Err(problem) = a.validate() {
                return Err(ConfigError::invalid("augment", &problem).at(origin));
            }
        }
        let m = &self.model;
        m.describe(self.data.features.c_in(), OUTPUTS)
            .validate()
            .map_err(|e| e.within("model").at(origin))?;
        if m.head == HeadKind::Kinematic && self.data.features == FeatureSet::Two {
            return bad(
                "model.head",
                "`kinematic` carries the start along the relative encoder angles, but the \
                 2-input feature set (Fx, Fy) has no encoders: use data.features = 4 or 12, \
                 or head = \"direct\"",
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{ConvBlock, ModelConfig};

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
            TrainConfig::from_toml_str(&cfg.to_toml().unwrap(), "x").unwrap(),
            cfg
        );
        // Seeds past TOML's integers (half the derived training seeds) too:
        // they were once written as an empty config.toml.
        for seed in [0, i64::MAX as u64, i64::MAX as u64 + 1, u64::MAX] {
            let cfg = TrainConfig {
                seed,
                ..TrainConfig::default()
            };
            let text = cfg.to_toml().unwrap();
            assert!(
                !text.is_empty() && text.contains(&seed.to_string()),
                "{text}"
            );
            assert_eq!(TrainConfig::from_toml_str(&text, "x").unwrap(), cfg);
            let json = serde_json::to_string(&cfg).unwrap();
            assert_eq!(serde_json::from_str::<TrainConfig>(&json).unwrap(), cfg);
        }
        // A u64 seed written as a JSON number (model files before) still reads.
        let old = serde_json::to_string(&TrainConfig::default())
            .unwrap()
            .replace("\"seed\":2026", &format!("\"seed\":{}", u64::MAX));
        assert_eq!(
            serde_json::from_str::<TrainConfig>(&old).unwrap().seed,
            u64::MAX
        );
        let bad = TrainConfig::from_toml_str("seed = \"12x\"\n", "x").unwrap_err();
        assert!(
            format!("{bad:?}").contains("expected an integer"),
            "{bad:?}"
        );
        // Every preset, including listed conv blocks and none at all.
        for name in PRESETS {
            let cfg = TrainConfig {
                model: Arch::preset(name).unwrap(),
                ..TrainConfig::default()
            };
            let text = cfg.to_toml().unwrap();
            let back: TrainConfig = toml::from_str(&text).unwrap();
            assert_eq!(back, cfg, "{name}:\n{text}");
            assert_eq!(back.model.preset_name(), Some(name));
            let json = serde_json::to_string(&cfg).unwrap();
            assert_eq!(serde_json::from_str::<TrainConfig>(&json).unwrap(), cfg);
        }
    }

    #[test]
    fn the_model_section_describes_the_network() {
        let parse = |text: &str| TrainConfig::from_toml_str(text, "m.toml");
        let paper = Arch::default().describe(12, 2);
        assert_eq!(paper, ModelConfig::default());
        assert_eq!(Arch::default().preset_name(), Some("cnn-bilstm"));
        // Uniform blocks, a list, a preset changed by a key, FC widths.
        let c = parse("[model]\nconv_layers = 3\nkernel = 7\n").unwrap();
        assert_eq!(c.model.conv, ConvBlock::repeat(3, 36, 7));
        let c = parse(
            "[model]\nconv = [{ filters = 8, kernel = 3 }, { filters = 16, kernel = 5 }]\nfc = [32, 16]\n",
        )
        .unwrap();
        assert_eq!(
            c.model.conv[1],
            ConvBlock {
                filters: 16,
                kernel: 5
            }
        );
        assert_eq!(c.model.fc, vec![32, 16]);
        assert_eq!(c.model.preset_name(), None);
        let c = parse("[model]\npreset = \"bilstm\"\nhidden = 32\n").unwrap();
        assert!(c.model.conv.is_empty() && c.model.hidden == 32);
        let c = parse("[model]\npreset = \"mlp\"\n").unwrap();
        let mlp = c.model.describe(12, 2);
        assert_eq!((mlp.window, mlp.recurrent, mlp.fc.len()), (9, None, 2));
        let c = parse("[model]\nrecurrent = \"none\"\nconv_layers = 0\n").unwrap();
        assert!(c.model.recurrent.is_none() && c.model.conv.is_empty());
        let c = parse("[model]\nbidirectional = false\nlayers = 2\n").unwrap();
        let r = c.model.describe(4, 2).recurrent.unwrap();
        assert_eq!((r.directions(), r.layers), (1, 2));
        // Mistakes name the key.
        for (text, want) in [
            ("[model]\nkernel = 4\n", "model.kernel"),
            ("[model]\nwindow = 2\n", "model.window"),
            ("[model]\nfc = [8, 0]\n", "model.fc"),
            ("[model]\nlayers = 0\n", "model.layers"),
            ("[model]\nrecurrent = \"tcn\"\n", "tcn"),
            ("[model]\npreset = \"resnet\"\n", "resnet"),
            ("[model]\nconv = []\nfilters = 3\n", "not both"),
            (
                "[data]\nfeatures = 2\n[model]\nhead = \"kinematic\"\n",
                "no encoders",
            ),
        ] {
            let e = crate::error_chain(&parse(text).unwrap_err());
            assert!(e.contains("m.toml") && e.contains(want), "{text}: {e}");
        }
    }

    /// The parameter counts the docs give for the compared kinds at 12 inputs
    /// (README, "Model kinds").
    #[test]
    fn preset_parameter_counts() {
        let counts: Vec<(&str, usize)> = PRESETS
            .iter()
            .map(|&n| {
                (
                    n,
                    Arch::preset(n)
                        .unwrap()
                        .describe(12, 2)
                        .num_params()
                        .unwrap(),
                )
            })
            .collect();
        assert_eq!(
            counts,
            [
                ("cnn-bilstm", 69_466),
                ("cnn-bigru", 56_410),
                ("cnn-birnn", 30_298),
                ("cnn-lstm", 39_258),
                ("bilstm", 48_322),
                ("cnn-bilstm-2layer", 168_794),
                ("mlp", 61_058),
            ]
        );
        for name in PRESETS {
            assert!(Arch::preset_label(name).is_some(), "{name} has a label");
        }
    }

    #[test]
    fn train_configs_of_earlier_model_files_still_read() {
        // `train_config` metadata as fivebar wrote it before the description.
        let old = r#"{"seed":2026,"epochs":100,"batch_size":6,"shuffle":"every-epoch",
            "data":{"seq_len":256,"ma_window":9,"features":12},
            "optim":{"learning_rate":0.0003,"beta1":0.9,"beta2":0.999,"epsilon":1e-8,
            "gradient_threshold":1.0,"clip":"per-tensor","lr_drop_factor":0.5,"lr_drop_period":25},
            "model":{"conv_layers":2,"filters":36,"kernel":5,"hidden":64,"fc":64}}"#;
        let cfg: TrainConfig = serde_json::from_str(old).unwrap();
        assert_eq!(cfg, TrainConfig::default());
    }

    #[test]
    fn an_augment_section_reads_with_its_defaults_and_is_checked() {
        let cfg = TrainConfig::from_toml_str("[augment]\nshare = 0.25\n", "a.toml").unwrap();
        assert_eq!(
            cfg.augment,
            Some(LoggerRanges {
                share: 0.25,
                ..LoggerRanges::default()
            })
        );
        let back = TrainConfig::from_toml_str(&cfg.to_toml().unwrap(), "b").unwrap();
        assert_eq!(back, cfg);
        assert!(!TrainConfig::default()
            .to_toml()
            .unwrap()
            .contains("augment"));
        let bad = TrainConfig::from_toml_str("[augment]\ndrop = 0.7\n", "a.toml").unwrap_err();
        let msg = format!("{bad}");
        assert!(
            msg.contains("augment") && msg.contains("drop = 0.7") && msg.contains("a.toml"),
            "{msg}"
        );
        assert!(TrainConfig::from_toml_str("[augment]\nrate = 2\n", "a.toml").is_err());
    }
}
