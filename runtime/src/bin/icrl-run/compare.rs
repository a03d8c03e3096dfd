//! `icrl-run compare`: held-out distance against the number of demonstrated
//! episodes, MAML against ICRL (the paper's Figure 8).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use icrl_runtime::report::icrl_vs_maml::compare;
use icrl_runtime::report::icrl_vs_maml_plot::plot_comparison;
use icrl_runtime::SealRule;

use crate::load::{load, load_maml};
use crate::task_args::{AdaptArgs, TaskArgs};

/// The arguments of `icrl-run compare`.
#[derive(Args)]
pub struct CompareArgs {
    /// The ICRL policy (.onnx); default: the shipped model.
    #[arg(long)]
    icrl: Option<PathBuf>,
    /// The MAML policy (.onnx).
    #[arg(long)]
    maml: PathBuf,
    #[command(flatten)]
    tasks: TaskArgs,
    /// MAML's gradient steps per task.
    #[arg(long, default_value_t = 16)]
    steps: usize,
    /// The largest number of demonstrated episodes for MAML.
    #[arg(long, default_value_t = 256)]
    max_episodes: usize,
    #[command(flatten)]
    adapt: AdaptArgs,
    /// Also draw the comparison to this PNG.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `icrl-run compare`.
pub fn run(args: CompareArgs, rule: SealRule) -> Result<()> {
    let CompareArgs { icrl, maml, tasks, steps, max_episodes, adapt, png, json } = args;

    let icrl = load(&icrl, rule)?;
    let maml = load_maml(&maml, rule)?;
    let adapt = adapt.config(steps)?;
    if max_episodes > adapt.steps * adapt.batch_episodes {
        eprintln!(
            "note: {} steps of {} episodes use only {} of the {max_episodes} demonstrations",
            adapt.steps,
            adapt.batch_episodes,
            adapt.steps * adapt.batch_episodes
        );
    }
    let c = compare(&icrl, &maml, &tasks.spec(), max_episodes, adapt).context("while comparing")?;
    if let Some(p) = &png {
        plot_comparison(&c, p)?;
        eprintln!("wrote {}", p.display());
    }
    if json {
        icrl_env::say!("{}", serde_json::to_string_pretty(&c)?);
    } else {
        icrl_env::say!("{} {:?} tasks; MAML: {} gradient steps; trial closed-loop mean per-step distance ± 95% interval", c.spec.tasks, c.spec.split, c.adapt.steps);
        icrl_env::say!(
            "{:>22} {:>20} {:>20} {:>20}",
            "demonstrated episodes",
            "ICRL",
            "MAML",
            "MAML one pass"
        );
        for (p, q) in c.maml.iter().zip(&c.maml_one_pass) {
            let i = c
                .icrl
                .iter()
                .find(|r| r.x == p.x)
                .map_or("".to_string(), |r| r.distance.to_string());
            icrl_env::say!(
                "{:>22} {:>20} {:>20} {:>20}",
                p.x,
                i,
                p.distance.to_string(),
                q.distance.to_string()
            );
        }
        for (name, r) in &c.references {
            icrl_env::say!("reference {name}: {r}");
        }
    }
    Ok(())
}
