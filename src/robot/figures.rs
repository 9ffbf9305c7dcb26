//! The paper's Figure 4 (force-manipulability ellipses over the workspace) and a
//! colour map of Yoshikawa's w, for the exact Jacobian and for the paper's
//! averaged-arm approximation, as SVG and PNG.

use super::kinematics::{self, AssemblyMode, Geometry, WorkingMode};
use super::manipulability::{self, Manipulability};
use crate::fsio::{self, FileError};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Which Jacobian a figure uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JacobianModel {
    /// The exact parallel Jacobian J = A^-1 B.
    Exact,
    /// The paper's average of the two serial-arm Jacobians (an approximation that
    /// is exactly singular on x = 0; for comparison only).
    PaperAverage,
}

impl JacobianModel {
    fn title(self) -> &'static str {
        match self {
            JacobianModel::Exact => "exact J = A\u{207b}\u{b9}B",
            JacobianModel::PaperAverage => "paper's approximation J = (J_R + J_L)/2",
        }
    }

    fn file_suffix(self) -> &'static str {
        match self {
            JacobianModel::Exact => "",
            JacobianModel::PaperAverage => "_paper_approx",
        }
    }
}

/// Options of the Figure 4 set. Defaults: the paper's window x -0.30..0.30 m,
/// y -0.40..-0.10 m, ellipses every 25 mm, w map cells of 4 mm, elbows out,
/// assembly mode minus.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure4Options {
    /// x window (m).
    pub x_range: (f64, f64),
    /// y window (m).
    pub y_range: (f64, f64),
    /// Spacing of the ellipse grid (m).
    pub ellipse_step: f64,
    /// Cell size of the w colour map (m).
    pub map_step: f64,
    /// Working mode used for the inverse kinematics.
    pub working_mode: WorkingMode,
    /// Only poses in this assembly mode count as reachable (the robot cannot change
    /// assembly mode without crossing a parallel singularity).
    pub assembly_mode: AssemblyMode,
    /// Image size in pixels (PNG; the SVG uses the same user units).
    pub size: (u32, u32),
}

impl Default for Figure4Options {
    fn default() -> Self {
        Figure4Options {
            x_range: (-0.30, 0.30),
            y_range: (-0.40, -0.10),
            ellipse_step: 0.025,
            map_step: 0.004,
            working_mode: WorkingMode::ELBOWS_OUT,
            assembly_mode: AssemblyMode::Minus,
            size: (1280, 760),
        }
    }
}

/// Errors writing the figures.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// Writing or reading a file failed.
    #[error(transparent)]
    File(#[from] FileError),
    /// plotters failed while drawing.
    #[error("drawing {figure}: {message}")]
    Draw { figure: String, message: String },
    /// The options are unusable.
    #[error("invalid figure option {name} = {value}")]
    InvalidOption { name: &'static str, value: f64 },
}

/// One pose of a sampled grid; `m` is `None` where the pose is unreachable in the
/// chosen working mode, in the other assembly mode, or exactly singular.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// Position (m).
    pub p: [f64; 2],
    /// The manipulability there, if the pose is valid.
    pub m: Option<Manipulability>,
}

/// Manipulability at `p` with the chosen Jacobian, or `None` if the pose is not a
/// valid pose of the robot.
pub fn sample(
    g: &Geometry,
    p: [f64; 2],
    model: JacobianModel,
    mode: WorkingMode,
    assembly: AssemblyMode,
) -> Sample {
    let m = kinematics::inverse(g, p, mode)
        .ok()
        .filter(|q| AssemblyMode::of(q) == assembly)
        .and_then(|q| match model {
            JacobianModel::Exact => manipulability::at_joints(g, &q).ok(),
            JacobianModel::PaperAverage => Some(manipulability::paper_at_joints(g, &q)),
        });
    Sample { p, m }
}

/// Grid values lo, lo + step, ..., up to hi (inclusive within half a step).
fn axis(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let n = ((hi - lo) / step + 0.5).floor() as usize;
    (0..=n).map(|i| lo + step * i as f64).collect()
}

/// The paper's training grid (mm): X +180..-180, Y -380..-240, 20 mm steps.
pub fn train_grid_mm() -> Vec<(f64, f64)> {
    grid_mm(180.0, -380.0, 19, 8)
}

/// The paper's test grid (mm): X +170..-170, Y -370..-250, 20 mm steps.
pub fn test_grid_mm() -> Vec<(f64, f64)> {
    grid_mm(170.0, -370.0, 18, 7)
}

fn grid_mm(x0: f64, y0: f64, nx: usize, ny: usize) -> Vec<(f64, f64)> {
    let mut v = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            v.push((x0 - 20.0 * i as f64, y0 + 20.0 * j as f64));
        }
    }
    v
}

/// Writes the four figures (ellipses and w map, exact and paper approximation) as
/// SVG and PNG into `dir`; returns the paths written.
pub fn write_figure4(
    g: &Geometry,
    opts: &Figure4Options,
    dir: &Path,
) -> Result<Vec<PathBuf>, FigureError> {
    for (name, value) in [
        ("ellipse_step", opts.ellipse_step),
        ("map_step", opts.map_step),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(FigureError::InvalidOption { name, value });
        }
    }
    if !(opts.x_range.0 < opts.x_range.1 && opts.y_range.0 < opts.y_range.1) {
        return Err(FigureError::InvalidOption {
            name: "range",
            value: f64::NAN,
        });
    }
    crate::plot::register_font();
    let mut written = Vec::new();
    for model in [JacobianModel::Exact, JacobianModel::PaperAverage] {
        let map = MapData::new(g, opts, model);
        let ell = EllipseFigure {
            g,
            opts,
            model,
            map: &map,
        };
        written.extend(save(
            &ell,
            dir,
            &format!("fig4_force_ellipses{}", model.file_suffix()),
            opts.size,
        )?);
        let wmap = WMapFigure {
            g,
            opts,
            model,
            map: &map,
        };
        written.extend(save(
            &wmap,
            dir,
            &format!("manipulability_map{}", model.file_suffix()),
            opts.size,
        )?);
    }
    Ok(written)
}

/// The fine grid of w values shared by both figures of one model.
struct MapData {
    xs: Vec<f64>,
    ys: Vec<f64>,
    /// Row-major (ys.len(), xs.len()).
    w: Vec<Option<f64>>,
    /// Colour-scale maximum: the 98th percentile of w (the exact w grows without
    /// bound near the parallel singularity, so the maximum would wash out the map).
    w_hi: f64,
}

impl MapData {
    fn new(g: &Geometry, o: &Figure4Options, model: JacobianModel) -> Self {
        let s = o.map_step;
        // Cell centres, so the cells tile the window exactly.
        let xs: Vec<f64> = axis(o.x_range.0 + 0.5 * s, o.x_range.1 - 0.5 * s, s);
        let ys: Vec<f64> = axis(o.y_range.0 + 0.5 * s, o.y_range.1 - 0.5 * s, s);
        let mut w = Vec::with_capacity(xs.len() * ys.len());
        for &y in &ys {
            for &x in &xs {
                w.push(
                    sample(g, [x, y], model, o.working_mode, o.assembly_mode)
                        .m
                        .map(|m| m.w),
                );
            }
        }
        let mut vals: Vec<f64> = w.iter().flatten().copied().collect();
        vals.sort_by(f64::total_cmp);
        let w_hi = vals
            .get((vals.len() as f64 * 0.98) as usize)
            .or(vals.last())
            .copied()
            .unwrap_or(1.0)
            .max(1e-12);
        MapData { xs, ys, w, w_hi }
    }
}

trait Figure {
    fn name(&self) -> String;
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

fn draw_err<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// Renders `fig` to `dir/name.svg` and `dir/name.png`, both written atomically.
fn save<F: Figure>(
    fig: &F,
    dir: &Path,
    name: &str,
    size: (u32, u32),
) -> Result<Vec<PathBuf>, FigureError> {
    let err = |message: String| FigureError::Draw {
        figure: fig.name(),
        message,
    };
    let svg_path = dir.join(format!("{name}.svg"));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        fig.draw(&root).map_err(err)?;
        root.present().map_err(|e| err(draw_err(e)))?;
    }
    fsio::write_atomic(&svg_path, svg.as_bytes())?;

    // plotters encodes PNG only when writing to a path, so render to a temporary
    // file beside the target, then move its bytes into place atomically.
    let png_path = dir.join(format!("{name}.png"));
    let tmp = dir.join(format!(".{name}.render.{}.png", std::process::id()));
    let rendered = (|| {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        fig.draw(&root)?;
        root.present().map_err(draw_err)
    })();
    let bytes = rendered.map_err(err).and_then(|()| Ok(fsio::read(&tmp)?));
    let _ = std::fs::remove_file(&tmp);
    fsio::write_atomic(&png_path, &bytes?)?;
    Ok(vec![svg_path, png_path])
}

const UNREACHABLE: RGBColor = RGBColor(226, 226, 226);
const TRAIN: RGBColor = RGBColor(20, 60, 160);
const TEST: RGBColor = RGBColor(215, 40, 30);
const ELLIPSE: RGBColor = RGBColor(0, 120, 110);
const CLIPPED: RGBColor = RGBColor(230, 130, 0);

/// Viridis (matplotlib's perceptually uniform map), linear between 9 of its
/// stops; `t` is clamped to [0, 1].
fn viridis(t: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let f = t * (STOPS.len() - 1) as f64;
    let i = (f.floor() as usize).min(STOPS.len() - 2);
    let u = f - i as f64;
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * u).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn links_label(g: &Geometry) -> String {
    format!(
        "L1..L6 = {:.3}, {:.3}, {:.3}, {:.3}, {:.3}, {:.3} m",
        g.l1, g.l2, g.l3, g.l4, g.l5, g.l6
    )
}

/// Axes in millimetres over the figure window, with a light mesh.
fn build_chart<'a, DB: DrawingBackend + 'a>(
    area: &'a DrawingArea<DB, Shift>,
    o: &Figure4Options,
    caption: &str,
) -> Result<Chart<'a, DB>, String> {
    let mm = |v: f64| v * 1000.0;
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (crate::plot::FONT, 22))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(62)
        .build_cartesian_2d(
            mm(o.x_range.0)..mm(o.x_range.1),
            mm(o.y_range.0)..mm(o.y_range.1),
        )
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("x (mm)")
        .y_desc("y (mm)")
        .label_style((crate::plot::FONT, 15))
        .axis_desc_style((crate::plot::FONT, 17))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(205, 205, 205))
        .x_labels(13)
        .y_labels(7)
        .draw()
        .map_err(draw_err)?;
    Ok(chart)
}

/// Grey cells where the pose is not a valid pose of the robot.
fn draw_unreachable<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    map: &MapData,
    step: f64,
) -> Result<(), String> {
    let h = 500.0 * step;
    let cells = map.ys.iter().enumerate().flat_map(|(r, &y)| {
        map.xs.iter().enumerate().filter_map(move |(c, &x)| {
            map.w[r * map.xs.len() + c].is_none().then(|| {
                let (x, y) = (x * 1000.0, y * 1000.0);
                Rectangle::new([(x - h, y - h), (x + h, y + h)], UNREACHABLE.filled())
            })
        })
    });
    chart
        .draw_series(cells)
        .map_err(draw_err)?
        .label("not a pose of this working/assembly mode")
        .legend(|(x, y)| Rectangle::new([(x - 6, y - 6), (x + 6, y + 6)], UNREACHABLE.filled()));
    Ok(())
}

/// Train grid as filled dots, test grid as crosses.
fn draw_grids<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>) -> Result<(), String> {
    chart
        .draw_series(
            train_grid_mm()
                .into_iter()
                .map(|p| Circle::new(p, 2.5, TRAIN.filled())),
        )
        .map_err(draw_err)?
        .label("train grid (152 positions, 20 mm)")
        .legend(|(x, y)| Circle::new((x, y), 3, TRAIN.filled()));
    chart
        .draw_series(
            test_grid_mm()
                .into_iter()
                .map(|p| Cross::new(p, 3, TEST.stroke_width(2))),
        )
        .map_err(draw_err)?
        .label("test grid (126 positions, 20 mm)")
        .legend(|(x, y)| Cross::new((x, y), 4, TEST.stroke_width(2)));
    Ok(())
}

fn draw_legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(150, 150, 150))
        .label_font((crate::plot::FONT, 15))
        .draw()
        .map_err(draw_err)
}

struct EllipseFigure<'a> {
    g: &'a Geometry,
    opts: &'a Figure4Options,
    model: JacobianModel,
    map: &'a MapData,
}

impl Figure for EllipseFigure<'_> {
    fn name(&self) -> String {
        format!("force-manipulability ellipses ({})", self.model.title())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let o = self.opts;
        root.fill(&WHITE).map_err(draw_err)?;
        let caption = format!(
            "Force-manipulability ellipses, {}; {}",
            self.model.title(),
            links_label(self.g)
        );
        let mut chart = build_chart(root, o, &caption)?;
        draw_unreachable(&mut chart, self.map, o.map_step)?;

        let samples: Vec<Sample> = axis(o.y_range.0, o.y_range.1, o.ellipse_step)
            .into_iter()
            .flat_map(|y| {
                axis(o.x_range.0, o.x_range.1, o.ellipse_step)
                    .into_iter()
                    .map(move |x| [x, y])
            })
            .map(|p| sample(self.g, p, self.model, o.working_mode, o.assembly_mode))
            .collect();
        // One scale for every ellipse (in pixels per N/(N m)): the median major
        // semi-axis fills 42 % of the grid spacing. Ellipses that would reach past
        // 95 % of the spacing (near a serial singularity, where 1/sigma_2 -> inf) are
        // shrunk to fit and drawn in another colour, so none hides its neighbours.
        let area = chart.plotting_area();
        let (px_w, _) = area.dim_in_pixel();
        let px_per_m = px_w as f64 / (o.x_range.1 - o.x_range.0);
        let spacing_px = o.ellipse_step * px_per_m;
        let mut majors: Vec<f64> = samples
            .iter()
            .filter_map(|s| s.m.and_then(|m| m.force))
            .map(|f| f.major)
            .collect();
        majors.sort_by(f64::total_cmp);
        let median = majors.get(majors.len() / 2).copied().unwrap_or(1.0);
        let scale = 0.42 * spacing_px / median;
        let cap = 0.95 * spacing_px;

        let pixel = area.strip_coord_spec();
        let mut normal = Vec::new();
        let mut clipped = Vec::new();
        for s in &samples {
            let Some(f) = s.m.and_then(|m| m.force) else {
                continue;
            };
            let centre = area.map_coordinate(&(s.p[0] * 1000.0, s.p[1] * 1000.0));
            let (mut a, mut b) = (f.major * scale, f.minor * scale);
            let shrink = a > cap || !a.is_finite();
            if shrink {
                b *= cap / a;
                a = cap;
            }
            // Screen y points down, so the angle flips sign.
            let (sn, cs) = (-f.angle).sin_cos();
            let (ox, oy) = area.get_base_pixel();
            let pts: Vec<(i32, i32)> = (0..48)
                .map(|k| {
                    let t = 2.0 * std::f64::consts::PI * k as f64 / 48.0;
                    let (u, v) = (a * t.cos(), b * t.sin());
                    (
                        centre.0 - ox + (cs * u - sn * v).round() as i32,
                        centre.1 - oy + (sn * u + cs * v).round() as i32,
                    )
                })
                .collect();
            if shrink {
                clipped.push(pts);
            } else {
                normal.push(pts);
            }
        }
        for (set, colour) in [(&normal, ELLIPSE), (&clipped, CLIPPED)] {
            for pts in set {
                pixel
                    .draw(&Polygon::new(pts.clone(), colour.mix(0.25).filled()))
                    .map_err(draw_err)?;
                let mut closed = pts.clone();
                closed.push(pts[0]);
                pixel
                    .draw(&PathElement::new(closed, colour.stroke_width(1)))
                    .map_err(draw_err)?;
            }
        }
        // Legend entries for the two ellipse kinds (empty series carry the labels).
        let ref_value = (median * 10.0).round() / 10.0;
        let ref_mm = ref_value * scale / px_per_m * 1000.0;
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(draw_err)?
            .label(format!("force ellipse, semi-axes 1/\u{3c3}\u{1d62}: {ref_value:.1} N/(N\u{b7}m) drawn as {ref_mm:.1} mm"))
            .legend(|(x, y)| Circle::new((x, y), 6, ELLIPSE.stroke_width(2)));
        if !clipped.is_empty() {
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(draw_err)?
                .label("shrunk to fit (near a singularity)")
                .legend(|(x, y)| Circle::new((x, y), 6, CLIPPED.stroke_width(2)));
        }
        draw_grids(&mut chart)?;
        draw_legend(&mut chart)
    }
}

struct WMapFigure<'a> {
    g: &'a Geometry,
    opts: &'a Figure4Options,
    model: JacobianModel,
    map: &'a MapData,
}

impl Figure for WMapFigure<'_> {
    fn name(&self) -> String {
        format!("manipulability map ({})", self.model.title())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let o = self.opts;
        let map = self.map;
        root.fill(&WHITE).map_err(draw_err)?;
        let (w_px, _) = root.dim_in_pixel();
        let (main, bar) = root.split_horizontally(w_px.saturating_sub(130));
        let caption = format!(
            "Yoshikawa manipulability w = |det J|, {}; {}",
            self.model.title(),
            links_label(self.g)
        );
        let mut chart = build_chart(&main, o, &caption)?;
        let h = 500.0 * o.map_step;
        let hi = map.w_hi;
        let cells = map.ys.iter().enumerate().flat_map(|(r, &y)| {
            map.xs.iter().enumerate().filter_map(move |(c, &x)| {
                map.w[r * map.xs.len() + c].map(|w| {
                    let (x, y) = (x * 1000.0, y * 1000.0);
                    // A hair of overlap so anti-aliased cell edges leave no seams.
                    Rectangle::new(
                        [(x - h * 1.02, y - h * 1.02), (x + h * 1.02, y + h * 1.02)],
                        viridis(w / hi).filled(),
                    )
                })
            })
        });
        chart.draw_series(cells).map_err(draw_err)?;
        draw_unreachable(&mut chart, map, o.map_step)?;
        draw_grids(&mut chart)?;
        draw_legend(&mut chart)?;

        // Colour bar.
        let mut cb = ChartBuilder::on(&bar)
            .margin_top(60)
            .margin_bottom(60)
            .margin_right(10)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..1.0, 0.0..hi)
            .map_err(draw_err)?;
        cb.configure_mesh()
            .disable_x_mesh()
            .disable_x_axis()
            .disable_y_mesh()
            .y_desc("w (m\u{b2}/rad\u{b2})")
            .label_style((crate::plot::FONT, 14))
            .axis_desc_style((crate::plot::FONT, 16))
            .y_label_formatter(&|v| format!("{v:.3}"))
            .draw()
            .map_err(draw_err)?;
        let n = 200;
        cb.draw_series((0..n).map(|i| {
            let (a, b) = (hi * i as f64 / n as f64, hi * (i + 1) as f64 / n as f64);
            Rectangle::new([(0.0, a), (1.0, b)], viridis(0.5 * (a + b) / hi).filled())
        }))
        .map_err(draw_err)?;
        // The exact w grows without bound at the parallel singularity; say so.
        bar.draw(&Text::new(
            "\u{2265} 98th pct",
            (8, 40),
            (crate::plot::FONT, 13).into_font(),
        ))
        .map_err(draw_err)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_have_the_paper_sizes_and_are_disjoint() {
        let (tr, te) = (train_grid_mm(), test_grid_mm());
        assert_eq!((tr.len(), te.len()), (152, 126));
        assert!(tr.contains(&(180.0, -380.0)) && tr.contains(&(-180.0, -240.0)));
        assert!(te.contains(&(170.0, -370.0)) && te.contains(&(-170.0, -250.0)));
        assert!(te.iter().all(|p| !tr.contains(p)));
    }

    #[test]
    fn every_grid_position_is_a_valid_pose() {
        let g = Geometry::paper();
        for (x, y) in train_grid_mm().into_iter().chain(test_grid_mm()) {
            let s = sample(
                &g,
                [x / 1000.0, y / 1000.0],
                JacobianModel::Exact,
                WorkingMode::ELBOWS_OUT,
                AssemblyMode::Minus,
            );
            assert!(
                s.m.is_some_and(|m| m.w > 0.0 && m.force.is_some()),
                "({x}, {y})"
            );
        }
    }
}
