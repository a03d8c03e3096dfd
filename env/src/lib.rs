//! # The Omniglot stroke environment for in-context RL
//!
//! ## Description
//! Write a character. A task `T = (drawing, dynamics)` pairs a drawing (Omniglot,
//! or a seeded synthetic glyph) resampled to `H = 50` points with a hidden affine
//! map `A_T` (rotation, shear, zoom, shift about the canvas centre) from action
//! space to the canvas. Because `A_T` is hidden, the goal image alone cannot tell
//! which actions write it: the dynamics must be inferred from context.
//!
//! ## Action space
//! [`Action`] `(x, y, lift)`, `f32`, unbounded (expert actions may leave the unit
//! square). The pen moves to `p_t = A_T(x, y)`, inking a segment from `p_{t-1}`
//! unless `lift >= 0.5`.
//!
//! ## Observation space
//! Per episode first the goal image ([`GoalImage`], `S x S` in `[0, 1]`, default
//! `S = 32`), then per step an [`Observation`] of [`OBS_DIM`] = 7 floats
//! `[a_{t-1} (3), p_{t-1} (2), r_{t-1}, (t - 1) / H]`, all zeros at `t = 1`, and
//! after the last step the END token `(a_H, p_H, r_H, 1)`.
//!
//! ## Rewards
//! `r_t = -|| (x, y) - a*_t.xy ||_2` in action space, with the expert action
//! `a*_t = (A_T^-1(g_t), lift_t)`. The expert earns 0 every step.
//!
//! ## Starting state
//! [`StrokeEnv::reset`] draws the goal image's noise from its seed; the pen has
//! no position yet (no segment is inked at the first step).
//!
//! ## Episode end
//! `terminated` after exactly `H` steps; never truncated.
//!
//! ## Arguments
//! [`EnvConfig`]: horizon, image size, pen width and the augmentations of the
//! paper's Table 1 ([`AugmentConfig`], each switchable). Task pools
//! ([`TaskSampler`]: N tasks or N = all, train / test split, `same` / `cross`
//! pairing), the pretraining [`SequenceBuilder`], reference policies and
//! [`evaluate`] complete the crate.
//!
//! ## Example
//! ```
//! use std::sync::Arc;
//! use icrl_env::{Corpus, EnvConfig, PoolSize, Split, StrokeEnv, TaskSampler};
//! let corpus = Arc::new(Corpus::synthetic(Default::default(), 50)?);
//! let sampler = TaskSampler::new(corpus, Split::Test, PoolSize::All, 0, Default::default())?;
//! let task = sampler.fresh_task(&mut <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0))?;
//! let mut env = StrokeEnv::new(task, EnvConfig::default())?;
//! let (start, _info) = env.reset(42);
//! assert_eq!(start.goal.pixels.len(), 32 * 32);
//! let expert = env.expert_actions().to_vec();
//! let step = env.step(&expert[0])?;
//! assert_eq!(step.reward, 0.0);
//! # Ok::<(), icrl_env::Error>(())
//! ```
#![warn(missing_docs)]

/// `println!` that ignores a closed stdout (e.g. output piped into `head`)
/// instead of panicking; for the project's command-line tools.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

pub mod data;
pub mod error;
pub mod evaluation;
pub mod policies;
pub mod pretraining;
pub mod shared;
pub mod tasks;
pub mod world;

pub use data::corpus::{Corpus, DataConfig, SourceKind, Split};
pub use data::demo_file::DemoFile;
pub use data::omniglot::Omniglot;
pub use data::synthetic::SyntheticConfig;
pub use error::{Error, Result};
pub use evaluation::attempts::{
    attempt_references, attempt_tasks, evaluate_attempts, AttemptCurve, Explore, Handover,
};
pub use evaluation::closeness::Shadowed;
pub use evaluation::one_shot::{
    evaluate, evaluate_demos, reference_policies, sample_eval_sequences, sample_eval_tasks,
    EvalResult, Interval, SuccessRate, SUCCESS_THRESHOLDS,
};
pub use evaluation::order_free::{evaluate_order_free, order_free_distance};
pub use evaluation::rollout::{rollout, Actor, EpisodeRecord};
pub use policies::continuity_oracle::{ContinuityConfig, ContinuityOracle};
pub use policies::finite_posterior::FpsPolicy;
pub use policies::image_oracle::ImageOracle;
pub use policies::maml_agent::{DemoEpisode, MamlAgent, MamlBackend};
pub use policies::maml_history::{history_at, HISTORY_DIM};
pub use policies::order_oracle::OrderOracle;
pub use policies::policy::{
    BlankGoal, ConstantReward, CopyPolicy, ExpertPolicy, GoalBlanking, MeanPolicy, Policy,
};
pub use policies::reward_oracles::{InkPosterior, Trilateration};
pub use pretraining::context::Context;
pub use pretraining::pretext::{PretextBatch, PretextBuilder, POINT_DIM};
pub use pretraining::sequence::{
    AttemptTeacher, Batch, EpisodeSetup, SequenceBuilder, SequenceConfig, TrialPolicy,
};
pub use tasks::task_env::{NextTask, TaskEnv};
pub use tasks::task_sampler::{Pairing, PoolSize, TaskSampler};
pub use world::drawing::{Drawing, Resampled, DEFAULT_HORIZON};
pub use world::geometry::{Dynamics, Point, DYNAMICS_DIM};
pub use world::render::GoalImage;
pub use world::stroke_env::{
    EnvConfig, EpisodeStart, Info, Observation, Step, StrokeEnv, ACTION_DIM, OBS_DIM, OBS_LAYOUT,
};
pub use world::task::{stroke_starts, Action, AugmentConfig, DrawingId, GlyphId, Task};
