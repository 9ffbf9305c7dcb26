//! Shared set-up for figures: plotters draws text with the DejaVu Sans font that
//! ships in `fixtures/fonts/` (compiled in), so figures need no system fonts.

use std::sync::Once;

/// The font family name every figure uses.
pub const FONT: &str = "sans-serif";

static REGISTER: Once = Once::new();

/// Registers the bundled font with plotters; call before drawing any text.
pub fn register_font() {
    REGISTER.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../fixtures/fonts/DejaVuSans.ttf");
        // The bytes are a valid TrueType font compiled into the binary, so the
        // only failure is a plotters bug; figures then lack text but still draw.
        let _ = plotters::style::register_font(FONT, plotters::style::FontStyle::Normal, bytes);
    });
}
