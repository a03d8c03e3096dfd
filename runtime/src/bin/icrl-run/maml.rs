//! `icrl-run maml`: a MAML policy adapted on each task's demonstrations (in
//! tract), its trial distance after 0, 1, 2, 4, .. gradient steps.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use icrl_runtime::SealRule;

use crate::load::load_maml;
use crate::task_args::{AdaptArgs, TaskArgs};

/// The arguments of `icrl-run maml`.
#[derive(Args)]
pub struct MamlArgs {
    /// The MAML policy (.onnx).
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    tasks: TaskArgs,
    /// Gradient steps (the curve reports 0, 1, 2, 4, .. up to this).
    #[arg(long, default_value_t = 16)]
    steps: usize,
    /// Demonstrated episodes of each task to adapt on.
    #[arg(long, default_value_t = 16)]
    episodes: usize,
    #[command(flatten)]
    adapt: AdaptArgs,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `icrl-run maml`.
pub fn run(args: MamlArgs, rule: SealRule) -> Result<()> {
    let MamlArgs { model, tasks, steps, episodes, adapt, json } = args;

    let maml = load_maml(&model, rule)?;
    let spec = tasks.spec();
    let adapt = adapt.config(steps)?;
    let record = icrl_runtime::report::check::maml_record(
        &maml,
        &model.display().to_string(),
        &spec,
        episodes,
        adapt,
    )
    .context("while adapting")?;
    let curve = &record.by_steps;
    if json {
        icrl_env::say!("{}", serde_json::to_string_pretty(&record)?);
    } else {
        let lr = adapt.inner_lr.unwrap_or(maml.meta_inner_lr());
        icrl_env::say!("{} {:?} tasks, {episodes} demonstrated episodes each, inner lr {lr:.4}; trial closed-loop mean per-step distance ± 95% interval", spec.tasks, spec.split);
        icrl_env::say!("{:>14} {:>20}", "gradient steps", "distance");
        for p in curve {
            icrl_env::say!("{:>14} {:>20}", p.x, p.distance.to_string());
        }
    }
    Ok(())
}
