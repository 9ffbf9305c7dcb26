//! The row catalogue: every model configuration a report can hold (Table 2's
//! heads and inputs, Table 3's model kinds, the best configuration) and the
//! lists of rows the protocols run.

use std::path::PathBuf;

use crate::data::features::FeatureSet;
use crate::eval::report::ReportTable;
use crate::train::config::TrainConfig;

/// One model configuration of a report: trained on `seeds` training seeds and
/// scored on every test draw.
#[derive(Clone, Debug)]
pub struct RowSpec {
    /// Its run folder under `runs/` and its id in report.json, e.g. "direct-12".
    pub key: String,
    /// The model, without its inputs, e.g. "direct head".
    pub model: String,
    /// The input channels (set in the row's config before `variant`).
    pub features: FeatureSet,
    /// What the row changes in the protocol's training config (another head,
    /// another recurrent kind, ...); [`no_change`] for the paper's model.
    pub variant: fn(&mut TrainConfig),
    /// Training seeds: `seed::training_seed(config seed, 0..seeds)`.
    pub seeds: usize,
    /// The paper's model: the headline shows it, Table 2 puts the paper's row
    /// of the same inputs beside it.
    pub paper_model: bool,
    /// The tables it appears in.
    pub tables: Vec<ReportTable>,
    /// Its seeds are the protocol's 12-input seed count, which
    /// [`Protocol::set_seeds_12`](crate::eval::Protocol::set_seeds_12) (`reproduce --seeds`) sets: the paper's
    /// 12-input model, the 12-input kinematic row and the best configuration.
    pub follows_seeds_12: bool,
}

/// The variant of the paper's model: the protocol's config as it is.
pub fn no_change(_: &mut TrainConfig) {}

impl RowSpec {
    /// A row of the paper's model (Table 2) with `features`.
    pub fn paper_model(features: FeatureSet, seeds: usize) -> RowSpec {
        RowSpec {
            key: format!("direct-{}", features.c_in()),
            model: "direct head".into(),
            features,
            variant: no_change,
            seeds,
            paper_model: true,
            tables: vec![ReportTable::Table2],
            follows_seeds_12: features == FeatureSet::Twelve,
        }
    }

    /// Another configuration: `variant` applied to the protocol's config.
    pub fn variant(
        key: &str,
        model: &str,
        features: FeatureSet,
        seeds: usize,
        tables: &[ReportTable],
        variant: fn(&mut TrainConfig),
    ) -> RowSpec {
        RowSpec {
            key: key.into(),
            model: model.into(),
            features,
            variant,
            seeds,
            paper_model: false,
            tables: tables.to_vec(),
            follows_seeds_12: false,
        }
    }

    /// The row with its seeds set by `--seeds` ([`RowSpec::follows_seeds_12`]).
    pub(crate) fn on_seeds_12(mut self) -> RowSpec {
        self.follows_seeds_12 = true;
        self
    }

    /// "direct head, 12 inputs".
    pub fn label(&self) -> String {
        format!("{}, {} inputs", self.model, self.features.c_in())
    }

    /// The training config of seed `index`: `base` with this row's inputs and
    /// variant, and training seed `index` of `base.seed`.
    pub fn config(&self, base: &TrainConfig, index: usize) -> TrainConfig {
        let mut c = base.clone();
        c.data.features = self.features;
        (self.variant)(&mut c);
        c.seed = crate::seed::training_seed(base.seed, index);
        c
    }

    /// The run folder of seed `index`, relative to the output folder.
    pub(crate) fn run_dir(&self, index: usize) -> PathBuf {
        PathBuf::from("runs")
            .join(&self.key)
            .join(format!("seed-{index}"))
    }
}

/// Training seeds of the paper's 12-input model in the full protocol.
pub(crate) const FULL_SEEDS_12: usize = 3;

/// The rows of Table 2 with `seeds_12` training seeds for the 12-input rows
/// and one for the others: the paper's model with 12, 4 and 2 inputs (the
/// 12-input model first: it is the main one). Every protocol takes its rows
/// from here; a new configuration (e.g. the kinematic head for 4 and 12
/// inputs) is one `RowSpec::variant(...)` line each, with its change to the
/// config as a closure, e.g.
///
/// ```text
/// RowSpec::variant("kinematic-12", "kinematic head", FeatureSet::Twelve, seeds_12,
///                  &[ReportTable::Table2], |c| c.model.head = Head::Kinematic),
/// ```
pub fn table2_rows(seeds_12: usize) -> Vec<RowSpec> {
    vec![
        RowSpec::paper_model(FeatureSet::Twelve, seeds_12),
        RowSpec::paper_model(FeatureSet::Four, 1),
        RowSpec::paper_model(FeatureSet::Two, 1),
        RowSpec::variant(
            "kinematic-12",
            "kinematic head",
            FeatureSet::Twelve,
            seeds_12,
            &[ReportTable::Table2],
            kinematic_head,
        )
        .on_seeds_12(),
        RowSpec::variant(
            "kinematic-4",
            "kinematic head",
            FeatureSet::Four,
            1,
            &[ReportTable::Table2],
            kinematic_head,
        ),
    ]
}

/// A variant that swaps the network for preset `name` of
/// [`crate::train::config::PRESETS`] (the rest of the config stays).
pub(crate) fn preset_variant(name: &str) -> Option<fn(&mut TrainConfig)> {
    use crate::train::config::Arch;
    macro_rules! swap {
        ($n:literal) => {
            (|c: &mut TrainConfig| {
                if let Some(a) = Arch::preset($n) {
                    c.model = a;
                }
            }) as fn(&mut TrainConfig)
        };
    }
    Some(match name {
        "cnn-bilstm" => no_change,
        "cnn-bigru" => swap!("cnn-bigru"),
        "cnn-birnn" => swap!("cnn-birnn"),
        "cnn-lstm" => swap!("cnn-lstm"),
        "bilstm" => swap!("bilstm"),
        "cnn-bilstm-2layer" => swap!("cnn-bilstm-2layer"),
        "mlp" => swap!("mlp"),
        _ => return None,
    })
}

/// The row of model kind `name` (a preset) with `features`: the paper's
/// model row itself for `cnn-bilstm` (so Table 2 and Table 3 share its
/// runs), else `<name>-<inputs>`; `None` for an unknown name.
pub(crate) fn model_kind_row(name: &str, features: FeatureSet, seeds: usize) -> Option<RowSpec> {
    let variant = preset_variant(name)?;
    let label = crate::train::config::Arch::preset_label(name)?;
    if name == "cnn-bilstm" {
        let mut r = RowSpec::paper_model(features, seeds);
        r.tables.push(ReportTable::Table3);
        return Some(r);
    }
    Some(RowSpec::variant(
        &format!("{name}-{}", features.c_in()),
        label,
        features,
        seeds,
        &[ReportTable::Table3],
        variant,
    ))
}

/// Table 3's rows other than the paper's model (which `table2_rows` has): every
/// other preset with 12 inputs, one training seed each.
pub(crate) fn table3_rows() -> Vec<RowSpec> {
    crate::train::config::PRESETS
        .iter()
        .filter(|&&n| n != "cnn-bilstm")
        .filter_map(|n| model_kind_row(n, FeatureSet::Twelve, 1))
        .collect()
}

/// The key of the project's best configuration so far: the CNN-BiGRU of
/// Table 3 with the kinematic head. It is trained on as many seeds as the
/// 12-input rows of Table 2 (`--seeds` sets both).
pub(crate) const BEST_ROW: &str = "cnn-bigru-kinematic-12";

/// The row of the best configuration ([`BEST_ROW`]), in Table 3.
pub(crate) fn best_row(seeds: usize) -> RowSpec {
    RowSpec::variant(
        BEST_ROW,
        "CNN-BiGRU, kinematic head",
        FeatureSet::Twelve,
        seeds,
        &[ReportTable::Table3],
        bigru_kinematic,
    )
    .on_seeds_12()
}

/// The variant of [`BEST_ROW`]: preset `cnn-bigru` with the kinematic head.
pub(crate) fn bigru_kinematic(c: &mut TrainConfig) {
    if let Some(a) = crate::train::config::Arch::preset("cnn-bigru") {
        c.model = a;
    }
    kinematic_head(c);
}

/// The variant of the kinematic-head rows (`src/nn/kinematic.rs`): the paper's
/// network, its per-step outputs pooled into a start carried along by the
/// encoders. It needs the encoders, so there is no 2-input row.
pub(crate) fn kinematic_head(c: &mut TrainConfig) {
    c.model.head = crate::nn::HeadKind::Kinematic;
}

/// The full protocol's rows: Table 2, then Table 3's other model kinds (the
/// paper's 12-input row is in both), then the best configuration
/// ([`BEST_ROW`]) on [`FULL_SEEDS_12`] seeds.
pub(crate) fn full_rows() -> Vec<RowSpec> {
    let mut rows = table2_rows(FULL_SEEDS_12);
    for r in rows.iter_mut() {
        if r.paper_model && r.features == FeatureSet::Twelve {
            r.tables.push(ReportTable::Table3);
        }
    }
    rows.extend(table3_rows());
    rows.push(best_row(FULL_SEEDS_12));
    rows
}

/// The headline row: the first 12-input row of the paper's model, else the
/// first row of the paper's model, else the first row.
pub(crate) fn headline_index(rows: &[RowSpec]) -> usize {
    rows.iter()
        .position(|r| r.paper_model && r.features == FeatureSet::Twelve)
        .or_else(|| rows.iter().position(|r| r.paper_model))
        .unwrap_or(0)
}
