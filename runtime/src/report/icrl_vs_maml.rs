//! The paper's Figure 8 comparison: held-out distance against the number of
//! demonstrated episodes, for MAML adapting by gradient steps (0 to 256
//! episodes) and for the ICRL transformer reading them in context (0 to
//! K - 1 for a model trained on K episodes: what its context holds). Every point is the same trial episode of the same
//! tasks ([`icrl_env::evaluate_demos`]), with a 95% interval.

use icrl_env::{evaluate_demos, Interval};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::icrl::IcrlPolicy;
use crate::maml::{AdaptConfig, MamlPolicy};
use crate::policy_eval::{task_set, EvalSpec};

/// One point of a curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Point {
    /// Demonstrated episodes (or, in [`adaptation_curve`], gradient steps).
    pub x: usize,
    /// Trial distance.
    pub distance: Interval,
}

/// The held-out distance of a MAML policy after each number of gradient steps
/// in `steps`, adapting on `episodes` demonstrations of each task.
pub fn adaptation_curve(
    maml: &MamlPolicy,
    spec: &EvalSpec,
    episodes: usize,
    steps: &[usize],
    adapt: AdaptConfig,
) -> Result<Vec<Point>> {
    let set = task_set(maml.info(), spec)?;
    let laps = crate::progress::Laps::start(format!("maml on {} tasks", spec.tasks));
    steps
        .iter()
        .map(|&k| {
            let mut agent = maml.agent(AdaptConfig { steps: k, ..adapt });
            let point = Point {
                x: k,
                distance: evaluate_demos(&mut agent, &set.tasks, episodes, &set.env, spec.seed)?,
            };
            laps.done(&format!("{k} gradient steps on {episodes} episodes"));
            Ok(point)
        })
        .collect()
}

/// `0, 1, 2, 4, ..` up to `max` (and `max` itself).
pub fn doubling(max: usize) -> Vec<usize> {
    let mut v = vec![0];
    let mut k = 1;
    while k < max {
        v.push(k);
        k *= 2;
    }
    if max > 0 {
        v.push(max);
    }
    v
}

/// The comparison table.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// The task set.
    pub spec: EvalSpec,
    /// How MAML adapted.
    pub adapt: AdaptConfig,
    /// ICRL: after 0 to K - 1 demonstrations (K the episodes its context holds).
    pub icrl: Vec<Point>,
    /// MAML: by number of demonstrations, `adapt.steps` gradient steps each.
    pub maml: Vec<Point>,
    /// MAML in one pass over the demonstrations: `ceil(episodes /
    /// batch_episodes)` gradient steps, each demonstration used once (the
    /// paper's "16 steps of 16 episodes" is its 256-episode point).
    pub maml_one_pass: Vec<Point>,
    /// Reference policies on the same trial: the training pool's mean (no
    /// demonstration) and copy (replays one demonstration).
    pub references: Vec<(String, Interval)>,
}

/// Runs both models on the tasks of `spec` (resolved with the ICRL model's
/// training settings) with `0, 1, 2, 4, .., max_episodes` demonstrations for MAML.
pub fn compare(
    icrl: &IcrlPolicy,
    maml: &MamlPolicy,
    spec: &EvalSpec,
    max_episodes: usize,
    adapt: AdaptConfig,
) -> Result<Comparison> {
    if icrl.info().horizon != maml.info().horizon
        || icrl.info().image_size != maml.info().image_size
    {
        return Err(Error::BadInput(format!(
            "the models live in different environments (horizon {} vs {}, image {} vs {})",
            icrl.info().horizon,
            maml.info().horizon,
            icrl.info().image_size,
            maml.info().image_size
        )));
    }
    let set = task_set(icrl.info(), spec)?;
    let laps = crate::progress::Laps::start(format!("compare on {} tasks", spec.tasks));
    let mut session = icrl.session();
    // As many demonstrations as its context holds before the trial: a model
    // trained on K episodes is scored after 0 to K - 1.
    let held = icrl.info().episodes_held().max(2);
    let icrl_points = (0..held)
        .map(|e| {
            Ok(Point {
                x: e,
                distance: evaluate_demos(&mut session, &set.tasks, e, &set.env, spec.seed)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    laps.done(&format!("ICRL after 0 to {} demonstrated episodes", held - 1));
    let mut agent = maml.agent(adapt);
    let maml_points = doubling(max_episodes)
        .into_iter()
        .map(|e| {
            let point = Point {
                x: e,
                distance: evaluate_demos(&mut agent, &set.tasks, e, &set.env, spec.seed)?,
            };
            laps.done(&format!("MAML, {} steps on {e} episodes", adapt.steps));
            Ok(point)
        })
        .collect::<Result<Vec<_>>>()?;
    let one_pass = doubling(max_episodes)
        .into_iter()
        .map(|e| {
            let mut agent =
                maml.agent(AdaptConfig { steps: e.div_ceil(adapt.batch_episodes.max(1)), ..adapt });
            let point = Point {
                x: e,
                distance: evaluate_demos(&mut agent, &set.tasks, e, &set.env, spec.seed)?,
            };
            laps.done(&format!("MAML, one pass over {e} episodes"));
            Ok(point)
        })
        .collect::<Result<Vec<_>>>()?;
    let mut references = Vec::new();
    for mut p in icrl_env::reference_policies(&set.train, set.pairing, &set.env, set.pool_seed)? {
        let demos = match p.name().as_str() {
            "mean" => 0,
            "copy" => 1,
            _ => continue,
        };
        references
            .push((p.name(), evaluate_demos(p.as_mut(), &set.tasks, demos, &set.env, spec.seed)?));
    }
    Ok(Comparison {
        spec: spec.clone(),
        adapt,
        icrl: icrl_points,
        maml: maml_points,
        maml_one_pass: one_pass,
        references,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubling_counts_start_at_zero_and_end_at_max() {
        assert_eq!(doubling(16), vec![0, 1, 2, 4, 8, 16]);
        assert_eq!(doubling(10), vec![0, 1, 2, 4, 8, 10]);
        assert_eq!(doubling(1), vec![0, 1]);
        assert_eq!(doubling(0), vec![0]);
    }
}
