//! F-PS: the exact posterior mean over a finite pool of pretraining tasks given
//! the context (equation 3 of the paper) — what a model that only did Bayesian
//! inference over its N training tasks would output.
//!
//! Hypotheses are the pool's tasks (under the `cross` pairing: a pool task for
//! episode 1 and one of its character's other drawings, with the same dynamics,
//! for later episodes). Every context token is scored as pretraining data would
//! be, with Gaussian likelihoods whose widths are the noise levels:
//! - goal image: per pixel, width `image_noise` (floor 0.01), against the
//!   hypothesis's clean render;
//! - each context action: `(x, y)` against the hypothesis's expert action, width
//!   `stroke_noise` (floor 0.001); lift, width 0.1;
//! - each pen position against `A_h(action)` and each reward against
//!   `-|| action - a*_h ||`, width `stroke_noise` (same floor).
//!
//! The output is `sum_h w_h a*_h(t)` (lift averaged too). Per step the cost is
//! O(hypotheses); per image O(hypotheses x S^2).

use crate::data::corpus::Corpus;
use crate::error::{Error, Result};
use crate::policies::policy::Policy;
use crate::tasks::task_sampler::Pairing;
use crate::world::render::GoalImage;
use crate::world::stroke_env::{clean_goal_image, EnvConfig, Observation};
use crate::world::task::{Action, Task};

struct Atom {
    task: Task,
    actions: Vec<Action>,
    image: Vec<f32>,
    image_sq: f64,
}

/// The posterior-mean policy over a finite task pool.
pub struct FpsPolicy {
    atoms: Vec<Atom>,
    /// Per hypothesis: the atom of episode 1, and of every later episode.
    hyps: Vec<[usize; 2]>,
    logw: Vec<f64>,
    weights: Vec<f64>,
    episode: usize,
    t: usize,
    inv2_img: f64,
    inv2_act: f64,
    inv2_lift: f64,
}

impl FpsPolicy {
    /// F-PS over `pool`. Under `Pairing::Cross`, `corpus` supplies each task's
    /// sibling drawings.
    pub fn new(
        pool: &[Task],
        pairing: Pairing,
        corpus: &Corpus,
        cfg: &EnvConfig,
    ) -> Result<FpsPolicy> {
        if pool.is_empty() {
            return Err(Error::Config("F-PS needs a finite, non-empty task pool".into()));
        }
        let atom = |task: Task| {
            let image = clean_goal_image(&task, cfg).pixels;
            let image_sq = image.iter().map(|&v| (v as f64).powi(2)).sum();
            Atom { actions: task.expert_actions(), task, image, image_sq }
        };
        let mut atoms: Vec<Atom> = pool.iter().cloned().map(atom).collect();
        let mut hyps = Vec::new();
        if pairing == Pairing::Transfer {
            return Err(Error::Config("F-PS is not defined for the transfer pairing (its query character is not in the pool)".into()));
        }
        for (i, task) in pool.iter().enumerate() {
            match pairing {
                Pairing::Same | Pairing::Transfer => hyps.push([i, i]),
                Pairing::Cross => {
                    let siblings: Vec<_> = corpus
                        .sibling_drawings(task.id)
                        .into_iter()
                        .filter(|&id| id != task.id)
                        .collect();
                    if siblings.is_empty() {
                        hyps.push([i, i]);
                    }
                    for id in siblings {
                        atoms.push(atom(task.with_target(id, corpus.resampled(id)?)));
                        hyps.push([i, atoms.len() - 1]);
                    }
                }
            }
        }
        let s_img = cfg.augment.image_noise.max(0.01) as f64;
        let s_act = cfg.augment.stroke_noise.max(0.001) as f64;
        let n = hyps.len();
        Ok(FpsPolicy {
            atoms,
            hyps,
            logw: vec![0.0; n],
            weights: vec![1.0 / n as f64; n],
            episode: 0,
            t: 0,
            inv2_img: 0.5 / (s_img * s_img),
            inv2_act: 0.5 / (s_act * s_act),
            inv2_lift: 0.5 / (0.1 * 0.1),
        })
    }

    /// Number of hypotheses.
    pub fn num_hypotheses(&self) -> usize {
        self.hyps.len()
    }

    /// The current posterior weights (sum to 1).
    pub fn posterior(&self) -> &[f64] {
        &self.weights
    }

    fn atom_of(&self, h: usize) -> &Atom {
        &self.atoms[self.hyps[h][self.episode.min(1)]]
    }

    fn normalise(&mut self) {
        let max = self.logw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut total = 0.0;
        for (w, &l) in self.weights.iter_mut().zip(&self.logw) {
            *w = (l - max).exp();
            total += *w;
        }
        for w in &mut self.weights {
            *w /= total;
        }
    }

    /// Scores a context step (action, pen, reward) against step `t` of every hypothesis.
    fn observe_step(&mut self, obs: &Observation, t: usize) {
        let a = obs.prev_action;
        for h in 0..self.hyps.len() {
            let atom = self.atom_of(h);
            let e = atom.actions[t];
            let d2 = ((a.x - e.x) as f64).powi(2) + ((a.y - e.y) as f64).powi(2);
            let pen = atom.task.pen_for(&a);
            let p2 = ((obs.prev_pen[0] - pen[0]) as f64).powi(2)
                + ((obs.prev_pen[1] - pen[1]) as f64).powi(2);
            let r2 = (obs.prev_reward as f64 + d2.sqrt()).powi(2);
            let l2 = ((a.lift - e.lift) as f64).powi(2);
            self.logw[h] -= (d2 + p2 + r2) * self.inv2_act + l2 * self.inv2_lift;
        }
        self.normalise();
    }
}

impl Policy for FpsPolicy {
    fn name(&self) -> String {
        "F-PS".into()
    }

    fn reset(&mut self) -> Result<()> {
        self.logw.iter_mut().for_each(|l| *l = 0.0);
        self.episode = 0;
        self.t = 0;
        self.normalise();
        Ok(())
    }

    fn begin_episode(&mut self, goal: &GoalImage) -> Result<()> {
        let g = &goal.pixels;
        if g.len() != self.atoms[0].image.len() {
            return Err(Error::ShapeMismatch {
                what: "F-PS goal image".into(),
                expected: self.atoms[0].image.len(),
                got: g.len(),
            });
        }
        let g_sq: f64 = g.iter().map(|&v| (v as f64).powi(2)).sum();
        for h in 0..self.hyps.len() {
            let atom = self.atom_of(h);
            let dot: f64 = atom.image.iter().zip(g).map(|(&c, &o)| c as f64 * o as f64).sum();
            let sq = g_sq - 2.0 * dot + atom.image_sq;
            self.logw[h] -= sq * self.inv2_img;
        }
        self.t = 0;
        self.normalise();
        Ok(())
    }

    fn act(&mut self, obs: &Observation) -> Result<Action> {
        if self.t > 0 {
            self.observe_step(obs, self.t - 1);
        }
        let t = self.t;
        let (mut x, mut y, mut lift) = (0.0f64, 0.0f64, 0.0f64);
        for h in 0..self.hyps.len() {
            let w = self.weights[h];
            if w < 1e-12 {
                continue;
            }
            let e = self.atom_of(h).actions.get(t).copied().unwrap_or_default();
            x += w * e.x as f64;
            y += w * e.y as f64;
            lift += w * e.lift as f64;
        }
        self.t += 1;
        Ok(Action { x: x as f32, y: y as f32, lift: lift as f32 })
    }

    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        if self.t > 0 {
            self.observe_step(last, self.t - 1);
        }
        self.episode += 1;
        Ok(())
    }
}
