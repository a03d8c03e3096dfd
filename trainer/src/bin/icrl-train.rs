//! `icrl-train`: pretrain the ICRL policy (or meta-train the MAML baseline,
//! `kind = "maml"`, e.g. `--config trainer/configs/maml-tiny.toml`) and export
//! every checkpoint as ONNX.
//!
//! `icrl-train --config trainer/configs/tiny.toml --steps 2000 --out runs/tiny`
//! reaches, on held-out synthetic glyphs, a closed-loop one-shot distance well
//! below its zero-shot distance (see docs/RESULTS.md for measured figures).

/// mimalloc keeps freed pages for reuse: with the system allocator every
/// large tensor of a step is a fresh mmap whose pages fault in again, which
/// cost about a third of the decoder's time (docs/PERFORMANCE.md).
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use icrl_trainer::{Error, TrainConfig};

/// Pretrain the ICRL transformer (or meta-train the MAML baseline) on expert stroke sequences.
#[derive(Parser)]
#[command(name = "icrl-train", version)]
struct Args {
    /// A TOML preset (trainer/configs/*.toml); defaults to the built-in tiny preset.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override the number of optimiser steps.
    #[arg(long)]
    steps: Option<usize>,
    /// Override the run's seed (weights, data stream, dropout; the config's
    /// `seed`, 0 in every preset).
    #[arg(long)]
    seed: Option<u64>,
    /// Output folder (metrics, checkpoints, curves). A folder that already
    /// holds a run is refused unless --force.
    #[arg(long, default_value = "runs/tiny")]
    out: PathBuf,
    /// Continue the run in this folder from its latest checkpoint, under its
    /// own config.toml: --set may change only threads, device and eval.*.
    #[arg(long, conflicts_with_all = ["config", "out", "force"])]
    resume: Option<PathBuf>,
    /// Replace the run in --out (its config, metrics and checkpoints).
    #[arg(long)]
    force: bool,
    /// Override any config field: `--set optim.lr=3e-4 --set data.n=16`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Print the resolved configuration and exit.
    #[arg(long)]
    print_config: bool,
    /// Print the SHA-256 of each array (images, steps, targets, mask,
    /// dynamics) of the run's first N training batches, as its data stream
    /// draws them, as JSON, and exit (what `icrl.data` must reproduce).
    #[arg(long, value_name = "N")]
    data_digest: Option<usize>,
    /// No progress bar (or, when stderr is not a terminal, no progress lines).
    #[arg(long)]
    quiet: bool,
}

fn run(args: Args) -> anyhow::Result<()> {
    let (mut cfg, out, resume) = match &args.resume {
        Some(dir) => {
            let path = dir.join("config.toml");
            (
                TrainConfig::read(&path)
                    .with_context(|| format!("while reading {}", path.display()))?,
                dir.clone(),
                true,
            )
        }
        None => {
            let cfg = match &args.config {
                Some(p) => TrainConfig::read(p)?,
                None => TrainConfig::default(),
            };
            (cfg, args.out.clone(), false)
        }
    };
    // --seed and --steps set their fields after the --set overrides, so they win over them.
    cfg = cfg.with_overrides_unvalidated(&args.overrides)?;
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(s) = args.steps {
        cfg.steps = s;
    }
    cfg.validate()?;
    if args.print_config {
        icrl_env::say!("{}", toml::to_string(&cfg)?);
        return Ok(());
    }
    if let Some(n) = args.data_digest {
        let builder = cfg.data.training_builder()?;
        let mut rng = icrl_trainer::config::DataSection::training_stream(cfg.seed);
        let digests = (0..n)
            .map(|_| {
                Ok(icrl_trainer::batch_stream::batch_digest(
                    &builder.build(cfg.data.batch_size, &mut rng)?,
                ))
            })
            .collect::<Result<Vec<_>, icrl_env::Error>>()?;
        icrl_env::say!("{}", serde_json::to_string_pretty(&digests)?);
        return Ok(());
    }
    let opts = icrl_trainer::train::TrainOptions {
        resume,
        overwrite: args.force,
        progress: !args.quiet,
        ..Default::default()
    };
    let summary = icrl_trainer::train::train(&cfg, &out, &opts).context("while training")?;
    icrl_env::say!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

fn main() -> ExitCode {
    if let Some(problem) = icrl_trainer::process::thread_settings_problem() {
        eprintln!("error: {problem}");
        return ExitCode::from(2);
    }
    icrl_trainer::process::configure(); // before any thread starts
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            let bad_input = e.chain().any(|c| {
                c.downcast_ref::<Error>().is_some_and(Error::is_bad_input)
                    || c.downcast_ref::<icrl_env::Error>().is_some()
            });
            ExitCode::from(if bad_input { 2 } else { 1 })
        }
    }
}
