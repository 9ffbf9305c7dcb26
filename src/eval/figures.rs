//! The figures of an evaluation: Figures 6-8 (traces at the paper's three
//! positions) and the error map over the test grid.

use std::path::Path;

use crate::eval::error::{mkdir, PipelineError};
use crate::eval::names::file_name;
use crate::eval::paper::FIGURE_POSITIONS_MM;
use crate::eval::protocol::GRID_STEP_MM;
use crate::eval::score::Scored;
use crate::plot::eval as plots;
use crate::stats::{Evaluation, MapCell};

/// Writes Figures 6-8 into `dir` from `draw0` (those of the paper's three
/// positions that are in the test set) and the error map of `all` (mean per
/// position over the test draws). Returns the file names written (relative to
/// `dir`).
pub fn evaluation_figures(
    dir: &Path,
    draw0: &Scored,
    all: &Evaluation,
    label: &str,
) -> Result<Vec<String>, PipelineError> {
    let mut files = trace_figures(dir, draw0, label)?;
    files.extend(map_figure(
        &dir.join("error_map"),
        &format!(
            "Per-position RMSE over the test grid, {label}, mean of {} test draws",
            all.test_draws
        ),
        &all.map,
    )?);
    Ok(files)
}

/// Figures 6-8 of one scored test draw.
pub(crate) fn trace_figures(
    dir: &Path,
    s: &Scored,
    label: &str,
) -> Result<Vec<String>, PipelineError> {
    mkdir(dir)?;
    let mut files = Vec::new();
    let t = s.sequences.seq_len;
    for (k, &(gx, gy)) in FIGURE_POSITIONS_MM.iter().enumerate() {
        let Some(i) = s
            .sequences
            .meta
            .iter()
            .position(|m| (m.grid_x_mm - gx).abs() < 1e-6 && (m.grid_y_mm - gy).abs() < 1e-6)
        else {
            continue;
        };
        let e = &s.evaluation.sequences[i];
        let title = format!(
            "Figure {}: test position ({gx:.0}, {gy:.0}) mm, {label}: RMSE X {:.2} mm, Y {:.2} mm",
            6 + k,
            e.rmse_x_mm,
            e.rmse_y_mm
        );
        let range = i * t * 2..(i + 1) * t * 2;
        let stem = dir.join(format!("fig{}_{gx:.0}_{gy:.0}", 6 + k));
        for p in plots::trace_figure(
            &stem,
            &title,
            &s.predictions[range.clone()],
            &s.sequences.targets[range],
        )? {
            files.push(file_name(&p));
        }
    }
    Ok(files)
}

pub(crate) fn map_figure(
    stem: &Path,
    title: &str,
    cells: &[MapCell],
) -> Result<Vec<String>, PipelineError> {
    if let Some(dir) = stem.parent() {
        mkdir(dir)?;
    }
    Ok(plots::error_map(stem, title, cells, GRID_STEP_MM)?
        .iter()
        .map(|p| file_name(p))
        .collect())
}
