//! `reward-continuity`: the reward-learning floor told what the model is told
//! (as `reward-image`: the goal image and its own actions, pens and rewards)
//! that also uses what a single attempt's rewards say together: the expert's
//! points follow one another along the strokes.
//!
//! After an attempt, step `t`'s reward puts `a*_t` on a circle around the
//! action played. One circle per step leaves each point anywhere on its
//! circle; the ink and the path's continuity pick one. At the start of every
//! later attempt the oracle runs a Viterbi pass over candidate points, step by
//! step: with one circle at a step, `angles` points around it; with two, the
//! points where they meet; with three that fix the point, that point. A
//! candidate scores the goal image's ink where the fitted dynamics take it
//! (`ln(floor + ink)`, bilinear between pixel centres), a move between
//! consecutive steps scores `ln((1 - jump) exp(-d^2 / 2 step_sd^2) + jump)`
//! (a step along a stroke, or a jump to the next one). It then plays the best
//! path. Attempt 1, with no circle, and the calibration of the dynamics are
//! `reward-image`'s.
//!
//! The same holds in a demonstration context: a noisy demonstration's
//! rewards put each `a*_t` on a circle around the executed action, so the
//! oracle's trial after one suboptimal demonstration is the floor of what
//! that demonstration can teach.

use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::policies::image_oracle::{ImageOracle, Map};
use crate::policies::policy::Policy;
use crate::policies::reward_oracles::{intersections, misfit, solve, Circle};
use crate::world::render::GoalImage;
use crate::world::stroke_env::Observation;
use crate::world::task::Action;

/// How well three circles must agree on their solution for it to be the only
/// candidate (as `reward-image`'s: the rewards are exact).
const EXACT_MISFIT: f64 = 1e-8;

/// The Viterbi pass's settings. The defaults were chosen on 100 training
/// tasks among 20 (`cargo run --release -p icrl-env --example continuity_grid`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContinuityConfig {
    /// Candidate points around a step's only circle.
    pub angles: usize,
    /// The deviation of a move between consecutive steps, action space.
    pub step_sd: f64,
    /// The weight of a jump (a move of any length) against a step.
    pub jump: f64,
    /// The score of blank canvas against full ink, `ln(floor + ink)`.
    pub floor: f64,
    /// After the pass, each point of a one-circle step is refined among
    /// this many angles within half a candidate spacing either side of it,
    /// its neighbours held (0: no refinement): the same precision from
    /// fewer candidates.
    pub refine: usize,
}

impl Default for ContinuityConfig {
    fn default() -> Self {
        ContinuityConfig { angles: 256, step_sd: 0.15, jump: 0.1, floor: 0.02, refine: 0 }
    }
}

impl ContinuityConfig {
    /// The candidates at a step with these circles.
    fn candidates(&self, circles: &[Circle]) -> Vec<[f64; 2]> {
        match circles {
            [] => Vec::new(),
            [c] => {
                let n = if c.radius > 1e-9 { self.angles.max(1) } else { 1 };
                (0..n).map(|k| on_circle(c, std::f64::consts::TAU * k as f64 / n as f64)).collect()
            }
            [a, b] => {
                let [p, q] = intersections(a, b);
                if (p[0] - q[0]).abs() + (p[1] - q[1]).abs() < 1e-12 {
                    vec![p]
                } else {
                    vec![p, q]
                }
            }
            _ => match solve(circles) {
                Some(x) if misfit(x, circles) < EXACT_MISFIT => vec![x],
                _ => {
                    let [p, q] = intersections(&circles[0], &circles[1]);
                    vec![p, q]
                }
            },
        }
    }

    /// The score of the ink at action-space point `x`.
    fn emission(&self, goal: &GoalImage, map: &Map, x: [f64; 2]) -> f64 {
        (self.floor + ink_at(goal, map.apply(x))).ln()
    }

    /// The score of a move from `a` to `b`.
    fn transition(&self, a: [f64; 2], b: [f64; 2]) -> f64 {
        let d2 = (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
        let jump = self.jump.clamp(0.0, 1.0);
        ((1.0 - jump) * (-d2 / (2.0 * self.step_sd.powi(2))).exp() + jump).ln()
    }

    /// The best path through every step's candidates given `circles[t]`
    /// (the earlier attempts' circles at step `t`), the goal image and the
    /// dynamics `map` (action space to canvas); empty when a step has no
    /// circle.
    pub(crate) fn best_path(
        &self,
        circles: &[&[Circle]],
        goal: &GoalImage,
        map: &Map,
    ) -> Vec<[f64; 2]> {
        let steps: Vec<Vec<[f64; 2]>> = circles.iter().map(|c| self.candidates(c)).collect();
        if steps.iter().any(Vec::is_empty) {
            return Vec::new();
        }
        let emission = |x| self.emission(goal, map, x);
        let mut path = viterbi(&steps, emission, |a, b| self.transition(a, b));
        if self.refine > 0 {
            for t in 0..path.len() {
                let [c] = circles[t] else { continue };
                if c.radius <= 1e-9 {
                    continue;
                }
                let score = |x: [f64; 2]| {
                    let before = t.checked_sub(1).map_or(0.0, |u| self.transition(path[u], x));
                    let after = path.get(t + 1).map_or(0.0, |&y| self.transition(x, y));
                    emission(x) + before + after
                };
                let at = (path[t][1] - c.centre[1]).atan2(path[t][0] - c.centre[0]);
                let half = std::f64::consts::PI / self.angles.max(1) as f64;
                let mut best = (score(path[t]), path[t]);
                for k in 0..=2 * self.refine {
                    let a = at - half + half * k as f64 / self.refine as f64;
                    let x = on_circle(c, a);
                    let v = score(x);
                    if v > best.0 {
                        best = (v, x);
                    }
                }
                path[t] = best.1;
            }
        }
        path
    }
}

/// The point of circle `c` at angle `a`.
fn on_circle(c: &Circle, a: f64) -> [f64; 2] {
    [c.centre[0] + c.radius * a.cos(), c.centre[1] + c.radius * a.sin()]
}

/// Told what the model is told, using the path's continuity: see the module docs.
#[derive(Debug, Clone, Default)]
pub struct ContinuityOracle {
    /// The settings of the Viterbi pass.
    pub cfg: ContinuityConfig,
    /// The calibration, the ink, the circles and attempt 1.
    image: ImageOracle,
    /// The current goal image.
    goal: Option<GoalImage>,
    /// This attempt's best path, one point per step that has circles.
    path: Vec<[f64; 2]>,
}

impl ContinuityOracle {
    /// The oracle with these settings.
    pub fn new(cfg: ContinuityConfig) -> Self {
        ContinuityOracle { cfg, ..Default::default() }
    }

    /// The best path over every step with circles, or nothing before the
    /// dynamics are known.
    fn best_path(&self) -> Vec<[f64; 2]> {
        let (Some(goal), Some(map)) = (&self.goal, self.image.dynamics()) else {
            return Vec::new();
        };
        let attempts = self.image.attempts();
        let circles: Vec<&[Circle]> = (0..attempts.steps()).map(|t| attempts.at(t)).collect();
        self.cfg.best_path(&circles, goal, &map)
    }
}

/// The most probable path through `steps`' candidates, one per step, under
/// the scores `emission` (of a candidate) and `transition` (of a move).
/// Scores that are not finite rank below every finite one.
fn viterbi(
    steps: &[Vec<[f64; 2]>],
    emission: impl Fn([f64; 2]) -> f64,
    transition: impl Fn([f64; 2], [f64; 2]) -> f64,
) -> Vec<[f64; 2]> {
    let finite = |v: f64| if v.is_finite() { v } else { f64::MIN };
    let Some(first) = steps.first() else { return Vec::new() };
    let mut score: Vec<f64> = first.iter().map(|&x| finite(emission(x))).collect();
    let mut back: Vec<Vec<usize>> = Vec::with_capacity(steps.len());
    back.push(vec![0; first.len()]);
    for t in 1..steps.len() {
        let (prev, here) = (&steps[t - 1], &steps[t]);
        let mut next = Vec::with_capacity(here.len());
        let mut from = Vec::with_capacity(here.len());
        for &x in here {
            let (mut best, mut arg) = (f64::NEG_INFINITY, 0);
            for (j, &p) in prev.iter().enumerate() {
                let s = score[j] + finite(transition(p, x));
                if s > best {
                    (best, arg) = (s, j);
                }
            }
            next.push(best + finite(emission(x)));
            from.push(arg);
        }
        score = next;
        back.push(from);
    }
    let mut k = (0..score.len()).fold(0, |b, j| if score[j] > score[b] { j } else { b });
    let mut path = vec![[0.0; 2]; steps.len()];
    for t in (0..steps.len()).rev() {
        path[t] = steps[t][k];
        k = back[t][k];
    }
    path
}

/// The goal image's ink at canvas point `p`, bilinear between pixel centres
/// (0 off the canvas).
fn ink_at(goal: &GoalImage, p: [f64; 2]) -> f64 {
    let s = goal.size;
    if s == 0 || !(p[0].is_finite() && p[1].is_finite()) {
        return 0.0;
    }
    let (u, v) = (p[0] * s as f64 - 0.5, p[1] * s as f64 - 0.5);
    let (i0, j0) = (u.floor(), v.floor());
    let (fu, fv) = (u - i0, v - j0);
    let px = |i: f64, j: f64| -> f64 {
        if i < 0.0 || j < 0.0 || i >= s as f64 || j >= s as f64 {
            0.0
        } else {
            goal.pixels[j as usize * s + i as usize] as f64
        }
    };
    (1.0 - fv) * ((1.0 - fu) * px(i0, j0) + fu * px(i0 + 1.0, j0))
        + fv * ((1.0 - fu) * px(i0, j0 + 1.0) + fu * px(i0 + 1.0, j0 + 1.0))
}

impl Policy for ContinuityOracle {
    fn name(&self) -> String {
        "reward-continuity".into()
    }
    fn reset(&mut self) -> Result<()> {
        *self = ContinuityOracle::new(self.cfg);
        Ok(())
    }
    fn begin_episode(&mut self, goal: &GoalImage) -> Result<()> {
        self.image.begin_episode(goal)?;
        self.goal = Some(goal.clone());
        self.path = self.best_path();
        Ok(())
    }
    fn act(&mut self, obs: &Observation) -> Result<Action> {
        let t = self.image.read(obs)?;
        let x = match self.path.get(t) {
            Some(&x) => x,
            None => self.image.guess(self.image.attempts().at(t), t),
        };
        Ok(self.image.play(x))
    }
    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        self.image.end_episode(last)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_path_follows_the_ink_and_its_continuity() {
        // Two steps, two candidates each: the inked pair wins, then with no
        // ink the nearer pair does.
        let steps = vec![vec![[0.0, 0.0], [1.0, 1.0]], vec![[0.1, 0.0], [0.9, 1.0]]];
        let inked = |x: [f64; 2]| if x[0] > 0.5 { 0.0 } else { -5.0 };
        let near = |a: [f64; 2], b: [f64; 2]| -((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2));
        assert_eq!(viterbi(&steps, inked, near), vec![[1.0, 1.0], [0.9, 1.0]]);
        // The first step's ink alone, the second blank: continuity carries it.
        let first_only = |x: [f64; 2]| if x == [1.0, 1.0] { 0.0 } else { -1.0 };
        assert_eq!(viterbi(&steps, first_only, near), vec![[1.0, 1.0], [0.9, 1.0]]);
        // A NaN score never wins.
        let nan = |x: [f64; 2]| if x[0] > 0.5 { f64::NAN } else { 0.0 };
        assert_eq!(viterbi(&steps, nan, near), vec![[0.0, 0.0], [0.1, 0.0]]);
        assert!(viterbi(&[], nan, near).is_empty());
    }

    #[test]
    fn ink_is_bilinear_between_pixel_centres() {
        let mut goal = GoalImage::blank(4);
        goal.pixels[4 + 1] = 1.0; // row 1, column 1: centred on (0.375, 0.375)
        assert!((ink_at(&goal, [0.375, 0.375]) - 1.0).abs() < 1e-12);
        assert!((ink_at(&goal, [0.5, 0.375]) - 0.5).abs() < 1e-12);
        assert_eq!(ink_at(&goal, [0.9, 0.9]), 0.0);
        assert_eq!(ink_at(&goal, [-3.0, f64::NAN]), 0.0);
    }

    #[test]
    fn one_circle_gives_points_around_it_and_three_the_point() {
        let o = ContinuityConfig { angles: 8, ..Default::default() };
        let c = Circle { centre: [0.5, 0.5], radius: 0.1 };
        let around = o.candidates(&[c]);
        assert_eq!(around.len(), 8);
        assert!(around.iter().all(|p| misfit(*p, &[c]) < 1e-20));
        let target = [0.3, 0.4];
        let at = |centre: [f64; 2]| Circle {
            centre,
            radius: ((centre[0] - target[0]).powi(2) + (centre[1] - target[1]).powi(2)).sqrt(),
        };
        let fixed = o.candidates(&[at([0.0, 0.0]), at([1.0, 0.0]), at([0.0, 1.0])]);
        assert_eq!(fixed.len(), 1);
        assert!((fixed[0][0] - 0.3).abs() < 1e-9 && (fixed[0][1] - 0.4).abs() < 1e-9);
        assert_eq!(o.candidates(&[at([0.0, 0.0]), at([1.0, 0.0])]).len(), 2);
    }
}
