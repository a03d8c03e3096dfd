//! What every plot of the project shares (feature `plot`): a system font for
//! the text, and the bitmap written as a PNG atomically.

use std::path::Path;

use plotters::style::FontStyle;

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
