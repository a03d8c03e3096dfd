//! Reference policies for learning from one's own rewards (the `attempts`
//! context: no demonstration, K attempts at one task, then the trial).
//!
//! Each attempt's reward at step `t` says how far its action was from the
//! expert's: `a*_t` lies on the circle of radius `|r_t|` around the action
//! played. These policies remember every attempt's (action, distance) pairs of
//! the current sequence, step by step, and use them in the next attempt:
//! - [`Trilateration`] (`reward-trilateration`): told nothing but its own
//!   actions and rewards. It probes at a fixed point, then a step to its
//!   right, then at one of the two points where the first two circles meet;
//!   from the third attempt on it solves for `a*_t`, exactly when the rewards
//!   are exact. Its curve is the floor of reward-only learning without the
//!   goal image.
//! - [`InkPosterior`] (`reward-ink`): told the ink (the drawing's pen-down
//!   path mapped into action space through the true dynamics) but not which
//!   point of it belongs to which step. It plays the posterior mean over
//!   points of the ink given the circles seen so far at that step (uniform
//!   prior). Its first attempt is the ink's centroid; the circles then leave
//!   the few places where the ink crosses them.
//!
//! Both play the pen lift of their best guess (rewards do not measure it).

use crate::error::{Error, Result};
use crate::policies::policy::Policy;
use crate::world::render::GoalImage;
use crate::world::stroke_env::Observation;
use crate::world::task::{Action, Task};

/// One attempt's evidence at one step: the action played and its distance to `a*_t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Circle {
    pub(crate) centre: [f64; 2],
    pub(crate) radius: f64,
}

/// The evidence of every attempt so far, step by step, and the step counter
/// of the current attempt.
#[derive(Debug, Clone, Default)]
pub(crate) struct Attempts {
    /// `circles[t]`: one circle per finished (or running) attempt at step `t`.
    circles: Vec<Vec<Circle>>,
    /// The actions of the current attempt (their count is the step).
    pub(crate) played: Vec<Action>,
    /// Attempts begun in this sequence.
    begun: usize,
}

impl Attempts {
    pub(crate) fn reset(&mut self) {
        *self = Attempts::default();
    }

    pub(crate) fn begin(&mut self) {
        self.played.clear();
        self.begun += 1;
    }

    /// Records the reward of the previous step, which `obs` carries.
    pub(crate) fn observe(&mut self, obs: &Observation) -> Result<()> {
        let t = self.played.len();
        if t == 0 {
            return Ok(());
        }
        // The action executed (the token's), which is the one chosen unless
        // an exploration wrapper moved it.
        let a = obs.prev_action;
        if !obs.prev_reward.is_finite() {
            return Err(Error::Policy(format!(
                "a non-finite reward {} at step {t}",
                obs.prev_reward
            )));
        }
        if self.circles.len() < t {
            self.circles.resize(t, Vec::new());
        }
        let circle = Circle { centre: [a.x as f64, a.y as f64], radius: -(obs.prev_reward as f64) };
        // One circle per attempt and step: `observe` may see the same reward twice
        // (the last step's via `act` of no further step and via the END token).
        if self.circles[t - 1].len() < self.begun {
            self.circles[t - 1].push(circle);
        }
        Ok(())
    }

    /// Records the reward `obs` carries and returns the step the next action
    /// is for (0-based): the start of every oracle's `act`.
    pub(crate) fn step(&mut self, obs: &Observation) -> Result<usize> {
        self.observe(obs)?;
        Ok(self.played.len())
    }

    /// Records the action chosen for the current step and returns it.
    pub(crate) fn record(&mut self, a: Action) -> Action {
        self.played.push(a);
        a
    }

    /// The circles of earlier attempts at step `t` (0-based).
    pub(crate) fn at(&self, t: usize) -> &[Circle] {
        self.circles.get(t).map_or(&[], Vec::as_slice)
    }

    /// The steps that hold at least one circle (those of the longest
    /// attempt so far).
    pub(crate) fn steps(&self) -> usize {
        self.circles.len()
    }
}

/// Reward-only trilateration: see the module docs.
#[derive(Debug, Clone)]
pub struct Trilateration {
    /// The first attempt's probe, every step.
    pub probe: [f32; 2],
    /// The second attempt's offset to the right of the probe.
    pub step: f32,
    attempts: Attempts,
}

impl Default for Trilateration {
    /// Probes at the canvas centre, then 0.1 to the right of it.
    fn default() -> Self {
        Trilateration { probe: [0.5, 0.5], step: 0.1, attempts: Attempts::default() }
    }
}

/// The two points where circles `a` and `b` meet (equal when they touch;
/// when they do not meet, the closest point of `a`'s circle to `b`'s, twice).
pub(crate) fn intersections(a: &Circle, b: &Circle) -> [[f64; 2]; 2] {
    let (dx, dy) = (b.centre[0] - a.centre[0], b.centre[1] - a.centre[1]);
    let d = (dx * dx + dy * dy).sqrt();
    if d < 1e-12 {
        return [a.centre; 2];
    }
    let (ux, uy) = (dx / d, dy / d);
    let along = ((a.radius * a.radius - b.radius * b.radius + d * d) / (2.0 * d))
        .clamp(-a.radius, a.radius);
    let across = (a.radius * a.radius - along * along).max(0.0).sqrt();
    let (mx, my) = (a.centre[0] + along * ux, a.centre[1] + along * uy);
    [[mx - across * uy, my + across * ux], [mx + across * uy, my - across * ux]]
}

/// The point whose distances to the circles' centres best match their radii
/// (least squares on the linearised equations `|x - c_j|^2 = r_j^2` less the
/// first); `None` when the centres are (nearly) collinear.
pub(crate) fn solve(circles: &[Circle]) -> Option<[f64; 2]> {
    let c0 = circles.first()?;
    let (mut ata, mut atb) = ([[0.0f64; 2]; 2], [0.0f64; 2]);
    for c in &circles[1..] {
        let row = [2.0 * (c.centre[0] - c0.centre[0]), 2.0 * (c.centre[1] - c0.centre[1])];
        let rhs = c0.radius.powi(2) - c.radius.powi(2) + c.centre[0].powi(2) - c0.centre[0].powi(2)
            + c.centre[1].powi(2)
            - c0.centre[1].powi(2);
        for i in 0..2 {
            atb[i] += row[i] * rhs;
            for j in 0..2 {
                ata[i][j] += row[i] * row[j];
            }
        }
    }
    let det = ata[0][0] * ata[1][1] - ata[0][1] * ata[1][0];
    let scale = (ata[0][0] + ata[1][1]).powi(2);
    if !(det.abs() > 1e-9 * scale && det.is_finite()) {
        return None;
    }
    Some([
        (ata[1][1] * atb[0] - ata[0][1] * atb[1]) / det,
        (ata[0][0] * atb[1] - ata[1][0] * atb[0]) / det,
    ])
}

/// How badly `x` fits the circles: the sum of squared radius errors.
pub(crate) fn misfit(x: [f64; 2], circles: &[Circle]) -> f64 {
    circles
        .iter()
        .map(|c| {
            let d = ((x[0] - c.centre[0]).powi(2) + (x[1] - c.centre[1]).powi(2)).sqrt();
            (d - c.radius).powi(2)
        })
        .sum()
}

impl Trilateration {
    /// The point to play at a step with these earlier circles.
    fn guess(&self, circles: &[Circle]) -> [f64; 2] {
        let probe = [self.probe[0] as f64, self.probe[1] as f64];
        match circles {
            [] => probe,
            [_] => [probe[0] + self.step as f64, probe[1]],
            [a, b] => intersections(a, b)[0],
            _ => {
                // The linear solution where the centres span the plane, else the
                // better fitting of the first two circles' meeting points.
                let [p, q] = intersections(&circles[0], &circles[1]);
                let mut best = if misfit(p, circles) <= misfit(q, circles) { p } else { q };
                if let Some(x) = solve(circles) {
                    if misfit(x, circles) <= misfit(best, circles) {
                        best = x;
                    }
                }
                best
            }
        }
    }
}

impl Policy for Trilateration {
    fn name(&self) -> String {
        "reward-trilateration".into()
    }
    fn reset(&mut self) -> Result<()> {
        self.attempts.reset();
        Ok(())
    }
    fn begin_episode(&mut self, _goal: &GoalImage) -> Result<()> {
        self.attempts.begin();
        Ok(())
    }
    fn act(&mut self, obs: &Observation) -> Result<Action> {
        let t = self.attempts.step(obs)?;
        let [x, y] = self.guess(self.attempts.at(t));
        Ok(self.attempts.record(Action { x: x as f32, y: y as f32, lift: 0.0 }))
    }
    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        self.attempts.observe(last)
    }
}

/// Points of the ink per pen-down segment of the drawing, besides its ends:
/// enough that a circle crossing the ink passes close to one of them.
const INK_POINTS_PER_SEGMENT: usize = 4;

/// The width of the likelihood of a circle given a candidate point: the
/// rewards are exact, so the width is set by the spacing of the ink points.
const INK_LIKELIHOOD_SD: f64 = 0.003;

/// Told the ink, learning from its own rewards: see the module docs.
#[derive(Debug, Clone, Default)]
pub struct InkPosterior {
    /// Candidate points `(x, y, lift)` in action space.
    candidates: Vec<[f64; 3]>,
    attempts: Attempts,
}

impl InkPosterior {
    /// The posterior mean over the candidates given the circles.
    fn guess(&self, circles: &[Circle]) -> Result<[f64; 3]> {
        if self.candidates.is_empty() {
            return Err(Error::Policy(
                "reward-ink acts before it was told the task's ink (observe_task)".into(),
            ));
        }
        let log_lik: Vec<f64> = self
            .candidates
            .iter()
            .map(|c| -misfit([c[0], c[1]], circles) / (2.0 * INK_LIKELIHOOD_SD.powi(2)))
            .collect();
        let top = log_lik.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (mut sum, mut w) = ([0.0f64; 3], 0.0f64);
        for (c, l) in self.candidates.iter().zip(&log_lik) {
            let p = (l - top).exp();
            w += p;
            for i in 0..3 {
                sum[i] += p * c[i];
            }
        }
        if !(w > 0.0 && w.is_finite()) {
            return Err(Error::Policy("reward-ink: the posterior over the ink is empty".into()));
        }
        Ok([sum[0] / w, sum[1] / w, sum[2] / w])
    }
}

impl Policy for InkPosterior {
    fn name(&self) -> String {
        "reward-ink".into()
    }
    fn reset(&mut self) -> Result<()> {
        self.attempts.reset();
        Ok(())
    }
    fn begin_episode(&mut self, _goal: &GoalImage) -> Result<()> {
        self.attempts.begin();
        Ok(())
    }
    fn act(&mut self, obs: &Observation) -> Result<Action> {
        let t = self.attempts.step(obs)?;
        let [x, y, lift] = self.guess(self.attempts.at(t))?;
        let lift = if lift >= 0.5 { 1.0 } else { 0.0 };
        Ok(self.attempts.record(Action { x: x as f32, y: y as f32, lift }))
    }
    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        self.attempts.observe(last)
    }
    fn observe_task(&mut self, task: &Task) {
        // The expert's points, and points along each pen-down segment between
        // them: the ink (an affine map keeps the segments straight).
        let experts = task.expert_actions();
        let mut out = Vec::with_capacity(experts.len() * (INK_POINTS_PER_SEGMENT + 1));
        for (t, a) in experts.iter().enumerate() {
            if t > 0 && a.lift < 0.5 {
                let p = experts[t - 1];
                for i in 1..=INK_POINTS_PER_SEGMENT {
                    let f = i as f64 / (INK_POINTS_PER_SEGMENT + 1) as f64;
                    out.push([
                        p.x as f64 + f * (a.x - p.x) as f64,
                        p.y as f64 + f * (a.y - p.y) as f64,
                        0.0,
                    ]);
                }
            }
            out.push([a.x as f64, a.y as f64, a.lift as f64]);
        }
        self.candidates = out;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn circle(centre: [f64; 2], target: [f64; 2]) -> Circle {
        let radius = ((centre[0] - target[0]).powi(2) + (centre[1] - target[1]).powi(2)).sqrt();
        Circle { centre, radius }
    }

    #[test]
    fn three_exact_distances_fix_the_point() {
        // By hand: from (0, 0), (1, 0), (0, 1) the point (0.3, 0.4) is at
        // 0.5, sqrt(0.49 + 0.16) and sqrt(0.09 + 0.36).
        let cs = [
            Circle { centre: [0.0, 0.0], radius: 0.5 },
            Circle { centre: [1.0, 0.0], radius: 0.65f64.sqrt() },
            Circle { centre: [0.0, 1.0], radius: 0.45f64.sqrt() },
        ];
        let x = solve(&cs).unwrap();
        assert!((x[0] - 0.3).abs() < 1e-12 && (x[1] - 0.4).abs() < 1e-12, "{x:?}");
        // Collinear centres leave a mirror ambiguity: no linear solution.
        let line = [cs[0], cs[1], Circle { centre: [2.0, 0.0], radius: 1.0 }];
        assert_eq!(solve(&line), None);
        // Two circles: the meeting points are the point and its mirror image.
        let [p, q] = intersections(&cs[0], &cs[1]);
        assert!((p[0] - 0.3).abs() < 1e-12 && (p[1].abs() - 0.4).abs() < 1e-12, "{p:?}");
        assert!((q[0] - 0.3).abs() < 1e-12 && (p[1] + q[1]).abs() < 1e-12, "{q:?}");
    }

    proptest! {
        #[test]
        fn the_fourth_attempt_is_exact_after_three(tx in -0.5f64..1.5, ty in -0.5f64..1.5) {
            let tri = Trilateration::default();
            let target = [tx, ty];
            let mut cs = Vec::new();
            for _ in 0..3 {
                let g = tri.guess(&cs);
                cs.push(circle(g, target));
            }
            let g = tri.guess(&cs);
            prop_assert!(((g[0] - tx).powi(2) + (g[1] - ty).powi(2)).sqrt() < 1e-6, "{g:?} vs {target:?}");
        }
    }

    #[test]
    fn the_ink_posterior_picks_the_ink_point_on_every_circle() {
        // Ink points (0, 0) and (1, 0); a circle of radius 1 around (0, 1)...
        let p = InkPosterior {
            candidates: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 1.0]],
            ..Default::default()
        };
        let centroid = p.guess(&[]).unwrap();
        assert_eq!(centroid, [0.5, 0.0, 0.5], "no circle: the ink's centroid");
        // ... is met by (0, 0) only.
        let g = p.guess(&[Circle { centre: [0.0, 1.0], radius: 1.0 }]).unwrap();
        assert!(g[0].abs() < 1e-9 && g[2].abs() < 1e-9, "{g:?}");
    }
}
