//! A seeded generator of character-like glyphs: 1 to 4 smooth strokes through
//! random control points, so that the whole system runs without a data set and
//! pretraining can use unbounded diversity.
//!
//! A glyph is a *character* (its seed fixes the control points) drawn by a
//! *drawer* (its number jitters the control points a little), mirroring
//! Omniglot's 20 drawers per character so that the `cross` pairing works on
//! synthetic data too. Train and test characters come from disjoint seed ranges.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::world::drawing::Drawing;
use crate::world::geometry::Point;
use crate::world::task::GlyphId;

/// Seeds of training characters are `0..TEST_SEED_START`.
pub const TEST_SEED_START: u64 = 1 << 32;
/// Seeds of held-out characters are `TEST_SEED_START..TEST_SEED_END`.
pub const TEST_SEED_END: u64 = 1 << 33;

/// Parameters of the glyph generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SyntheticConfig {
    /// Most strokes per glyph (at least 1). Default 4.
    pub max_strokes: usize,
    /// Fewest control points per stroke (at least 2). Default 2.
    pub min_control_points: usize,
    /// Most control points per stroke. Default 5.
    pub max_control_points: usize,
    /// Control points lie in `[margin, 1 - margin]^2`. Default 0.15.
    pub margin: f32,
    /// Standard deviation of a drawer's jitter of each control point. Default 0.02.
    pub drawer_jitter: f32,
    /// Drawers per character (for the `cross` pairing). Default 20.
    pub drawers: u32,
    /// Polyline points per control-point interval. Default 12.
    pub samples_per_span: usize,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        Self {
            max_strokes: 4,
            min_control_points: 2,
            max_control_points: 5,
            margin: 0.15,
            drawer_jitter: 0.02,
            drawers: 20,
            samples_per_span: 12,
        }
    }
}

impl SyntheticConfig {
    /// Checks that the parameters describe a possible generator.
    pub fn validate(&self) -> crate::error::Result<()> {
        let ok = self.max_strokes >= 1
            && self.min_control_points >= 2
            && self.max_control_points >= self.min_control_points
            && (0.0..0.5).contains(&self.margin)
            && self.drawer_jitter >= 0.0
            && self.drawers >= 1
            && self.samples_per_span >= 1;
        if ok {
            Ok(())
        } else {
            Err(crate::error::Error::Config(format!(
                "impossible synthetic glyph parameters: {self:?}"
            )))
        }
    }

    /// The drawing of character `id.seed` by drawer `id.drawer`. Deterministic.
    pub fn glyph(&self, id: GlyphId) -> Drawing {
        let mut rng = ChaCha8Rng::seed_from_u64(id.seed);
        let n_strokes = rng.gen_range(1..=self.max_strokes);
        let controls: Vec<Vec<Point>> = (0..n_strokes)
            .map(|_| {
                let n = rng.gen_range(self.min_control_points..=self.max_control_points);
                let lo = self.margin;
                let hi = 1.0 - self.margin;
                (0..n).map(|_| [rng.gen_range(lo..hi), rng.gen_range(lo..hi)]).collect()
            })
            .collect();
        // The drawer's jitter has its own stream, so drawers share the character.
        let mut jrng = ChaCha8Rng::seed_from_u64(
            id.seed ^ 0x9E37_79B9_7F4A_7C15u64.wrapping_mul(id.drawer as u64 + 1),
        );
        let jitter = Normal::new(0.0, self.drawer_jitter.max(0.0))
            .expect("jitter is a finite non-negative deviation");
        let strokes = controls
            .into_iter()
            .map(|cps| {
                let cps: Vec<Point> = cps
                    .into_iter()
                    .map(|p| {
                        if id.drawer == 0 {
                            p
                        } else {
                            [p[0] + jitter.sample(&mut jrng), p[1] + jitter.sample(&mut jrng)]
                        }
                    })
                    .collect();
                catmull_rom(&cps, self.samples_per_span)
            })
            .collect();
        Drawing { strokes }
    }

    /// A uniformly random training (`held_out = false`) or held-out character.
    pub fn random_id(&self, held_out: bool, rng: &mut impl Rng) -> GlyphId {
        let seed = if held_out {
            rng.gen_range(TEST_SEED_START..TEST_SEED_END)
        } else {
            rng.gen_range(0..TEST_SEED_START)
        };
        GlyphId { seed, drawer: rng.gen_range(0..self.drawers) }
    }
}

/// A Catmull-Rom spline through the control points, as a polyline.
fn catmull_rom(cps: &[Point], per_span: usize) -> Vec<Point> {
    if cps.len() < 2 {
        return cps.to_vec();
    }
    let at = |i: isize| -> Point {
        let j = i.clamp(0, cps.len() as isize - 1) as usize;
        cps[j]
    };
    let mut out = Vec::with_capacity((cps.len() - 1) * per_span + 1);
    for i in 0..cps.len() as isize - 1 {
        let (p0, p1, p2, p3) = (at(i - 1), at(i), at(i + 1), at(i + 2));
        for k in 0..per_span {
            let u = k as f32 / per_span as f32;
            let (u2, u3) = (u * u, u * u * u);
            let f = |a: f32, b: f32, c: f32, d: f32| {
                0.5 * (2.0 * b
                    + (-a + c) * u
                    + (2.0 * a - 5.0 * b + 4.0 * c - d) * u2
                    + (-a + 3.0 * b - 3.0 * c + d) * u3)
            };
            out.push([f(p0[0], p1[0], p2[0], p3[0]), f(p0[1], p1[1], p2[1], p3[1])]);
        }
    }
    out.push(*cps.last().expect("at least two control points"));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn glyphs_are_deterministic_and_well_formed(seed in any::<u64>(), drawer in 0u32..20) {
            let cfg = SyntheticConfig::default();
            let a = cfg.glyph(GlyphId { seed, drawer });
            prop_assert_eq!(&a, &cfg.glyph(GlyphId { seed, drawer }));
            prop_assert!((1..=4).contains(&a.strokes.len()));
            a.validate().unwrap();
            // Catmull-Rom overshoots a little, never far outside the margin box.
            for p in a.strokes.iter().flatten() {
                prop_assert!(p[0] > -0.2 && p[0] < 1.2 && p[1] > -0.2 && p[1] < 1.2, "{p:?}");
            }
        }
    }

    #[test]
    fn drawers_vary_the_same_character_slightly() {
        let cfg = SyntheticConfig::default();
        let a = cfg.glyph(GlyphId { seed: 7, drawer: 0 });
        let b = cfg.glyph(GlyphId { seed: 7, drawer: 3 });
        let c = cfg.glyph(GlyphId { seed: 8, drawer: 0 });
        assert_eq!(a.strokes.len(), b.strokes.len());
        assert_ne!(a, b);
        let da: f32 = a.strokes[0]
            .iter()
            .zip(&b.strokes[0])
            .map(|(p, q)| crate::world::geometry::distance(*p, *q))
            .sum::<f32>()
            / a.strokes[0].len() as f32;
        assert!(da < 0.1, "drawer jitter moved points by {da} on average");
        assert_ne!(a, c);
    }

    #[test]
    fn split_ranges_are_disjoint() {
        let cfg = SyntheticConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..1000 {
            assert!(cfg.random_id(false, &mut rng).seed < TEST_SEED_START);
            assert!(cfg.random_id(true, &mut rng).seed >= TEST_SEED_START);
        }
    }
}
