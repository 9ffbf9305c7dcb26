//! Every figure the tool draws, in one place, and their shared set-up: plotters
//! draws text with the DejaVu Sans font that ships in `fixtures/fonts/` (compiled
//! in), so figures need no system fonts.
//!
//! - [`robot`]: the paper's Figure 4 (manipulability ellipses, the w map).
//! - [`trials`]: a few simulated trials (signals and paths).
//! - [`eval`]: loss curves, Figures 6-8, the error map over the test grid.
//! - [`floor`]: the information floor's per-position map.

pub mod eval;
pub mod floor;
pub mod robot;
pub mod trials;

use std::path::{Path, PathBuf};
use std::sync::Once;

/// The font family name every figure uses.
pub(crate) const FONT: &str = "sans-serif";

static REGISTER: Once = Once::new();

/// Registers the bundled font with plotters; call before drawing any text.
pub(crate) fn register_font() {
    REGISTER.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../fixtures/fonts/DejaVuSans.ttf");
        // The bytes are a valid TrueType font compiled into the binary, so the
        // only failure is a plotters bug; figures then lack text but still draw.
        let _ = plotters::style::register_font(FONT, plotters::style::FontStyle::Normal, bytes);
    });
}

/// The colour at `t` in [0, 1] of the map through `stops` (evenly spaced,
/// linear between them, each channel rounded); `t` is clamped to [0, 1] and a
/// non-finite `t` takes `not_finite`.
pub(crate) fn colour_map(
    stops: &[(u8, u8, u8)],
    t: f64,
    not_finite: f64,
) -> plotters::style::RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        not_finite
    };
    let f = t * (stops.len() - 1) as f64;
    let i = (f.floor() as usize).min(stops.len() - 2);
    let u = f - i as f64;
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * u).round() as u8;
    let (a, b) = (stops[i], stops[i + 1]);
    plotters::style::RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// A figure that could not be drawn or written (every figure of [`crate::plot`]).
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// plotters failed while drawing.
    #[error("drawing {figure}: {message}")]
    Draw { figure: String, message: String },
    /// Writing or reading a file failed.
    #[error(transparent)]
    File(#[from] crate::fsio::FileError),
    /// A figure with no data.
    #[error("{figure}: nothing to plot")]
    Empty { figure: String },
    /// The figure options are unusable.
    #[error("invalid figure option {name} = {value}: {reason}")]
    InvalidOption {
        name: &'static str,
        value: f64,
        reason: &'static str,
    },
    /// A requested trial index is not in the data set.
    #[error("trial {index} requested, the data set has {len} trials")]
    NoSuchTrial { index: usize, len: usize },
    /// No trials picked to draw.
    #[error("no trials to draw")]
    NoTrials,
    /// The drawing backend failed while writing `path`.
    #[error("{path}: {message}")]
    Backend { path: String, message: String },
    /// Rendering a PNG into its temporary file failed.
    #[error("{path}: drawing failed: {message}")]
    Png { path: PathBuf, message: String },
}

/// Writes a PNG atomically. plotters' bitmap backend encodes PNG only when it
/// writes a file itself, so `render(tmp)` draws into a temporary file beside
/// `path`, whose bytes then go into place through [`crate::fsio::write_atomic`].
pub(crate) fn write_png_atomic(
    path: &Path,
    render: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), FigureError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.render.{}.png", std::process::id()));
    let rendered = render(&tmp).map_err(|message| FigureError::Png {
        path: path.to_path_buf(),
        message,
    });
    let bytes = rendered.and_then(|()| Ok(crate::fsio::read(&tmp)?));
    let _ = std::fs::remove_file(&tmp);
    crate::fsio::write_atomic(path, &bytes?)?;
    Ok(())
}
