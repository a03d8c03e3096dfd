//! Text on pictures: a title over each panel, a caption under the row and a
//! legend of the stroke colours, drawn with the public-domain 8x8 bitmap font
//! of `font8x8`, so every PNG reads the same on any machine, with no system
//! font needed.

use image::{Rgb, RgbImage};

use crate::shared::picture::{disc, line, order_colour};

/// Pixels per font pixel: glyphs are 16 pixels tall.
pub const TEXT_SCALE: u32 = 2;
const GLYPH: u32 = 8 * TEXT_SCALE;
const ROW: u32 = GLYPH + 10;
const MARGIN: u32 = 8;
const INK: Rgb<u8> = Rgb([0, 0, 0]);
const WHITE: Rgb<u8> = Rgb([255, 255, 255]);

/// Width in pixels of `text` at [`TEXT_SCALE`].
pub fn text_width(text: &str) -> u32 {
    text.chars().count() as u32 * GLYPH
}

/// Draws `text` with its top-left corner at `(x, y)`; characters outside ASCII
/// are drawn as `?`; what falls outside the picture is clipped.
pub fn draw_text(pic: &mut RgbImage, x: i64, y: i64, text: &str, colour: Rgb<u8>) {
    let s = TEXT_SCALE as i64;
    for (k, c) in text.chars().enumerate() {
        let code = if c.is_ascii() { c as usize } else { '?' as usize };
        let glyph = font8x8::legacy::BASIC_LEGACY[code];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 0 {
                    continue;
                }
                for dy in 0..s {
                    for dx in 0..s {
                        let px = x + (k as i64 * 8 + col) * s + dx;
                        let py = y + row as i64 * s + dy;
                        if px >= 0
                            && py >= 0
                            && (px as u32) < pic.width()
                            && (py as u32) < pic.height()
                        {
                            pic.put_pixel(px as u32, py as u32, colour);
                        }
                    }
                }
            }
        }
    }
}

/// Panels side by side, each under its title, then the caption lines (wrapped
/// at word boundaries to the width of the row), then a legend of the first `legend_strokes` stroke colours (none when 0; at most
/// six, the palette's length).
pub fn titled_row(
    panels: &[(RgbImage, &str)],
    caption: &[String],
    legend_strokes: usize,
) -> RgbImage {
    let gap = 8;
    let panel_h = panels.iter().map(|(p, _)| p.height()).max().unwrap_or(0);
    let panels_w = panels.iter().map(|(p, _)| p.width()).sum::<u32>()
        + gap * (panels.len().saturating_sub(1) as u32);
    let legend = legend_strokes.min(6);
    let legend_w = if legend > 0 { legend_width(legend) } else { 0 };
    let w = panels_w.max(legend_w).max(GLYPH * 16 + 2 * MARGIN);
    let caption: Vec<String> =
        caption.iter().flat_map(|c| wrap(c, ((w - 2 * MARGIN) / GLYPH) as usize)).collect();
    let rows = caption.len() as u32 + u32::from(legend > 0);
    let h = ROW + panel_h + rows * ROW + if rows > 0 { MARGIN } else { 0 };
    let mut out = RgbImage::from_pixel(w, h, WHITE);
    let mut x = 0;
    for (p, title) in panels {
        let tx = x as i64 + (p.width() as i64 - text_width(title) as i64).max(0) / 2;
        draw_text(&mut out, tx, 4, title, INK);
        image::imageops::replace(&mut out, p, x as i64, ROW as i64);
        x += p.width() + gap;
    }
    let mut y = ROW + panel_h + MARGIN;
    for c in &caption {
        draw_text(&mut out, MARGIN as i64, y as i64, c, INK);
        y += ROW;
    }
    if legend > 0 {
        draw_legend(&mut out, MARGIN as f32, y as f32, legend);
    }
    out
}

/// Splits `text` into lines of at most `width` characters at spaces (a word
/// longer than a line is cut).
fn wrap(text: &str, width: usize) -> Vec<String> {
    let width = width.max(1);
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let mut word: Vec<char> = word.chars().collect();
        while word.len() > width {
            if !line.is_empty() {
                lines.push(std::mem::take(&mut line));
            }
            lines.push(word.drain(..width).collect());
        }
        let word: String = word.into_iter().collect();
        if !line.is_empty() && line.chars().count() + 1 + word.chars().count() > width {
            lines.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(&word);
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

const LEGEND_INTRO: &str = "stroke order:";
const LEGEND_END: &str = "dot: stroke start";
const LEGEND_ITEM: u32 = 18 + 4 + GLYPH + 10;

fn legend_width(strokes: usize) -> u32 {
    text_width(LEGEND_INTRO)
        + MARGIN
        + strokes as u32 * LEGEND_ITEM
        + 14
        + text_width(LEGEND_END)
        + 2 * MARGIN
}

/// "stroke order: -1 -2 -3 ... (dot): stroke start", each in its stroke colour.
fn draw_legend(pic: &mut RgbImage, x0: f32, y: f32, strokes: usize) {
    let mid = y + GLYPH as f32 / 2.0;
    draw_text(pic, x0 as i64, y as i64, LEGEND_INTRO, INK);
    let mut x = x0 + (text_width(LEGEND_INTRO) + MARGIN) as f32;
    for k in 0..strokes {
        let col = order_colour(k, strokes);
        line(pic, x, mid, x + 18.0, mid, 2.0, col);
        draw_text(pic, (x + 22.0) as i64, y as i64, &format!("{}", k + 1), col);
        x += LEGEND_ITEM as f32;
    }
    disc(pic, x + 5.0, mid, 4.5, order_colour(0, strokes));
    draw_text(pic, (x + 14.0) as i64, y as i64, &LEGEND_END[3..], INK);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dark(pic: &RgbImage, y0: u32, y1: u32) -> usize {
        (y0..y1)
            .flat_map(|y| (0..pic.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| pic.get_pixel(x, y).0.iter().all(|&c| c < 100))
            .count()
    }

    #[test]
    fn titles_captions_and_legend_are_drawn_in_their_rows() {
        let panel = RgbImage::from_pixel(100, 100, WHITE);
        let pic =
            titled_row(&[(panel.clone(), "demo"), (panel, "goal")], &["distance 0.05".into()], 3);
        assert_eq!(pic.width(), legend_width(3).max(208).max(GLYPH * 16 + 2 * MARGIN));
        assert_eq!(pic.height(), ROW + 100 + 2 * ROW + MARGIN);
        assert!(dark(&pic, 0, ROW) > 50, "titles");
        assert_eq!(dark(&pic, ROW, ROW + 100), 0, "the white panels stay white");
        assert!(dark(&pic, ROW + 100, ROW + 100 + ROW + MARGIN) > 50, "caption");
        // The legend row holds the stroke colours.
        let orange = order_colour(1, 3);
        let legend_y = ROW + 100 + MARGIN + ROW;
        assert!((legend_y..pic.height())
            .any(|y| (0..pic.width()).any(|x| *pic.get_pixel(x, y) == orange)));
        // Long captions wrap at spaces to the row's width.
        assert_eq!(wrap("aa bb cc", 5), ["aa bb", "cc"]);
        assert_eq!(wrap("abcdefg h", 3), ["abc", "def", "g h"]);
        let wide =
            titled_row(&[(RgbImage::from_pixel(300, 50, WHITE), "x")], &["word ".repeat(40)], 0);
        assert!(
            wide.width() == 300 && wide.height() > ROW + 50 + 3 * ROW,
            "{}x{}",
            wide.width(),
            wide.height()
        );
        // Text is clipped, never out of bounds; non-ASCII becomes '?'.
        let mut small = RgbImage::from_pixel(10, 10, WHITE);
        draw_text(&mut small, -5, -5, "héllo", INK);
        assert_eq!(text_width("héllo"), 5 * GLYPH);
    }
}
