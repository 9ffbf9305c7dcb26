//! The protocol of a `reproduce` run (full, quick or custom), its checks and
//! its estimated wall time.

use std::time::Instant;

use crate::data::store::DatasetKind;
use crate::eval::error::PipelineError;
use crate::eval::estimators::{default_references, quick_references};
use crate::eval::references::ReferenceHook;
use crate::eval::rows::{full_rows, table2_rows, RowSpec};
use crate::robot::experiment::{simulate_positions, Grid};
use crate::robot::profile::Profile;
use crate::stats::Bootstrap;
use crate::train::config::TrainConfig;
use crate::train::trainer;

/// Grid spacing of the paper's train and test grids, mm.
pub(crate) const GRID_STEP_MM: f64 = 20.0;

/// Which protocol a run follows: the paper's, the quick one, or either with
/// settings changed (`reproduce --config`, `--trials`, ...).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProtocolMode {
    Full,
    Quick,
    Custom,
}

impl ProtocolMode {
    /// The name the report shows: "full", "quick" or "custom".
    pub fn as_str(self) -> &'static str {
        match self {
            ProtocolMode::Full => "full",
            ProtocolMode::Quick => "quick",
            ProtocolMode::Custom => "custom",
        }
    }
}

impl std::fmt::Display for ProtocolMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The protocol of a `reproduce` run.
#[derive(Clone, Debug)]
pub struct Protocol {
    /// Full, quick or custom (shown in the report).
    pub mode: ProtocolMode,
    /// Simulator profile and its name.
    pub profile: Profile,
    pub profile_name: String,
    /// Training and test positions, mm.
    pub train_positions: Vec<(f64, f64)>,
    pub test_positions: Vec<(f64, f64)>,
    /// Trials per training position (each test draw has one per position, as in the paper).
    pub trials_per_position: usize,
    /// Data seed: the training set and the test draws follow `seed::train_set_seed`
    /// and `seed::test_draw_seed`.
    pub data_seed: u64,
    /// Independent test draws (draw 0 is the paper's test set).
    pub test_draws: usize,
    /// Training configuration; every row sets its inputs (its `data.features`
    /// is replaced) and its variant on it.
    pub train: TrainConfig,
    /// The rows of the report, trained in this order (the headline is the
    /// first 12-input row of the paper's model).
    pub rows: Vec<RowSpec>,
    /// Rows computed outside the learned models.
    pub references: Vec<ReferenceHook>,
    /// How the intervals are made.
    pub bootstrap: Bootstrap,
    /// Draw progress bars.
    pub progress: bool,
}

/// Test draws of the full and the quick protocol.
pub(crate) const TEST_DRAWS: usize = 5;

impl Protocol {
    /// The paper's full protocol: 152 x 50 training trials, 100 epochs, Table
    /// 2 (the 12-input model on three training seeds), scored on five test
    /// draws of the 126 test positions.
    pub fn full() -> Protocol {
        Protocol {
            mode: ProtocolMode::Full,
            profile: Profile::paper(),
            profile_name: "paper".into(),
            train_positions: Grid::Train.positions_mm(),
            test_positions: Grid::Test.positions_mm(),
            trials_per_position: crate::eval::paper::TRIALS_PER_POSITION,
            data_seed: crate::seed::DEFAULT_DATA_SEED,
            test_draws: TEST_DRAWS,
            train: TrainConfig::default(),
            rows: full_rows(),
            references: default_references(),
            bootstrap: Bootstrap::default(),
            progress: true,
        }
    }

    /// The quick protocol: every position of both grids and every row but the
    /// 4-input kinematic one, with fewer trials per training position, fewer epochs and one training seed
    /// per row (see [`QUICK_TRIALS`], [`QUICK_EPOCHS`], [`QUICK_SEEDS`]).
    pub fn quick() -> Protocol {
        let mut p = Protocol::full();
        p.mode = ProtocolMode::Quick;
        p.trials_per_position = QUICK_TRIALS;
        p.train.epochs = QUICK_EPOCHS;
        p.train.optim.lr_drop_period = QUICK_DROP_PERIOD;
        // Both heads, but the 4-input kinematic row only in the full protocol:
        // the quick run stays under 5 minutes.
        p.rows = table2_rows(QUICK_SEEDS)
            .into_iter()
            .filter(|r| r.key != "kinematic-4")
            .collect();
        p.references = quick_references();
        p
    }

    /// Sets the training seeds of the rows that follow the 12-input seed
    /// count ([`RowSpec::follows_seeds_12`]: Table 2's 12-input rows and the
    /// best configuration); Table 3's other model kinds keep one.
    pub fn set_seeds_12(&mut self, seeds: usize) {
        for r in self.rows.iter_mut().filter(|r| r.follows_seeds_12) {
            r.seeds = seeds;
        }
    }

    /// Checks the protocol can run: something to train on and test on, at
    /// least one trial, draw, row and seed, distinct row keys, a valid config.
    pub fn validate(&self) -> Result<(), PipelineError> {
        let bad = |field: &str, problem: &str| {
            Err(PipelineError::Protocol {
                field: field.into(),
                problem: problem.into(),
            })
        };
        if self.trials_per_position == 0 {
            return bad(
                "trials per training position",
                "is 0: the training set would be empty",
            );
        }
        if self.test_draws == 0 {
            return bad("test draws", "is 0: nothing to test on");
        }
        if self.train_positions.is_empty() || self.test_positions.is_empty() {
            return bad("positions", "are empty");
        }
        if self.rows.is_empty() {
            return bad("rows", "are empty: no model to train");
        }
        for (i, r) in self.rows.iter().enumerate() {
            if r.seeds == 0 {
                return bad(&format!("row {}", r.key), "has 0 training seeds");
            }
            if self.rows[..i].iter().any(|o| o.key == r.key) {
                return bad(&format!("row {}", r.key), "appears twice");
            }
            for j in 0..r.seeds {
                if let Err(e) = r.config(&self.train, j).validate("protocol") {
                    return bad(&format!("row {}", r.key), &e.to_string());
                }
            }
        }
        Ok(())
    }
}

/// Quick mode: trials per training position.
pub const QUICK_TRIALS: usize = 6;
/// Quick mode: epochs.
pub const QUICK_EPOCHS: usize = 25;
/// Quick mode: the learning rate halves every this many epochs (the full
/// protocol halves it every 25 of 100 epochs; here every 10 of 25).
pub(crate) const QUICK_DROP_PERIOD: usize = 10;
/// Quick mode: training seeds per row.
pub const QUICK_SEEDS: usize = 1;

/// The estimated wall time of a protocol, s: simulation from timing a few
/// trials, training from timing a few steps of each row's model.
pub(crate) fn estimate_seconds(p: &Protocol) -> Result<f64, PipelineError> {
    let t0 = Instant::now();
    let probe = 4.min(p.train_positions.len());
    simulate_positions(
        &p.profile,
        &p.train_positions[..probe],
        DatasetKind::Train,
        1,
        p.data_seed ^ 0x5eed,
        None,
    )
    .map_err(|source| PipelineError::Sim {
        what: "probe".into(),
        source,
    })?;
    let per_trial = t0.elapsed().as_secs_f64() / probe.max(1) as f64;
    let trials =
        p.train_positions.len() * p.trials_per_position + p.test_positions.len() * p.test_draws;
    let mut training = 0.0;
    for r in &p.rows {
        let cfg = r.config(&p.train, 0);
        let step = trainer::time_per_step(&cfg, 3).map_err(|source| PipelineError::Train {
            row: format!("{} (timing a few steps)", r.label()),
            source: Box::new(source),
        })?;
        let steps = (p.train_positions.len() * p.trials_per_position) / cfg.batch_size.max(1)
            * cfg.epochs
            * r.seeds;
        training += step * steps as f64;
    }
    Ok(per_trial * trials as f64 + training)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::features::FeatureSet;
    use crate::eval::report::ReportTable;
    use crate::eval::rows::{headline_index, model_kind_row, BEST_ROW, FULL_SEEDS_12};

    #[test]
    fn protocols_take_their_rows_from_one_list() {
        let full = Protocol::full();
        let quick = Protocol::quick();
        let keys = |p: &Protocol| p.rows.iter().map(|r| r.key.clone()).collect::<Vec<_>>();
        assert_eq!(
            keys(&full)[..5],
            [
                "direct-12",
                "direct-4",
                "direct-2",
                "kinematic-12",
                "kinematic-4"
            ]
        );
        // The kinematic rows train the kinematic head, on 3 seeds for 12 inputs.
        let k12 = full.rows[3].config(&full.train, 0);
        assert_eq!(k12.model.head, crate::nn::HeadKind::Kinematic);
        assert_eq!(full.rows[3].seeds, FULL_SEEDS_12);
        assert_eq!(keys(&quick), keys(&full)[..4]);
        // Table 3: every other model kind with 12 inputs, the paper's row shared.
        assert_eq!(
            keys(&full)[5..],
            [
                "cnn-bigru-12",
                "cnn-birnn-12",
                "cnn-lstm-12",
                "bilstm-12",
                "cnn-bilstm-2layer-12",
                "mlp-12",
                BEST_ROW
            ]
        );
        // The best configuration: the BiGRU with the kinematic head, on the
        // 12-input rows' seeds (set by --seeds with them).
        let best = full.rows.last().unwrap();
        let c = best.config(&full.train, 0);
        assert_eq!(c.model.head, crate::nn::HeadKind::Kinematic);
        let mut gru = crate::train::config::Arch::preset("cnn-bigru").unwrap();
        gru.head = crate::nn::HeadKind::Kinematic;
        assert_eq!(c.model, gru);
        assert_eq!(best.seeds, FULL_SEEDS_12);
        let mut two = Protocol::full();
        two.set_seeds_12(2);
        let seeds = |p: &Protocol, k: &str| p.rows.iter().find(|r| r.key == k).unwrap().seeds;
        assert_eq!(seeds(&two, BEST_ROW), 2);
        assert_eq!(seeds(&two, "direct-12"), 2);
        assert_eq!(seeds(&two, "cnn-bigru-12"), 1);
        assert_eq!(seeds(&two, "kinematic-12"), 2);
        assert_eq!(
            (seeds(&two, "direct-4"), seeds(&two, "kinematic-4")),
            (1, 1)
        );
        assert!(full.rows[0].tables.contains(&ReportTable::Table3));
        assert!(full.rows[1..5]
            .iter()
            .all(|r| !r.tables.contains(&ReportTable::Table3)));
        assert!(model_kind_row("transformer", FeatureSet::Twelve, 1).is_none());
        let gru = full.rows[5].config(&full.train, 0);
        assert_eq!(
            gru.model,
            crate::train::config::Arch::preset("cnn-bigru").unwrap()
        );
        assert_eq!(full.rows[0].seeds, FULL_SEEDS_12);
        assert!(quick.rows.iter().all(|r| r.seeds == QUICK_SEEDS));
        assert_eq!(
            (full.test_draws, quick.test_draws),
            (TEST_DRAWS, TEST_DRAWS)
        );
        assert_eq!(full.data_seed, crate::seed::DEFAULT_DATA_SEED);
        assert_eq!(headline_index(&full.rows), 0);
        full.validate().unwrap();
        quick.validate().unwrap();
        // Row configs: inputs set, seed j derived, the rest the protocol's.
        let c = full.rows[2].config(&full.train, 1);
        assert_eq!(c.data.features, FeatureSet::Two);
        assert_eq!(c.seed, crate::seed::training_seed(full.train.seed, 1));
        assert_eq!(c.epochs, full.train.epochs);
        let mut zero = Protocol::quick();
        zero.trials_per_position = 0;
        let e = zero.validate().unwrap_err().to_string();
        assert!(
            e.contains("trials per training position") && e.contains("empty"),
            "{e}"
        );
        let mut twice = Protocol::quick();
        twice.rows.push(twice.rows[0].clone());
        assert!(twice.validate().unwrap_err().to_string().contains("twice"));
    }
}
