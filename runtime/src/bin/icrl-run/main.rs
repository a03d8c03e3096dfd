//! `icrl-run`: one-shot in-context RL with an exported policy, run by tract.
//!
//! - `icrl-run --demo examples/demo.json [--model m.onnx] [--png out.png]`: reads
//!   the demonstration, writes the query closed loop, prints JSON.
//! - `icrl-run eval --model m.onnx --split test --tasks 200 [--json]`.
//! - `icrl-run maml --model maml.onnx --split test --tasks 100 --steps 16 --episodes 16`:
//!   adapts a MAML policy on each task's demonstrations with tract and reports the
//!   trial distance after 0, 1, 2, 4, 8, 16 gradient steps.
//! - `icrl-run compare --icrl m.onnx --maml maml.onnx [--png plot.png]`: distance
//!   against demonstrated episodes (MAML 0 to 256, ICRL 0 to what its
//!   context holds).
//! - `icrl-run info m.onnx`.
//! - `icrl-run seal m.onnx ...`: adds the integrity seal (a SHA-256 digest) to
//!   exports made before sealing, so that damage to them is detected at load.
//!
//! Every command loads unsealed model files with a warning, or refuses them
//! with `--require-seal` or ICRL_REQUIRE_SEAL=1; `check` and `bless` refuse
//! them unless `--allow-unsealed`.
//!
//! Exit codes: 0 success, 2 bad usage or bad input, 1 other failure; `check`:
//! 1 a figure regressed, 3 some models skipped (not re-run here).

mod bless;
mod check;
mod compare;
mod eval;
mod gallery;
mod info;
mod load;
mod maml;
mod seal;
mod sign;
mod task_args;
mod write;

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};
use icrl_runtime::SealRule;

/// One-shot in-context RL on the Omniglot stroke environment with an exported policy.
#[derive(Parser)]
#[command(name = "icrl-run", version, args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: write::RunArgs,
    /// Refuse every model file that carries no integrity seal (as
    /// ICRL_REQUIRE_SEAL=1 does); without it such a file runs with a warning.
    #[arg(long, global = true)]
    require_seal: bool,
    /// Load only model files signed by this public key (a file from
    /// `icrl-run keygen`; or the file ICRL_TRUSTED_KEY names): each needs
    /// MODEL.sig beside it (`icrl-run sign`) over exactly its bytes.
    #[arg(long, global = true, value_name = "FILE")]
    trusted_key: Option<std::path::PathBuf>,
}

#[derive(Subcommand)]
enum Command {
    /// Closed-loop evaluation on a task set, with the reference policies on the same tasks.
    Eval(eval::EvalArgs),
    /// Adapt a MAML policy on demonstrations of each task (in tract) and report
    /// the trial distance after 0, 1, 2, 4, .. gradient steps.
    Maml(maml::MamlArgs),
    /// Held-out distance against the number of demonstrated episodes: MAML
    /// (0, 1, 2, 4, .. up to --max-episodes; with --steps gradient steps, and in
    /// one pass over the demonstrations) against ICRL (0 to K - 1 for a model
    /// trained on K episodes).
    Compare(compare::CompareArgs),
    /// The regression gate: for each model folder (model.onnx, test_data_set_*/,
    /// eval.json), load the file, replay every data set in tract and re-run the
    /// recorded evaluation within its stated tolerance. Unsealed files are
    /// refused unless --allow-unsealed. Exit 0 all pass, 1 a figure
    /// regressed, 2 bad input, 3 some models skipped (not re-run here).
    Check(check::CheckArgs),
    /// Record a model folder's eval.json (with the tolerances its check uses), atomically.
    Bless(bless::BlessArgs),
    /// A gallery: one row per task (its demonstration and goal first), one
    /// column per model, each cell the character the model wrote closed loop
    /// with its distance.
    Gallery(gallery::GalleryArgs),
    /// Seal exported models made before sealing: add the SHA-256 digest that
    /// the runtime checks at load (every other byte is kept). A file is sealed
    /// only when it loads and replays every backend-test data set beside it
    /// (test_data_set_*/ in its folder) within 1e-4; a file with none is
    /// refused unless --without-data-set. A sealed file is left as it is.
    Seal(seal::SealArgs),
    /// Print a model's metadata and training configuration.
    Info(info::InfoArgs),
    /// Make an Ed25519 key pair for signing models (NAME.key, NAME.pub).
    Keygen(sign::KeygenArgs),
    /// Sign model files with a secret key: MODEL.sig beside each, which
    /// `--trusted-key` checks against the file's bytes.
    Sign(sign::SignArgs),
}

fn main() -> ExitCode {
    icrl_runtime::guard::silence_caught_panics();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if let Some(Exit(code, _)) = e.downcast_ref::<Exit>() {
                return ExitCode::from(*code);
            }
            let bad_input = e.chain().any(|c| {
                c.downcast_ref::<icrl_runtime::Error>().is_some_and(|e| e.is_bad_input())
                    || c.downcast_ref::<icrl_env::Error>().is_some()
            });
            ExitCode::from(if bad_input { 2 } else { 1 })
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let rule = SealRule::required_or_env(cli.require_seal)?;
    load::set_trusted_key(cli.trusted_key.as_deref())?;
    // Each part of a long evaluation as it ends, on stderr: a log (Slurm, a
    // pipe) would otherwise hold nothing between the start and the report.
    icrl_runtime::progress::set_sink(Box::new(|line| eprintln!("icrl-run: {line}")));
    match cli.command {
        Some(Command::Eval(args)) => eval::run(args, rule),
        Some(Command::Maml(args)) => maml::run(args, rule),
        Some(Command::Compare(args)) => compare::run(args, rule),
        Some(Command::Check(args)) => check::run(args, rule),
        Some(Command::Bless(args)) => bless::run(args, rule),
        Some(Command::Gallery(args)) => gallery::run(args, rule),
        Some(Command::Seal(args)) => seal::run(args),
        Some(Command::Info(args)) => info::run(args, rule),
        Some(Command::Keygen(args)) => sign::keygen(args),
        Some(Command::Sign(args)) => sign::sign(args),
        None => write::run(cli.run, rule),
    }
}

/// A failure that carries its own exit code.
#[derive(Debug)]
pub struct Exit(pub u8, pub String);

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.1)
    }
}

impl std::error::Error for Exit {}
