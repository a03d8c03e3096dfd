//! `icrl-run eval`: closed-loop evaluation on a task set, with the reference
//! policies on the same tasks, printed as tables (or JSON).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use icrl_env::{Pairing, PoolSize, SourceKind, Split};
use icrl_runtime::{evaluate_policy, EvalMeasures, EvalSpec, IcrlPolicy, SealRule};

use crate::load::load;

/// The arguments of `icrl-run eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// The policy (.onnx); default: the shipped model.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Which tasks: train (the model's pretraining pool) or test (held out).
    #[arg(long, default_value = "test")]
    split: Split,
    /// Number of tasks.
    #[arg(long, default_value_t = 200)]
    tasks: usize,
    /// Data source; default: the one the model was trained on.
    #[arg(long)]
    source: Option<SourceKind>,
    /// Number of pretraining tasks N for train tasks and F-PS; default: the model's.
    #[arg(long)]
    n: Option<PoolSize>,
    /// Pairing; default: the model's.
    #[arg(long)]
    pairing: Option<Pairing>,
    /// Seed of the evaluation tasks.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Draw the held-out tasks with the standard augmentations (the
    /// paper's Table 1, DESIGN section 1) instead of the model's trained
    /// ones: scores a model trained with an augmentation removed on the
    /// standard held-out tasks.
    #[arg(long)]
    standard_augment: bool,
    /// Also measure how close the model's one-shot actions are to F-PS's and copy's.
    #[arg(long)]
    closeness: bool,
    #[command(flatten)]
    measures: EvalMeasures,
    /// With --attempts: draw the curves (distance against attempt) to this PNG.
    #[arg(long, value_name = "FILE", requires = "attempts")]
    attempts_png: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `icrl-run eval`.
pub fn run(args: EvalArgs, rule: SealRule) -> Result<()> {
    let EvalArgs {
        model,
        split,
        tasks,
        source,
        n,
        pairing,
        seed,
        standard_augment,
        closeness,
        measures,
        attempts_png,
        json,
    } = args;
    if attempts_png.is_some() && measures.attempts == 0 {
        return Err(icrl_runtime::Error::BadInput(
            "--attempts-png needs --attempts N (N >= 1)".into(),
        )
        .into());
    }
    let augment = standard_augment.then(icrl_env::AugmentConfig::default);
    let spec = EvalSpec { split, tasks, source, n, pairing, seed, augment, measures };
    evaluate_and_print(&load(&model, rule)?, &spec, closeness, json, attempts_png.as_deref())
}

/// Evaluates and prints the tables (or the JSON), drawing the attempts curve when asked.
fn evaluate_and_print(
    policy: &IcrlPolicy,
    spec: &EvalSpec,
    closeness: bool,
    json: bool,
    attempts_png: Option<&Path>,
) -> Result<()> {
    let mut r = evaluate_policy(policy, spec, true).context("while evaluating")?;
    if closeness {
        r.closeness = icrl_runtime::policy_eval::closeness(policy, spec)
            .context("while measuring closeness")?;
    }
    if let Some(png) = attempts_png {
        use icrl_runtime::report::attempts_plot::{lines_of, plot_attempt_curves};
        let title = format!(
            "{} tasks ({}, seed {}): distance per attempt, no demonstration",
            r.split, r.tasks, r.seed
        );
        plot_attempt_curves(&lines_of(&r.attempts, "model"), &title, png)
            .with_context(|| format!("while drawing {}", png.display()))?;
    }
    if json {
        icrl_env::say!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    icrl_env::say!("{} tasks: {} ({:?}, N = {}, pairing {:?}, seed {}); closed-loop mean per-step distance ± 95% interval", r.split, r.tasks, r.source, r.n, r.pairing, r.seed);
    icrl_env::say!("{:<24} {:>20} {:>20}", "policy", "zero-shot (ep. 1)", "one-shot (ep. 2)");
    let fmt = |i: &Option<icrl_env::Interval>| i.map_or("n/a".to_string(), |i| i.to_string());
    for row in &r.rows {
        icrl_env::say!("{:<24} {:>20} {:>20}", row.policy, fmt(&row.zero_shot), fmt(&row.one_shot));
    }
    let [lo, hi] = icrl_env::SUCCESS_THRESHOLDS;
    icrl_env::say!("success: share of episodes with mean distance < {lo} / < {hi} [95% Wilson]; episode-2 return (sum of rewards)");
    icrl_env::say!(
        "{:<24} {:>30} {:>30} {:>20}",
        "policy",
        "zero-shot",
        "one-shot",
        "one-shot return"
    );
    let rates = |v: &[icrl_env::SuccessRate]| {
        v.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(" / ")
    };
    for row in &r.rows {
        icrl_env::say!(
            "{:<24} {:>30} {:>30} {:>20}",
            row.policy,
            rates(&row.zero_shot_success),
            rates(&row.one_shot_success),
            fmt(&row.one_shot_return)
        );
    }
    for (name, c) in &r.closeness {
        icrl_env::say!("one-shot action distance to {name}: {c}");
    }
    for (name, i) in &r.order_free {
        icrl_env::say!("order-free one-shot distance (best stroke order) of {name}: {i}");
    }
    if !r.suboptimal_demos.is_empty() {
        icrl_env::say!("suboptimal demonstrations (the expert's actions with noise executed, rewards true): distance ± 95% interval");
        icrl_env::say!(
            "{:>10} {:>17} {:>17} {:>20} {:>22}",
            "demo noise",
            "demonstration",
            "trial",
            "trial - demo",
            "trial, rewards mean"
        );
        for s in &r.suboptimal_demos {
            icrl_env::say!(
                "{:>10} {:>17} {:>17} {:>20} {:>22}",
                s.demo_noise,
                s.demonstration.to_string(),
                s.trial.to_string(),
                s.trial_less_demonstration.to_string(),
                s.trial_rewards_replaced.to_string()
            );
        }
        for s in &r.suboptimal_demos {
            let floors: Vec<String> =
                s.floors.iter().map(|(name, i)| format!("{name} {i}")).collect();
            if !floors.is_empty() {
                icrl_env::say!(
                    "the floors' trial after the demonstrations at noise {}: {}",
                    s.demo_noise,
                    floors.join(", ")
                );
            }
        }
    }
    if !r.attempts.is_empty() {
        icrl_env::say!("attempts (no demonstration; each after the policy's own earlier attempts and rewards): distance ± 95% interval");
        let header: Vec<String> =
            (1..=spec.measures.attempts).map(|k| format!("attempt {k}")).collect();
        icrl_env::say!(
            "{:<24} {}",
            "policy",
            header.iter().map(|h| format!("{h:>17}")).collect::<String>()
        );
        for c in &r.attempts {
            let cells: String =
                c.distance.iter().map(|i| format!("{:>17}", i.to_string())).collect();
            icrl_env::say!("{:<24} {cells}", c.policy);
        }
        if !r.attempts_explored.is_empty() {
            if spec.measures.attempt_noise_learned {
                icrl_env::say!(
                    "the same, exploring with the model's learned noise on all attempts but the last:"
                );
            } else {
                icrl_env::say!(
                    "the same, exploring (noise {} on all attempts but the last):",
                    spec.measures.attempt_noise
                );
            }
            for c in &r.attempts_explored {
                let cells: String =
                    c.distance.iter().map(|i| format!("{:>17}", i.to_string())).collect();
                icrl_env::say!("{:<24} {cells}", c.policy);
            }
        }
        if let Some(c) = &r.attempts_rewards_replaced {
            icrl_env::say!("the model again, every reward it reads replaced by one constant:");
            let cells: String =
                c.distance.iter().map(|i| format!("{:>17}", i.to_string())).collect();
            icrl_env::say!("{:<24} {cells}", c.policy);
        }
        if let Some(model) = r.attempts.first() {
            let gains: Vec<String> = model
                .gains()
                .iter()
                .enumerate()
                .map(|(j, g)| format!("attempt {} - 1: {g}", j + 2))
                .collect();
            icrl_env::say!("model, paired: {}", gains.join("; "));
            let below: Vec<String> =
                model.success.iter().map(|s| format!("{:.0}%", 100.0 * s[0].rate)).collect();
            icrl_env::say!("model, share of attempts under {lo}: {}", below.join(" / "));
        }
    }
    Ok(())
}
