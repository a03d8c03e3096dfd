//! What every plot of the project shares (feature `plot`): a system font for
//! the text, the figure drawn on a white bitmap and written as a PNG
//! atomically, and the legend's style.

use std::path::Path;

use plotters::chart::{ChartContext, SeriesLabelPosition};
use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::{BitMapBackend, Color, DrawingArea, DrawingBackend, IntoDrawingArea};
use plotters::style::{FontStyle, BLACK, WHITE};

use crate::error::{Error, Result};

const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers a system font as `sans-serif` once; false when none is found (plots
/// are then drawn without text).
pub fn ensure_font() -> bool {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FONT.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// What a figure's drawing returns: any plotters error, named once by [`draw_png`].
pub type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

/// Draws a figure of `w x h` pixels and writes it as a PNG at `path`
/// (atomically): the white bitmap, the font, the present and the write that
/// every plot needs, around `draw`, which gets the drawing area and whether a
/// font was found (without one, plots are drawn without text).
pub fn draw_png(
    w: u32,
    h: u32,
    path: &Path,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>, bool) -> DrawResult,
) -> Result<()> {
    let failed = |e: &dyn std::fmt::Display| Error::Config(format!("plot {}: {e}", path.display()));
    let mut buf = vec![0u8; (w as usize) * (h as usize) * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| failed(&e))?;
        draw(&root, ensure_font()).map_err(|e| failed(&e))?;
        root.present().map_err(|e| failed(&e))?;
    }
    write_png(buf, w, h, path)
}

/// Draws the chart's legend (its series labels) at `position`, on a white,
/// slightly transparent box with a black border, as every figure here does.
pub fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Writes an RGB bitmap of `w x h` pixels as a PNG at `path` (atomically).
pub fn write_png(rgb: Vec<u8>, w: u32, h: u32, path: &Path) -> Result<()> {
    let img = image::RgbImage::from_raw(w, h, rgb)
        .ok_or_else(|| Error::Config(format!("plot buffer is not {w}x{h} RGB")))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| Error::Config(format!("PNG encoding: {e}")))?;
    crate::shared::io::write_atomic(path, &png)
}

/// The Okabe-Ito palette, which colour-blind readers can tell apart, in the
/// order plots use it for categories: blue, orange, bluish green, vermillion,
/// reddish purple, sky blue, yellow, black.
pub use crate::world::render::OKABE_ITO;

/// The `i`-th category colour (the palette repeats).
pub fn category_colour(i: usize) -> (u8, u8, u8) {
    OKABE_ITO[i % OKABE_ITO.len()]
}
