//! A gradient-based learner (the MAML baseline) as a [`Policy`]: it collects
//! each demonstrated episode as training rows, adapts its weights on them when
//! the next episode it acts in begins, and acts from the goal-image embedding
//! and the history of [`crate::policies::maml_history`].
//!
//! The network itself (candle in the trainer, tract in the runtime) is a
//! [`MamlBackend`]; the bookkeeping here is shared by both.

use crate::error::Result;
use crate::policies::maml_history::{episode_history, executed_actions, history_at, HISTORY_DIM};
use crate::policies::policy::Policy;
use crate::world::render::GoalImage;
use crate::world::stroke_env::{Observation, OBS_DIM};
use crate::world::task::Action;

/// One demonstrated episode as training rows for the adaptation step.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoEpisode {
    /// The goal image's embedding (the backend's encoder output).
    pub embedding: Vec<f32>,
    /// `(H, HISTORY_DIM)` history features, flat.
    pub history: Vec<f32>,
    /// `(H, 3)` the executed (demonstrated) actions, flat: the targets.
    pub actions: Vec<f32>,
}

impl DemoEpisode {
    /// The rows of an episode given its step tokens `o_1..o_H` and END token.
    pub fn from_tokens(
        embedding: Vec<f32>,
        steps: &[Observation],
        end: &Observation,
    ) -> DemoEpisode {
        let h = steps.len();
        let tokens: Vec<f32> =
            steps.iter().chain(std::iter::once(end)).flat_map(|o| o.to_features()).collect();
        let (mut history, mut actions) =
            (Vec::with_capacity(h * HISTORY_DIM), Vec::with_capacity(h * 3));
        episode_history(&tokens, h, &mut history);
        executed_actions(&tokens, h, &mut actions);
        DemoEpisode { embedding, history, actions }
    }

    /// Steps in the episode.
    pub fn len(&self) -> usize {
        self.actions.len() / 3
    }

    /// True when the episode has no steps.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

/// The network behind a [`MamlAgent`].
pub trait MamlBackend {
    /// A short name for tables.
    fn name(&self) -> String;
    /// The goal image's embedding.
    fn encode(&mut self, goal: &GoalImage) -> Result<Vec<f32>>;
    /// Back to the meta-learned weights.
    fn reset_weights(&mut self) -> Result<()>;
    /// Adapts the current weights on the demonstrations (the backend's number
    /// of gradient steps).
    fn adapt(&mut self, demos: &[DemoEpisode]) -> Result<()>;
    /// The next action from the episode's embedding and the step's history.
    fn act(&mut self, embedding: &[f32], history: &[f32; HISTORY_DIM]) -> Result<Action>;
}

/// A [`MamlBackend`] driven as a [`Policy`]: demonstrations are collected, and
/// the weights adapt on all demonstrations so far (from the meta-learned ones)
/// when an episode the agent acts in begins. Without demonstrations it acts
/// with the meta-learned weights (zero-shot).
pub struct MamlAgent<B> {
    /// The network.
    pub backend: B,
    demos: Vec<DemoEpisode>,
    stale: bool,
    embedding: Vec<f32>,
    tokens: Vec<f32>,
}

impl<B: MamlBackend> MamlAgent<B> {
    /// Wraps a backend.
    pub fn new(backend: B) -> Self {
        Self { backend, demos: Vec::new(), stale: false, embedding: Vec::new(), tokens: Vec::new() }
    }

    /// The demonstrations collected since the last reset.
    pub fn demonstrations(&self) -> &[DemoEpisode] {
        &self.demos
    }
}

impl<B: MamlBackend> Policy for MamlAgent<B> {
    fn name(&self) -> String {
        self.backend.name()
    }

    fn reset(&mut self) -> Result<()> {
        self.demos.clear();
        self.stale = false;
        self.backend.reset_weights()
    }

    fn begin_episode(&mut self, goal: &GoalImage) -> Result<()> {
        if self.stale {
            self.backend.reset_weights()?;
            self.backend.adapt(&self.demos)?;
            self.stale = false;
        }
        self.embedding = self.backend.encode(goal)?;
        self.tokens.clear();
        Ok(())
    }

    fn act(&mut self, obs: &Observation) -> Result<Action> {
        self.tokens.extend_from_slice(&obs.to_features());
        let t = self.tokens.len() / OBS_DIM - 1;
        let history = history_at(&self.tokens, t);
        self.backend.act(&self.embedding, &history)
    }

    fn end_episode(&mut self, _last: &Observation) -> Result<()> {
        Ok(())
    }

    fn observe_episode(
        &mut self,
        goal: &GoalImage,
        steps: &[Observation],
        end: &Observation,
    ) -> Result<()> {
        let embedding = self.backend.encode(goal)?;
        self.demos.push(DemoEpisode::from_tokens(embedding, steps, end));
        self.stale = true;
        Ok(())
    }
}
