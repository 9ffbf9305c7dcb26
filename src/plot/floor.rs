//! The information floor's figure: the per-position Cramér-Rao bound on the
//! start over the test grid, X and Y panels on a shared colour scale (the
//! same drawing as the models' error map, `plot::eval::error_map`, so the two
//! can be set side by side).

use std::path::{Path, PathBuf};

use crate::floor::FloorReport;
use crate::plot::eval::error_map;
use crate::plot::FigureError;
use crate::stats::MapCell;

/// Draws `stem.svg` and `stem.png`: the bound sqrt(var) per position, mm.
/// `cell_mm` is the grid spacing (20 mm for the paper's grids).
pub fn floor_map(
    stem: &Path,
    report: &FloorReport,
    cell_mm: f64,
) -> Result<Vec<PathBuf>, FigureError> {
    let cells: Vec<MapCell> = report.map_cells();
    let title = format!(
        "Cramér-Rao floor on the start (x0, y0), one trial, profile {} rev {} (ours, simulator): pooled X {:.4} mm, Y {:.4} mm",
        report.profile, report.profile_revision, report.pooled_mm[0], report.pooled_mm[1]
    );
    error_map(stem, &title, &cells, cell_mm)
}
