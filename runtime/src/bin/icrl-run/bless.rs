//! `icrl-run bless`: records a model folder's eval.json, atomically.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use icrl_env::shared::io::{read_bounded, FileKind};
use icrl_env::Split;
use icrl_runtime::SealRule;

use crate::load::refuse_contradiction;

/// The arguments of `icrl-run bless`.
#[derive(Args)]
pub struct BlessArgs {
    /// The model folder (holding model.onnx).
    dir: PathBuf,
    /// train (the model's pretraining pool) or test (held out).
    #[arg(long, default_value = "test")]
    split: Split,
    /// Number of tasks; default: 200 (ICRL), 50 (MAML).
    #[arg(long)]
    tasks: Option<usize>,
    /// Seed of the evaluation tasks.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Tolerance recorded for every mean distance.
    #[arg(long, default_value_t = icrl_runtime::report::check::DEFAULT_TOLERANCE)]
    tolerance: f64,
    /// Tolerance recorded for each step of the one-shot curve.
    #[arg(long, default_value_t = icrl_runtime::report::check::DEFAULT_CURVE_TOLERANCE)]
    curve_tolerance: f64,
    /// Also record a new backend-test data set: test_data_set_0's inputs with the outputs tract computes now.
    #[arg(long)]
    data_set: bool,
    /// Bless a model file that carries no integrity seal (with a warning)
    /// instead of refusing it.
    #[arg(long)]
    allow_unsealed: bool,
    /// Also record the model's curve over N attempts with no
    /// demonstration (a model trained on its own attempts); the gate then
    /// re-plays each attempt's distance.
    #[arg(long, value_name = "N", default_value_t = 0)]
    attempts: usize,
}

/// Runs `icrl-run bless`.
pub fn run(args: BlessArgs, rule: SealRule) -> Result<()> {
    refuse_contradiction(rule, args.allow_unsealed)?;
    let spec = icrl_runtime::report::check::BlessSpec {
        split: args.split,
        tasks: args.tasks,
        seed: args.seed,
        tolerance: args.tolerance,
        curve_tolerance: args.curve_tolerance,
        data_set: args.data_set,
        allow_unsealed: args.allow_unsealed,
        attempts: args.attempts,
        ..Default::default()
    };
    let dir = args.dir;
    let onnx = dir.join("model.onnx");
    if let Ok(b) = read_bounded(&onnx, FileKind::Model) {
        if spec.allow_unsealed
            && icrl_model_file::integrity::verify(&b)
                == Ok(icrl_model_file::integrity::Integrity::Unsealed)
        {
            let name = onnx.display().to_string();
            eprintln!("warning: {}", icrl_runtime::seal_rule::unsealed_warning(&name));
        }
    }
    for path in icrl_runtime::report::check::bless(&dir, &spec)
        .with_context(|| format!("while blessing {}", dir.display()))?
    {
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}
