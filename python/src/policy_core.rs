//! `PolicyCore`: an exported ICRL policy run by the tract runtime, behind
//! `icrl.Policy`: whole demo rollouts, a step-wise interface for a user's own
//! loop, and the evaluation of `icrl-run eval`.

use std::path::PathBuf;
use std::sync::Arc;

use icrl_env::data::demo_file::DemoEpisode;
use icrl_env::{DemoFile, GoalImage, Observation, Policy as _, OBS_DIM};
use icrl_runtime::{EvalSpec, Evaluand, IcrlPolicy, SealRule, Session};
use pyo3::prelude::*;

use crate::errors::{env_error, guarded, runtime_error, value_error};
use crate::protocol::{Failure, ProtocolPolicy};

/// A loaded policy and one rollout state (its context so far). Not shared
/// between threads: the tract state it holds is single-threaded.
#[pyclass(module = "icrl._icrl", unsendable)]
pub struct PolicyCore {
    policy: Arc<IcrlPolicy>,
    session: Session<'static>,
}

fn json<T: serde::Serialize>(v: &T) -> PyResult<String> {
    serde_json::to_string(v).map_err(|e| value_error(format!("serialising the result: {e}")))
}

impl PolicyCore {
    fn goal(&self, pixels: Vec<f32>) -> PyResult<GoalImage> {
        let s = self.policy.info().image_size;
        if pixels.len() != s * s {
            return Err(value_error(format!(
                "the goal image has {} pixels; this model reads {s} x {s} = {}",
                pixels.len(),
                s * s
            )));
        }
        if pixels.iter().any(|v| !v.is_finite()) {
            return Err(value_error("the goal image has a non-finite pixel"));
        }
        Ok(GoalImage { size: s, pixels })
    }
}

/// A step token, refused (`ValueError`) when a feature is not finite.
fn finite_token(obs: [f32; OBS_DIM]) -> PyResult<Observation> {
    if obs.iter().any(|v| !v.is_finite()) {
        return Err(value_error(format!("the step token {obs:?} has a non-finite value")));
    }
    Ok(Observation::from_features(obs))
}

#[pymethods]
impl PolicyCore {
    /// Loads an exported model; None loads a shipped one: `shipped` names
    /// which ("default": models/tiny-synthetic, "attempts":
    /// models/tiny-attempts-synthetic). `require_seal` refuses a file without
    /// the integrity seal, as ICRL_REQUIRE_SEAL=1 does (`icrl.Policy` warns
    /// when it accepts one).
    #[new]
    #[pyo3(signature = (path=None, require_seal=false, shipped="default"))]
    fn new(path: Option<PathBuf>, require_seal: bool, shipped: &str) -> PyResult<Self> {
        guarded(|| {
            let rule = SealRule::required_or_env(require_seal).map_err(runtime_error)?;
            let policy = match (path, shipped) {
                (Some(p), _) => IcrlPolicy::load_with(&p, rule),
                (None, "default") => icrl_runtime::default_policy(),
                (None, "attempts") => icrl_runtime::attempts_policy(),
                (None, other) => {
                    return Err(value_error(format!(
                        "shipped={other:?}: the shipped models are \"default\" and \"attempts\""
                    )))
                }
            }
            .map_err(runtime_error)?;
            let policy = Arc::new(policy);
            let session = IcrlPolicy::shared_session(&policy);
            Ok(PolicyCore { policy, session })
        })
    }

    /// The model's metadata as JSON (the `info` that `icrl-run info` prints).
    fn info_json(&self) -> PyResult<String> {
        json(self.policy.info())
    }

    /// One-shot ICRL on a demo file's text (`name` labels errors): the
    /// rollout as JSON (actions, pens, rewards, distance, ...), as `icrl-run
    /// --demo` prints it. Uses a fresh context; the step-wise one is untouched.
    fn rollout_json(&self, demo_text: &str, name: &str) -> PyResult<String> {
        guarded(|| {
            let demo = DemoFile::parse(demo_text, name).map_err(env_error)?;
            let out = icrl_runtime::run_demo(&self.policy, &demo).map_err(runtime_error)?;
            json(&out)
        })
    }

    /// Learning from its own rewards on a demo file's query (`name` labels
    /// errors): `attempts` attempts with no demonstration, as JSON (one
    /// rollout each). Uses a fresh context; the step-wise one is untouched.
    fn attempts_json(&self, demo_text: &str, name: &str, attempts: usize) -> PyResult<String> {
        guarded(|| {
            let demo = DemoFile::parse(demo_text, name).map_err(env_error)?;
            let out =
                icrl_runtime::run_attempts(&self.policy, &demo, attempts).map_err(runtime_error)?;
            json(&out)
        })
    }

    /// Forgets the context: a new task starts.
    fn reset(&mut self) -> PyResult<()> {
        guarded(|| self.session.reset().map_err(env_error))
    }

    /// Reads a demonstrated episode: its goal image, the H actions, the pen
    /// positions after each, the H rewards (a demo file's `demonstration`).
    fn observe_demonstration(
        &mut self,
        goal: Vec<f32>,
        actions: Vec<[f32; 3]>,
        pens: Vec<[f32; 2]>,
        rewards: Vec<f32>,
    ) -> PyResult<()> {
        guarded(|| {
            let h = self.policy.info().horizon;
            for (what, n) in
                [("actions", actions.len()), ("pens", pens.len()), ("rewards", rewards.len())]
            {
                if n != h {
                    return Err(value_error(format!(
                        "the demonstration has {n} {what}; this model's episodes have {h} steps"
                    )));
                }
            }
            let goal = self.goal(goal)?;
            let episode = DemoEpisode { goal_image: goal.pixels.clone(), actions, pens, rewards };
            if let Some(bad) = episode
                .actions
                .iter()
                .flatten()
                .chain(episode.pens.iter().flatten())
                .chain(&episode.rewards)
                .find(|v| !v.is_finite())
            {
                return Err(value_error(format!(
                    "the demonstration holds a non-finite value ({bad})"
                )));
            }
            let (steps, end) = icrl_runtime::demo_rollout::episode_observations(&episode);
            self.session.observe_episode(&goal, &steps, &end).map_err(env_error)
        })
    }

    /// An episode starts with this goal image.
    fn begin_episode(&mut self, goal: Vec<f32>) -> PyResult<()> {
        guarded(|| {
            let goal = self.goal(goal)?;
            self.session.begin_episode(&goal).map_err(env_error)
        })
    }

    /// The next action `(x, y, lift)` given the step token `o_t`.
    fn act(&mut self, obs: [f32; OBS_DIM]) -> PyResult<[f32; 3]> {
        guarded(|| Ok(self.session.act(&finite_token(obs)?).map_err(env_error)?.to_array()))
    }

    /// The episode ends with its END token `(a_H, p_H, r_H, 1)`.
    fn end_episode(&mut self, obs: [f32; OBS_DIM]) -> PyResult<()> {
        guarded(|| self.session.end_episode(&finite_token(obs)?).map_err(env_error))
    }

    /// Tokens in the context so far.
    fn context_len(&self) -> usize {
        self.session.context_len()
    }

    /// Closed-loop evaluation as `icrl-run eval --json` prints it. With a
    /// `protocol` driver (`icrl.policy._ProtocolDriver` around a user's
    /// policy, named `protocol_name`), that policy is scored instead, on the
    /// tasks this model's settings draw.
    #[pyo3(signature = (split, tasks, seed, source=None, n=None, pairing=None, constant_reward=false, blank_goal=None, standard_augment=false, oracles=false, attempts=0, order_free=false, ablate_rewards=false, demo_noise=Vec::new(), protocol=None, protocol_name=String::new()))]
    #[allow(clippy::too_many_arguments)]
    fn evaluate_json(
        &self,
        py: Python<'_>,
        split: &str,
        tasks: usize,
        seed: u64,
        source: Option<&str>,
        n: Option<&str>,
        pairing: Option<&str>,
        constant_reward: bool,
        blank_goal: Option<&str>,
        standard_augment: bool,
        oracles: bool,
        attempts: usize,
        order_free: bool,
        ablate_rewards: bool,
        demo_noise: Vec<f32>,
        protocol: Option<Py<PyAny>>,
        protocol_name: String,
    ) -> PyResult<String> {
        guarded(|| {
            if tasks == 0 {
                return Err(value_error("tasks must be at least 1"));
            }
            let spec = EvalSpec {
                split: split.parse().map_err(env_error)?,
                tasks,
                source: source.map(str::parse).transpose().map_err(env_error)?,
                n: n.map(str::parse).transpose().map_err(env_error)?,
                pairing: pairing.map(str::parse).transpose().map_err(env_error)?,
                seed,
                augment: standard_augment.then(icrl_env::AugmentConfig::default),
                measures: icrl_runtime::EvalMeasures {
                    constant_reward,
                    blank_goal: blank_goal.map(str::parse).transpose().map_err(env_error)?,
                    oracles,
                    attempts,
                    attempts_reward_ablation: ablate_rewards,
                    demo_noise,
                    order_free,
                    ..Default::default()
                },
            };
            let Some(driver) = protocol else {
                let report = icrl_runtime::evaluate_policy(&self.policy, &spec, true)
                    .map_err(runtime_error)?;
                return json(&report);
            };
            let failure = Failure::default();
            let open = || {
                let driver = Python::attach(|py| driver.clone_ref(py));
                Box::new(ProtocolPolicy::new(driver, protocol_name.clone(), failure.clone()))
                    as Box<dyn icrl_env::Policy>
            };
            let model =
                Evaluand { settings: self.policy.info(), open: &open, holds_episodes: None };
            match icrl_runtime::evaluate_evaluand(&model, &spec, true) {
                Ok(report) => json(&report),
                // The policy's own exception, as the user's type, with the
                // task, episode and step named and its traceback chained.
                Err(e) => Err(match failure.borrow_mut().take() {
                    Some(cause) => {
                        let err = PyErr::from_type(cause.get_type(py), e.to_string());
                        err.set_cause(py, Some(cause));
                        err
                    }
                    None => runtime_error(e),
                }),
            }
        })
    }
}
