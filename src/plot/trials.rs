//! A figure of a few trials: force and encoder signals over time, and the paths of
//! the end-effector on the workspace over the grid points.

use crate::data::store::Dataset;
use crate::plot::{register_font, FigureError, FONT};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// Up to five trials spread over the data set (the first trial of positions spread
/// over the grid), for a representative figure.
pub(crate) fn default_picks(ds: &Dataset) -> Vec<usize> {
    let firsts: Vec<usize> = ds
        .trials
        .iter()
        .enumerate()
        .filter(|(_, t)| t.meta.trial_index == 0)
        .map(|(i, _)| i)
        .collect();
    if firsts.is_empty() {
        return (0..ds.trials.len().min(5)).collect();
    }
    let n = firsts.len();
    let m = n.min(5);
    // Evenly spaced in grid order plus a growing offset, so that on a row-major grid
    // the picks walk diagonally (different x and y) instead of down one column.
    let mut picks: Vec<usize> = (0..m)
        .map(|k| firsts[(k * n / m + 3 * k).min(n - 1)])
        .collect();
    picks.dedup();
    picks
}

/// Draws trials `picks` of `ds` to `path` (PNG, or SVG if the name ends in .svg).
pub(crate) fn plot_trials(ds: &Dataset, picks: &[usize], path: &Path) -> Result<(), FigureError> {
    if picks.is_empty() {
        return Err(FigureError::NoTrials);
    }
    for &i in picks {
        if i >= ds.trials.len() {
            return Err(FigureError::NoSuchTrial {
                index: i,
                len: ds.trials.len(),
            });
        }
    }
    register_font();
    let size = (1500, 1000);
    let err = |message: String| FigureError::Backend {
        path: path.display().to_string(),
        message,
    };
    // Both formats are written atomically: SVG into a string, PNG through a
    // temporary file.
    if path.extension().is_some_and(|e| e == "svg") {
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
            draw(&root, ds, picks).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))?;
        }
        crate::fsio::write_atomic(path, svg.as_bytes()).map_err(|e| err(e.to_string()))
    } else {
        crate::plot::write_png_atomic(path, |tmp| {
            let root = BitMapBackend::new(tmp, size).into_drawing_area();
            draw(&root, ds, picks)?;
            root.present().map_err(|e| e.to_string())
        })
        .map_err(|e| err(e.to_string()))
    }
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

type Series<'a> = (&'a str, Vec<Vec<(f64, f64)>>);

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series<'_>],
    labels: &[String],
) -> Result<(), String> {
    let all = || series.iter().flat_map(|(_, s)| s.iter().flatten());
    let (x0, x1) = range(all().map(|p| p.0));
    let (y0, y1) = range(all().map(|p| p.1));
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .label_style((FONT, 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for (si, (_, per_trial)) in series.iter().enumerate() {
        for (k, pts) in per_trial.iter().enumerate() {
            let c = Palette99::pick(k).to_rgba();
            let style = if si == 0 {
                c.stroke_width(2)
            } else {
                c.mix(0.6).stroke_width(1)
            };
            let s = chart
                .draw_series(LineSeries::new(pts.iter().copied(), style))
                .map_err(|e| e.to_string())?;
            if si == 0 {
                let label = labels.get(k).cloned().unwrap_or_default();
                s.label(label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            }
        }
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    ds: &Dataset,
    picks: &[usize],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let trials: Vec<_> = picks.iter().map(|&i| &ds.trials[i]).collect();
    let labels: Vec<String> = trials
        .iter()
        .map(|t| {
            let stop = if t.meta.stopped { ", stopped" } else { "" };
            format!(
                "({:.0}, {:.0}) mm #{}{stop}",
                t.meta.grid_x_mm, t.meta.grid_y_mm, t.meta.trial_index
            )
        })
        .collect();
    let (top, bottom) = root.split_vertically(500);
    let (a, b) = top.split_horizontally(750);
    let (c, d) = bottom.split_horizontally(750);
    let sig = |f: &dyn Fn(&crate::data::trial::RawTrial) -> (&[f64], f64)| -> Vec<Vec<(f64, f64)>> {
        trials
            .iter()
            .map(|t| {
                let (v, scale) = f(t);
                t.time
                    .iter()
                    .zip(v)
                    .map(|(&ti, &vi)| (ti, vi * scale))
                    .collect()
            })
            .collect()
    };
    panel(
        &a,
        "Force sensor (thick Fx, thin Fy)",
        "time (s)",
        "force (N)",
        &[
            ("Fx", sig(&|t| (&t.fx, 1.0))),
            ("Fy", sig(&|t| (&t.fy, 1.0))),
        ],
        &labels,
    )?;
    panel(
        &b,
        "Relative encoders at the link (thick enc1, thin enc2)",
        "time (s)",
        "angle change (mrad)",
        &[
            ("enc1", sig(&|t| (&t.enc1, 1e3))),
            ("enc2", sig(&|t| (&t.enc2, 1e3))),
        ],
        &labels,
    )?;
    let rel = |f: &dyn Fn(&crate::data::trial::RawTrial) -> &[f64]| -> Vec<Vec<(f64, f64)>> {
        trials
            .iter()
            .map(|t| {
                let v = f(t);
                let v0 = v.first().copied().unwrap_or(0.0);
                t.time
                    .iter()
                    .zip(v)
                    .map(|(&ti, &vi)| (ti, vi - v0))
                    .collect()
            })
            .collect()
    };
    panel(
        &c,
        "Displacement from the start (thick x, thin y)",
        "time (s)",
        "displacement (mm)",
        &[("x", rel(&|t| &t.x)), ("y", rel(&|t| &t.y))],
        &labels,
    )?;
    // Workspace: all grid points of the data set in grey, the paths in colour.
    let paths: Vec<Vec<(f64, f64)>> = trials
        .iter()
        .map(|t| t.x.iter().zip(&t.y).map(|(&x, &y)| (x, y)).collect())
        .collect();
    let grid_pts: Vec<(f64, f64)> = ds
        .trials
        .iter()
        .map(|t| (t.meta.grid_x_mm, t.meta.grid_y_mm))
        .collect();
    let (x0, x1) = range(
        grid_pts
            .iter()
            .map(|p| p.0)
            .chain(paths.iter().flatten().map(|p| p.0)),
    );
    let (y0, y1) = range(
        grid_pts
            .iter()
            .map(|p| p.1)
            .chain(paths.iter().flatten().map(|p| p.1)),
    );
    let mut chart = ChartBuilder::on(&d)
        .caption("End-effector paths on the workspace", (FONT, 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((x0 - 10.0)..(x1 + 10.0), (y0 - 10.0)..(y1 + 10.0))
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("x (mm)")
        .y_desc("y (mm)")
        .label_style((FONT, 14))
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(
            grid_pts
                .iter()
                .map(|&p| Circle::new(p, 2, RGBColor(170, 170, 170).filled())),
        )
        .map_err(|e| e.to_string())?;
    for (k, pts) in paths.iter().enumerate() {
        let col = Palette99::pick(k).to_rgba();
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(3)))
            .map_err(|e| e.to_string())?;
        if let Some(&p0) = pts.first() {
            chart
                .draw_series(std::iter::once(Circle::new(p0, 4, col.filled())))
                .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}
