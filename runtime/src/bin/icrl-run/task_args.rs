//! The task set and MAML adaptation flags shared by `maml` and `compare`.

use anyhow::Result;
use clap::Args;
use icrl_env::{SourceKind, Split};
use icrl_runtime::{AdaptConfig, EvalSpec};

/// Which tasks to evaluate on.
#[derive(Args)]
pub struct TaskArgs {
    /// train (the model's pretraining pool) or test (held out).
    #[arg(long, default_value = "test")]
    split: Split,
    /// Number of tasks.
    #[arg(long, default_value_t = 100)]
    tasks: usize,
    /// Data source; default: the one the model was trained on.
    #[arg(long)]
    source: Option<SourceKind>,
    /// Seed of the evaluation tasks.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

impl TaskArgs {
    pub fn spec(&self) -> EvalSpec {
        EvalSpec { source: self.source, ..EvalSpec::new(self.split, self.tasks, self.seed) }
    }
}

/// How MAML adapts.
#[derive(Args)]
pub struct AdaptArgs {
    /// Demonstrated episodes per gradient step (windows of this many when there are more).
    #[arg(long, default_value_t = 16)]
    batch_episodes: usize,
    /// Inner learning rate; default: the meta-learned one in the file.
    #[arg(long)]
    inner_lr: Option<f32>,
}

impl AdaptArgs {
    pub fn config(&self, steps: usize) -> Result<AdaptConfig> {
        if self.batch_episodes == 0 || self.inner_lr.is_some_and(|l| !(l.is_finite() && l > 0.0)) {
            return Err(icrl_runtime::Error::BadInput(
                "--batch-episodes must be positive and --inner-lr a positive number".into(),
            )
            .into());
        }
        Ok(AdaptConfig { steps, batch_episodes: self.batch_episodes, inner_lr: self.inner_lr })
    }
}
