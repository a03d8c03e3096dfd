//! Two oracles that bound what reading the goal image can give (docs/RESULTS.md,
//! "Is the goal reachable?"): both are told the episode's true task — its dynamics and its
//! ink, stroke by stroke — but not the order in which the strokes are drawn
//! nor the direction of each, which a goal image does not show.
//!
//! A candidate is one drawing order: a permutation of the task's strokes and a
//! direction per stroke. Reversing a stroke reverses its resampled points
//! exactly (they sit at equal arc lengths including both ends), so every
//! candidate is the target re-concatenated, and its expert actions follow
//! from the true dynamics. Up to [`ENUMERATED_ORDERS`] candidates every order
//! is enumerated (1 to 4 strokes: all synthetic glyphs); beyond that a seeded
//! sample of that many, so the figure is then an approximation.
//!
//! - [`OrderOracle::blind`] (open loop): plays, at every step, the geometric
//!   median of the candidates' actions (the point nearest to all of them on
//!   average, what minimises the expected distance when every order is equally
//!   likely). It uses no reward: the floor of any policy that reads the image
//!   perfectly and knows the dynamics but does not search within the episode.
//!   On synthetic glyphs every order is exactly equally likely given the image
//!   (the generator draws strokes and control points independently), so this
//!   is the best such a policy can do there; on Omniglot, whose drawers share
//!   conventions (top to bottom, left to right), it is an upper bound.
//! - [`OrderOracle::mean`] (open loop): the candidates' mean action, what a
//!   model trained by mean squared error converges to when it reads the image
//!   perfectly and knows the dynamics (the posterior mean; farther from the
//!   truth on average than the median, which minimises the distance itself).
//! - [`OrderOracle::demo_order`] (open loop): draws the ink in the order and
//!   directions the first demonstration suggests (each stroke placed at the
//!   demonstration's time where it passes nearest, a stroke reversed when the
//!   demonstration passes its end first). Under `cross` (another drawer's
//!   drawing of the same character) what a perfect reader that takes the
//!   drawing order from the demonstration writes; under `same`, the expert's
//!   order recovered (near 0). With no demonstration, the blind median.
//! - [`OrderOracle::search`] (closed loop): keeps a posterior over the
//!   candidates, updated by each observed reward (`-|| a - a* ||`, exact in
//!   this environment), and plays the action of a candidate drawn from it
//!   (posterior sampling). What in-episode reinforcement learning over the
//!   drawing order could reach once image and dynamics are known.
//! - [`OrderOracle::canonical`] (closed loop): the same posterior, but
//!   deterministic: it plays the point the most candidates still agree on,
//!   ties broken by the smallest `x + y` (top left first), then `x`. A
//!   wrong guess at a stroke's start costs one step and its reward tells
//!   where the stroke is; its choices depend only on the ink, the dynamics
//!   and the rewards, so a model can learn to imitate it (the `order-search`
//!   trial policy of the pretraining sequences' `SequenceConfig::trial_policy`).

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::policies::policy::Policy;
use crate::world::drawing::Resampled;
use crate::world::render::GoalImage;
use crate::world::stroke_env::Observation;
use crate::world::task::{Action, Task};

/// Orders enumerated exhaustively up to this many (`k! 2^k` for `k` strokes:
/// 384 at `k = 4`); a seeded sample of this many beyond.
pub const ENUMERATED_ORDERS: usize = 384;

/// Width of the reward likelihood of [`OrderOracle::search`]: rewards are
/// exact here, so a small floor that only keeps the posterior finite when the
/// true order is not among sampled candidates.
const REWARD_WIDTH: f64 = 1e-3;

/// Weiszfeld iterations of the geometric median (converged well below 1e-4
/// for the few hundred points of a step).
const MEDIAN_ITERATIONS: usize = 50;

/// How an [`OrderOracle`] turns its candidates into an action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Median,
    Mean,
    Demo,
    Search,
    Canonical,
}

/// An oracle that knows the task but not the drawing order (module docs).
pub struct OrderOracle {
    mode: Mode,
    rng: ChaCha8Rng,
    /// Expert actions of each candidate order of the current task.
    candidates: Vec<Vec<Action>>,
    log_weights: Vec<f64>,
    t: usize,
    /// The current episode's task (for [`Mode::Demo`]).
    task: Option<Task>,
    /// The executed actions of each finished episode, and of the current one.
    episodes: Vec<Vec<Action>>,
    current: Vec<Action>,
}

impl OrderOracle {
    /// The open-loop oracle: the geometric median over all drawing orders.
    pub fn blind(seed: u64) -> OrderOracle {
        OrderOracle::new(Mode::Median, seed)
    }

    /// The open-loop oracle that plays the candidates' mean action (the
    /// squared-error optimum).
    pub fn mean(seed: u64) -> OrderOracle {
        OrderOracle::new(Mode::Mean, seed)
    }

    /// The open-loop oracle that takes the drawing order from the first
    /// demonstration.
    pub fn demo_order(seed: u64) -> OrderOracle {
        OrderOracle::new(Mode::Demo, seed)
    }

    /// The closed-loop oracle that searches deterministically (module docs).
    pub fn canonical(seed: u64) -> OrderOracle {
        OrderOracle::new(Mode::Canonical, seed)
    }

    /// The closed-loop oracle: posterior sampling over drawing orders, updated
    /// by the observed rewards.
    pub fn search(seed: u64) -> OrderOracle {
        OrderOracle::new(Mode::Search, seed)
    }

    fn new(mode: Mode, seed: u64) -> OrderOracle {
        OrderOracle {
            mode,
            rng: ChaCha8Rng::seed_from_u64(seed),
            candidates: Vec::new(),
            log_weights: Vec::new(),
            t: 0,
            task: None,
            episodes: Vec::new(),
            current: Vec::new(),
        }
    }

    /// Every oracle of the module, in the order the reference tables list
    /// them: blind, mean, demo order, search, canonical.
    pub fn all(seed: u64) -> Vec<OrderOracle> {
        vec![
            OrderOracle::blind(seed),
            OrderOracle::mean(seed),
            OrderOracle::demo_order(seed),
            OrderOracle::search(seed),
            OrderOracle::canonical(seed),
        ]
    }

    fn posterior(&self) -> Vec<f64> {
        let top = self.log_weights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let w: Vec<f64> = self.log_weights.iter().map(|&l| (l - top).exp()).collect();
        let total: f64 = w.iter().sum();
        w.into_iter().map(|v| v / total).collect()
    }

    /// Scores each candidate's action at step `t - 1` against the executed
    /// action and the reward it earned.
    fn update(&mut self, obs: &Observation) {
        let (t, played, reward) = (self.t - 1, obs.prev_action, obs.prev_reward as f64);
        for (c, lw) in self.candidates.iter().zip(&mut self.log_weights) {
            let Some(a) = c.get(t) else { continue };
            let predicted = -(played.xy_distance(a) as f64);
            *lw -= (reward - predicted).powi(2) / (2.0 * REWARD_WIDTH * REWARD_WIDTH);
        }
    }
}

/// The strokes of a resampled target: index ranges, each starting at a lift.
fn stroke_ranges(target: &Resampled) -> Vec<std::ops::Range<usize>> {
    let mut starts: Vec<usize> = (0..target.len()).filter(|&t| t == 0 || target.lifts[t]).collect();
    starts.push(target.len());
    starts.windows(2).map(|w| w[0]..w[1]).collect()
}

/// Every permutation of `0..k` (Heap's algorithm).
fn permutations(k: usize) -> Vec<Vec<usize>> {
    fn heap(n: usize, a: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if n <= 1 {
            out.push(a.clone());
            return;
        }
        for i in 0..n - 1 {
            heap(n - 1, a, out);
            let j = if n.is_multiple_of(2) { i } else { 0 };
            a.swap(j, n - 1);
        }
        heap(n - 1, a, out);
    }
    let mut out = Vec::new();
    heap(k, &mut (0..k).collect(), &mut out);
    out
}

/// `k! 2^k`, saturating.
fn order_count(k: usize) -> usize {
    (1..=k)
        .fold(1usize, |acc, i| acc.saturating_mul(i))
        .saturating_mul(1usize.checked_shl(k as u32).unwrap_or(usize::MAX))
}

/// The target drawn in stroke order `order`, stroke `i` reversed when bit `i`
/// of `reversed` is set.
fn reordered(
    target: &Resampled,
    ranges: &[std::ops::Range<usize>],
    order: &[usize],
    reversed: &[bool],
) -> Resampled {
    let mut points = Vec::with_capacity(target.len());
    let mut lifts = Vec::with_capacity(target.len());
    for &s in order {
        let r = ranges[s].clone();
        let mut stroke: Vec<_> = target.points[r].to_vec();
        if reversed[s] {
            stroke.reverse();
        }
        for (i, p) in stroke.into_iter().enumerate() {
            points.push(p);
            lifts.push(i == 0);
        }
    }
    Resampled { points, lifts }
}

/// The candidate drawing orders of `task` (module docs), each as its expert
/// actions under the task's dynamics.
pub fn candidate_orders(task: &Task, rng: &mut impl Rng) -> Vec<Vec<Action>> {
    let ranges = stroke_ranges(&task.target);
    let k = ranges.len();
    let mut orders: Vec<(Vec<usize>, Vec<bool>)> = Vec::new();
    if order_count(k) <= ENUMERATED_ORDERS {
        for perm in permutations(k) {
            for bits in 0..1usize << k {
                orders.push((perm.clone(), (0..k).map(|i| bits >> i & 1 == 1).collect()));
            }
        }
    } else {
        for _ in 0..ENUMERATED_ORDERS {
            let mut perm: Vec<usize> = (0..k).collect();
            perm.shuffle(rng);
            orders.push((perm, (0..k).map(|_| rng.gen_bool(0.5)).collect()));
        }
    }
    orders
        .into_iter()
        .map(|(perm, rev)| {
            task.with_target(task.id, reordered(&task.target, &ranges, &perm, &rev))
                .expert_actions()
        })
        .collect()
}

/// The task's ink drawn in the order the demonstration's actions suggest:
/// strokes sorted by the mean over their points of the demonstration's step
/// nearest to each point (in action space, shared by the episodes of a task
/// under `same` and `cross`), each stroke reversed when the demonstration
/// reaches its last point before its first.
fn demo_ordered(task: &Task, demo: &[Action]) -> Vec<Action> {
    let ranges = stroke_ranges(&task.target);
    let expert = task.expert_actions();
    let nearest = |a: &Action| -> f64 {
        let mut best = (f32::INFINITY, 0usize);
        for (i, d) in demo.iter().enumerate() {
            let dist = a.xy_distance(d);
            if dist < best.0 {
                best = (dist, i);
            }
        }
        best.1 as f64
    };
    let when: Vec<f64> = ranges
        .iter()
        .map(|r| expert[r.clone()].iter().map(nearest).sum::<f64>() / r.len() as f64)
        .collect();
    let mut order: Vec<usize> = (0..ranges.len()).collect();
    order.sort_by(|&a, &b| when[a].total_cmp(&when[b]));
    let reversed: Vec<bool> =
        ranges.iter().map(|r| nearest(&expert[r.end - 1]) < nearest(&expert[r.start])).collect();
    task.with_target(task.id, reordered(&task.target, &ranges, &order, &reversed)).expert_actions()
}

/// The action the most posterior mass agrees on (points within 1e-5 are one),
/// ties (equal mass to 1e-9) broken by the smallest `x + y`, then `x`.
fn most_agreed(at: &[Action], weights: &[f64]) -> Action {
    let mut groups: Vec<(Action, f64)> = Vec::new();
    for (a, &w) in at.iter().zip(weights) {
        if w < 1e-12 {
            continue;
        }
        match groups.iter_mut().find(|(b, _)| b.xy_distance(a) < 1e-5) {
            Some(g) => g.1 += w,
            None => groups.push((*a, w)),
        }
    }
    let mass = |w: f64| (w * 1e9).round() as i64;
    groups
        .into_iter()
        .max_by(|(a, wa), (b, wb)| {
            mass(*wa)
                .cmp(&mass(*wb))
                .then_with(|| (b.x + b.y).total_cmp(&(a.x + a.y)))
                .then_with(|| b.x.total_cmp(&a.x))
        })
        .map_or_else(Action::default, |(a, _)| a)
}

/// The weighted mean of `points`.
fn weighted_mean(points: &[[f64; 2]], weights: &[f64]) -> [f64; 2] {
    let total: f64 = weights.iter().sum();
    let mut m = [0.0; 2];
    for (p, w) in points.iter().zip(weights) {
        m[0] += w * p[0] / total;
        m[1] += w * p[1] / total;
    }
    m
}

/// The weighted geometric median of `points` (Weiszfeld, started at the mean).
fn geometric_median(points: &[[f64; 2]], weights: &[f64]) -> [f64; 2] {
    let mut m = weighted_mean(points, weights);
    for _ in 0..MEDIAN_ITERATIONS {
        let (mut num, mut den) = ([0.0; 2], 0.0);
        for (p, w) in points.iter().zip(weights) {
            let d = ((p[0] - m[0]).powi(2) + (p[1] - m[1]).powi(2)).sqrt().max(1e-9);
            num[0] += w * p[0] / d;
            num[1] += w * p[1] / d;
            den += w / d;
        }
        m = [num[0] / den, num[1] / den];
    }
    m
}

impl Policy for OrderOracle {
    fn name(&self) -> String {
        match self.mode {
            Mode::Median => "order-blind",
            Mode::Mean => "order-mean",
            Mode::Demo => "order-demo",
            Mode::Search => "order-search",
            Mode::Canonical => "order-canonical",
        }
        .into()
    }
    fn reset(&mut self) -> Result<()> {
        self.t = 0;
        self.episodes.clear();
        self.current.clear();
        Ok(())
    }
    fn begin_episode(&mut self, _goal: &GoalImage) -> Result<()> {
        self.t = 0;
        self.current.clear();
        if let (Mode::Demo, Some(demo), Some(task)) = (self.mode, self.episodes.first(), &self.task)
        {
            self.candidates = vec![demo_ordered(task, demo)];
        }
        self.log_weights = vec![0.0; self.candidates.len()];
        Ok(())
    }
    fn act(&mut self, obs: &Observation) -> Result<Action> {
        if self.t > 0 {
            self.current.push(obs.prev_action);
        }
        if matches!(self.mode, Mode::Search | Mode::Canonical) && self.t > 0 {
            self.update(obs);
        }
        let t = self.t;
        self.t += 1;
        let weights = self.posterior();
        let at: Vec<Action> =
            self.candidates.iter().map(|c| c.get(t).copied().unwrap_or_default()).collect();
        if at.is_empty() {
            return Ok(Action::default());
        }
        if self.mode == Mode::Search {
            let mut u = self.rng.gen::<f64>();
            for (a, w) in at.iter().zip(&weights) {
                u -= w;
                if u <= 0.0 {
                    return Ok(*a);
                }
            }
            return Ok(*at.last().expect("non-empty candidates"));
        }
        if self.mode == Mode::Canonical {
            return Ok(most_agreed(&at, &weights));
        }
        let xy: Vec<[f64; 2]> = at.iter().map(|a| [a.x as f64, a.y as f64]).collect();
        let m = match self.mode {
            Mode::Mean => weighted_mean(&xy, &weights),
            _ => geometric_median(&xy, &weights),
        };
        let lift: f64 = at.iter().zip(&weights).map(|(a, w)| w * a.lift as f64).sum();
        Ok(Action { x: m[0] as f32, y: m[1] as f32, lift: if lift >= 0.5 { 1.0 } else { 0.0 } })
    }
    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        self.current.push(last.prev_action);
        self.episodes.push(std::mem::take(&mut self.current));
        Ok(())
    }
    fn observe_task(&mut self, task: &Task) {
        self.task = Some(task.clone());
        self.candidates = candidate_orders(task, &mut self.rng);
        self.log_weights = vec![0.0; self.candidates.len()];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::drawing::Drawing;
    use crate::world::geometry::Dynamics;
    use crate::world::task::DrawingId;
    use proptest::prelude::*;

    fn task_of(strokes: Vec<Vec<[f32; 2]>>) -> Task {
        let target = Drawing { strokes }.resample(50).unwrap();
        Task::new(
            DrawingId::Synthetic(crate::world::task::GlyphId { seed: 1, drawer: 0 }),
            target,
            Dynamics::default(),
        )
        .unwrap()
    }

    #[test]
    fn permutations_are_all_distinct_orders() {
        for k in 0..=5 {
            let p = permutations(k);
            let mut sorted = p.clone();
            sorted.sort();
            sorted.dedup();
            assert_eq!(sorted.len(), (1..=k).product::<usize>().max(1));
            assert!(p.iter().all(|o| {
                let mut s = o.clone();
                s.sort();
                s == (0..k).collect::<Vec<_>>()
            }));
        }
        assert_eq!(order_count(4), 384);
        assert_eq!(order_count(40), usize::MAX);
    }

    proptest! {
        #[test]
        fn every_candidate_is_the_same_ink_and_the_truth_is_among_them(seed in 0u64..1000) {
            let cfg = crate::data::synthetic::SyntheticConfig::default();
            let task = task_of(cfg.glyph(crate::world::task::GlyphId { seed, drawer: 0 }).strokes);
            let expert = task.expert_actions();
            let cands = candidate_orders(&task, &mut ChaCha8Rng::seed_from_u64(0));
            let k = stroke_ranges(&task.target).len();
            prop_assert_eq!(cands.len(), order_count(k));
            let key = |a: &Action| ((a.x * 1e4).round() as i64, (a.y * 1e4).round() as i64);
            let mut ink: Vec<_> = expert.iter().map(key).collect();
            ink.sort();
            for c in &cands {
                prop_assert_eq!(c.len(), expert.len());
                prop_assert_eq!(c.iter().filter(|a| a.is_lift()).count(), k);
                let mut mine: Vec<_> = c.iter().map(key).collect();
                mine.sort();
                prop_assert_eq!(&mine, &ink);
            }
            prop_assert!(cands.iter().any(|c| c.iter().zip(&expert).all(|(a, b)| a.xy_distance(b) < 1e-6)));
        }
    }

    #[test]
    fn the_blind_oracle_draws_one_straight_stroke_through_its_middle() {
        // One straight stroke: two orders (forward, backward); the median of two
        // points lies between them, so the blind oracle stays near the middle
        // and pays half the stroke's spread at the ends.
        let task = task_of(vec![vec![[0.1, 0.5], [0.9, 0.5]]]);
        let mut blind = OrderOracle::blind(0);
        blind.observe_task(&task);
        blind.begin_episode(&GoalImage { size: 1, pixels: vec![0.0] }).unwrap();
        let first = blind.act(&Observation::default()).unwrap();
        assert!((first.x - 0.5).abs() < 0.05 && (first.y - 0.5).abs() < 1e-4, "{first:?}");
    }
}
