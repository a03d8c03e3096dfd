//! `reward-image`: the reward-learning floor told exactly what the model is
//! told: the goal image and its own actions, pens and rewards; neither the
//! dynamics nor the clean ink (which `reward-ink` is given, privileged).
//!
//! - The dynamics: the pen is the executed action through the hidden affine
//!   map, exactly, so three of its own steps that are not collinear fix the
//!   map. It opens attempt 1 with three such probes and fits the map to every
//!   (action, pen) pair it has seen, by least squares.
//! - The ink: the goal image's inked pixels (at least half ink, which the
//!   image noise of 0.1 almost never reaches on blank canvas), their centres
//!   mapped into action space by the inverse of the fitted map.
//! - At each step it plays the point three circles of its own rewards fix,
//!   when they do (trilateration); else the posterior mean over the ink
//!   pixels given the circles seen so far at that step (uniform prior,
//!   Gaussian misfit of half a pixel); the first attempt, with no circle,
//!   plays the ink's centroid.
//!
//! It plays no pen lift (the rewards do not measure it).

use crate::error::{Error, Result};
use crate::policies::policy::Policy;
use crate::policies::reward_oracles::{misfit, solve, Attempts, Circle};
use crate::world::render::GoalImage;
use crate::world::stroke_env::Observation;
use crate::world::task::Action;

/// Attempt 1's first three steps, before the map is known: not collinear.
const CALIBRATION_PROBES: [[f64; 2]; 3] = [[0.5, 0.5], [0.6, 0.5], [0.5, 0.6]];

/// How well three circles must agree on their solution for it to be played:
/// the rewards are exact, so a true solution fits to rounding.
const EXACT_MISFIT: f64 = 1e-8;

/// An affine map `y = m x + b` in f64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Map {
    m: [[f64; 2]; 2],
    b: [f64; 2],
}

impl Map {
    pub(crate) fn apply(&self, x: [f64; 2]) -> [f64; 2] {
        [
            self.m[0][0] * x[0] + self.m[0][1] * x[1] + self.b[0],
            self.m[1][0] * x[0] + self.m[1][1] * x[1] + self.b[1],
        ]
    }

    /// The map of a task's dynamics (action space to canvas).
    pub(crate) fn of_dynamics(d: &crate::world::geometry::Dynamics) -> Map {
        let at = |x: f32, y: f32| {
            let p = d.affine().apply([x, y]);
            [p[0] as f64, p[1] as f64]
        };
        let (o, ex, ey) = (at(0.0, 0.0), at(1.0, 0.0), at(0.0, 1.0));
        Map { m: [[ex[0] - o[0], ey[0] - o[0]], [ex[1] - o[1], ey[1] - o[1]]], b: o }
    }

    fn det(&self) -> f64 {
        self.m[0][0] * self.m[1][1] - self.m[0][1] * self.m[1][0]
    }

    fn inverse(&self) -> Option<Map> {
        let d = self.det();
        if !(d.is_finite() && d.abs() > 1e-9) {
            return None;
        }
        let [[a, b], [c, e]] = self.m;
        let m = [[e / d, -b / d], [-c / d, a / d]];
        let ob =
            [m[0][0] * self.b[0] + m[0][1] * self.b[1], m[1][0] * self.b[0] + m[1][1] * self.b[1]];
        Some(Map { m, b: [-ob[0], -ob[1]] })
    }

    /// The least-squares map taking each pair's first point to its second;
    /// `None` unless the first points span the plane.
    fn fit(pairs: &[([f64; 2], [f64; 2])]) -> Option<Map> {
        // Normal equations of [x, y, 1] w = target, one per output coordinate.
        let mut ata = [[0.0f64; 3]; 3];
        let mut atb = [[0.0f64; 3]; 2];
        for (a, p) in pairs {
            let row = [a[0], a[1], 1.0];
            for i in 0..3 {
                for j in 0..3 {
                    ata[i][j] += row[i] * row[j];
                }
                atb[0][i] += row[i] * p[0];
                atb[1][i] += row[i] * p[1];
            }
        }
        let det3 = |m: &[[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let d = det3(&ata);
        let scale = (ata[0][0] + ata[1][1] + ata[2][2]).powi(3);
        if !(d.is_finite() && d.abs() > 1e-12 * scale) {
            return None;
        }
        // Cramer's rule, column by column.
        let solve3 = |rhs: [f64; 3]| -> [f64; 3] {
            let mut out = [0.0; 3];
            for (k, o) in out.iter_mut().enumerate() {
                let mut m = ata;
                for r in 0..3 {
                    m[r][k] = rhs[r];
                }
                *o = det3(&m) / d;
            }
            out
        };
        let (wx, wy) = (solve3(atb[0]), solve3(atb[1]));
        Some(Map { m: [[wx[0], wx[1]], [wy[0], wy[1]]], b: [wx[2], wy[2]] })
    }
}

/// Told what the model is told, learning from its own rewards: see the module docs.
#[derive(Debug, Clone, Default)]
pub struct ImageOracle {
    /// Every (executed action, pen) pair of this sequence.
    pairs: Vec<([f64; 2], [f64; 2])>,
    /// Action space to canvas, once fitted.
    dynamics: Option<Map>,
    /// The current goal image's inked pixel centres, canvas coordinates.
    ink: Vec<[f64; 2]>,
    /// The image's side S (the posterior's width is half a pixel).
    size: usize,
    /// The ink in action space, once the map is known.
    candidates: Vec<[f64; 2]>,
    attempts: Attempts,
}

impl ImageOracle {
    /// Reads the pair an observation carries and refits the map when it has
    /// none yet (the pairs are exact: one fit from three is the map).
    fn learn(&mut self, obs: &Observation) {
        if *obs == Observation::default() {
            return;
        }
        let a = obs.prev_action;
        let pair = ([a.x as f64, a.y as f64], [obs.prev_pen[0] as f64, obs.prev_pen[1] as f64]);
        if pair.0.iter().chain(&pair.1).all(|v| v.is_finite()) {
            self.pairs.push(pair);
        }
        if self.dynamics.is_none() {
            self.dynamics = Map::fit(&self.pairs);
            self.map_ink();
        }
    }

    /// The ink in action space through the inverse of the fitted map.
    fn map_ink(&mut self) {
        self.candidates = match self.dynamics.and_then(|m| m.inverse()) {
            Some(inv) => self.ink.iter().map(|&p| inv.apply(p)).collect(),
            None => Vec::new(),
        };
    }

    /// Half a pixel, in action space.
    fn width(&self) -> f64 {
        let det = self.dynamics.map_or(1.0, |m| m.det().abs().max(1e-6));
        0.5 / self.size.max(1) as f64 / det.sqrt()
    }

    /// The point to play at step `t` with these earlier circles.
    pub(crate) fn guess(&self, circles: &[Circle], t: usize) -> [f64; 2] {
        if circles.len() >= 3 {
            if let Some(x) = solve(circles) {
                if misfit(x, circles) < EXACT_MISFIT {
                    return x;
                }
            }
        }
        if self.candidates.is_empty() {
            // Not calibrated yet: the probes, in turn (attempt 1's first
            // steps; later ones only when the image holds no ink).
            return CALIBRATION_PROBES[t % CALIBRATION_PROBES.len()];
        }
        let sd = self.width();
        let log_lik: Vec<f64> =
            self.candidates.iter().map(|&c| -misfit(c, circles) / (2.0 * sd * sd)).collect();
        let top = log_lik.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (mut sum, mut w) = ([0.0f64; 2], 0.0f64);
        for (c, l) in self.candidates.iter().zip(&log_lik) {
            let p = (l - top).exp();
            w += p;
            sum[0] += p * c[0];
            sum[1] += p * c[1];
        }
        if w > 0.0 && w.is_finite() {
            [sum[0] / w, sum[1] / w]
        } else {
            CALIBRATION_PROBES[0]
        }
    }
}

impl ImageOracle {
    /// Action space to canvas, once the oracle's own pens have fixed it.
    pub(crate) fn dynamics(&self) -> Option<Map> {
        self.dynamics
    }

    /// The evidence of every attempt so far.
    pub(crate) fn attempts(&self) -> &Attempts {
        &self.attempts
    }

    /// Reads a step token: the previous step's reward and (action, pen) pair.
    /// Returns the step the next action is for (0-based).
    pub(crate) fn read(&mut self, obs: &Observation) -> Result<usize> {
        let t = self.attempts.step(obs)?;
        self.learn(obs);
        Ok(t)
    }

    /// Plays `x` (no pen lift: the rewards do not measure it).
    pub(crate) fn play(&mut self, [x, y]: [f64; 2]) -> Action {
        self.attempts.record(Action { x: x as f32, y: y as f32, lift: 0.0 })
    }
}

impl Policy for ImageOracle {
    fn name(&self) -> String {
        "reward-image".into()
    }
    fn reset(&mut self) -> Result<()> {
        *self = ImageOracle::default();
        Ok(())
    }
    fn begin_episode(&mut self, goal: &GoalImage) -> Result<()> {
        if goal.pixels.len() != goal.size * goal.size {
            return Err(Error::Policy(format!(
                "reward-image: a goal image of side {} with {} pixels",
                goal.size,
                goal.pixels.len()
            )));
        }
        self.attempts.begin();
        let s = goal.size;
        self.size = s;
        self.ink = (0..s * s)
            .filter(|&i| goal.pixels[i] >= 0.5)
            .map(|i| [((i % s) as f64 + 0.5) / s as f64, ((i / s) as f64 + 0.5) / s as f64])
            .collect();
        self.map_ink();
        Ok(())
    }
    fn act(&mut self, obs: &Observation) -> Result<Action> {
        let t = self.read(obs)?;
        let x = self.guess(self.attempts.at(t), t);
        Ok(self.play(x))
    }
    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        self.attempts.observe(last)?;
        self.learn(last);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_pairs_fix_the_map_and_its_inverse() {
        let truth = Map { m: [[0.9, -0.3], [0.2, 1.1]], b: [0.05, -0.1] };
        let pairs: Vec<_> = CALIBRATION_PROBES.iter().map(|&a| (a, truth.apply(a))).collect();
        let fit = Map::fit(&pairs).unwrap();
        for i in 0..2 {
            assert!((fit.b[i] - truth.b[i]).abs() < 1e-9);
            for j in 0..2 {
                assert!((fit.m[i][j] - truth.m[i][j]).abs() < 1e-9, "{fit:?}");
            }
        }
        let back = fit.inverse().unwrap().apply(truth.apply([0.3, 0.7]));
        assert!((back[0] - 0.3).abs() < 1e-9 && (back[1] - 0.7).abs() < 1e-9);
        // Collinear actions do not fix it.
        let line: Vec<_> =
            [[0.0, 0.0], [0.5, 0.5], [1.0, 1.0]].iter().map(|&a| (a, truth.apply(a))).collect();
        assert!(Map::fit(&line).is_none());
    }
}
