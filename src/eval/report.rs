//! The reproduction report: `report.md` (for people) and `report.json` (for
//! tools), our numbers beside the paper's. The paper's come from a real robot,
//! ours from the simulator; every table says which is which.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::eval::metrics::{Evaluation, THRESHOLDS_MM};
use crate::eval::paper;
use crate::provenance::ProfileStamp;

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
    /// Sequences used for training and for testing.
    pub train_sequences: usize,
    pub test_sequences: usize,
    /// Trials the simulator's watchdog stopped early (kept, resampled over their span).
    pub stopped_trials: usize,
    /// Training epochs, batch size, seeds.
    pub epochs: usize,
    pub batch_size: usize,
    pub train_seed: u64,
    pub data_seed: u64,
    /// Trainable parameters of the 12-input model.
    pub parameters: usize,
    /// Wall time per stage, s (e.g. "simulate", "train 12", "evaluate").
    pub wall_time_s: BTreeMap<String, f64>,
}

/// One row of Table 2 (ours).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AblationRow {
    pub inputs: usize,
    /// Pooled RMSE over all test steps, mm.
    pub rmse_x_mm: f64,
    pub rmse_y_mm: f64,
    /// Training loss of the last epoch (MSE on z-scored targets); none for the paper.
    pub final_train_loss: Option<f64>,
}

/// The paper's numbers, as stored in the JSON report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PaperNumbers {
    pub source: String,
    pub table1_x: Vec<f64>,
    pub table1_y: Vec<f64>,
    pub table1_total: Vec<f64>,
    pub pooled_rmse_mm: [f64; 2],
    pub table2: Vec<AblationRow>,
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
            table2: paper::TABLE2
                .iter()
                .map(|&(inputs, x, y)| AblationRow {
                    inputs,
                    rmse_x_mm: x,
                    rmse_y_mm: y,
                    final_train_loss: None,
                })
                .collect(),
        }
    }
}

/// The whole report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub run: RunInfo,
    /// Ours, on the simulator: the 12-input model's evaluation.
    pub ours_simulator: Evaluation,
    /// Ours, on the simulator: Table 2.
    pub ours_table2: Vec<AblationRow>,
    /// Theirs, on the real robot.
    pub paper_real_robot: PaperNumbers,
    /// Figure files, relative to the report.
    pub figures: Vec<String>,
    /// Caveats and decisions worth reading before the numbers.
    pub notes: Vec<String>,
}

fn pct(v: &[f64]) -> String {
    v.iter().map(|x| format!(" {x:.2} |")).collect()
}

impl Report {
    /// The Markdown report.
    pub fn to_markdown(&self) -> String {
        let r = &self.run;
        let e = &self.ours_simulator;
        let p = &self.paper_real_robot;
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
                    "> This is a **quick** run with a reduced protocol (fewer trials and epochs, \
                     see below); its numbers are not comparable with a full run's.\n"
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
        let _ = writeln!(s, "## Protocol\n");
        let _ = writeln!(
            s,
            "| | ours (simulator) | paper (real robot) |\n|---|---|---|"
        );
        let _ = writeln!(
            s,
            "| training positions x trials | {} x {} | 152 x 50 |",
            r.train_positions, r.trials_per_position
        );
        let _ = writeln!(s, "| training sequences | {} | 7600 |", r.train_sequences);
        let _ = writeln!(
            s,
            "| test sequences | {} | {} |",
            r.test_sequences,
            paper::TEST_SEQUENCES
        );
        let _ = writeln!(
            s,
            "| epochs / mini-batch | {} / {} | 100 / 6 |",
            r.epochs, r.batch_size
        );
        let _ = writeln!(
            s,
            "| parameters (12 inputs) | {} | 69,466 (PyTorch layout) |",
            r.parameters
        );
        let _ = writeln!(
            s,
            "| stopped trials (watchdog) | {} | - |",
            r.stopped_trials
        );
        let _ = writeln!(
            s,
            "| seeds (train / data) | {} / {} | - |\n",
            r.train_seed, r.data_seed
        );

        let _ = writeln!(
            s,
            "## Table 1: share of test sequences with RMSE below a threshold (%)\n"
        );
        let _ = writeln!(
            s,
            "Total = (X + Y) / 2, as the paper computes it. Shares are of {} test sequences.\n",
            e.table1.sequences
        );
        table1_and_pooled(&mut s, e, p, "ours (simulator)");
        let _ = writeln!(s);

        let _ = writeln!(s, "## Table 2: ablation of the inputs (pooled RMSE, mm)\n");
        let _ = writeln!(s, "| inputs | X ours (simulator) | Y ours (simulator) | X paper (real robot) | Y paper (real robot) | final training loss (ours) |");
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        for row in &p.table2 {
            let ours = self.ours_table2.iter().find(|o| o.inputs == row.inputs);
            let (ox, oy, ol) = match ours {
                Some(o) => (
                    format!("{:.2}", o.rmse_x_mm),
                    format!("{:.2}", o.rmse_y_mm),
                    o.final_train_loss.map_or("-".into(), |l| format!("{l:.4}")),
                ),
                None => ("-".into(), "-".into(), "-".into()),
            };
            let _ = writeln!(
                s,
                "| {} | {ox} | {oy} | {:.2} | {:.2} | {ol} |",
                row.inputs, row.rmse_x_mm, row.rmse_y_mm
            );
        }
        let _ = writeln!(s);

        if !self.figures.is_empty() {
            let _ = writeln!(s, "## Figures\n");
            for f in &self.figures {
                if f.ends_with(".png") {
                    let _ = writeln!(s, "![{f}]({f})\n");
                }
            }
        }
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

/// Table 1's rows (after its heading) and the pooled-RMSE section of `e` beside
/// the paper's, with our rows labelled `ours`. Shared by the report and
/// `fivebar evaluate`.
fn table1_and_pooled(s: &mut String, e: &Evaluation, p: &PaperNumbers, ours: &str) {
    let head: String = THRESHOLDS_MM
        .iter()
        .map(|t| format!(" < {t:.0} mm |"))
        .collect();
    let _ = writeln!(s, "| |{head}\n|---|{}", "---|".repeat(THRESHOLDS_MM.len()));
    for (name, o, theirs) in [
        ("X", &e.table1.x, &p.table1_x),
        ("Y", &e.table1.y, &p.table1_y),
        ("Total", &e.table1.total, &p.table1_total),
    ] {
        let _ = writeln!(s, "| {name}, {ours} |{}", pct(o));
        let _ = writeln!(s, "| {name}, paper (real robot) |{}", pct(theirs));
    }
    let _ = writeln!(s, "\n## Overall RMSE pooled over all test steps (mm)\n");
    let _ = writeln!(s, "| | X | Y |\n|---|---|---|");
    let _ = writeln!(
        s,
        "| {ours} | {:.2} | {:.2} |",
        e.pooled_rmse_mm[0], e.pooled_rmse_mm[1]
    );
    let _ = writeln!(
        s,
        "| paper (real robot) | {:.2} | {:.2} |",
        p.pooled_rmse_mm[0], p.pooled_rmse_mm[1]
    );
}

/// Table 1 and the pooled RMSE of one evaluation beside the paper's, as
/// Markdown (what `fivebar evaluate` writes).
pub fn evaluation_markdown(e: &Evaluation, title: &str) -> String {
    let p = PaperNumbers::default();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# {title}
"
    );
    let _ = writeln!(
        s,
        "Ours: {} test sequences, {} inputs. Paper: the real robot, 126 test sequences, 12 inputs.
",
        e.table1.sequences, e.inputs
    );
    let _ = writeln!(
        s,
        "## Table 1: share of test sequences with RMSE below a threshold (%)
"
    );
    table1_and_pooled(&mut s, e, &p, "ours");
    s
}

/// Table 2 (ours beside the paper's) as Markdown (what `fivebar ablate` writes).
pub fn table2_markdown(rows: &[AblationRow]) -> String {
    let mut s =
        String::from("# Table 2: ablation of the inputs (pooled RMSE over all test steps, mm)\n\n");
    s.push_str("| inputs | X ours | Y ours | X paper (real robot) | Y paper (real robot) |\n|---|---|---|---|---|\n");
    for &(inputs, px, py) in paper::TABLE2.iter() {
        let (ox, oy) = rows
            .iter()
            .find(|r| r.inputs == inputs)
            .map_or(("-".to_string(), "-".to_string()), |r| {
                (format!("{:.2}", r.rmse_x_mm), format!("{:.2}", r.rmse_y_mm))
            });
        let _ = writeln!(s, "| {inputs} | {ox} | {oy} | {px:.2} | {py:.2} |");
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

/// Wall-time stages in the order a run does them (simulate, train, evaluate,
/// anything else), `total` last; the map itself is sorted by name.
fn stages_in_run_order(times: &BTreeMap<String, f64>) -> Vec<(&str, f64)> {
    let rank = |k: &str| match k.split(' ').next() {
        Some("simulate") => 0,
        Some("train") => 1,
        Some("evaluate") => 2,
        Some("total") => 4,
        _ => 3,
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
                "total"
            ]
        );
    }

    #[test]
    fn markdown_has_every_table_and_labels_both_sources() {
        let meta = vec![TrialMeta::default(); 2];
        let pred = [1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let e = Evaluation::from_predictions(12, &pred, &[0.0; 8], 2, &meta);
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
                test_sequences: 2,
                stopped_trials: 0,
                epochs: 8,
                batch_size: 6,
                train_seed: 1,
                data_seed: 2,
                parameters: 69466,
                wall_time_s: [("train 12".to_string(), 1.5)].into_iter().collect(),
            },
            ours_simulator: e,
            ours_table2: vec![AblationRow {
                inputs: 12,
                rmse_x_mm: 0.5,
                rmse_y_mm: 0.0,
                final_train_loss: Some(0.1),
            }],
            paper_real_robot: PaperNumbers::default(),
            figures: vec!["fig6.png".into()],
            notes: vec!["a note".into()],
        };
        let md = r.to_markdown();
        for needle in [
            "## Table 1",
            "## Table 2",
            "## Overall RMSE",
            "| X, ours (simulator) | 50.00 | 100.00 |",
            "| Total, paper (real robot) | 6.75 | 28.97 |",
            "| 12 | 0.50 | 0.00 | 3.81 | 2.94 | 0.1000 |",
            "| 2 | - | - | 5.59 | 5.30 | - |",
            "| ours (simulator) | 0.71 | 0.00 |",
            "**quick** run",
            "![fig6.png](fig6.png)",
        ] {
            assert!(md.contains(needle), "missing {needle:?} in\n{md}");
        }
        let dir = tempfile::tempdir().unwrap();
        r.write(dir.path()).unwrap();
        let j: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap())
                .unwrap();
        assert_eq!(j["paper_real_robot"]["pooled_rmse_mm"][0], 3.81);
        assert_eq!(j["ours_simulator"]["table1"]["x"][0], 50.0);
    }
}
