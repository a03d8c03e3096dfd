//! One-shot ICRL on a demo file: the policy reads the demonstration, then
//! writes the query closed loop, its actions executed through the query's
//! dynamics and fed back.

use icrl_env::world::geometry::Point;
use icrl_env::{Action, DemoFile, EnvConfig, Observation, Policy, StrokeEnv};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::icrl::{IcrlPolicy, Session};

/// What a demo rollout produced.
#[derive(Debug, Clone, Serialize)]
pub struct DemoRollout {
    /// The policy's executed actions `a_1..a_H`.
    pub actions: Vec<[f32; 3]>,
    /// Pen positions after each action (canvas).
    pub pens: Vec<Point>,
    /// Per-step rewards, when the query's target is known.
    pub rewards: Option<Vec<f32>>,
    /// The mean per-step distance `-mean reward`, when the target is known.
    pub distance: Option<f64>,
    /// The demonstration's own mean distance (its stroke noise), for scale.
    pub demo_distance: f64,
    /// Tokens in the context at the end.
    pub context_tokens: usize,
}

/// The observations a policy reads for a demonstrated episode: `o_1..o_H` and END.
pub fn demo_observations(demo: &DemoFile) -> (Vec<Observation>, Observation) {
    episode_observations(&demo.demonstration)
}

/// The observations of one demonstrated episode (its horizon is its number of
/// actions; pens and rewards must be as long).
pub fn episode_observations(
    d: &icrl_env::data::demo_file::DemoEpisode,
) -> (Vec<Observation>, Observation) {
    let horizon = d.actions.len();
    let h = horizon as f32;
    let mut obs = vec![Observation::default()];
    for t in 0..horizon {
        let o = Observation {
            prev_action: Action::from_array(d.actions[t]),
            prev_pen: d.pens[t],
            prev_reward: d.rewards[t],
            time: (t + 1) as f32 / h,
        };
        obs.push(o);
    }
    let end = obs.pop().expect("horizon >= 1");
    (obs, end)
}

/// Runs one-shot ICRL on `demo` with `policy`.
///
/// Without a known target the rewards fed back are the demonstration's mean
/// reward (what an expert-trained model expects; DESIGN section 6).
pub fn run_demo(policy: &IcrlPolicy, demo: &DemoFile) -> Result<DemoRollout> {
    run_demo_in(policy.session(), demo)
}

/// [`run_demo`] in a given session (e.g. [`IcrlPolicy::session_without_cache`],
/// which recomputes the whole context at every step).
pub fn run_demo_in(mut session: Session<'_>, demo: &DemoFile) -> Result<DemoRollout> {
    let info = session.policy().info();
    if demo.horizon != info.horizon {
        return Err(Error::BadInput(format!(
            "the demo's horizon is {}, the model's {}",
            demo.horizon, info.horizon
        )));
    }
    if demo.image_size != info.image_size {
        return Err(Error::BadInput(format!(
            "the demo's image size is {}, the model's {}",
            demo.image_size, info.image_size
        )));
    }
    session.reset()?;
    let (steps, end) = demo_observations(demo);
    session.observe_episode(&demo.demo_goal(), &steps, &end)?;
    let demo_distance =
        -demo.demonstration.rewards.iter().map(|&r| r as f64).sum::<f64>() / demo.horizon as f64;
    let h = demo.horizon;
    let (actions, pens, rewards) = write_query(&mut session, demo)?;
    let known = demo.query.target.is_some();
    let distance = known.then(|| -rewards.iter().map(|&r| r as f64).sum::<f64>() / h as f64);
    Ok(DemoRollout {
        actions,
        pens,
        rewards: known.then_some(rewards),
        distance,
        demo_distance,
        context_tokens: session.context_len(),
    })
}

/// Learning from its own rewards on a demo file's query, with no
/// demonstration: the policy plays `attempts` attempts at the query in one
/// context, each after the attempts before it and their rewards (the
/// demonstration is not read). Each attempt's figures are a
/// [`DemoRollout`] (its `demo_distance` the demonstration's, for scale).
/// The query's target must be known (the rewards are the policy's only
/// teacher), and the model's context must hold the attempts.
pub fn run_attempts(
    policy: &IcrlPolicy,
    demo: &DemoFile,
    attempts: usize,
) -> Result<Vec<DemoRollout>> {
    let info = policy.info();
    if demo.horizon != info.horizon || demo.image_size != info.image_size {
        return Err(Error::BadInput(format!(
            "the demo's horizon and image size are {} and {}, the model's {} and {}",
            demo.horizon, demo.image_size, info.horizon, info.image_size
        )));
    }
    let fits = info.episodes_held();
    if attempts == 0 || attempts > fits {
        return Err(Error::BadInput(format!(
            "{attempts} attempts: the model's context holds 1 to {fits} episodes"
        )));
    }
    if demo.query.target.is_none() {
        return Err(Error::BadInput(
            "the demo's query has no known drawing, so there are no rewards to learn from: attempts need a demo made from a known task (icrl-env demo)".into(),
        ));
    }
    let demo_distance =
        -demo.demonstration.rewards.iter().map(|&r| r as f64).sum::<f64>() / demo.horizon as f64;
    let mut session = policy.session();
    session.reset()?;
    let h = demo.horizon;
    let mut out = Vec::with_capacity(attempts);
    for _ in 0..attempts {
        let (actions, pens, rewards) = write_query(&mut session, demo)?;
        let distance = -rewards.iter().map(|&r| r as f64).sum::<f64>() / h as f64;
        out.push(DemoRollout {
            actions,
            pens,
            rewards: Some(rewards),
            distance: Some(distance),
            demo_distance,
            context_tokens: session.context_len(),
        });
    }
    Ok(out)
}

/// One episode of the query in `session`'s context, closed loop: the
/// executed actions, their pens and rewards.
fn write_query(
    session: &mut Session<'_>,
    demo: &DemoFile,
) -> Result<(Vec<[f32; 3]>, Vec<Point>, Vec<f32>)> {
    let h = demo.horizon;
    session.begin_episode(&demo.query_goal())?;
    let mut world = QueryWorld::new(demo)?;
    let (mut actions, mut pens, mut rewards) =
        (Vec::with_capacity(h), Vec::with_capacity(h), Vec::with_capacity(h));
    let mut obs = Observation::default();
    for _ in 0..h {
        let a = session.act(&obs)?;
        obs = world.step(&a)?;
        actions.push(a.to_array());
        pens.push(obs.prev_pen);
        rewards.push(obs.prev_reward);
    }
    session.end_episode(&obs)?;
    Ok((actions, pens, rewards))
}

/// The query of a demo file as a world to act in: executes actions through
/// the query's dynamics and returns the next observation. With a known target
/// the rewards are the true ones; without, each is the demonstration's mean
/// reward (what an expert-trained model expects; DESIGN section 6).
pub struct QueryWorld {
    horizon: usize,
    t: usize,
    kind: WorldKind,
}

enum WorldKind {
    Known(Box<StrokeEnv>),
    Blind { affine: icrl_env::world::geometry::Affine, expected: f32 },
}

impl QueryWorld {
    /// At the query's first step.
    pub fn new(demo: &DemoFile) -> Result<QueryWorld> {
        let h = demo.horizon;
        let kind = match demo.query_task()? {
            Some(task) => {
                let cfg =
                    EnvConfig { horizon: h, image_size: demo.image_size, ..EnvConfig::default() };
                let mut env = StrokeEnv::new(task, cfg)?;
                env.reset(0);
                WorldKind::Known(Box::new(env))
            }
            None => {
                let mean =
                    demo.demonstration.rewards.iter().map(|&r| r as f64).sum::<f64>() / h as f64;
                WorldKind::Blind { affine: demo.query.dynamics.affine(), expected: mean as f32 }
            }
        };
        Ok(QueryWorld { horizon: h, t: 0, kind })
    }

    /// Executes `a`; the observation `o_{t+1}` (after the last step, the END
    /// token). A non-finite action, or a step past the horizon, is an error.
    pub fn step(&mut self, a: &Action) -> Result<Observation> {
        if self.t >= self.horizon {
            return Err(Error::BadInput(format!("the query has only {} steps", self.horizon)));
        }
        let obs = match &mut self.kind {
            WorldKind::Known(env) => {
                env.step(a)
                    .map_err(|e| {
                        Error::BadInput(format!("the policy's action {:?}: {e}", a.to_array()))
                    })?
                    .obs
            }
            WorldKind::Blind { affine, expected } => {
                if !a.is_finite() {
                    return Err(Error::BadInput(format!(
                        "the policy emitted a non-finite action {:?}",
                        a.to_array()
                    )));
                }
                Observation {
                    prev_action: *a,
                    prev_pen: affine.apply([a.x, a.y]),
                    prev_reward: *expected,
                    time: (self.t + 1) as f32 / self.horizon as f32,
                }
            }
        };
        self.t += 1;
        Ok(obs)
    }
}
