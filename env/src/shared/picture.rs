//! Colour pictures of goals and trajectories (feature `png`): panels, strokes
//! in [`OKABE_ITO`] order, side-by-side strips, and atomic PNG output.

use image::{Rgb, RgbImage};

use crate::world::geometry::Point;
use crate::world::render::{GoalImage, OKABE_ITO};

/// A grey image as an RGB picture scaled up by `scale` (ink dark on white).
pub fn to_rgb(img: &GoalImage, scale: u32) -> RgbImage {
    let side = img.size as u32 * scale;
    RgbImage::from_fn(side, side, |x, y| {
        let v = img.pixels[(y / scale) as usize * img.size + (x / scale) as usize];
        let g = (255.0 * (1.0 - v.clamp(0.0, 1.0))) as u8;
        Rgb([g, g, g])
    })
}

/// A square panel of `side` pixels: the goal image (ink dark on white) and,
/// when given, a trajectory drawn over the faded goal.
pub fn panel(goal: &GoalImage, side: u32, trajectory: Option<(&[Point], &[bool])>) -> RgbImage {
    let scale = side.div_ceil(goal.size as u32).max(1);
    let mut pic = to_rgb(goal, scale);
    if let Some((points, lifts)) = trajectory {
        pic.pixels_mut().for_each(|p| p.0.iter_mut().for_each(|c| *c = 255 - (255 - *c) / 3));
        draw_trajectory(&mut pic, points, lifts);
    }
    image::imageops::resize(&pic, side, side, image::imageops::FilterType::Triangle)
}

/// Panels side by side on white, 8 pixels apart.
pub fn side_by_side(panels: &[RgbImage]) -> RgbImage {
    let gap = 8;
    let h = panels.iter().map(|p| p.height()).max().unwrap_or(0);
    let w = panels.iter().map(|p| p.width()).sum::<u32>()
        + gap * (panels.len().saturating_sub(1) as u32);
    let mut out = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let mut x = 0;
    for p in panels {
        image::imageops::replace(&mut out, p, x as i64, 0);
        x += p.width() + gap;
    }
    out
}

/// Writes a picture as PNG, atomically.
pub fn save_png(pic: &RgbImage, path: &std::path::Path) -> crate::error::Result<()> {
    let mut bytes = Vec::new();
    pic.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).map_err(|e| {
        crate::error::Error::BadImage { path: path.display().to_string(), reason: e.to_string() }
    })?;
    crate::shared::io::write_atomic(path, &bytes)
}

/// The colour of stroke `k` of `n`: the first six colours of [`OKABE_ITO`] in
/// order (yellow and black are left out: too faint on white, or the goal's
/// ink), repeating after six strokes. `n` is kept for the callers' symmetry.
pub fn order_colour(k: usize, _n: usize) -> Rgb<u8> {
    let (r, g, b) = OKABE_ITO[k % 6];
    Rgb([r, g, b])
}

/// `order_colour(k, strokes)`, with a dot at each stroke start. Points are in
/// canvas coordinates; the picture covers the unit square.
pub fn draw_trajectory(pic: &mut RgbImage, points: &[Point], lifts: &[bool]) {
    let side = pic.width() as f32;
    let n_strokes = lifts.iter().filter(|&&l| l).count().max(1);
    let mut stroke = 0usize;
    for t in 0..points.len() {
        if lifts[t] {
            if t > 0 {
                stroke += 1;
            }
            let col = order_colour(stroke.min(n_strokes - 1), n_strokes);
            let p = points[t];
            disc(pic, p[0] * side, p[1] * side, side / 80.0 + 1.5, col);
        } else if t > 0 {
            let col = order_colour(stroke.min(n_strokes - 1), n_strokes);
            let (a, b) = (points[t - 1], points[t]);
            line(pic, a[0] * side, a[1] * side, b[0] * side, b[1] * side, side / 150.0 + 1.0, col);
        }
    }
}

pub(crate) fn disc(pic: &mut RgbImage, cx: f32, cy: f32, r: f32, col: Rgb<u8>) {
    line(pic, cx, cy, cx, cy, r, col);
}

pub(crate) fn line(pic: &mut RgbImage, ax: f32, ay: f32, bx: f32, by: f32, r: f32, col: Rgb<u8>) {
    let (w, h) = (pic.width() as i64, pic.height() as i64);
    let x0 = ((ax.min(bx) - r).floor() as i64).max(0);
    let y0 = ((ay.min(by) - r).floor() as i64).max(0);
    let x1 = ((ax.max(bx) + r).ceil() as i64).min(w);
    let y1 = ((ay.max(by) + r).ceil() as i64).min(h);
    let (dx, dy) = (bx - ax, by - ay);
    let len2 = dx * dx + dy * dy;
    for y in y0..y1 {
        for x in x0..x1 {
            let (cx, cy) = (x as f32 + 0.5, y as f32 + 0.5);
            let u = if len2 > 0.0 {
                (((cx - ax) * dx + (cy - ay) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (ex, ey) = (ax + u * dx - cx, ay + u * dy - cy);
            let a = (r + 0.5 - (ex * ex + ey * ey).sqrt()).clamp(0.0, 1.0);
            if a > 0.0 {
                let p = pic.get_pixel_mut(x as u32, y as u32);
                for k in 0..3 {
                    p.0[k] = (p.0[k] as f32 * (1.0 - a) + col.0[k] as f32 * a) as u8;
                }
            }
        }
    }
}
