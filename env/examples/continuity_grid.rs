//! Chooses `reward-continuity`'s settings on training tasks: its attempts
//! curve, and its trial after one noisy demonstration, over a small grid of
//! `step_sd`, `jump` and `floor`, beside `reward-image`.
//!
//! `cargo run --release -p icrl-env --example continuity_grid -- [TASKS] [SOURCE]`
//! (SOURCE `synthetic`, the default, or `omniglot`, which reads OMNIGLOT_DIR).
//! Training split, tasks of seed 7, the environment's defaults. The settings
//! chosen are those of the least mean of attempt 2, attempt 3 and the trial
//! after the demonstration.

use std::sync::Arc;

use icrl_env::{
    attempt_tasks, evaluate_attempts, rollout, Actor, ContinuityConfig, ContinuityOracle, Corpus,
    DataConfig, EnvConfig, ImageOracle, Policy, PoolSize, SourceKind, Split, Task, TaskSampler,
};

/// The trial's mean distance after one demonstration with executed-action noise `sd`.
fn trial_after_noisy_demo(
    p: &mut dyn Policy,
    tasks: &[Task],
    cfg: &EnvConfig,
    sd: f32,
) -> anyhow::Result<f64> {
    let mut noisy = cfg.clone();
    noisy.augment.stroke_noise = sd;
    let mut sum = 0.0;
    for (i, t) in tasks.iter().enumerate() {
        let seq = [t.clone(), t.clone()];
        let recs = rollout(&seq, &[Actor::Demonstrator, Actor::Policy], p, &noisy, 7 + i as u64)?;
        sum += recs[1].distance();
    }
    Ok(sum / tasks.len().max(1) as f64)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let count: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(100);
    let mut data = DataConfig::default();
    if args.get(2).map(String::as_str) == Some("omniglot") {
        data.source = SourceKind::Omniglot;
    }
    let cfg = EnvConfig::default();
    let corpus = Arc::new(Corpus::from_config(&data, cfg.horizon)?);
    let train = TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, cfg.augment.clone())?;
    let tasks = attempt_tasks(&train, count, 7)?;
    let report = |name: &str, p: &mut dyn Policy| -> anyhow::Result<f64> {
        let curve = evaluate_attempts(p, &tasks, 4, &cfg, 7)?.means();
        let demo = trial_after_noisy_demo(p, &tasks, &cfg, 0.2)?;
        let c: Vec<String> = curve.iter().map(|m| format!("{m:.4}")).collect();
        println!("{name:<34} attempts {}  after a demo at 0.2: {demo:.4}", c.join(" "));
        Ok((curve[1] + curve[2] + demo) / 3.0)
    };
    let mut best: Option<(f64, String)> = None;
    report("reward-image", &mut ImageOracle::default())?;
    for step_sd in [0.05, 0.1, 0.15, 0.2, 0.3] {
        for jump in [0.01, 0.1] {
            for floor in [0.02, 0.1] {
                let c = ContinuityConfig { step_sd, jump, floor, ..Default::default() };
                let name = format!("sd {step_sd} jump {jump} floor {floor}");
                let score = report(&name, &mut ContinuityOracle::new(c))?;
                if best.as_ref().is_none_or(|(b, _)| score < *b) {
                    best = Some((score, name));
                }
            }
        }
    }
    if let Some((score, name)) = best {
        println!("chosen: {name} (mean of attempt 2, attempt 3 and the trial {score:.4})");
    }
    Ok(())
}
