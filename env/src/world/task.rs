//! Tasks: a resampled drawing plus hidden dynamics, their expert actions, and the
//! augmentation settings that draw the dynamics (DESIGN section 2).

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::world::drawing::Resampled;
use crate::world::geometry::{Affine, Dynamics, OMNIGLOT_PIXELS};

/// One action `a_t = (x, y, lift)`; the pen lifts (moves without ink) when
/// `lift >= 0.5`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Action {
    /// x in action space.
    pub x: f32,
    /// y in action space.
    pub y: f32,
    /// Pen lift: 1 = move without ink, 0 = draw.
    pub lift: f32,
}

impl Action {
    /// The action as `[x, y, lift]`.
    pub fn to_array(self) -> [f32; 3] {
        [self.x, self.y, self.lift]
    }

    /// From `[x, y, lift]`.
    pub fn from_array(a: [f32; 3]) -> Self {
        Action { x: a[0], y: a[1], lift: a[2] }
    }

    /// Whether the pen lifts.
    pub fn is_lift(&self) -> bool {
        self.lift >= 0.5
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.lift.is_finite()
    }

    /// Distance between the (x, y) parts of two actions.
    pub fn xy_distance(&self, other: &Action) -> f32 {
        ((self.x - other.x).powi(2) + (self.y - other.y).powi(2)).sqrt()
    }
}

/// The augmentations of the paper's Table 1, each switchable (0 = off).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentConfig {
    /// Deviation of the Gaussian goal-image noise (clipped to [0, 1]). Default 0.1.
    pub image_noise: f32,
    /// Deviation of the Gaussian noise on the demonstrator's input actions
    /// (targets stay clean). Default 0.005.
    pub stroke_noise: f32,
    /// Largest shift per axis, in pixels of 105. Default 10.
    pub shift_px: f32,
    /// Largest relative zoom: the scale is uniform in `[1 - zoom, 1 + zoom]`. Default 0.3.
    pub zoom: f32,
    /// Width of the rotation range in degrees, centred on 0. Default 360.
    pub rotation_deg: f32,
    /// Largest shear factor: uniform in `[-shear, shear]`. Default 0.4.
    pub shear: f32,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            image_noise: 0.1,
            stroke_noise: 0.005,
            shift_px: 10.0,
            zoom: 0.3,
            rotation_deg: 360.0,
            shear: 0.4,
        }
    }
}

impl AugmentConfig {
    /// Every augmentation off: identity dynamics, clean images and actions.
    pub fn none() -> Self {
        Self {
            image_noise: 0.0,
            stroke_noise: 0.0,
            shift_px: 0.0,
            zoom: 0.0,
            rotation_deg: 0.0,
            shear: 0.0,
        }
    }

    /// Checks the ranges (finite, non-negative, zoom below 1, shear below 1).
    pub fn validate(&self) -> Result<()> {
        let all = [
            self.image_noise,
            self.stroke_noise,
            self.shift_px,
            self.zoom,
            self.rotation_deg,
            self.shear,
        ];
        if all.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(Error::Config(format!(
                "augmentations must be finite and non-negative: {self:?}"
            )));
        }
        if self.zoom >= 1.0 {
            return Err(Error::Config(format!("zoom must be below 1 (got {})", self.zoom)));
        }
        if self.shear >= 1.0 {
            return Err(Error::Config(format!("shear must be below 1 (got {})", self.shear)));
        }
        Ok(())
    }

    /// Draws one task's dynamics.
    pub fn sample_dynamics(&self, rng: &mut impl Rng) -> Dynamics {
        let sym =
            |rng: &mut dyn rand::RngCore, r: f32| if r > 0.0 { rng.gen_range(-r..=r) } else { 0.0 };
        let half_rot = (self.rotation_deg * 0.5).to_radians();
        let shift = self.shift_px / OMNIGLOT_PIXELS;
        Dynamics {
            rotation: sym(rng, half_rot),
            shear: sym(rng, self.shear),
            zoom: 1.0 + sym(rng, self.zoom),
            shift: [sym(rng, shift), sym(rng, shift)],
        }
    }
}

/// Where the strokes of a played action sequence start (`[x, y, lift]` per
/// step): the first step, and every step whose pen lifts (no ink is drawn
/// into it). What a picture of the sequence needs to break its polyline.
pub fn stroke_starts(actions: &[[f32; 3]]) -> Vec<bool> {
    actions.iter().enumerate().map(|(t, a)| t == 0 || Action::from_array(*a).is_lift()).collect()
}

/// Identifies one synthetic drawing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct GlyphId {
    /// The character's seed.
    pub seed: u64,
    /// The drawer, `0..drawers`.
    pub drawer: u32,
}

/// Which drawing a task uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DrawingId {
    /// Index into the Omniglot drawings (`data::omniglot::Omniglot::drawings`).
    Omniglot(usize),
    /// A synthetic glyph.
    Synthetic(GlyphId),
    /// A drawing that came from outside a corpus (e.g. a demo file).
    External,
}

/// A task `T = (drawing, dynamics)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// Which drawing.
    pub id: DrawingId,
    /// The drawing resampled to `H` points: where the expert's pen lands.
    pub target: Resampled,
    /// The hidden dynamics `A_T` (action space -> canvas).
    pub dynamics: Dynamics,
    forward: Affine,
    inverse: Affine,
}

impl Task {
    /// A task from a resampled drawing and dynamics.
    pub fn new(id: DrawingId, target: Resampled, dynamics: Dynamics) -> Result<Task> {
        if !dynamics.is_valid() {
            return Err(Error::Config(format!("invalid dynamics {dynamics:?}")));
        }
        let forward = dynamics.affine();
        let inverse = forward
            .inverse()
            .ok_or_else(|| Error::Config(format!("dynamics {dynamics:?} are not invertible")))?;
        Ok(Task { id, target, dynamics, forward, inverse })
    }

    /// A stable 64-bit key of the task: FNV-1a over its drawing's resampled
    /// points and pen lifts and its dynamics' parameters, bit for bit. Equal
    /// tasks have equal keys on every platform and build; different ones
    /// differ but for a hash collision. What tells a batch's tasks apart
    /// (`icrl.data`'s `task_ids`).
    pub fn key(&self) -> u64 {
        const PRIME: u64 = 0x0000_0100_0000_01b3;
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bytes: &[u8]| {
            for &b in bytes {
                h = (h ^ b as u64).wrapping_mul(PRIME);
            }
        };
        for (p, lift) in self.target.points.iter().zip(&self.target.lifts) {
            eat(&p[0].to_bits().to_le_bytes());
            eat(&p[1].to_bits().to_le_bytes());
            eat(&[*lift as u8]);
        }
        let d = &self.dynamics;
        for v in [d.rotation, d.shear, d.zoom, d.shift[0], d.shift[1]] {
            eat(&v.to_bits().to_le_bytes());
        }
        h
    }

    /// The same dynamics on another drawing (the `cross` pairing).
    pub fn with_target(&self, id: DrawingId, target: Resampled) -> Task {
        Task { id, target, ..self.clone() }
    }

    /// The horizon `H`.
    pub fn horizon(&self) -> usize {
        self.target.len()
    }

    /// `A_T`: where action (x, y) puts the pen.
    pub fn pen_for(&self, a: &Action) -> [f32; 2] {
        self.forward.apply([a.x, a.y])
    }

    /// The expert action `a*_t = (A_T^-1(g_t), lift_t)` for step `t` (0-based).
    pub fn expert_action(&self, t: usize) -> Action {
        let p = self.inverse.apply(self.target.points[t]);
        Action { x: p[0], y: p[1], lift: if self.target.lifts[t] { 1.0 } else { 0.0 } }
    }

    /// All `H` expert actions.
    pub fn expert_actions(&self) -> Vec<Action> {
        (0..self.horizon()).map(|t| self.expert_action(t)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::geometry::distance;
    use rand::SeedableRng;

    #[test]
    fn a_tasks_key_is_its_drawing_and_dynamics() {
        const PINNED: u64 = 0xd8b3_1077_05a7_e530;
        let target = crate::world::drawing::Drawing { strokes: vec![vec![[0.1, 0.2], [0.9, 0.7]]] }
            .resample(50)
            .unwrap();
        let d = Dynamics::default();
        let a = Task::new(DrawingId::External, target.clone(), d).unwrap();
        assert_eq!(a.key(), a.clone().key());
        assert_eq!(a.key(), Task::new(DrawingId::Omniglot(3), target.clone(), d).unwrap().key());
        let turned = Dynamics { rotation: 1e-6, ..d };
        assert_ne!(a.key(), Task::new(DrawingId::External, target.clone(), turned).unwrap().key());
        let other = crate::world::drawing::Drawing { strokes: vec![vec![[0.1, 0.2], [0.9, 0.8]]] };
        assert_ne!(a.key(), a.with_target(DrawingId::External, other.resample(50).unwrap()).key());
        // Stable across builds and platforms (FNV-1a of fixed bytes): the
        // keys a user stored stay valid.
        assert_eq!(a.key(), PINNED, "{:#x}", a.key());
    }

    #[test]
    fn expert_pen_lands_on_the_drawing() {
        let target = crate::world::drawing::Drawing {
            strokes: vec![vec![[0.1, 0.2], [0.9, 0.7]], vec![[0.4, 0.4], [0.5, 0.9]]],
        }
        .resample(50)
        .unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20 {
            let dynamics = AugmentConfig::default().sample_dynamics(&mut rng);
            let task = Task::new(DrawingId::Omniglot(0), target.clone(), dynamics).unwrap();
            for t in 0..50 {
                let a = task.expert_action(t);
                assert!(distance(task.pen_for(&a), target.points[t]) < 1e-5);
                assert_eq!(a.is_lift(), target.lifts[t]);
            }
        }
    }

    #[test]
    fn sampled_dynamics_respect_the_ranges() {
        let cfg = AugmentConfig::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for _ in 0..1000 {
            let d = cfg.sample_dynamics(&mut rng);
            assert!(d.rotation.abs() <= std::f32::consts::PI + 1e-6);
            assert!(d.shear.abs() <= 0.4 && (0.7..=1.3).contains(&d.zoom));
            assert!(d.shift.iter().all(|s| s.abs() <= 10.0 / 105.0 + 1e-6));
        }
        assert_eq!(AugmentConfig::none().sample_dynamics(&mut rng), Dynamics::IDENTITY);
        assert!(AugmentConfig { zoom: 1.0, ..AugmentConfig::default() }.validate().is_err());
        assert!(AugmentConfig { image_noise: f32::NAN, ..AugmentConfig::default() }
            .validate()
            .is_err());
    }
}
