//! Flag groups several commands share, flattened into their `Args` structs so
//! that each flag is spelled, documented and applied in one place.

use std::path::PathBuf;

use anyhow::Context;

use crate::train::config::TrainConfig;

/// The training flags of `train`, `ablate` and `reproduce`.
#[derive(clap::Args, Debug)]
pub struct TrainingFlags {
    /// Training config (TOML). Missing keys take the paper's defaults (see fixtures/train.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override the config's number of epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
}

impl TrainingFlags {
    /// The training config the flags give: `--config`'s file (or the paper's
    /// defaults) with `--epochs` applied.
    pub(crate) fn config(&self) -> anyhow::Result<TrainConfig> {
        let mut cfg = TrainConfig::default();
        self.apply(&mut cfg, false)?;
        Ok(cfg)
    }

    /// Applies the flags to `cfg`: `--config`'s file replaces it (keeping
    /// `cfg`'s epochs when `keep_epochs`), then `--epochs` sets the epochs.
    /// Returns whether either flag was given.
    pub(crate) fn apply(&self, cfg: &mut TrainConfig, keep_epochs: bool) -> anyhow::Result<bool> {
        if let Some(path) = &self.config {
            let epochs = cfg.epochs;
            *cfg = TrainConfig::from_toml_file(path).context("reading the training config")?;
            if keep_epochs {
                cfg.epochs = epochs;
            }
        }
        if let Some(e) = self.epochs {
            cfg.epochs = e;
        }
        Ok(self.config.is_some() || self.epochs.is_some())
    }
}

/// The simulator flags of `reproduce` and `sweep`.
#[derive(clap::Args, Debug)]
pub struct SimulatorFlags {
    /// Simulator profile (TOML); default: the paper profile (revision 2).
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Data seed of the training sets and the test draws (the seed rule of `fivebar simulate`).
    #[arg(long)]
    pub data_seed: Option<u64>,
}
