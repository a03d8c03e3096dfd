//! The pretext task of the paper's image encoder: locate the stroke points in
//! a goal image.
//!
//! A sample is a task's goal image (with the image noise the policy sees) and
//! its resampled drawing `g_1..g_H` with lifts, in canvas coordinates. The
//! goal image is rendered from `g` itself (DESIGN section 2), so the points are
//! exactly what the image shows and do not depend on the task's hidden
//! dynamics: they are a clean target for an encoder that must keep where the
//! ink is.
//!
//! # Shapes (row-major)
//! - `images`: `(B, S, S)`, ink 1, background 0, plus noise;
//! - `points`: `(B, H, 3)`: `(g_t.x, g_t.y, lift_t)` with lift 1 where a
//!   stroke starts.

use rand::Rng;

use crate::error::Result;
use crate::tasks::task_sampler::TaskSampler;
use crate::world::stroke_env::{EnvConfig, StrokeEnv};

/// Values per point target: x, y, lift.
pub const POINT_DIM: usize = 3;

/// A batch of (goal image, stroke points) pairs (see the module docs).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PretextBatch {
    /// B.
    pub batch: usize,
    /// H.
    pub horizon: usize,
    /// S.
    pub image_size: usize,
    /// `(B, S, S)`.
    pub images: Vec<f32>,
    /// `(B, H, POINT_DIM)`.
    pub points: Vec<f32>,
}

impl PretextBatch {
    /// Sample `i`'s points `(H, POINT_DIM)`.
    pub fn points_of(&self, i: usize) -> &[f32] {
        let n = self.horizon * POINT_DIM;
        &self.points[i * n..(i + 1) * n]
    }

    /// Sample `i`'s image `(S, S)`.
    pub fn image_of(&self, i: usize) -> &[f32] {
        let n = self.image_size * self.image_size;
        &self.images[i * n..(i + 1) * n]
    }
}

/// Draws pretext batches from a task sampler (the same pool the policy is
/// trained on, so a finite N stays finite here too).
#[derive(Debug, Clone)]
pub struct PretextBuilder {
    sampler: TaskSampler,
    env: EnvConfig,
}

impl PretextBuilder {
    /// A builder; the sampler's horizon must match the config's.
    pub fn new(sampler: TaskSampler, env: EnvConfig) -> Result<PretextBuilder> {
        env.validate()?;
        if sampler.corpus().horizon() != env.horizon {
            return Err(crate::error::Error::ShapeMismatch {
                what: "corpus horizon".into(),
                expected: env.horizon,
                got: sampler.corpus().horizon(),
            });
        }
        Ok(PretextBuilder { sampler, env })
    }

    /// A new batch of `batch` samples.
    pub fn build(&self, batch: usize, rng: &mut impl Rng) -> Result<PretextBatch> {
        let (h, s) = (self.env.horizon, self.env.image_size);
        let mut out = PretextBatch {
            batch,
            horizon: h,
            image_size: s,
            images: Vec::with_capacity(batch * s * s),
            points: Vec::with_capacity(batch * h * POINT_DIM),
        };
        for _ in 0..batch {
            let task = self.sampler.sample(rng)?;
            for (p, &lift) in task.target.points.iter().zip(&task.target.lifts) {
                out.points.extend_from_slice(&[p[0], p[1], if lift { 1.0 } else { 0.0 }]);
            }
            let mut env = StrokeEnv::new(task, self.env.clone())?;
            let (start, _) = env.reset(rng.gen());
            out.images.extend_from_slice(&start.goal.pixels);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::corpus::{Corpus, Split};
    use crate::tasks::task_sampler::PoolSize;
    use crate::world::task::AugmentConfig;
    use rand::SeedableRng;
    use std::sync::Arc;

    fn builder(augment: AugmentConfig) -> PretextBuilder {
        let corpus = Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
        let sampler =
            TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, augment.clone()).unwrap();
        PretextBuilder::new(sampler, EnvConfig { augment, ..Default::default() }).unwrap()
    }

    #[test]
    fn points_are_where_the_image_has_ink() {
        // No image noise, so ink is exactly the rendered drawing.
        let b = builder(AugmentConfig { image_noise: 0.0, ..Default::default() })
            .build(6, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3))
            .unwrap();
        assert_eq!(b.images.len(), 6 * 32 * 32);
        assert_eq!(b.points.len(), 6 * 50 * POINT_DIM);
        for i in 0..b.batch {
            let (img, pts) = (b.image_of(i), b.points_of(i));
            assert_eq!(pts[2], 1.0, "the first point starts a stroke");
            let mut inked = 0;
            for t in 0..b.horizon {
                let [x, y] = [pts[t * 3], pts[t * 3 + 1]];
                let (px, py) = (
                    (x * 32.0).floor().clamp(0.0, 31.0) as usize,
                    (y * 32.0).floor().clamp(0.0, 31.0) as usize,
                );
                // Ink within one pixel of every point on a segment's end.
                let near = (py.saturating_sub(1)..=(py + 1).min(31)).any(|r| {
                    (px.saturating_sub(1)..=(px + 1).min(31)).any(|c| img[r * 32 + c] > 0.2)
                });
                inked += near as usize;
            }
            // Single-point strokes draw no segment; everything else is inked.
            assert!(
                inked >= b.horizon - 4,
                "sample {i}: only {inked} of {} points on ink",
                b.horizon
            );
        }
    }

    #[test]
    fn points_are_the_drawing_not_the_actions_and_the_seed_fixes_the_batch() {
        let pb = builder(AugmentConfig::default());
        let a = pb.build(4, &mut rand_chacha::ChaCha8Rng::seed_from_u64(9)).unwrap();
        assert_eq!(a, pb.build(4, &mut rand_chacha::ChaCha8Rng::seed_from_u64(9)).unwrap());
        // Replay the builder's draws: each target is the task's resampled drawing,
        // which the hidden dynamics map away from the expert's actions.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut action_gap = 0f32;
        for i in 0..4 {
            let task = pb.sampler.sample(&mut rng).unwrap();
            let _: u64 = rng.gen();
            let pts = a.points_of(i);
            for (t, (p, &lift)) in task.target.points.iter().zip(&task.target.lifts).enumerate() {
                assert_eq!(
                    [pts[t * 3], pts[t * 3 + 1], pts[t * 3 + 2]],
                    [p[0], p[1], lift as u8 as f32]
                );
                let e = task.expert_action(t);
                action_gap += (e.x - p[0]).abs() + (e.y - p[1]).abs();
            }
        }
        assert!(
            action_gap / 200.0 > 0.01,
            "with dynamics, actions differ from canvas points ({action_gap})"
        );
    }
}
