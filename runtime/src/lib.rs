//! # icrl-runtime
//!
//! Runs exported ICRL policies (`.onnx` files written by `icrl-train`) with
//! tract, with nothing else: no candle, no trainer. A [`IcrlPolicy`] is loaded
//! once (metadata validated, tract plans built); each rollout uses a
//! [`Session`], which implements [`icrl_env::Policy`], so the environment's
//! closed-loop rollouts and evaluation drive it directly.
//!
//! Inference runs the image encoder once per episode and the decoder one token
//! at a time with cached keys and values: a closed-loop step costs O(context).
//! Demonstrations are read in one decoder call (prefill).
//!
//! A [`MamlPolicy`] (the MAML baseline) adapts to a task by running the
//! adaptation step exported in its file (one gradient step as graph
//! operations) on demonstrations, then acts closed loop; `report::icrl_vs_maml`
//! (feature `cli`) sets the two side by side against the number of
//! demonstrated episodes.
//!
//! ```no_run
//! use icrl_env::{rollout, Actor, DemoFile, EnvConfig, Policy};
//! let policy = icrl_runtime::IcrlPolicy::load("models/tiny-synthetic/model.onnx")?;
//! let mut session = policy.session();
//! let demo = DemoFile::read("examples/demo.json")?;
//! let result = icrl_runtime::run_demo(&policy, &demo)?;
//! println!("one-shot distance {:?}", result.distance);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod data_set_replay;
pub mod demo_rollout;
pub mod error;
pub mod eval_measures;
pub mod graph_contract;
pub mod guard;
pub mod icrl;
pub mod info;
pub mod maml;
mod native_decoder;
pub mod policy_eval;
pub mod progress;
#[cfg(feature = "cli")]
pub mod report;
pub mod seal_rule;
pub mod shipped;
#[cfg(feature = "signatures")]
pub mod signature;
pub mod tract_kernels;
mod tract_plan;

pub use demo_rollout::{run_attempts, run_demo, DemoRollout};
pub use error::{Error, Result};
pub use eval_measures::EvalMeasures;
pub use icrl::{IcrlPolicy, Session};
pub use info::ModelInfo;
pub use maml::{AdaptConfig, MamlPolicy};
pub use policy_eval::{evaluate_evaluand, evaluate_policy, EvalReport, EvalSpec, Evaluand};
pub use seal_rule::SealRule;
pub use shipped::{attempts_policy, default_policy};
