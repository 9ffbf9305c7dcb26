//! `fivebar ablate`: the paper's Table 2, one model per input set (2, 4, 12)
//! trained with the same protocol on one or more training seeds and scored on
//! every test draw of the data folder, with bootstrap intervals; with
//! `--models`, Table 3: every named model kind x every input set.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context};

use super::flags::TrainingFlags;
use crate::data::features::FeatureSet;
use crate::eval::report::{table2_markdown, table3_markdown, RowResult};
use crate::eval::{self, RowSpec};
use crate::stats::Bootstrap;
use crate::train::config::PRESETS;

/// Arguments of `fivebar ablate`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  fivebar simulate --out data --test-draws 5\n  fivebar ablate --data data --out ablation\n  fivebar ablate --data data --out ablation --config my.toml --epochs 20 --features 2,12 --seeds 3\n  fivebar ablate --data data --out table3 --features 12 --models cnn-bilstm,cnn-bigru,cnn-birnn,cnn-lstm,bilstm,cnn-bilstm-2layer,mlp\n\nModels go to OUT/runs/<kind>-<inputs>/seed-<j>/ (the paper's model: direct-<inputs>; finished\nones are reused); every model is scored on test.safetensors and every test_<k>.safetensors of --data."
)]
pub struct AblateArgs {
    /// Folder holding train.safetensors and the test draws (as `fivebar simulate` writes).
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder: runs/, table2.md and table2.json (table3.* with --models).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub training: TrainingFlags,
    /// Input sets to train, comma separated (each replaces the config's feature set).
    #[arg(long, value_delimiter = ',', default_values_t = FeatureSet::ALL.to_vec())]
    pub features: Vec<FeatureSet>,
    /// Training seeds per input set (seed j: `seed::training_seed(config seed, j)`).
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
    /// Table 3: these model kinds (presets: cnn-bilstm, cnn-bigru, cnn-birnn, cnn-lstm,
    /// bilstm, cnn-bilstm-2layer, mlp), each with every input set of --features, in place of
    /// the config's network; writes table3.md / table3.json.
    #[arg(long, value_delimiter = ',')]
    pub models: Vec<String>,
}

/// Runs `fivebar ablate`.
pub fn run(args: AblateArgs) -> anyhow::Result<()> {
    if args.seeds == 0 {
        bail!("--seeds 0: at least 1 training seed is needed");
    }
    let cfg = args.training.config()?;
    cfg.validate("command line")
        .context("checking the training config")?;
    // Streamed from the file for each model trained (see `fivebar train`).
    let train =
        super::train::open_dataset(&args.data.join("train.safetensors"), "train.safetensors")?;
    super::logs::require_labels(train.is_labelled(), train.path(), "ablate")?;
    let files = super::evaluate::draw_files(std::slice::from_ref(&args.data))?;
    let draws =
        super::evaluate::read_draws(&files, &crate::data::csv::LogFormat::default(), "ablate")?;
    let trials: Vec<&[crate::data::trial::RawTrial]> =
        draws.iter().map(|d| d.trials.as_slice()).collect();
    let table3 = !args.models.is_empty();
    let mut rows: Vec<RowSpec> = Vec::new();
    if table3 {
        for m in &args.models {
            for &f in &args.features {
                let row = eval::model_kind_row(m, f, args.seeds).with_context(|| {
                    format!(
                        "--models: unknown model kind {m:?} (known: {})",
                        PRESETS.join(", ")
                    )
                })?;
                if rows.iter().any(|r| r.key == row.key) {
                    bail!("--models: {m} is named twice");
                }
                rows.push(row);
            }
        }
    } else {
        rows = args
            .features
            .iter()
            .map(|&f| RowSpec::paper_model(f, args.seeds))
            .collect();
    }
    let boot = Bootstrap::default();
    let mut times = BTreeMap::new();
    let runs = eval::run_rows(
        &train, &trials, &cfg, &rows, &args.out, &boot, true, &mut times,
    )
    .context("ablation")?;
    let table: Vec<RowResult> = runs.iter().map(|r| r.result(&boot)).collect();
    let sequences = trials.iter().map(|t| t.len()).sum();
    let (md, name) = if table3 {
        (table3_markdown(&table, sequences, &boot), "table3")
    } else {
        (table2_markdown(&table, sequences, &boot), "table2")
    };
    crate::fsio::write_atomic(&args.out.join(format!("{name}.md")), md.as_bytes())?;
    let json = serde_json::json!({
        "ours_simulator": table,
        "test_draws": files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
        "bootstrap": boot,
        "wall_time_s": times,
    });
    crate::fsio::write_atomic(
        &args.out.join(format!("{name}.json")),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    print!("{md}");
    Ok(())
}
