//! `fivebar ablate`: the paper's Table 2, one model per input set (2, 4, 12)
//! trained and evaluated with the same protocol.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context;

use crate::data::features::FeatureSet;
use crate::eval::pipeline;
use crate::eval::report::{table2_markdown, AblationRow};

/// Arguments of `fivebar ablate`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar simulate --out data\n  fivebar ablate --data data --out ablation\n  fivebar ablate --data data --out ablation --config my.toml --epochs 20 --features 2,12"
)]
pub struct AblateArgs {
    /// Folder holding train.safetensors and test.safetensors (as `fivebar simulate` writes).
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder: one run folder per input set, table2.md, table2.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Training config (TOML; its feature set is replaced by each of --features).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override the config's number of epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Input sets to train, comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = FeatureSet::ALL.to_vec())]
    pub features: Vec<FeatureSet>,
}

/// Runs `fivebar ablate`.
pub fn run(args: AblateArgs) -> anyhow::Result<()> {
    let mut cfg = super::train::load_config(args.config.as_ref())?;
    if let Some(e) = args.epochs {
        cfg.epochs = e;
    }
    cfg.validate("command line")
        .context("checking the training config")?;
    // Streamed from the file for each model trained (see `fivebar train`).
    let train =
        super::train::open_dataset(&args.data.join("train.safetensors"), "train.safetensors")?;
    let test = super::train::read_dataset(&args.data.join("test.safetensors"), "test.safetensors")?;
    let mut times = BTreeMap::new();
    let rows = pipeline::ablate(
        &train,
        &test.trials,
        &cfg,
        &args.features,
        &args.out,
        true,
        &mut times,
    )
    .context("ablation")?;
    let table: Vec<AblationRow> = rows.into_iter().map(|(r, _, _)| r).collect();
    let md = table2_markdown(&table);
    crate::fsio::write_atomic(&args.out.join("table2.md"), md.as_bytes())?;
    let json = serde_json::json!({ "ours_simulator": table, "wall_time_s": times });
    crate::fsio::write_atomic(
        &args.out.join("table2.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    print!("{md}");
    Ok(())
}
