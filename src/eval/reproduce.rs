//! `reproduce`: the whole protocol as a sequence of named steps, the data, the
//! rows, the reference rows, the figures and the report.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use crate::data::store::{Dataset, DatasetReader};
use crate::data::trial::RawTrial;
use crate::eval::data_sets::prepare_data;
use crate::eval::error::{mkdir, PipelineError};
use crate::eval::figures::{map_figure, trace_figures};
use crate::eval::names::{file_name, SEQUENCES_CSV};
use crate::eval::paper::FIGURE_POSITIONS_MM;
use crate::eval::protocol::{Protocol, ProtocolMode};
use crate::eval::references::{reference_rows, ReferenceInput};
use crate::eval::report::{
    PaperNumbers, ReferenceKind, ReferenceResult, Report, RowResult, RunInfo,
};
use crate::eval::rows::headline_index;
use crate::eval::runs::{ensemble_runs, run_rows, RowRun};
use crate::eval::score::write_sequence_csv;
use crate::plot::eval as plots;

/// Wall time of each step, s, by step name (the report's `wall_time_s`).
type Times = BTreeMap<String, f64>;

/// Runs the whole protocol into `out`: `data/`, `runs/<key>/seed-<j>/`,
/// `references/`, `figures/`, `test_sequences.csv` (the headline model),
/// `report.md`, `report.json`.
pub fn reproduce(p: &Protocol, out: &Path) -> Result<Report, PipelineError> {
    p.validate()?;
    let started = Instant::now();
    let mut times = Times::new();
    let (train, draws) = prepare_data(p, out, &mut times)?;
    let (runs, rows) = train_rows(p, &train, &draws, out, &mut times)?;
    let references = reference_rows_of(p, &draws, out, &mut times)?;
    let picks = Picks::of(p, &runs, &rows);
    let (figures, mut notes) = write_figures(out, &runs, &picks, &references)?;
    write_sequence_csv(
        &out.join(SEQUENCES_CSV),
        &runs[picks.head].seeds[0].evaluation,
    )?;
    notes.extend(protocol_notes(p));
    times.insert("total".to_string(), started.elapsed().as_secs_f64());
    let report = assemble_report(
        p,
        &train,
        &draws,
        &runs,
        &picks,
        Parts {
            rows,
            references,
            figures,
            notes,
            times,
        },
    );
    report.write(out)?;
    Ok(report)
}

/// Trains (or reuses) every row on its seeds, scores each on every test draw,
/// adds the ensembles of the rows on several seeds, and returns the runs with
/// their rows as the report shows them.
fn train_rows(
    p: &Protocol,
    train: &DatasetReader,
    draws: &[Dataset],
    out: &Path,
    times: &mut Times,
) -> Result<(Vec<RowRun>, Vec<RowResult>), PipelineError> {
    let trials: Vec<&[RawTrial]> = draws.iter().map(|d| d.trials.as_slice()).collect();
    let boot = &p.bootstrap;
    let runs = run_rows(
        train, &trials, &p.train, &p.rows, out, boot, p.progress, times,
    )?;
    let runs = ensemble_runs(runs, &trials, out, boot, times)?;
    let rows = runs.iter().map(|r| r.result(boot)).collect();
    Ok((runs, rows))
}

/// The protocol's reference rows on its test draws (from `references/` when
/// cached for the same inputs).
fn reference_rows_of(
    p: &Protocol,
    draws: &[Dataset],
    out: &Path,
    times: &mut Times,
) -> Result<Vec<ReferenceResult>, PipelineError> {
    let input = ReferenceInput {
        profile: &p.profile,
        test_draws: draws,
        seq_len: p.train.data.seq_len,
    };
    reference_rows(
        &p.references,
        &input,
        &p.test_positions,
        &p.bootstrap,
        out,
        times,
    )
}

/// The runs the report singles out: the headline (the paper's model) and the
/// best row (lowest 2-D RMSE).
struct Picks {
    head: usize,
    best: usize,
}

impl Picks {
    fn of(p: &Protocol, runs: &[RowRun], rows: &[RowResult]) -> Picks {
        let head = runs
            .iter()
            .position(|r| r.spec.key == p.rows[headline_index(&p.rows)].key)
            .unwrap_or(0);
        let best = (0..rows.len())
            .min_by(|&a, &b| rows[a].rmse_2d_mm().total_cmp(&rows[b].rmse_2d_mm()))
            .unwrap_or(head);
        Picks { head, best }
    }
}

/// Draws `figures/`: Figures 6-8 of the headline model's first seed, the best
/// row's error map, the floor's map (if a reference row is a bound with a map)
/// and the loss curves. Returns the files (relative to `out`) and a note for
/// each figure position the test set lacks.
fn write_figures(
    out: &Path,
    runs: &[RowRun],
    picks: &Picks,
    references: &[ReferenceResult],
) -> Result<(Vec<String>, Vec<String>), PipelineError> {
    let fig_dir = out.join("figures");
    mkdir(&fig_dir)?;
    let mut figures = Vec::new();
    let mut notes = Vec::new();
    let headline = &runs[picks.head];
    let main = &headline.seeds[0];
    let label = format!(
        "{} (ours, simulator), training seed {}",
        headline.spec.label(),
        main.train_seed
    );
    for f in trace_figures(&fig_dir, &main.draw0, &label)? {
        figures.push(format!("figures/{f}"));
    }
    let best_run = &runs[picks.best].seeds[0];
    let trained = match runs[picks.best].ensemble_of {
        Some(k) => format!("mean of {k} training seeds' predictions"),
        None => format!("training seed {}", best_run.train_seed),
    };
    for f in map_figure(
        &fig_dir.join("error_map"),
        &format!(
            "Per-position RMSE, our best: {} (ours, simulator), {trained}, mean of {} test draws",
            runs[picks.best].spec.label(),
            best_run.evaluation.test_draws
        ),
        &best_run.evaluation.map,
    )? {
        figures.push(format!("figures/{f}"));
    }
    let floor_map = references.iter().find_map(|r| {
        (r.kind == ReferenceKind::Bound)
            .then_some(r.map.as_ref().map(|m| (&r.label, m)))
            .flatten()
    });
    if let Some((name, cells)) = floor_map {
        for f in map_figure(
            &fig_dir.join("floor_map"),
            &format!("Per-position {name} (ours, simulator)"),
            cells,
        )? {
            figures.push(format!("figures/{f}"));
        }
    }
    let missing: Vec<String> = FIGURE_POSITIONS_MM
        .iter()
        .filter(|(x, y)| {
            !main
                .draw0
                .sequences
                .meta
                .iter()
                .any(|m| (m.grid_x_mm - x).abs() < 1e-6 && (m.grid_y_mm - y).abs() < 1e-6)
        })
        .map(|(x, y)| format!("({x:.0}, {y:.0})"))
        .collect();
    if !missing.is_empty() {
        notes.push(format!(
            "The test set has no sequence at {}, so those figures are missing.",
            missing.join(", ")
        ));
    }
    let series: Vec<(String, Vec<f64>)> = runs
        .iter()
        .filter(|r| r.ensemble_of.is_none())
        .map(|r| (r.spec.label(), r.seeds[0].losses.clone()))
        .collect();
    for f in plots::loss_curve(
        &fig_dir.join("loss"),
        "Training loss per epoch, first training seed of each row (ours, simulator)",
        &series,
    )? {
        figures.push(format!("figures/{}", file_name(&f)));
    }
    Ok((figures, notes))
}

/// The report's notes on the protocol itself: the quick protocol's cuts, the
/// paper's numbers, the seed rule, Table 1's shares, the sequences' making.
fn protocol_notes(p: &Protocol) -> Vec<String> {
    let mut notes = Vec::new();
    if p.mode == ProtocolMode::Quick {
        notes.push(format!(
            "Quick run: {} trials per training position instead of 50, {} epochs instead of 100 (learning rate halved every {} epochs instead of 25) and one training seed per row. Use `fivebar reproduce` without `--quick` for the paper's protocol.",
            p.trials_per_position, p.train.epochs, p.train.optim.lr_drop_period
        ));
    }
    notes.push("Paper numbers: a real robot (Baek 2026, section 5). Ours: the physics simulator of this project; they are a reference, not a target. The paper's model runs with the paper's hyper-parameters as they are (fixtures/train.toml), whatever it gives; nothing in that row is tuned toward the paper.".into());
    notes.push(format!(
        "Seeds: data seed {S} makes the training set (seed {S}) and test draw k (seed derive({S}, [1 + k])), as `fivebar simulate --seed {S} --test-draws {}` does, so the files in data/ are those simulate writes; a row's training seed j is the config seed for j = 0 and derive(config seed, [stream, j]) after that (src/seed.rs).",
        p.test_draws,
        S = p.data_seed
    ));
    notes.push("Table 1 shares count test sequences with RMSE strictly below each threshold; Total = (X share + Y share) / 2, which reproduces the paper's Total row from its X and Y rows.".into());
    // The widest input set of the rows: the channels the features are made of.
    let channels = p.rows.iter().map(|r| r.features.c_in()).max().unwrap_or(0);
    notes.push(format!(
        "Sequences: each trial linearly interpolated onto {} uniform samples over its recorded span; {channels} channels as PAPER.md section 4; z-score with training-set statistics only.",
        p.train.data.seq_len
    ));
    if p.references.is_empty() {
        notes.push("No reference rows (physics baseline, Cramér-Rao floor) in this build's protocol (`pipeline::default_references`).".into());
    }
    notes
}

/// What the steps made, for [`assemble_report`].
struct Parts {
    rows: Vec<RowResult>,
    references: Vec<ReferenceResult>,
    figures: Vec<String>,
    notes: Vec<String>,
    times: Times,
}

/// The report of the run: its protocol and data, the rows, the reference rows,
/// the figures and the notes.
fn assemble_report(
    p: &Protocol,
    train: &DatasetReader,
    draws: &[Dataset],
    runs: &[RowRun],
    picks: &Picks,
    parts: Parts,
) -> Report {
    let headline = &runs[picks.head];
    let main = &headline.seeds[0];
    let best_run = &runs[picks.best].seeds[0];
    let stopped = train
        .metas()
        .iter()
        .chain(draws.iter().flat_map(|d| d.trials.iter().map(|t| &t.meta)))
        .filter(|m| m.stopped)
        .count();
    Report {
        run: RunInfo {
            mode: p.mode.to_string(),
            profile: p.profile_name.clone(),
            profile_stamp: p.profile.stamp(),
            train_positions: p.train_positions.len(),
            trials_per_position: p.trials_per_position,
            train_sequences: train.len(),
            test_draws: draws.len(),
            test_sequences: draws.iter().map(|d| d.trials.len()).sum(),
            test_draw_seeds: draws.iter().map(|d| d.seed).collect(),
            stopped_trials: stopped,
            epochs: p.train.epochs,
            batch_size: p.train.batch_size,
            train_seed: p.train.seed,
            data_seed: p.data_seed,
            parameters: main.parameters,
            bootstrap: p.bootstrap,
            wall_time_s: parts.times,
        },
        headline_row: headline.spec.key.clone(),
        best_row: runs[picks.best].spec.key.clone(),
        ours_simulator: main.evaluation.clone(),
        best_simulator: (picks.best != picks.head).then(|| best_run.evaluation.clone()),
        rows: parts.rows,
        references: parts.references,
        paper_real_robot: PaperNumbers::default(),
        figures: parts.figures,
        notes: parts.notes,
    }
}
