//! The paper's Figure 4 (force-manipulability ellipses over the workspace) and a
//! colour map of Yoshikawa's w, for the exact Jacobian and for the paper's
//! averaged-arm approximation, as SVG and PNG.

use crate::fsio;
use crate::plot::FigureError;
use crate::robot::kinematics::{self, AssemblyMode, Geometry, WorkingMode};
use crate::robot::manipulability::{self, Manipulability};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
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
/// y -0.40..-0.10 m, ellipses every 30 mm, w map cells of 4 mm, elbows out,
/// assembly mode minus.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Figure4Options {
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
            ellipse_step: 0.03,
            map_step: 0.004,
            working_mode: WorkingMode::ELBOWS_OUT,
            assembly_mode: AssemblyMode::Minus,
            size: (1280, 760),
        }
    }
}

/// Most ellipses and map cells a figure may have.
const MAX_ELLIPSES: f64 = 1e4;
const MAX_MAP_CELLS: f64 = 4e6;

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
pub(crate) fn train_grid_mm() -> Vec<(f64, f64)> {
    grid_mm(180.0, -380.0, 19, 8)
}

/// The paper's test grid (mm): X +170..-170, Y -370..-250, 20 mm steps.
pub(crate) fn test_grid_mm() -> Vec<(f64, f64)> {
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
pub(crate) fn write_figure4(
    g: &Geometry,
    opts: &Figure4Options,
    dir: &Path,
) -> Result<Vec<PathBuf>, FigureError> {
    let (xr, yr) = (
        opts.x_range.1 - opts.x_range.0,
        opts.y_range.1 - opts.y_range.0,
    );
    if !(xr.is_finite() && yr.is_finite() && xr > 0.0 && yr > 0.0) {
        let reason = "the window must have finite, increasing x and y ranges";
        return Err(FigureError::InvalidOption {
            name: "range",
            value: xr.min(yr),
            reason,
        });
    }
    // Bounds keep a typo (1e-9 for 1e-3) from allocating without end.
    for (name, value, max_cells) in [
        ("ellipse_step", opts.ellipse_step, MAX_ELLIPSES),
        ("map_step", opts.map_step, MAX_MAP_CELLS),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(FigureError::InvalidOption {
                name,
                value,
                reason: "must be positive and finite (m)",
            });
        }
        if (xr / value + 1.0) * (yr / value + 1.0) > max_cells {
            let reason = "too fine for the window (more than 10^4 ellipses or 4 10^6 map cells)";
            return Err(FigureError::InvalidOption {
                name,
                value,
                reason,
            });
        }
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
    /// Top of the colour scale: the largest w, unless it exceeds 1.5 times the
    /// 98th percentile (w is unbounded near a parallel singularity), in which case
    /// the 98th percentile and the scale saturates.
    w_hi: f64,
    /// Whether some cells exceed `w_hi`.
    saturated: bool,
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
        let max = vals.last().copied().unwrap_or(1.0).max(1e-12);
        let p98 = vals
            .get((vals.len() as f64 * 0.98) as usize)
            .copied()
            .unwrap_or(max)
            .max(1e-12);
        let (w_hi, saturated) = if max <= 1.5 * p98 {
            (max, false)
        } else {
            (p98, true)
        };
        MapData {
            xs,
            ys,
            w,
            w_hi,
            saturated,
        }
    }
}

impl MapData {
    /// Marching squares over the cell-centre grid: the segments where w crosses
    /// `level`, in metres. Squares with an invalid corner are skipped; a saddle
    /// (four crossings) joins them in edge order.
    fn iso_segments(&self, level: f64) -> Vec<[[f64; 2]; 2]> {
        let (nx, ny) = (self.xs.len(), self.ys.len());
        let mut out = Vec::new();
        for r in 0..ny.saturating_sub(1) {
            for c in 0..nx.saturating_sub(1) {
                let corner = |dr: usize, dc: usize| {
                    self.w[(r + dr) * nx + c + dc].map(|w| ([self.xs[c + dc], self.ys[r + dr]], w))
                };
                let (Some(a), Some(b), Some(d), Some(e)) =
                    (corner(0, 0), corner(0, 1), corner(1, 1), corner(1, 0))
                else {
                    continue;
                };
                let mut pts = Vec::with_capacity(4);
                for (p, q) in [(a, b), (b, d), (d, e), (e, a)] {
                    if (p.1 - level) * (q.1 - level) < 0.0 {
                        let t = (level - p.1) / (q.1 - p.1);
                        pts.push([
                            p.0[0] + t * (q.0[0] - p.0[0]),
                            p.0[1] + t * (q.0[1] - p.0[1]),
                        ]);
                    }
                }
                for pair in pts.chunks_exact(2) {
                    out.push([pair[0], pair[1]]);
                }
            }
        }
        out
    }
}

/// A round step near `v`: 1, 2 or 5 times a power of ten.
fn nice_step(v: f64) -> f64 {
    if !(v.is_finite() && v > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(v.log10().floor());
    let m = v / p;
    let k = if m < 1.5 {
        1.0
    } else if m < 3.5 {
        2.0
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    };
    // Round to the step's own decimals so it prints cleanly.
    let decimals = (-(k * p).log10().floor()).max(0.0) as i32;
    let f = 10f64.powi(decimals);
    (k * p * f).round() / f
}

trait Figure {
    fn name(&self) -> String;
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

fn draw_err<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// Renders `fig` to `dir/name.svg` and `dir/name.png`, both written atomically.
fn save<F: Figure>(fig: &F, dir: &Path, name: &str) -> Result<Vec<PathBuf>, FigureError> {
    let err = |message: String| FigureError::Draw {
        figure: fig.name(),
        message,
    };
    let size = fig.size();
    let svg_path = dir.join(format!("{name}.svg"));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        fig.draw(&root).map_err(err)?;
        root.present().map_err(|e| err(draw_err(e)))?;
    }
    fsio::write_atomic(&svg_path, svg.as_bytes())?;

    let png_path = dir.join(format!("{name}.png"));
    crate::plot::write_png_atomic(&png_path, |tmp| {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        fig.draw(&root)?;
        root.present().map_err(draw_err)
    })
    .map_err(|e| err(e.to_string()))?;
    Ok(vec![svg_path, png_path])
}

const UNREACHABLE: RGBColor = RGBColor(222, 222, 222);
const TRAIN: RGBColor = RGBColor(20, 60, 160);
const TEST: RGBColor = RGBColor(215, 40, 30);
const ELLIPSE: RGBColor = RGBColor(0, 120, 110);
const CLIPPED: RGBColor = RGBColor(230, 130, 0);

/// Heights of the title strip and the legend strip, width of the colour bar (px).
const TITLE_H: u32 = 38;
const LEGEND_H: u32 = 62;
const BAR_W: u32 = 140;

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
    crate::plot::colour_map(&STOPS, t, 1.0)
}

type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn mm(v: f64) -> f64 {
    v * 1000.0
}

/// The axes (millimetres) over the figure window, without the mesh.
fn chart_on<'a, DB: DrawingBackend + 'a>(
    area: &'a DrawingArea<DB, Shift>,
    o: &Figure4Options,
) -> Result<Chart<'a, DB>, String> {
    ChartBuilder::on(area)
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(64)
        .build_cartesian_2d(
            mm(o.x_range.0)..mm(o.x_range.1),
            mm(o.y_range.0)..mm(o.y_range.1),
        )
        .map_err(draw_err)
}

/// Figure size for a chart `main_w` pixels wide (plus `extra_w` beside it) whose
/// plotting area has equal x and y scales, so ellipses and angles are true. The
/// axes' overhead is measured on a throw-away chart.
fn equal_aspect_size(o: &Figure4Options, main_w: u32, extra_w: u32) -> (u32, u32) {
    let probe = 1000u32;
    let mut sink = String::new();
    let (ow, oh) = {
        let area = SVGBackend::with_string(&mut sink, (probe, probe)).into_drawing_area();
        let dims = chart_on(&area, o).map(|c| c.plotting_area().dim_in_pixel());
        match dims {
            Ok((pw, ph)) => (probe.saturating_sub(pw), probe.saturating_sub(ph)),
            Err(_) => (90, 80),
        }
    };
    let plot_w = main_w.saturating_sub(ow).max(100) as f64;
    let plot_h = plot_w * (o.y_range.1 - o.y_range.0) / (o.x_range.1 - o.x_range.0);
    (
        main_w + extra_w,
        TITLE_H + oh + plot_h.round() as u32 + LEGEND_H,
    )
}

/// A pixel-addressed drawing area.
type Area<DB> = DrawingArea<DB, Shift>;

/// Splits the root into title strip, chart area and legend strip, and writes the
/// title.
fn frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<(Area<DB>, Area<DB>), String> {
    root.fill(&WHITE).map_err(draw_err)?;
    let (_, h) = root.dim_in_pixel();
    let (top, rest) = root.split_vertically(TITLE_H);
    let (body, legend) = rest.split_vertically(h.saturating_sub(TITLE_H + LEGEND_H));
    let (w, _) = top.dim_in_pixel();
    let style = TextStyle::from((crate::plot::FONT, 22).into_font())
        .pos(Pos::new(HPos::Center, VPos::Center))
        .color(&BLACK);
    top.draw(&Text::new(
        title.to_string(),
        (w as i32 / 2, TITLE_H as i32 / 2 + 2),
        style,
    ))
    .map_err(draw_err)?;
    Ok((body, legend))
}

fn draw_mesh<DB: DrawingBackend>(chart: &mut Chart<'_, DB>) -> Result<(), String> {
    chart
        .configure_mesh()
        .x_desc("x (mm)")
        .y_desc("y (mm)")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style((crate::plot::FONT, 15))
        .axis_desc_style((crate::plot::FONT, 17))
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(200, 200, 200))
        .x_labels(13)
        .y_labels(7)
        .draw()
        .map_err(draw_err)
}

/// A legend symbol.
enum Sym {
    Block(RGBColor),
    Dot(RGBColor),
    X(RGBColor),
    Ring(RGBColor),
    /// A line sample on a mid-grey swatch (for white contour lines).
    Line(RGBColor),
}

/// Draws legend entries left to right in the bottom strip, wrapping to a second
/// row when the first is full.
fn draw_legend_strip<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(Sym, String)],
) -> Result<(), String> {
    let font = TextStyle::from((crate::plot::FONT, 15).into_font());
    let (w, _) = area.dim_in_pixel();
    let (mut x, mut y) = (76i32, 14i32);
    for (sym, text) in entries {
        let (tw, _) = area.estimate_text_size(text, &font).map_err(draw_err)?;
        let need = 22 + tw as i32 + 26;
        if x + need > w as i32 - 10 && x > 76 {
            x = 76;
            y += 24;
        }
        let c = (x + 7, y);
        match sym {
            Sym::Block(col) => area.draw(&Rectangle::new(
                [(c.0 - 7, c.1 - 7), (c.0 + 7, c.1 + 7)],
                col.filled(),
            )),
            Sym::Dot(col) => area.draw(&Circle::new(c, 3, col.filled())),
            Sym::X(col) => area.draw(&Cross::new(c, 4, col.stroke_width(2))),
            Sym::Line(col) => {
                area.draw(&Rectangle::new(
                    [(c.0 - 8, c.1 - 7), (c.0 + 8, c.1 + 7)],
                    viridis(0.45).filled(),
                ))
                .map_err(draw_err)?;
                area.draw(&PathElement::new(
                    vec![(c.0 - 8, c.1), (c.0 + 8, c.1)],
                    col.stroke_width(2),
                ))
            }
            Sym::Ring(col) => {
                area.draw(&Circle::new(c, 7, col.mix(0.25).filled()))
                    .map_err(draw_err)?;
                area.draw(&Circle::new(c, 7, col.stroke_width(1)))
            }
        }
        .map_err(draw_err)?;
        let style = font.clone().pos(Pos::new(HPos::Left, VPos::Center));
        area.draw(&Text::new(text.clone(), (x + 22, y), style))
            .map_err(draw_err)?;
        x += need;
    }
    Ok(())
}

fn geometry_entry(g: &Geometry, o: &Figure4Options) -> (Sym, String) {
    (
        Sym::Block(WHITE),
        format!(
            "L1..L6 = {}, {}, {}, {}, {}, {} m; working mode {}, assembly mode {}",
            g.l1, g.l2, g.l3, g.l4, g.l5, g.l6, o.working_mode, o.assembly_mode
        ),
    )
}

fn grid_entries() -> [(Sym, String); 2] {
    [
        (Sym::Dot(TRAIN), "train grid (152 positions)".to_string()),
        (Sym::X(TEST), "test grid (126 positions)".to_string()),
    ]
}

/// Grey cells where the pose is not a valid pose of the robot.
fn draw_unreachable<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    map: &MapData,
    step: f64,
) -> Result<(), String> {
    let h = 0.5 * mm(step);
    let cells = map.ys.iter().enumerate().flat_map(|(r, &y)| {
        map.xs
            .iter()
            .enumerate()
            .filter(move |&(c, _)| map.w[r * map.xs.len() + c].is_none())
            .map(move |(_, &x)| {
                let (x, y) = (mm(x), mm(y));
                Rectangle::new([(x - h, y - h), (x + h, y + h)], UNREACHABLE.filled())
            })
    });
    chart.draw_series(cells).map_err(draw_err)?;
    Ok(())
}

/// Train grid as filled dots, test grid as crosses.
fn draw_grids<DB: DrawingBackend>(chart: &mut Chart<'_, DB>) -> Result<(), String> {
    chart
        .draw_series(
            train_grid_mm()
                .into_iter()
                .map(|p| Circle::new(p, 2.5, TRAIN.filled())),
        )
        .map_err(draw_err)?;
    chart
        .draw_series(
            test_grid_mm()
                .into_iter()
                .map(|p| Cross::new(p, 3, TEST.stroke_width(2))),
        )
        .map_err(draw_err)?;
    Ok(())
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

    fn size(&self) -> (u32, u32) {
        equal_aspect_size(self.opts, self.opts.size.0, 0)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let o = self.opts;
        let title = format!("Force-manipulability ellipses, {}", self.model.title());
        let (body, legend) = frame(root, &title)?;
        let mut chart = chart_on(&body, o)?;
        draw_mesh(&mut chart)?;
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
        // One scale for every ellipse (pixels per N/(N m)): the median major
        // semi-axis spans 36 % of the grid spacing. An ellipse whose major semi-axis
        // would pass half the spacing (near a serial singularity 1/sigma_2 -> inf)
        // is shrunk to exactly half and drawn in another colour, so none hides its
        // neighbours.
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
        let scale = 0.36 * spacing_px / median;
        let cap = 0.5 * spacing_px;

        let pixel = area.strip_coord_spec();
        let (ox, oy) = area.get_base_pixel();
        let mut normal = Vec::new();
        let mut clipped = Vec::new();
        for s in &samples {
            let Some(f) = s.m.and_then(|m| m.force) else {
                continue;
            };
            let centre = area.map_coordinate(&(mm(s.p[0]), mm(s.p[1])));
            let (mut a, mut b) = (f.major * scale, f.minor * scale);
            let shrink = a > cap || !a.is_finite();
            if shrink {
                b = if a.is_finite() { b * cap / a } else { 0.0 };
                a = cap;
            }
            // Screen y points down, so the angle flips sign.
            let (sn, cs) = (-f.angle).sin_cos();
            let pts: Vec<(i32, i32)> = (0..=48)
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
                    .draw(&Polygon::new(pts.clone(), colour.mix(0.22).filled()))
                    .map_err(draw_err)?;
                pixel
                    .draw(&PathElement::new(pts.clone(), colour.stroke_width(1)))
                    .map_err(draw_err)?;
            }
        }
        draw_grids(&mut chart)?;

        let ref_text = significant(median);
        let ref_value: f64 = ref_text.parse().unwrap_or(median);
        let ref_mm = ref_value * scale / px_per_m * 1000.0;
        let mut entries = vec![(
            Sym::Ring(ELLIPSE),
            format!("force ellipse, semi-axes 1/\u{3c3}: {ref_text} N/(N\u{b7}m) drawn as {ref_mm:.1} mm"),
        )];
        if !clipped.is_empty() {
            entries.push((
                Sym::Ring(CLIPPED),
                "shrunk to fit (near a singularity)".to_string(),
            ));
        }
        entries.push((
            Sym::Block(UNREACHABLE),
            "unreachable in this working/assembly mode".to_string(),
        ));
        entries.extend(grid_entries());
        entries.push(geometry_entry(self.g, o));
        draw_legend_strip(&legend, &entries)
    }
}

/// `v` to two significant digits, as text (for a legend's reference length).
fn significant(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return "1".to_string();
    }
    let decimals = (1.0 - v.log10().floor()).max(0.0) as usize;
    format!("{v:.decimals$}")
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

    fn size(&self) -> (u32, u32) {
        equal_aspect_size(self.opts, self.opts.size.0.saturating_sub(BAR_W), BAR_W)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let o = self.opts;
        let map = self.map;
        let title = format!(
            "Yoshikawa manipulability w = |det J|, {}",
            self.model.title()
        );
        let (body, legend) = frame(root, &title)?;
        let (w_px, _) = body.dim_in_pixel();
        let (main, bar) = body.split_horizontally(w_px.saturating_sub(BAR_W));
        let mut chart = chart_on(&main, o)?;
        draw_mesh(&mut chart)?;
        let h = 0.5 * mm(o.map_step);
        let hi = map.w_hi;
        let cells = map.ys.iter().enumerate().flat_map(|(r, &y)| {
            map.xs.iter().enumerate().filter_map(move |(c, &x)| {
                map.w[r * map.xs.len() + c].map(|w| {
                    let (x, y) = (mm(x), mm(y));
                    // A hair of overlap so anti-aliased cell edges leave no seams.
                    Rectangle::new(
                        [(x - h * 1.05, y - h * 1.05), (x + h * 1.05, y + h * 1.05)],
                        viridis(w / hi).filled(),
                    )
                })
            })
        });
        chart.draw_series(cells).map_err(draw_err)?;
        let level_step = nice_step(hi / 6.0);
        let levels: Vec<f64> = (1..)
            .map(|k| k as f64 * level_step)
            .take_while(|&l| l < hi)
            .collect();
        let segments: Vec<_> = levels.iter().flat_map(|&l| map.iso_segments(l)).collect();
        chart
            .draw_series(segments.into_iter().map(|[a, b]| {
                PathElement::new(
                    vec![(mm(a[0]), mm(a[1])), (mm(b[0]), mm(b[1]))],
                    WHITE.mix(0.85).stroke_width(1),
                )
            }))
            .map_err(draw_err)?;
        draw_unreachable(&mut chart, map, o.map_step)?;
        draw_grids(&mut chart)?;

        // Colour bar, aligned with the plotting area (same top margin, and the
        // bottom margin plus the x label area).
        let mut cb = ChartBuilder::on(&bar)
            .margin_top(12)
            .margin_bottom(12 + 50)
            .margin_left(18)
            .margin_right(8)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..1.0, 0.0..hi)
            .map_err(draw_err)?;
        let unit = if self.model == JacobianModel::Exact {
            "w (m\u{b2}/rad\u{b2})"
        } else {
            "w (paper approx.)"
        };
        cb.configure_mesh()
            .disable_x_mesh()
            .disable_x_axis()
            .disable_y_mesh()
            .y_desc(unit)
            .y_labels(8)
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

        let mut entries = vec![(
            Sym::Block(UNREACHABLE),
            "unreachable in this working/assembly mode".to_string(),
        )];
        entries.extend(grid_entries());
        entries.push((
            Sym::Line(WHITE),
            format!("iso-w lines every {level_step} m\u{b2}/rad\u{b2}"),
        ));
        if map.saturated {
            entries.push((
                Sym::Block(viridis(1.0)),
                format!("w \u{2265} {hi:.3} (98th percentile)"),
            ));
        }
        entries.push(geometry_entry(self.g, o));
        draw_legend_strip(&legend, &entries)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso_lines_of_a_plane_are_straight_and_in_place() {
        // w = x on a 3x3 grid: the 0.5 level is the vertical line x = 0.5.
        let xs = vec![0.0, 1.0, 2.0];
        let ys = vec![0.0, 1.0, 2.0];
        let w = (0..9).map(|i| Some(xs[i % 3])).collect();
        let map = MapData {
            xs,
            ys,
            w,
            w_hi: 2.0,
            saturated: false,
        };
        let segs = map.iso_segments(0.5);
        assert_eq!(segs.len(), 2);
        assert!(segs.iter().flatten().all(|p| (p[0] - 0.5).abs() < 1e-15));
        assert_eq!(nice_step(0.0055), 0.005);
        assert_eq!(nice_step(0.0021), 0.002);
    }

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
