//! Goal-image rendering: anti-aliased pen-down segments at S x S (ink = 1,
//! background = 0) and Gaussian image noise. Colour pictures of trajectories
//! are the `shared::picture` module's (feature `png`).
//!
//! A pixel's ink is its coverage by the pen: with `d` the distance (in pixels)
//! from the pixel centre to the nearest segment and `w` the pen width in pixels,
//! `ink = clamp(w / 2 + 0.5 - d, 0, 1)`, a one-pixel linear ramp at the edge. The
//! canvas is the unit square; ink outside it is clipped.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::world::geometry::Point;

/// The default goal-image side S.
pub const DEFAULT_IMAGE_SIZE: usize = 32;
/// The largest supported goal-image side.
pub const MAX_IMAGE_SIZE: usize = 105;
/// The default pen width in canvas units: 5.25 px of Omniglot's 105, the width
/// that best matches the official PNGs (mean ink IoU 0.91 over all 4840
/// drawings; `cargo run -p icrl-env --example iou_sweep` reproduces the sweep).
pub const DEFAULT_PEN_WIDTH: f32 = 0.05;

/// Omniglot's PNG pixel `(i, j)` is centred on motor coordinate `(i, -j)`, while
/// this renderer centres pixel `i` on `(i + 0.5) / S`: comparisons with the
/// official PNGs shift drawings by this much (half a pixel of 105) first.
pub const OMNIGLOT_PIXEL_CENTRE_OFFSET: f32 = 0.5 / 105.0;

/// A square grey image, row-major (y then x), values in `[0, 1]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalImage {
    /// The side S.
    pub size: usize,
    /// `size * size` values.
    pub pixels: Vec<f32>,
}

impl GoalImage {
    /// A blank image.
    pub fn blank(size: usize) -> Self {
        GoalImage { size, pixels: vec![0.0; size * size] }
    }
}

/// Renders pen-down segments (canvas coordinates) with anti-aliasing.
///
/// The pen width is `max(pen_width * size, 1)` pixels, so that thin strokes stay
/// visible at small sizes.
pub fn render_segments(
    segments: impl IntoIterator<Item = (Point, Point)>,
    size: usize,
    pen_width: f32,
) -> GoalImage {
    let mut img = GoalImage::blank(size);
    let s = size as f32;
    let half = (pen_width * s).max(1.0) * 0.5 + 0.5; // reach of the ramp, in pixels
    for (a, b) in segments {
        let (ax, ay, bx, by) = (a[0] * s, a[1] * s, b[0] * s, b[1] * s);
        let x0 = ((ax.min(bx) - half).floor().max(0.0)) as usize;
        let y0 = ((ay.min(by) - half).floor().max(0.0)) as usize;
        let x1 = ((ax.max(bx) + half).ceil().min(s)) as usize;
        let y1 = ((ay.max(by) + half).ceil().min(s)) as usize;
        let (dx, dy) = (bx - ax, by - ay);
        let len2 = dx * dx + dy * dy;
        for y in y0..y1 {
            let cy = y as f32 + 0.5;
            let row = &mut img.pixels[y * size..(y + 1) * size];
            for (x, px) in row.iter_mut().enumerate().take(x1).skip(x0) {
                let cx = x as f32 + 0.5;
                let u = if len2 > 0.0 {
                    (((cx - ax) * dx + (cy - ay) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (ex, ey) = (ax + u * dx - cx, ay + u * dy - cy);
                let ink = (half - (ex * ex + ey * ey).sqrt()).clamp(0.0, 1.0);
                if ink > *px {
                    *px = ink;
                }
            }
        }
    }
    img
}

/// Adds Gaussian noise of deviation `sigma` to every pixel, clipped to `[0, 1]`.
pub fn add_noise(img: &mut GoalImage, sigma: f32, rng: &mut impl Rng) {
    if sigma <= 0.0 {
        return;
    }
    for p in &mut img.pixels {
        let n: f32 = StandardNormal.sample(rng);
        *p = (*p + sigma * n).clamp(0.0, 1.0);
    }
}

/// Ink mask of an image at threshold 0.5.
pub fn ink_mask(img: &GoalImage) -> Vec<bool> {
    img.pixels.iter().map(|&v| v >= 0.5).collect()
}

/// Intersection over union of two ink masks (1 when both are empty).
pub fn iou(a: &[bool], b: &[bool]) -> f64 {
    let inter = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
    let union = a.iter().zip(b).filter(|(x, y)| **x || **y).count();
    if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    }
}

/// Okabe and Ito's palette, which readers with any common colour-vision
/// deficiency can tell apart: blue, orange, bluish green, vermillion, reddish
/// purple, sky blue, yellow, black. Every plot and picture of the project uses it.
pub const OKABE_ITO: [(u8, u8, u8); 8] = [
    (0, 114, 178),
    (230, 159, 0),
    (0, 158, 115),
    (213, 94, 0),
    (204, 121, 167),
    (86, 180, 233),
    (240, 228, 66),
    (0, 0, 0),
];

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_horizontal_segment_inks_its_row_and_nothing_far_away() {
        // The segment runs through the centres of pixel row 16.
        let y = 16.5 / 32.0;
        let img = render_segments([([0.1, y], [0.9, y])], 32, 0.03);
        let at = |x: usize, y: usize| img.pixels[y * 32 + x];
        assert!(at(16, 16) > 0.99, "{}", at(16, 16));
        assert!(at(16, 15) < 0.1, "{}", at(16, 15));
        assert_eq!(at(16, 5), 0.0);
        assert_eq!(at(1, 16), 0.0);
        assert!(img.pixels.iter().all(|v| (0.0..=1.0).contains(v)));
    }

    #[test]
    fn ink_outside_the_canvas_is_clipped() {
        let img = render_segments([([-0.5, -0.5], [1.5, 1.5])], 16, 0.05);
        assert_eq!(img.pixels.len(), 256);
        assert!(img.pixels[0] > 0.5 && img.pixels[255] > 0.5);
    }

    #[test]
    fn noise_stays_in_range_and_is_seeded() {
        let base = render_segments([([0.2, 0.2], [0.8, 0.8])], 32, 0.03);
        let mut a = base.clone();
        let mut b = base.clone();
        add_noise(&mut a, 0.1, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
        add_noise(&mut b, 0.1, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
        assert_eq!(a, b);
        assert_ne!(a, base);
        assert!(a.pixels.iter().all(|v| (0.0..=1.0).contains(v)));
    }

    #[test]
    fn iou_of_identical_masks_is_one() {
        let m = vec![true, false, true];
        assert_eq!(iou(&m, &m), 1.0);
        assert_eq!(iou(&[true, false], &[false, true]), 0.0);
    }
}
