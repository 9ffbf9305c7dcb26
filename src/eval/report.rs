//! The reproduction report: `report.md` (for people) and `report.json` (for
//! tools), our numbers beside the paper's. The paper's come from a real robot,
//! ours from the simulator; every table says which is which.
//!
//! Order of `report.md`: the headline (pooled RMSE of the paper's model and of
//! our best configuration, the reference rows and the paper, with 95 %
//! intervals), Table 1, Table 2, Table 3 (when the protocol has its rows),
//! figures, then the protocol, how the error bars are made, wall time and notes.
//!
//! A row of ours is a model configuration trained on one or more training
//! seeds and scored on every test draw ([`RowResult`]); a reference row is
//! computed outside the learned models, by an estimator scored on the same
//! sequences or as a bound ([`ReferenceResult`]).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::eval::paper;
use crate::provenance::ProfileStamp;
use crate::stats::{Bootstrap, Evaluation, MapCell, SequenceError, THRESHOLDS_MM};

/// How the run was set up.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// "full" (the paper's protocol), "quick" (reduced, see `notes`) or "custom".
    pub mode: String,
    /// Where the simulator profile came from: "paper" (built in) or its file.
    pub profile: String,
    /// The profile's name, revision and value hash.
    pub profile_stamp: ProfileStamp,
    /// Training-grid positions and trials at each.
    pub train_positions: usize,
    pub trials_per_position: usize,
    /// Sequences used for training.
    pub train_sequences: usize,
    /// Independent test draws of the test grid, and the sequences in all of them.
    pub test_draws: usize,
    pub test_sequences: usize,
    /// The data-set seed of each test draw (`seed::test_draw_seed`).
    pub test_draw_seeds: Vec<u64>,
    /// Trials the simulator's watchdog stopped early (kept, resampled over their span).
    pub stopped_trials: usize,
    /// Training epochs and batch size of the protocol's training config.
    pub epochs: usize,
    pub batch_size: usize,
    /// The training config's seed: every row's first training seed (the others
    /// derive from it, `seed::training_seed`).
    pub train_seed: u64,
    /// The data seed (`seed::train_set_seed`, `seed::test_draw_seed`).
    pub data_seed: u64,
    /// Trainable parameters of the headline model.
    pub parameters: usize,
    /// How the intervals were computed.
    pub bootstrap: Bootstrap,
    /// Wall time per stage, s (e.g. "simulate train", "train direct-12 seed 0").
    pub wall_time_s: BTreeMap<String, f64>,
}

/// The tables of the report a row of ours appears in (besides the headline,
/// which shows the paper's model and the best row).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReportTable {
    /// Table 2: the inputs (and heads) side by side, the paper beside.
    Table2,
    /// Table 3: model kind x inputs with size and training time.
    Table3,
}

/// One training seed of a row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedResult {
    /// The training config's seed of this run.
    pub train_seed: u64,
    /// The run folder, relative to the report.
    pub run_dir: String,
    /// Pooled RMSE over every test draw, [X, Y] mm, and its 95 % interval.
    pub rmse_mm: [f64; 2],
    pub rmse_ci95_mm: [[f64; 2]; 2],
    /// Training loss of the last epoch (MSE on z-scored targets).
    pub final_train_loss: Option<f64>,
    /// Wall time per training epoch when it was trained (recorded in the run
    /// folder, so a reused model keeps it); none if never recorded.
    pub seconds_per_epoch: Option<f64>,
}

/// One model configuration of ours over its training seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RowResult {
    /// The row's id and run folder under `runs/`, e.g. "direct-12".
    pub key: String,
    /// The model without its inputs, e.g. "direct head".
    pub model: String,
    pub inputs: usize,
    pub tables: Vec<ReportTable>,
    /// The paper's model (the paper's Table 2 row of its inputs is shown beside it).
    pub paper_model: bool,
    /// Trainable parameters.
    pub parameters: usize,
    /// Test sequences each seed was scored on.
    pub test_sequences: usize,
    /// Pooled RMSE, [X, Y] mm: the mean over the training seeds, and the 95 %
    /// interval of that mean (resamples shared by the seeds).
    pub rmse_mm: [f64; 2],
    pub rmse_ci95_mm: [[f64; 2]; 2],
    /// The smallest and largest seed's pooled RMSE, [[X min, X max], [Y min,
    /// Y max]] mm; none with one seed.
    pub seed_range_mm: Option<[[f64; 2]; 2]>,
    pub seeds: Vec<SeedResult>,
    /// An ensemble row: the mean of this many training seeds' predictions
    /// (of the row `key` without its `-ensemble`), scored as one model; its
    /// one entry in `seeds` is that mean.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ensemble_of: Option<usize>,
}

impl RowResult {
    /// "direct head, 12 inputs".
    pub fn label(&self) -> String {
        format!("{}, {} inputs", self.model, self.inputs)
    }

    /// The 2-D pooled RMSE sqrt(X^2 + Y^2) of the seed mean, mm: how rows are ranked.
    pub(crate) fn rmse_2d_mm(&self) -> f64 {
        self.rmse_mm[0].hypot(self.rmse_mm[1])
    }

    /// Mean of the seeds' last training losses.
    pub(crate) fn final_train_loss(&self) -> Option<f64> {
        mean(self.seeds.iter().filter_map(|s| s.final_train_loss))
    }

    /// Mean seconds per epoch over the seeds that recorded it.
    pub fn seconds_per_epoch(&self) -> Option<f64> {
        mean(self.seeds.iter().filter_map(|s| s.seconds_per_epoch))
    }

    /// Fills the seed statistics from each seed's result and per-sequence
    /// errors (`errors[j]` of `seeds[j]`, all over the same sequences).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn from_seeds(
        key: &str,
        model: &str,
        inputs: usize,
        tables: &[ReportTable],
        paper_model: bool,
        parameters: usize,
        seeds: Vec<SeedResult>,
        errors: &[&[SequenceError]],
        boot: &Bootstrap,
    ) -> RowResult {
        let (rmse_mm, rmse_ci95_mm) = boot.seed_mean(errors).unwrap_or_else(|| {
            // Seeds scored on different sequences cannot be paired: fall back
            // to the mean of the seeds' own values and intervals.
            let k = seeds.len().max(1) as f64;
            let mut m = [0.0; 2];
            let mut ci = [[0.0; 2]; 2];
            for s in &seeds {
                for a in 0..2 {
                    m[a] += s.rmse_mm[a] / k;
                    ci[a][0] += s.rmse_ci95_mm[a][0] / k;
                    ci[a][1] += s.rmse_ci95_mm[a][1] / k;
                }
            }
            (m, ci)
        });
        let seed_range_mm = (seeds.len() > 1).then(|| {
            let range = |a: usize| {
                let v = seeds.iter().map(|s| s.rmse_mm[a]);
                [
                    v.clone().fold(f64::INFINITY, f64::min),
                    v.fold(f64::NEG_INFINITY, f64::max),
                ]
            };
            [range(0), range(1)]
        });
        RowResult {
            key: key.to_string(),
            model: model.to_string(),
            inputs,
            tables: tables.to_vec(),
            paper_model,
            parameters,
            test_sequences: errors.first().map_or(0, |e| e.len()),
            rmse_mm,
            rmse_ci95_mm,
            seed_range_mm,
            seeds,
            ensemble_of: None,
        }
    }
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// What a reference row is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReferenceKind {
    /// An estimator scored on the test sequences like the models (e.g. the
    /// physics baseline).
    Estimator,
    /// A bound on the RMSE per axis (e.g. the Cramér-Rao floor).
    Bound,
}

/// A reference row as its maker supplies it (see `pipeline::ReferenceHook`).
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceRow {
    /// Its id in report.json, e.g. "physics-baseline".
    pub key: String,
    /// Shown in the tables, e.g. "physics baseline (Gauss-Newton fit)".
    pub label: String,
    pub values: ReferenceValues,
    /// Shown under the headline (how it was computed, its cross-check).
    pub notes: Vec<String>,
}

/// The numbers of a reference row.
#[derive(Clone, Debug, PartialEq)]
pub enum ReferenceValues {
    /// Per-sequence errors of an estimator on the test draws (in the order of
    /// the draws' trials, `test_draw` set): pooled and bootstrapped exactly as
    /// a model's, with the same resamples.
    Sequences(Vec<SequenceError>),
    /// A per-axis bound, [X, Y] mm, with its 95 % interval computed by its
    /// maker, and optionally its value per test position.
    Bound {
        rmse_mm: [f64; 2],
        ci95_mm: [[f64; 2]; 2],
        map: Option<Vec<MapCell>>,
    },
}

/// A reference row in the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReferenceResult {
    pub key: String,
    pub label: String,
    pub kind: ReferenceKind,
    /// [X, Y] mm and its 95 % interval.
    pub rmse_mm: [f64; 2],
    pub rmse_ci95_mm: [[f64; 2]; 2],
    /// Sequences an estimator was scored on (none for a bound).
    pub test_sequences: Option<usize>,
    /// Per test position (mean over the draws for an estimator), if known.
    pub map: Option<Vec<MapCell>>,
    pub notes: Vec<String>,
}

impl ReferenceResult {
    /// Scores an estimator's errors or takes a bound as given.
    pub(crate) fn from_row(row: ReferenceRow, boot: &Bootstrap) -> ReferenceResult {
        let (kind, rmse_mm, rmse_ci95_mm, test_sequences, map) = match row.values {
            ReferenceValues::Sequences(errors) => {
                let e = Evaluation::from_sequences(0, errors, boot);
                (
                    ReferenceKind::Estimator,
                    e.pooled_rmse_mm,
                    e.pooled_rmse_ci95_mm,
                    Some(e.sequences.len()),
                    Some(e.map),
                )
            }
            ReferenceValues::Bound {
                rmse_mm,
                ci95_mm,
                map,
            } => (ReferenceKind::Bound, rmse_mm, ci95_mm, None, map),
        };
        ReferenceResult {
            key: row.key,
            label: row.label,
            kind,
            rmse_mm,
            rmse_ci95_mm,
            test_sequences,
            map,
            notes: row.notes,
        }
    }
}

/// One row of the paper's Table 2.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PaperTable2Row {
    pub inputs: usize,
    /// Pooled RMSE [X, Y], mm.
    pub rmse_mm: [f64; 2],
}

/// The paper's numbers, as stored in the JSON report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PaperNumbers {
    pub source: String,
    pub table1_x: Vec<f64>,
    pub table1_y: Vec<f64>,
    pub table1_total: Vec<f64>,
    pub pooled_rmse_mm: [f64; 2],
    pub test_sequences: usize,
    pub table2: Vec<PaperTable2Row>,
}

impl Default for PaperNumbers {
    fn default() -> Self {
        let t = paper::TABLE1;
        PaperNumbers {
            source: "Baek 2026, Sensors 26(2) 470, section 5: measured on the real robot".into(),
            table1_x: t.x.to_vec(),
            table1_y: t.y.to_vec(),
            table1_total: t.total.to_vec(),
            pooled_rmse_mm: [paper::POOLED_RMSE_MM.0, paper::POOLED_RMSE_MM.1],
            test_sequences: paper::TEST_SEQUENCES,
            table2: paper::TABLE2
                .iter()
                .map(|&(inputs, x, y)| PaperTable2Row {
                    inputs,
                    rmse_mm: [x, y],
                })
                .collect(),
        }
    }
}

/// The whole report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub run: RunInfo,
    /// Key of the headline row: the paper's model under the run's protocol.
    pub headline_row: String,
    /// Key of our best row (lowest 2-D pooled RMSE of its seed mean).
    pub best_row: String,
    /// The headline row's first training seed on every test draw: Table 1,
    /// per-sequence errors, the map.
    pub ours_simulator: Evaluation,
    /// The best row's first training seed (or its ensemble) on every test
    /// draw, when it is not the headline row: its Table 1 beside the paper's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_simulator: Option<Evaluation>,
    /// Every row of ours, in the protocol's order.
    pub rows: Vec<RowResult>,
    /// Rows computed outside the learned models.
    pub references: Vec<ReferenceResult>,
    /// Theirs, on the real robot.
    pub paper_real_robot: PaperNumbers,
    /// Figure files, relative to the report.
    pub figures: Vec<String>,
    /// Caveats and decisions worth reading before the numbers.
    pub notes: Vec<String>,
}

fn pct(v: &[f64], ci: Option<&[[f64; 2]]>) -> String {
    v.iter()
        .enumerate()
        .map(|(i, x)| match ci.and_then(|c| c.get(i)) {
            Some(c) => format!(" {x:.2} [{:.2}, {:.2}] |", c[0], c[1]),
            None => format!(" {x:.2} |"),
        })
        .collect()
}

/// "12.95 [11.80, 14.20]".
fn with_ci(v: f64, ci: [f64; 2]) -> String {
    // Millimetres to 2 decimals; a bound of micrometres (the floor) to 5.
    if v != 0.0 && v.abs() < 0.01 {
        format!("{v:.5} [{:.5}, {:.5}]", ci[0], ci[1])
    } else {
        format!("{v:.2} [{:.2}, {:.2}]", ci[0], ci[1])
    }
}

/// One row of Table 3 (the report's and `fivebar ablate --models`'s).
fn table3_row(r: &RowResult) -> String {
    format!(
        "| {} | {} | {} | {} | {} | {} | {} |",
        r.inputs,
        r.model,
        with_ci(r.rmse_mm[0], r.rmse_ci95_mm[0]),
        with_ci(r.rmse_mm[1], r.rmse_ci95_mm[1]),
        r.parameters,
        r.seconds_per_epoch()
            .map_or("-".into(), |t| format!("{t:.1}")),
        seeds_cell(r)
    )
}

fn seeds_cell(r: &RowResult) -> String {
    if let Some(k) = r.ensemble_of {
        return format!("mean of {k} seeds' predictions");
    }
    match r.seed_range_mm {
        Some(g) => format!(
            "{} seeds: X {:.2}-{:.2}, Y {:.2}-{:.2}",
            r.seeds.len(),
            g[0][0],
            g[0][1],
            g[1][0],
            g[1][1]
        ),
        None => "1 seed".into(),
    }
}

impl Report {
    /// The row with `key`.
    pub fn row(&self, key: &str) -> Option<&RowResult> {
        self.rows.iter().find(|r| r.key == key)
    }

    /// The Markdown report.
    pub(crate) fn to_markdown(&self) -> String {
        let r = &self.run;
        let mut s = String::new();
        let _ = writeln!(s, "# fivebar reproduction report ({} run)\n", r.mode);
        let _ = writeln!(
            s,
            "Baek 2026 (Sensors 26(2) 470) reproduced end to end. **Paper: a real robot. Ours: the \
             simulator** (profile `{}`, {}), so the paper's numbers are a reference, not a \
             target.\n",
            r.profile_stamp,
            if r.profile == "paper" {
                "built in".to_string()
            } else {
                format!("from `{}`", r.profile)
            }
        );
        match r.mode.as_str() {
            "full" => {}
            "quick" => {
                let _ = writeln!(
                    s,
                    "> This is a **quick** run with a reduced protocol (fewer trials, epochs and \
                     training seeds, see below); its numbers are not comparable with a full run's.\n"
                );
            }
            mode => {
                let _ = writeln!(
                    s,
                    "> This is a **{mode}** run: its protocol, training config or simulator \
                     profile differs from the paper's (see the profile above and the protocol \
                     below), so compare it with a full run only with that in mind.\n"
                );
            }
        }
        self.headline(&mut s);
        self.table1(&mut s);
        self.table2(&mut s);
        self.table3(&mut s);
        self.figures_section(&mut s);
        self.protocol(&mut s);
        let _ = writeln!(s, "## Error bars\n");
        let _ = writeln!(
            s,
            "Brackets are 95 % percentile-bootstrap intervals over whole test sequences \
             (B = {} resamples of all {} sequences of the {} test draws, generator seed {}; \
             `src/eval/metrics.rs` says why this method). A row trained on several seeds gives \
             the mean of the seeds' pooled RMSE, the interval of that mean (each resample \
             scores every seed on the same sequences) and the seeds' range (smallest to \
             largest). The paper publishes one test set and no intervals.\n",
            r.bootstrap.replicates, r.test_sequences, r.test_draws, r.bootstrap.seed
        );
        let _ = writeln!(s, "## Wall time\n");
        let _ = writeln!(s, "| stage | s |\n|---|---|");
        for (k, v) in stages_in_run_order(&r.wall_time_s) {
            let _ = writeln!(s, "| {k} | {v:.1} |");
        }
        let _ = writeln!(s);
        if !self.notes.is_empty() {
            let _ = writeln!(s, "## Notes\n");
            for n in &self.notes {
                let _ = writeln!(s, "- {n}");
            }
        }
        s
    }

    fn headline(&self, s: &mut String) {
        let r = &self.run;
        let p = &self.paper_real_robot;
        let _ = writeln!(s, "## Overall RMSE pooled over all test steps (mm)\n");
        let _ = writeln!(
            s,
            "Ours: {} test draws x {} = {} test sequences of the simulator, 95 % intervals in \
             brackets (see Error bars). Paper: one test set of {} sequences on the real robot.\n",
            r.test_draws,
            r.test_sequences / r.test_draws.max(1),
            r.test_sequences,
            p.test_sequences
        );
        let _ = writeln!(
            s,
            "| | X | Y | training seeds | test sequences |\n|---|---|---|---|---|"
        );
        let mut shown = Vec::new();
        if let Some(h) = self.row(&self.headline_row) {
            // A custom run without the paper's model shows its first row.
            shown.push((
                if h.paper_model {
                    "paper's model"
                } else {
                    "first row"
                },
                h,
            ));
        }
        if let Some(b) = self.row(&self.best_row) {
            if b.key != self.headline_row {
                shown.push(("our best", b));
            }
        }
        for (what, row) in shown {
            let _ = writeln!(
                s,
                "| {what}: {} (ours, simulator) | {} | {} | {} | {} |",
                row.label(),
                with_ci(row.rmse_mm[0], row.rmse_ci95_mm[0]),
                with_ci(row.rmse_mm[1], row.rmse_ci95_mm[1]),
                seeds_cell(row),
                row.test_sequences
            );
        }
        for f in &self.references {
            let _ = writeln!(
                s,
                "| {} (ours, simulator) | {} | {} | - | {} |",
                f.label,
                with_ci(f.rmse_mm[0], f.rmse_ci95_mm[0]),
                with_ci(f.rmse_mm[1], f.rmse_ci95_mm[1]),
                f.test_sequences
                    .map_or("- (bound)".to_string(), |n| n.to_string())
            );
        }
        let _ = writeln!(
            s,
            "| paper's model (paper, real robot) | {:.2} | {:.2} | - | {} |\n",
            p.pooled_rmse_mm[0], p.pooled_rmse_mm[1], p.test_sequences
        );
        for f in &self.references {
            for n in &f.notes {
                let _ = writeln!(s, "- {}: {n}", f.label);
            }
        }
        if self.references.iter().any(|f| !f.notes.is_empty()) {
            let _ = writeln!(s);
        }
    }

    fn table1(&self, s: &mut String) {
        let e = &self.ours_simulator;
        let _ = writeln!(
            s,
            "## Table 1: share of test sequences with RMSE below a threshold (%)\n"
        );
        let seed = self
            .row(&self.headline_row)
            .and_then(|h| h.seeds.first())
            .map_or(String::new(), |x| {
                format!(", training seed {}", x.train_seed)
            });
        let _ = writeln!(
            s,
            "The paper's model{seed}, on {} test sequences ({} draws). Total = (X + Y) / 2, as \
             the paper computes it.\n",
            e.table1.sequences, e.test_draws
        );
        table1_rows(s, e, &self.paper_real_robot, "ours (simulator)");
        let _ = writeln!(s);
        if let (Some(b), Some(row)) = (&self.best_simulator, self.row(&self.best_row)) {
            let _ = writeln!(
                s,
                "Our best configuration, {} ({}), on the same {} test sequences:\n",
                row.label(),
                seeds_cell(row),
                b.table1.sequences
            );
            table1_rows(s, b, &self.paper_real_robot, "our best (simulator)");
            let _ = writeln!(s);
        }
    }

    fn table2(&self, s: &mut String) {
        let mut rows: Vec<&RowResult> = self
            .rows
            .iter()
            .filter(|r| r.tables.contains(&ReportTable::Table2))
            .collect();
        if rows.is_empty() {
            return;
        }
        rows.sort_by_key(|r| r.inputs);
        let _ = writeln!(s, "## Table 2: ablation of the inputs (pooled RMSE, mm)\n");
        let _ = writeln!(s, "| inputs | model | X ours (simulator) | Y ours (simulator) | training seeds | X paper (real robot) | Y paper (real robot) | final training loss (ours) |");
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
        for r in rows {
            let paper = if r.paper_model {
                paper::table2_rmse_mm(r.inputs)
            } else {
                None
            };
            let (px, py) = paper.map_or(("-".into(), "-".into()), |p| {
                (format!("{:.2}", p[0]), format!("{:.2}", p[1]))
            });
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {px} | {py} | {} |",
                r.inputs,
                r.model,
                with_ci(r.rmse_mm[0], r.rmse_ci95_mm[0]),
                with_ci(r.rmse_mm[1], r.rmse_ci95_mm[1]),
                seeds_cell(r),
                r.final_train_loss()
                    .map_or("-".into(), |l| format!("{l:.4}"))
            );
        }
        self.reference_rows(s, 8);
        let _ = writeln!(s);
    }

    /// The reference rows as table rows of `columns` columns: label, X, Y,
    /// then dashes.
    fn reference_rows(&self, s: &mut String, columns: usize) {
        for f in &self.references {
            let _ = writeln!(
                s,
                "| - | {} | {} | {} |{}",
                f.label,
                with_ci(f.rmse_mm[0], f.rmse_ci95_mm[0]),
                with_ci(f.rmse_mm[1], f.rmse_ci95_mm[1]),
                " - |".repeat(columns.saturating_sub(4))
            );
        }
    }

    fn table3(&self, s: &mut String) {
        let rows: Vec<&RowResult> = self
            .rows
            .iter()
            .filter(|r| r.tables.contains(&ReportTable::Table3))
            .collect();
        if rows.is_empty() {
            return;
        }
        let _ = writeln!(s, "## Table 3: model kind x inputs\n");
        let _ = writeln!(s, "| inputs | model | X ours (simulator) | Y ours (simulator) | parameters | s / epoch | training seeds |\n|---|---|---|---|---|---|---|");
        for r in rows {
            let _ = writeln!(s, "{}", table3_row(r));
        }
        self.reference_rows(s, 7);
        let _ = writeln!(s);
    }

    fn figures_section(&self, s: &mut String) {
        if self.figures.is_empty() {
            return;
        }
        let _ = writeln!(s, "## Figures\n");
        let is_map = |f: &str| f.ends_with("error_map.png") || f.ends_with("floor_map.png");
        let maps: Vec<&String> = self.figures.iter().filter(|f| is_map(f)).collect();
        for f in self.figures.iter().filter(|f| f.ends_with(".png")) {
            if maps.len() == 2 && is_map(f) {
                // The best configuration's map beside the floor's, once.
                if f == maps[0] {
                    let _ = writeln!(
                        s,
                        "| error map of our best configuration | the floor |\n|---|---|\n| ![{0}]({0}) | ![{1}]({1}) |\n",
                        maps[0], maps[1]
                    );
                }
                continue;
            }
            let _ = writeln!(s, "![{f}]({f})\n");
        }
    }

    fn protocol(&self, s: &mut String) {
        let r = &self.run;
        let _ = writeln!(s, "## Protocol\n");
        let _ = writeln!(
            s,
            "| | ours (simulator) | paper (real robot) |\n|---|---|---|"
        );
        let _ = writeln!(
            s,
            "| training positions x trials | {} x {} | {} x {} |",
            r.train_positions,
            r.trials_per_position,
            paper::TRAIN_POSITIONS,
            paper::TRIALS_PER_POSITION
        );
        let _ = writeln!(
            s,
            "| training sequences | {} | {} |",
            r.train_sequences,
            paper::TRAIN_POSITIONS * paper::TRIALS_PER_POSITION
        );
        let _ = writeln!(
            s,
            "| test sequences | {} draws x {} = {} | {} |",
            r.test_draws,
            r.test_sequences / r.test_draws.max(1),
            r.test_sequences,
            paper::TEST_SEQUENCES
        );
        let _ = writeln!(
            s,
            "| epochs / mini-batch | {} / {} | {} / {} |",
            r.epochs,
            r.batch_size,
            paper::EPOCHS,
            paper::BATCH_SIZE
        );
        let _ = writeln!(
            s,
            "| parameters (paper's model) | {} | {} (PyTorch layout) |",
            r.parameters,
            paper::PARAMETERS_12
        );
        let _ = writeln!(
            s,
            "| stopped trials (watchdog) | {} | - |",
            r.stopped_trials
        );
        let _ = writeln!(
            s,
            "| seeds: data / test draws / training | {} / {} / {} and derived | - |\n",
            r.data_seed,
            r.test_draw_seeds
                .iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            r.train_seed
        );
        let _ = writeln!(s, "| row | run folders (training seeds) |\n|---|---|");
        for row in &self.rows {
            let _ = writeln!(
                s,
                "| {} | {} |",
                row.label(),
                row.seeds
                    .iter()
                    .map(|x| format!("`{}` ({})", x.run_dir, x.train_seed))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        let _ = writeln!(s);
    }

    /// Writes `report.md` and `report.json` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), ReportError> {
        crate::fsio::write_atomic(&dir.join("report.md"), self.to_markdown().as_bytes())?;
        let json = serde_json::to_string_pretty(self).map_err(|e| ReportError::Json {
            message: e.to_string(),
        })?;
        crate::fsio::write_atomic(&dir.join("report.json"), json.as_bytes())?;
        Ok(())
    }
}

/// Table 1's rows (header included) of `e` beside the paper's, our rows
/// labelled `ours`, with intervals.
fn table1_rows(s: &mut String, e: &Evaluation, p: &PaperNumbers, ours: &str) {
    let head: String = THRESHOLDS_MM
        .iter()
        .map(|t| format!(" < {t:.0} mm |"))
        .collect();
    let _ = writeln!(s, "| |{head}\n|---|{}", "---|".repeat(THRESHOLDS_MM.len()));
    let t = &e.table1;
    for (name, o, ci, theirs) in [
        ("X", &t.x, &t.x_ci95, &p.table1_x),
        ("Y", &t.y, &t.y_ci95, &p.table1_y),
        ("Total", &t.total, &t.total_ci95, &p.table1_total),
    ] {
        let _ = writeln!(s, "| {name}, {ours} |{}", pct(o, Some(ci)));
        let _ = writeln!(s, "| {name}, paper (real robot) |{}", pct(theirs, None));
    }
}

/// Table 1 and the pooled RMSE of one evaluation beside the paper's, with
/// intervals, as Markdown (what `fivebar evaluate` writes).
pub(crate) fn evaluation_markdown(e: &Evaluation, title: &str, boot: &Bootstrap) -> String {
    let p = PaperNumbers::default();
    let mut s = String::new();
    let _ = writeln!(s, "# {title}\n");
    let _ = writeln!(
        s,
        "Ours: {} test sequences ({} test draws), {} inputs. Paper: the real robot, {} test \
         sequences, 12 inputs. Brackets: 95 % percentile-bootstrap intervals over whole test \
         sequences (B = {}, seed {}).\n",
        e.table1.sequences, e.test_draws, e.inputs, p.test_sequences, boot.replicates, boot.seed
    );
    let _ = writeln!(s, "## Overall RMSE pooled over all test steps (mm)\n");
    let _ = writeln!(s, "| | X | Y |\n|---|---|---|");
    let _ = writeln!(
        s,
        "| ours | {} | {} |",
        with_ci(e.pooled_rmse_mm[0], e.pooled_rmse_ci95_mm[0]),
        with_ci(e.pooled_rmse_mm[1], e.pooled_rmse_ci95_mm[1])
    );
    let _ = writeln!(
        s,
        "| paper (real robot) | {:.2} | {:.2} |\n",
        p.pooled_rmse_mm[0], p.pooled_rmse_mm[1]
    );
    let _ = writeln!(
        s,
        "## Table 1: share of test sequences with RMSE below a threshold (%)\n"
    );
    table1_rows(&mut s, e, &p, "ours");
    s
}

/// Table 2 (ours beside the paper's) as Markdown (what `fivebar ablate` writes).
pub(crate) fn table2_markdown(
    rows: &[RowResult],
    test_sequences: usize,
    boot: &Bootstrap,
) -> String {
    let mut s =
        String::from("# Table 2: ablation of the inputs (pooled RMSE over all test steps, mm)\n\n");
    let _ = writeln!(
        s,
        "Ours: {test_sequences} test sequences; 95 % percentile-bootstrap intervals over whole \
         test sequences in brackets (B = {}, seed {}); several training seeds: their mean, \
         the interval of the mean and the range.\n",
        boot.replicates, boot.seed
    );
    s.push_str("| inputs | model | X ours | Y ours | training seeds | X paper (real robot) | Y paper (real robot) |\n|---|---|---|---|---|---|---|\n");
    let mut sorted: Vec<&RowResult> = rows.iter().collect();
    sorted.sort_by_key(|r| r.inputs);
    for r in sorted {
        let (px, py) = paper::table2_rmse_mm(r.inputs)
            .filter(|_| r.paper_model)
            .map_or(("-".into(), "-".into()), |p| {
                (format!("{:.2}", p[0]), format!("{:.2}", p[1]))
            });
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {px} | {py} |",
            r.inputs,
            r.model,
            with_ci(r.rmse_mm[0], r.rmse_ci95_mm[0]),
            with_ci(r.rmse_mm[1], r.rmse_ci95_mm[1]),
            seeds_cell(r)
        );
    }
    s
}

/// Table 3 on its own (`fivebar ablate --models`): model kind x inputs with
/// parameter count and seconds per epoch.
pub(crate) fn table3_markdown(
    rows: &[RowResult],
    test_sequences: usize,
    boot: &Bootstrap,
) -> String {
    let mut s =
        String::from("# Table 3: model kind x inputs (pooled RMSE over all test steps, mm)\n\n");
    let _ = writeln!(
        s,
        "Ours (simulator): {test_sequences} test sequences; 95 % percentile-bootstrap intervals \
         over whole test sequences in brackets (B = {}, seed {}). The paper has no Table 3 \
         (its future work 4 asks for it).\n",
        boot.replicates, boot.seed
    );
    s.push_str("| inputs | model | X ours | Y ours | parameters | s / epoch | training seeds |\n|---|---|---|---|---|---|---|\n");
    for r in rows {
        let _ = writeln!(s, "{}", table3_row(r));
    }
    s
}

/// A report that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    File(#[from] crate::fsio::FileError),
    #[error("serialising the report: {message}")]
    Json { message: String },
}

/// Wall-time stages in the order a run does them (simulate, reference rows,
/// train, evaluate, anything else), `total` last; the map itself is sorted by
/// name.
fn stages_in_run_order(times: &BTreeMap<String, f64>) -> Vec<(&str, f64)> {
    let rank = |k: &str| match k.split(' ').next() {
        Some("simulate") => 0,
        Some("train") => 1,
        Some("evaluate") => 2,
        Some("reference") => 3,
        Some("total") => 5,
        _ => 4,
    };
    let mut v: Vec<(&str, f64)> = times.iter().map(|(k, t)| (k.as_str(), *t)).collect();
    v.sort_by_key(|(k, _)| rank(k));
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::trial::TrialMeta;

    #[test]
    fn wall_time_stages_follow_the_run() {
        let times: BTreeMap<String, f64> = [
            "evaluate 12",
            "simulate test",
            "total",
            "train 12",
            "reference floor",
            "simulate train",
            "train 2",
        ]
        .iter()
        .map(|k| (k.to_string(), 1.0))
        .collect();
        let order: Vec<&str> = stages_in_run_order(&times)
            .into_iter()
            .map(|(k, _)| k)
            .collect();
        assert_eq!(
            order,
            [
                "simulate test",
                "simulate train",
                "train 12",
                "train 2",
                "evaluate 12",
                "reference floor",
                "total"
            ]
        );
    }

    fn seed_result(seed: u64, e: &Evaluation) -> SeedResult {
        SeedResult {
            train_seed: seed,
            run_dir: format!("runs/x/seed-{seed}"),
            rmse_mm: e.pooled_rmse_mm,
            rmse_ci95_mm: e.pooled_rmse_ci95_mm,
            final_train_loss: Some(0.1),
            seconds_per_epoch: Some(2.0),
        }
    }

    #[test]
    fn markdown_has_every_table_in_order_and_labels_both_sources() {
        let meta = vec![TrialMeta::default(); 2];
        let boot = Bootstrap::default();
        let pred = [1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let e = Evaluation::from_predictions(12, &pred, &[0.0; 8], 2, &meta, &boot);
        let worse = Evaluation::from_predictions(12, &[2.0; 8], &[0.0; 8], 2, &meta, &boot);
        let twelve = RowResult::from_seeds(
            "direct-12",
            "direct head",
            12,
            &[ReportTable::Table2, ReportTable::Table3],
            true,
            69466,
            vec![seed_result(1, &e), seed_result(7, &worse)],
            &[&e.sequences, &worse.sequences],
            &boot,
        );
        // X: seed 1 sqrt(0.5) = 0.71, seed 7 2.00; mean 1.35.
        assert!((twelve.rmse_mm[0] - (0.5f64.sqrt() + 2.0) / 2.0).abs() < 1e-12);
        assert_eq!(twelve.seed_range_mm.unwrap()[0], [0.5f64.sqrt(), 2.0]);
        let best = RowResult::from_seeds(
            "other-4",
            "other head",
            4,
            &[ReportTable::Table2],
            false,
            100,
            vec![seed_result(1, &e)],
            &[&e.sequences],
            &boot,
        );
        let floor = ReferenceResult::from_row(
            ReferenceRow {
                key: "floor".into(),
                label: "a floor".into(),
                values: ReferenceValues::Bound {
                    rmse_mm: [0.25, 0.5],
                    ci95_mm: [[0.2, 0.3], [0.4, 0.6]],
                    map: None,
                },
                notes: vec!["cross-checked".into()],
            },
            &boot,
        );
        let r = Report {
            run: RunInfo {
                mode: "quick".into(),
                profile: "paper".into(),
                profile_stamp: ProfileStamp {
                    name: "paper".into(),
                    revision: 2,
                    hash: "0123456789abcdef".into(),
                },
                train_positions: 152,
                trials_per_position: 4,
                train_sequences: 608,
                test_draws: 1,
                test_sequences: 2,
                test_draw_seeds: vec![5],
                stopped_trials: 0,
                epochs: 8,
                batch_size: 6,
                train_seed: 1,
                data_seed: 2,
                parameters: 69466,
                bootstrap: boot,
                wall_time_s: [("train 12".to_string(), 1.5)].into_iter().collect(),
            },
            headline_row: "direct-12".into(),
            best_row: "other-4".into(),
            best_simulator: Some(e.clone()),
            ours_simulator: e,
            rows: vec![twelve, best],
            references: vec![floor],
            paper_real_robot: PaperNumbers::default(),
            figures: vec!["fig6.png".into()],
            notes: vec!["a note".into()],
        };
        let md = r.to_markdown();
        for needle in [
            "| X, ours (simulator) | 50.00 [0.00, 100.00] | 100.00 [100.00, 100.00] |",
            "| Total, paper (real robot) | 6.75 | 28.97 |",
            "| 12 | direct head | 1.35 [",
            "| 2 seeds: X 0.71-2.00, Y 0.00-2.00 | 3.81 | 2.94 | 0.1000 |",
            "| 4 | other head | 0.71 [",
            "| 1 seed | - | - | 0.1000 |",
            "| paper's model: direct head, 12 inputs (ours, simulator) | 1.35 [",
            "| our best: other head, 4 inputs (ours, simulator) | 0.71 [",
            "| a floor (ours, simulator) | 0.25 [0.20, 0.30] | 0.50 [0.40, 0.60] | - | - (bound) |",
            "| - | a floor | 0.25 [0.20, 0.30] | 0.50 [0.40, 0.60] | - | - | - | - |",
            "- a floor: cross-checked",
            "| paper's model (paper, real robot) | 3.81 | 2.94 | - | 126 |",
            "| 12 | direct head | 1.35 [",
            "| 69466 | 2.0 | 2 seeds",
            "**quick** run",
            "![fig6.png](fig6.png)",
            "B = 10000 resamples",
            "Our best configuration, other head, 4 inputs (1 seed), on the same 2 test sequences:",
            "| X, our best (simulator) | 50.00 [0.00, 100.00] |",
        ] {
            assert!(md.contains(needle), "missing {needle:?} in\n{md}");
        }
        // The headline comes first, then Table 1, 2, 3, then the protocol.
        let at = |h: &str| md.find(h).unwrap_or_else(|| panic!("no {h}"));
        assert!(at("## Overall RMSE") < at("## Table 1"));
        assert!(at("## Table 1") < at("## Table 2"));
        assert!(at("## Table 2") < at("## Table 3"));
        assert!(at("## Table 3") < at("## Protocol"));
        let dir = tempfile::tempdir().unwrap();
        r.write(dir.path()).unwrap();
        let j: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap())
                .unwrap();
        assert_eq!(j["paper_real_robot"]["pooled_rmse_mm"][0], 3.81);
        assert_eq!(j["ours_simulator"]["table1"]["x"][0], 50.0);
        assert_eq!(j["rows"][0]["tables"][1], "table3");
        assert_eq!(j["references"][0]["kind"], "bound");
        let back: Report = serde_json::from_value(j).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn an_estimator_reference_is_scored_like_a_model() {
        let boot = Bootstrap::default();
        let meta = vec![TrialMeta::default(); 3];
        let pred = [3.0, 4.0, 3.0, 4.0, 1.0, 0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 2.0];
        let e = Evaluation::from_predictions(12, &pred, &[0.0; 12], 2, &meta, &boot);
        let f = ReferenceResult::from_row(
            ReferenceRow {
                key: "b".into(),
                label: "baseline".into(),
                values: ReferenceValues::Sequences(e.sequences.clone()),
                notes: vec![],
            },
            &boot,
        );
        assert_eq!(f.kind, ReferenceKind::Estimator);
        assert_eq!(f.rmse_mm, e.pooled_rmse_mm);
        assert_eq!(f.rmse_ci95_mm, e.pooled_rmse_ci95_mm);
        assert_eq!(f.test_sequences, Some(3));
    }
}
