//! Figures: the training-loss curve, the paper's Figures 6-8 (predicted and
//! measured X(t), Y(t) at one test position) and an error map over the test
//! grid. Each figure is written as SVG and PNG (same drawing code, two
//! backends), through `fsio::write_atomic`.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::{register_font, FigureError, FONT};
use crate::stats::MapCell;

fn draw_err<E: std::fmt::Debug>(figure: &str) -> impl Fn(E) -> FigureError + '_ {
    move |e| FigureError::Draw {
        figure: figure.to_string(),
        message: format!("{e:?}"),
    }
}

/// Renders `$draw(&root)` into `$stem.svg` and `$stem.png`; returns both paths.
macro_rules! render {
    ($stem:expr, $size:expr, |$root:ident| $draw:expr) => {{
        let stem: &Path = $stem;
        let size: (u32, u32) = $size;
        let name = stem.display().to_string();
        register_font();
        let svg_path = stem.with_extension("svg");
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
            root.fill(&WHITE).map_err(draw_err(&name))?;
            let $root = &root;
            $draw?;
            root.present().map_err(draw_err(&name))?;
        }
        crate::fsio::write_atomic(&svg_path, svg.as_bytes())?;
        let png_path = stem.with_extension("png");
        crate::plot::write_png_atomic(&png_path, |tmp| {
            let root = BitMapBackend::new(tmp, size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| format!("{e:?}"))?;
            let $root = &root;
            $draw.map_err(|e| e.to_string())?;
            root.present().map_err(|e| format!("{e:?}"))
        })
        .map_err(|e| FigureError::Draw {
            figure: name.clone(),
            message: e.to_string(),
        })?;
        Ok::<Vec<PathBuf>, FigureError>(vec![svg_path, png_path])
    }};
}

fn font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().into()
}

/// The training loss (mean MSE on z-scored targets) per epoch.
/// `series` holds (label, per-epoch losses), e.g. one per feature set.
pub(crate) fn loss_curve(
    stem: &Path,
    title: &str,
    series: &[(String, Vec<f64>)],
) -> Result<Vec<PathBuf>, FigureError> {
    let name = stem.display().to_string();
    let all: Vec<f64> = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    if all.is_empty() {
        return Err(FigureError::Empty { figure: name });
    }
    let lo = 0.0;
    let hi = all.iter().copied().fold(0.0, f64::max) * 1.1;
    let epochs = series
        .iter()
        .map(|(_, v)| v.len())
        .max()
        .unwrap_or(1)
        .max(2);
    render!(stem, (800, 500), |root| draw_loss(
        root, &name, title, series, epochs, lo, hi
    ))
}

#[allow(clippy::too_many_arguments)]
fn draw_loss<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    name: &str,
    title: &str,
    series: &[(String, Vec<f64>)],
    epochs: usize,
    lo: f64,
    hi: f64,
) -> Result<(), FigureError> {
    let mut chart = ChartBuilder::on(root)
        .caption(title, font(22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(1f64..epochs as f64, lo..hi)
        .map_err(draw_err(name))?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc("training loss (MSE, z-scored)")
        .label_style(font(14))
        .axis_desc_style(font(16))
        .draw()
        .map_err(draw_err(name))?;
    for (i, (label, v)) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                v.iter().enumerate().map(|(e, &l)| ((e + 1) as f64, l)),
                color.stroke_width(2),
            ))
            .map_err(draw_err(name))?
            .label(label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart
            .draw_series(
                v.iter()
                    .enumerate()
                    .map(|(e, &l)| Circle::new(((e + 1) as f64, l), 3, color.filled())),
            )
            .map_err(draw_err(name))?;
    }
    chart
        .configure_series_labels()
        .label_font(font(14))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(draw_err(name))?;
    Ok(())
}

/// One test sequence: predicted and measured X(t) (top) and Y(t) (bottom), mm,
/// against the sample index of the resampled sequence. `pred`, `measured`:
/// (T, 2) interleaved X, Y.
pub(crate) fn trace_figure(
    stem: &Path,
    title: &str,
    pred: &[f64],
    measured: &[f64],
) -> Result<Vec<PathBuf>, FigureError> {
    let name = stem.display().to_string();
    if pred.len() < 4 || pred.len() != measured.len() {
        return Err(FigureError::Empty { figure: name });
    }
    render!(stem, (900, 700), |root| draw_trace(
        root, &name, title, pred, measured
    ))
}

fn draw_trace<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    name: &str,
    title: &str,
    pred: &[f64],
    measured: &[f64],
) -> Result<(), FigureError> {
    let t = pred.len() / 2;
    let (top, body) = root.split_vertically(40);
    top.draw(&Text::new(title.to_string(), (20, 10), font(20)))
        .map_err(draw_err(name))?;
    let panels = body.split_evenly((2, 1));
    for (axis, panel) in panels.iter().enumerate() {
        let p: Vec<f64> = pred.iter().skip(axis).step_by(2).copied().collect();
        let m: Vec<f64> = measured.iter().skip(axis).step_by(2).copied().collect();
        let lo = p.iter().chain(&m).copied().fold(f64::INFINITY, f64::min);
        let hi = p
            .iter()
            .chain(&m)
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let pad = ((hi - lo) * 0.08).max(0.5);
        let label = if axis == 0 { "X (mm)" } else { "Y (mm)" };
        let mut chart = ChartBuilder::on(panel)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..(t - 1) as f64, (lo - pad)..(hi + pad))
            .map_err(draw_err(name))?;
        chart
            .configure_mesh()
            .x_desc("sample (of the resampled sequence)")
            .y_desc(label)
            .label_style(font(14))
            .axis_desc_style(font(16))
            .draw()
            .map_err(draw_err(name))?;
        let blue = RGBColor(31, 119, 180);
        let orange = RGBColor(230, 85, 13);
        chart
            .draw_series(LineSeries::new(
                m.iter().enumerate().map(|(i, &v)| (i as f64, v)),
                blue.stroke_width(3),
            ))
            .map_err(draw_err(name))?
            .label("measured (simulator reference)")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(3))
            });
        chart
            .draw_series(DashedLineSeries::new(
                p.iter().enumerate().map(|(i, &v)| (i as f64, v)),
                8,
                4,
                orange.stroke_width(2),
            ))
            .map_err(draw_err(name))?
            .label("predicted")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], orange.stroke_width(2))
            });
        chart
            .configure_series_labels()
            .label_font(font(14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(draw_err(name))?;
    }
    Ok(())
}

/// Viridis (matplotlib's default map) through 8 stops, h in [0, 1].
fn viridis(h: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 8] = [
        (68, 1, 84),
        (70, 50, 127),
        (54, 92, 141),
        (39, 127, 143),
        (31, 162, 136),
        (74, 194, 110),
        (160, 219, 57),
        (254, 232, 37),
    ];
    crate::plot::colour_map(&STOPS, h, 0.0)
}

/// Per-position RMSE over the test grid: X (left) and Y (right) panels, one
/// square per grid point coloured on a shared scale and labelled with its value.
/// `cell_mm` is the grid spacing (20 mm for the paper's grids); positions off
/// such a grid (seeded or listed test positions) are drawn as dots.
pub fn error_map(
    stem: &Path,
    title: &str,
    cells: &[MapCell],
    cell_mm: f64,
) -> Result<Vec<PathBuf>, FigureError> {
    let name = stem.display().to_string();
    if cells.is_empty() {
        return Err(FigureError::Empty { figure: name });
    }
    let half = cell_mm / 2.0;
    let xs = cells.iter().map(|c| c.grid_x_mm);
    let x_lo = xs.clone().fold(f64::INFINITY, f64::min) - half;
    let x_hi = xs.fold(f64::NEG_INFINITY, f64::max) + half;
    let ys = cells.iter().map(|c| c.grid_y_mm);
    let y_lo = ys.clone().fold(f64::INFINITY, f64::min) - half;
    let y_hi = ys.fold(f64::NEG_INFINITY, f64::max) + half;
    let vmax = cells
        .iter()
        .flat_map(|c| [c.rmse_x_mm, c.rmse_y_mm])
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-9);
    let range = (x_lo, x_hi, y_lo, y_hi, vmax, half);
    render!(stem, (1300, 560), |root| draw_map(
        root, &name, title, cells, range
    ))
}

fn draw_map<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    name: &str,
    title: &str,
    cells: &[MapCell],
    range: (f64, f64, f64, f64, f64, f64),
) -> Result<(), FigureError> {
    let (x_lo, x_hi, y_lo, y_hi, vmax, half) = range;
    // On a grid of spacing 2 half from the lowest point, or scattered.
    let on_grid = |v: f64, lo: f64| {
        let k = (v - lo - half) / (2.0 * half);
        (k - k.round()).abs() < 1e-6
    };
    let scattered = cells
        .iter()
        .any(|c| !on_grid(c.grid_x_mm, x_lo) || !on_grid(c.grid_y_mm, y_lo));
    // One decimal for maps in mm; more for small values (the floor's map).
    let dec = (1.0 - vmax.log10()).ceil().clamp(1.0, 6.0) as usize;
    let (top, body) = root.split_vertically(40);
    top.draw(&Text::new(
        format!(
            "{title} (colour scale 0 to {vmax:.prec$} mm)",
            prec = dec + 1
        ),
        (20, 10),
        font(20),
    ))
    .map_err(draw_err(name))?;
    let (maps, bar) = body.split_horizontally(body.dim_in_pixel().0 as i32 - 90);
    let panels = maps.split_evenly((1, 2));
    for (axis, panel) in panels.iter().enumerate() {
        let mut chart = ChartBuilder::on(panel)
            .caption(
                if axis == 0 {
                    "RMSE X per test position (mm)"
                } else {
                    "RMSE Y per test position (mm)"
                },
                font(16),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)
            .map_err(draw_err(name))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (mm)")
            .y_desc("y (mm)")
            .label_style(font(12))
            .axis_desc_style(font(14))
            .draw()
            .map_err(draw_err(name))?;
        if scattered {
            // Positions off a grid (`simulate --test-positions`): a dot each,
            // squares would overlap.
            chart
                .draw_series(cells.iter().map(|c| {
                    let v = if axis == 0 { c.rmse_x_mm } else { c.rmse_y_mm };
                    Circle::new((c.grid_x_mm, c.grid_y_mm), 5, viridis(v / vmax).filled())
                }))
                .map_err(draw_err(name))?;
            continue;
        }
        chart
            .draw_series(cells.iter().map(|c| {
                let v = if axis == 0 { c.rmse_x_mm } else { c.rmse_y_mm };
                Rectangle::new(
                    [
                        (c.grid_x_mm - half, c.grid_y_mm - half),
                        (c.grid_x_mm + half, c.grid_y_mm + half),
                    ],
                    viridis(v / vmax).filled(),
                )
            }))
            .map_err(draw_err(name))?;
        if cells.len() <= 200 {
            chart
                .draw_series(cells.iter().map(|c| {
                    let v = if axis == 0 { c.rmse_x_mm } else { c.rmse_y_mm };
                    let color: &'static RGBColor = if v / vmax > 0.6 { &BLACK } else { &WHITE };
                    Text::new(
                        format!("{v:.dec$}"),
                        (c.grid_x_mm - half * 0.6, c.grid_y_mm + half * 0.3),
                        font(11).color(color),
                    )
                }))
                .map_err(draw_err(name))?;
        }
    }
    let mut chart = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(50)
        .margin_right(10)
        .y_label_area_size(45)
        .build_cartesian_2d(0f64..1.0, 0f64..vmax)
        .map_err(draw_err(name))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .label_style(font(12))
        .draw()
        .map_err(draw_err(name))?;
    let steps = 64;
    chart
        .draw_series((0..steps).map(|i| {
            let (a, b) = (i as f64 / steps as f64, (i + 1) as f64 / steps as f64);
            Rectangle::new(
                [(0.0, a * vmax), (1.0, b * vmax)],
                viridis((a + b) / 2.0).filled(),
            )
        }))
        .map_err(draw_err(name))?;
    Ok(())
}

/// Heat maps of a payload x torque sweep: one panel per `(title, values)` in
/// `panels` (values payload-major, `None` drawn as a grey "n/a" cell), laid
/// out four to a row, every cell labelled with its value; panels whose title
/// ends with the same axis letter share a colour scale (0 to the largest X or
/// Y value).
pub(crate) fn condition_heat_maps(
    stem: &Path,
    title: &str,
    payloads_kg: &[f64],
    torques_nm: &[f64],
    panels: &[(String, Vec<Option<f64>>)],
) -> Result<Vec<PathBuf>, FigureError> {
    let name = stem.display().to_string();
    let cells = payloads_kg.len() * torques_nm.len();
    if panels.is_empty() || cells == 0 || panels.iter().any(|(_, v)| v.len() != cells) {
        return Err(FigureError::Empty { figure: name });
    }
    let cols = 4usize;
    let rows = panels.len().div_ceil(cols);
    let size = (320 * cols as u32 + 20, 300 * rows as u32 + 50);
    render!(stem, size, |root| draw_heat_maps(
        root,
        &name,
        title,
        (payloads_kg, torques_nm),
        panels,
        cols
    ))
}

/// The label of the tick at `v`: the value of cell `v` when `v` is a cell
/// centre (an integer), else none.
fn tick(values: &[f64], v: f64) -> String {
    let i = v.round();
    if (v - i).abs() > 1e-6 || i < 0.0 {
        return String::new();
    }
    values
        .get(i as usize)
        .map_or(String::new(), |x| format!("{x}"))
}

fn draw_heat_maps<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    name: &str,
    title: &str,
    (payloads, torques): (&[f64], &[f64]),
    panels: &[(String, Vec<Option<f64>>)],
    cols: usize,
) -> Result<(), FigureError> {
    let (top, body) = root.split_vertically(40);
    top.draw(&Text::new(title.to_string(), (20, 10), font(18)))
        .map_err(draw_err(name))?;
    let rows = panels.len().div_ceil(cols);
    let areas = body.split_evenly((rows, cols));
    let vmax = |axis: char| {
        panels
            .iter()
            .filter(|(t, _)| t.ends_with(axis))
            .flat_map(|(_, v)| v.iter().flatten().copied())
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max)
            .max(1e-9)
    };
    let (nt, np) = (torques.len(), payloads.len());
    for ((t, values), area) in panels.iter().zip(areas.iter()) {
        let scale = vmax(t.chars().last().unwrap_or('X'));
        let mut chart = ChartBuilder::on(area)
            .caption(
                if scale < 0.01 {
                    format!("{t} (0-{scale:.1e} mm)")
                } else {
                    format!("{t} (0-{scale:.2} mm)")
                },
                font(14),
            )
            .margin(8)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(-0.5f64..nt as f64 - 0.5, -0.5f64..np as f64 - 0.5)
            .map_err(draw_err(name))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(nt)
            .y_labels(np)
            .x_label_formatter(&|v| tick(torques, *v))
            .y_label_formatter(&|v| tick(payloads, *v))
            .x_desc("torque (N m)")
            .y_desc("payload (kg)")
            .label_style(font(11))
            .axis_desc_style(font(12))
            .draw()
            .map_err(draw_err(name))?;
        // Cell k is centred on (torque index, payload index).
        let at = |k: usize| ((k % nt) as f64 - 0.5, (k / nt) as f64 - 0.5);
        chart
            .draw_series(values.iter().enumerate().map(|(k, v)| {
                let (x, y) = at(k);
                let color = v.map_or(RGBColor(200, 200, 200), |v| viridis(v / scale));
                Rectangle::new([(x, y), (x + 1.0, y + 1.0)], color.filled())
            }))
            .map_err(draw_err(name))?;
        chart
            .draw_series(values.iter().enumerate().map(|(k, v)| {
                let (x, y) = at(k);
                let (text, dark) = match v {
                    Some(v) if v.abs() < 0.01 => (format!("{v:.1e}"), v / scale > 0.6),
                    Some(v) => (format!("{v:.2}"), v / scale > 0.6),
                    None => ("n/a".to_string(), true),
                };
                let color: &'static RGBColor = if dark { &BLACK } else { &WHITE };
                Text::new(text, (x + 0.3, y + 0.6), font(13).color(color))
            }))
            .map_err(draw_err(name))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viridis_ends_and_clamps() {
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(254, 232, 37));
        assert_eq!(viridis(7.0), viridis(1.0));
        assert_eq!(viridis(f64::NAN), viridis(0.0));
    }

    #[test]
    fn figures_are_written_as_svg_and_png() {
        let dir = tempfile::tempdir().unwrap();
        let losses = vec![("12 inputs".to_string(), vec![1.0, 0.5, 0.3])];
        let files = loss_curve(&dir.path().join("loss"), "loss", &losses).unwrap();
        assert_eq!(files.len(), 2);
        for f in &files {
            assert!(std::fs::metadata(f).unwrap().len() > 1000, "{f:?}");
        }
        let pred: Vec<f64> = (0..20).map(|i| i as f64).collect();
        let meas: Vec<f64> = (0..20).map(|i| i as f64 + 0.5).collect();
        trace_figure(&dir.path().join("trace"), "trace", &pred, &meas).unwrap();
        let cells = vec![
            MapCell {
                grid_x_mm: 10.0,
                grid_y_mm: -310.0,
                rmse_x_mm: 1.0,
                rmse_y_mm: 2.0,
                sequences: 1,
            },
            MapCell {
                grid_x_mm: 30.0,
                grid_y_mm: -310.0,
                rmse_x_mm: 3.0,
                rmse_y_mm: 0.5,
                sequences: 1,
            },
        ];
        error_map(&dir.path().join("map"), "map", &cells, 20.0).unwrap();
        let names: std::collections::BTreeSet<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        let want: std::collections::BTreeSet<String> = [
            "loss.png",
            "loss.svg",
            "map.png",
            "map.svg",
            "trace.png",
            "trace.svg",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        assert_eq!(names, want, "no temporaries are left behind");
        assert!(matches!(
            loss_curve(&dir.path().join("x"), "x", &[]),
            Err(FigureError::Empty { .. })
        ));
    }
}
