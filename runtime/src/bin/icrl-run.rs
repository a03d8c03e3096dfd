//! `icrl-run`: one-shot in-context RL with an exported policy, run by tract.
//!
//! - `icrl-run --demo examples/demo.json [--model m.onnx] [--png out.png]`: reads
//!   the demonstration, writes the query closed loop, prints JSON.
//! - `icrl-run eval --model m.onnx --split test --tasks 200 [--json]`.
//! - `icrl-run maml --model maml.onnx --split test --tasks 100 --steps 16 --episodes 16`:
//!   adapts a MAML policy on each task's demonstrations with tract and reports the
//!   trial distance after 0, 1, 2, 4, 8, 16 gradient steps.
//! - `icrl-run compare --icrl m.onnx --maml maml.onnx [--png plot.png]`: distance
//!   against demonstrated episodes (MAML 0 to 256, ICRL 0 and 1).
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

use icrl_env::shared::io::{read_bounded, FileKind};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use icrl_env::{DemoFile, Pairing, PoolSize, SourceKind, Split};
use icrl_runtime::report::icrl_vs_maml::compare;
use icrl_runtime::report::icrl_vs_maml_plot::plot_comparison;
use icrl_runtime::{evaluate_policy, AdaptConfig, EvalSpec, IcrlPolicy, MamlPolicy, SealRule};
use serde::Serialize;

/// One-shot in-context RL on the Omniglot stroke environment with an exported policy.
#[derive(Parser)]
#[command(name = "icrl-run", version, args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
    /// Refuse every model file that carries no integrity seal (as
    /// ICRL_REQUIRE_SEAL=1 does); without it such a file runs with a warning.
    #[arg(long, global = true)]
    require_seal: bool,
}

#[derive(Args)]
struct RunArgs {
    /// The policy (.onnx); default: the model shipped with the binary.
    #[arg(long)]
    model: Option<PathBuf>,
    /// The demo file (docs/demo-format.md).
    #[arg(long)]
    demo: Option<PathBuf>,
    /// Also render to this PNG: the demonstration | the query goal | the written character over the faded goal.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Learn from its own rewards instead: play N attempts at the demo's
    /// query with no demonstration, each after the attempts before it and
    /// their rewards (default model: the shipped attempts model,
    /// models/tiny-attempts-synthetic); prints a table of the attempts, the
    /// JSON with --json, and with --png the goal | attempt 1 | ... | attempt N.
    #[arg(long, value_name = "N", requires = "demo")]
    attempts: Option<usize>,
    /// With --attempts: print JSON instead of a table.
    #[arg(long, requires = "attempts")]
    json: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Closed-loop evaluation on a task set, with the reference policies on the same tasks.
    Eval {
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
        /// Also evaluate with every fed-back reward replaced by the expert's expected reward.
        #[arg(long)]
        constant_reward: bool,
        /// Also evaluate with blank goal images: `trial` (the episodes the
        /// model writes; demonstrations keep theirs) or `all`.
        #[arg(long, value_name = "trial|all")]
        blank_goal: Option<icrl_env::GoalBlanking>,
        /// Draw the held-out tasks with the standard augmentations (the
        /// paper's Table 1, DESIGN section 1) instead of the model's trained
        /// ones: scores a model trained with an augmentation removed on the
        /// standard held-out tasks.
        #[arg(long)]
        standard_augment: bool,
        /// Also measure how close the model's one-shot actions are to F-PS's and copy's.
        #[arg(long)]
        closeness: bool,
        /// Also evaluate the drawing-order oracles, told each trial's dynamics
        /// and ink but not its stroke order: `order-blind` (the geometric
        /// median over all orders, open loop), `order-mean` (their mean, the
        /// squared-error optimum), `order-demo` (in the order the
        /// demonstration suggests), `order-search` (posterior
        /// sampling over orders, updated by the rewards) and `order-canonical`
        /// (the same search, deterministic).
        #[arg(long)]
        oracles: bool,
        /// Also play N attempts at each task with no demonstration, each after
        /// the model's own earlier attempts and their rewards (attempt 1 is
        /// zero-shot), with the reward-learning references on the same tasks:
        /// `reward-trilateration` (rewards only), `reward-image` (told what the
        /// model is told: the image and its own actions, pens and rewards),
        /// `reward-ink` (privileged: told the ink through the true dynamics)
        /// and `mean`. The model's block_size must hold N episodes.
        #[arg(long, value_name = "N", default_value_t = 0)]
        attempts: usize,
        /// With --attempts: also play every policy's curve exploring, with
        /// Gaussian noise of this deviation on the actions of all attempts but
        /// the last.
        #[arg(long, value_name = "SD", default_value_t = 0.0, requires = "attempts")]
        attempt_noise: f32,
        /// With --attempts: play the exploring curves with the model's own
        /// learned deviations (a model trained with `explore.learned`; its
        /// metadata `attempt_scales`), the references with the same ones.
        #[arg(long, requires = "attempts", conflicts_with = "attempt_noise")]
        attempt_noise_learned: bool,
        /// With --attempts: also play the model's curve with every reward it
        /// reads replaced by the mean reward of its own curve (the rewards
        /// ablation: what is left of the gain is not the rewards').
        #[arg(long, requires = "attempts")]
        ablate_rewards: bool,
        /// Also prompt the model with suboptimal demonstrations: at each of
        /// these deviations (comma-separated), the expert's actions with
        /// that much Gaussian noise executed, rewards true; each level again
        /// with the rewards replaced by their mean (the paper's section 3.1).
        #[arg(long, value_name = "SD,..", value_delimiter = ',')]
        demo_noise: Vec<f32>,
        /// Also score the one-shot trials order-free: against the trial's ink
        /// in its best stroke order and directions (which a goal image does
        /// not show), for the model and the references.
        #[arg(long)]
        order_free: bool,
        /// With --attempts: draw the curves (distance against attempt) to this PNG.
        #[arg(long, value_name = "FILE", requires = "attempts")]
        attempts_png: Option<PathBuf>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Adapt a MAML policy on demonstrations of each task (in tract) and report
    /// the trial distance after 0, 1, 2, 4, .. gradient steps.
    Maml {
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
    },
    /// Held-out distance against the number of demonstrated episodes: MAML
    /// (0, 1, 2, 4, .. up to --max-episodes; with --steps gradient steps, and in
    /// one pass over the demonstrations) against ICRL (0 and 1).
    Compare {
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
    },
    /// The regression gate: for each model folder (model.onnx, test_data_set_*/,
    /// eval.json), load the file, replay every data set in tract and re-run the
    /// recorded evaluation within its stated tolerance. Unsealed files are
    /// refused unless --allow-unsealed. Exit 0 all pass, 1 a figure
    /// regressed, 2 bad input, 3 some models skipped (not re-run here).
    Check {
        /// Model folders (the layout of models/).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Tolerance on every recorded mean distance; default: eval.json's,
        /// else 2e-5 (at most 1e-3).
        #[arg(long)]
        tolerance: Option<f64>,
        /// Tolerance on each step of the one-shot curve; default: eval.json's,
        /// else 2e-5 (at most 1e-3).
        #[arg(long)]
        curve_tolerance: Option<f64>,
        /// Check model files that carry no integrity seal (with a warning)
        /// instead of refusing them as bad input.
        #[arg(long)]
        allow_unsealed: bool,
        /// Exit 0 even when some models could not be re-run here (an Omniglot
        /// model without OMNIGLOT_DIR); without it a skip exits 3.
        #[arg(long)]
        allow_skips: bool,
        /// Print JSON instead of lines.
        #[arg(long)]
        json: bool,
    },
    /// Record a model folder's eval.json (with the tolerances its check uses), atomically.
    Bless {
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
    },
    /// A gallery: one row per task (its demonstration and goal first), one
    /// column per model, each cell the character the model wrote closed loop
    /// with its distance.
    Gallery {
        /// The policies (.onnx), one column each.
        #[arg(long, required = true, num_args = 1..)]
        models: Vec<PathBuf>,
        /// A column title per model (repeat the flag); default: each model's run folder.
        #[arg(long = "label")]
        labels: Vec<String>,
        /// Tasks (rows).
        #[arg(long, default_value_t = 6)]
        tasks: usize,
        /// train (the first model's pretraining pool) or test (held out).
        #[arg(long, default_value = "test")]
        split: Split,
        /// Seed of the tasks.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Side of a cell in pixels.
        #[arg(long, default_value_t = 160)]
        side: u32,
        /// Show each model's own attempts 1..N instead (no demonstration; each
        /// attempt after its earlier ones and their rewards).
        #[arg(long, value_name = "N")]
        attempts: Option<usize>,
        /// With --attempts: Gaussian noise of this deviation on the actions of
        /// every attempt but the last (exploration, as `eval --attempt-noise`).
        #[arg(long, value_name = "SD", default_value_t = 0.0, requires = "attempts")]
        attempt_noise: f32,
        /// The PNG to write.
        #[arg(long)]
        png: PathBuf,
        /// Print the distances as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Seal exported models made before sealing: add the SHA-256 digest that
    /// the runtime checks at load (every other byte is kept). A file is sealed
    /// only when it loads and replays every backend-test data set beside it
    /// (test_data_set_*/ in its folder) within 1e-4; a file with none is
    /// refused unless --without-data-set. A sealed file is left as it is.
    Seal {
        /// The policies (.onnx).
        #[arg(required = true)]
        models: Vec<PathBuf>,
        /// Seal a file that has no backend-test data set beside it, checked
        /// only by loading it (a damaged file that still loads gets sealed).
        #[arg(long)]
        without_data_set: bool,
    },
    /// Print a model's metadata and training configuration.
    Info {
        /// The policy (.onnx).
        model: PathBuf,
    },
}

/// Which tasks to evaluate on.
#[derive(Args)]
struct TaskArgs {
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
    fn spec(&self) -> EvalSpec {
        EvalSpec { source: self.source, ..EvalSpec::new(self.split, self.tasks, self.seed) }
    }
}

/// How MAML adapts.
#[derive(Args)]
struct AdaptArgs {
    /// Demonstrated episodes per gradient step (windows of this many when there are more).
    #[arg(long, default_value_t = 16)]
    batch_episodes: usize,
    /// Inner learning rate; default: the meta-learned one in the file.
    #[arg(long)]
    inner_lr: Option<f32>,
}

impl AdaptArgs {
    fn config(&self, steps: usize) -> Result<AdaptConfig> {
        if self.batch_episodes == 0 || self.inner_lr.is_some_and(|l| !(l.is_finite() && l > 0.0)) {
            return Err(icrl_runtime::Error::BadInput(
                "--batch-episodes must be positive and --inner-lr a positive number".into(),
            )
            .into());
        }
        Ok(AdaptConfig { steps, batch_episodes: self.batch_episodes, inner_lr: self.inner_lr })
    }
}

fn load(model: &Option<PathBuf>, rule: SealRule) -> Result<IcrlPolicy> {
    Ok(match model {
        Some(p) => load_icrl(p, rule)?,
        None => icrl_runtime::default_policy()?,
    })
}

/// Says so when a model file carries no seal: damage to it cannot be detected.
fn warn_unsealed(info: &icrl_runtime::ModelInfo, path: &Path) {
    if info.digest.is_none() {
        let path = path.display().to_string();
        eprintln!("warning: {}", icrl_runtime::seal_rule::unsealed_warning(&path));
    }
}

fn load_icrl(path: &Path, rule: SealRule) -> Result<IcrlPolicy> {
    let p = IcrlPolicy::load_with(path, rule)?;
    warn_unsealed(p.info(), path);
    Ok(p)
}

fn load_maml(path: &Path, rule: SealRule) -> Result<MamlPolicy> {
    let p = MamlPolicy::load_with(path, rule)?;
    warn_unsealed(p.info(), path);
    Ok(p)
}

/// Loads the bytes as either kind of policy and returns its metadata.
fn load_any(
    bytes: &[u8],
    name: &str,
    rule: SealRule,
) -> Result<icrl_runtime::ModelInfo, icrl_runtime::Error> {
    match IcrlPolicy::from_bytes_with(bytes, name, rule) {
        Ok(p) => Ok(p.info().clone()),
        Err(icrl_runtime::Error::Foreign { .. }) => {
            Ok(MamlPolicy::from_bytes_with(bytes, name, rule)?.info().clone())
        }
        Err(e) => Err(e),
    }
}

/// Seals each file that loads and reproduces its backend-test data sets.
fn seal(models: &[PathBuf], without_data_set: bool) -> Result<()> {
    use icrl_runtime::report::check::{data_sets, DATA_SET_TOLERANCE};
    for path in models {
        let name = path.display().to_string();
        let bytes = read_bounded(path, FileKind::Model)
            .map_err(|e| icrl_runtime::Error::Io { path: name.clone(), reason: e.to_string() })?;
        let sealed = icrl_model_file::integrity::seal(&bytes).map_err(|d| {
            icrl_runtime::Error::Damaged { path: name.clone(), reason: d.to_string() }
        })?;
        // Only a file that loads as a policy is sealed: sealing must not bless a broken one.
        let info = load_any(&sealed, &name, SealRule::Required)?;
        if sealed == bytes {
            eprintln!("{name} is already sealed (sha256 {})", info.digest.unwrap_or_default());
            continue;
        }
        // Loading is not enough: a damaged weight still loads. The file must
        // also compute what it computed when it was exported.
        let folder = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let sets = data_sets(&folder)?;
        if sets.is_empty() && !without_data_set {
            return Err(icrl_runtime::Error::BadInput(format!(
                "{name}: no backend-test data set (test_data_set_*/) beside it, so nothing shows \
                 that it is undamaged; --without-data-set seals it after loading it only"
            ))
            .into());
        }
        for set in &sets {
            let err = icrl_runtime::data_set_replay::replay_data_set(path, set)?;
            if !(err <= DATA_SET_TOLERANCE) {
                return Err(icrl_runtime::Error::BadInput(format!(
                    "{name} is not sealed: it replays {} with relative error {err:e}, over \
                     {DATA_SET_TOLERANCE:e}, so it no longer computes what was exported",
                    set.display()
                ))
                .into());
            }
        }
        icrl_env::shared::io::write_atomic(path, &sealed)?;
        eprintln!(
            "sealed {name} (sha256 {}; {} data set(s) replayed)",
            info.digest.unwrap_or_default(),
            sets.len()
        );
    }
    Ok(())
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
    match cli.command {
        Some(Command::Maml { model, tasks, steps, episodes, adapt, json }) => {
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
        Some(Command::Compare { icrl, maml, tasks, steps, max_episodes, adapt, png, json }) => {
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
            let c = compare(&icrl, &maml, &tasks.spec(), max_episodes, adapt)
                .context("while comparing")?;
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
        Some(Command::Check {
            dirs,
            tolerance,
            curve_tolerance,
            allow_unsealed,
            allow_skips,
            json,
        }) => {
            refuse_contradiction(rule, allow_unsealed)?;
            let opts = icrl_runtime::report::check::CheckOptions {
                tolerance,
                curve_tolerance,
                allow_unsealed,
            };
            Ok(check(&dirs, &opts, allow_skips, json)?)
        }
        Some(Command::Bless {
            dir,
            split,
            tasks,
            seed,
            tolerance,
            curve_tolerance,
            data_set,
            allow_unsealed,
            attempts,
        }) => {
            refuse_contradiction(rule, allow_unsealed)?;
            let spec = icrl_runtime::report::check::BlessSpec {
                split,
                tasks,
                seed,
                tolerance,
                curve_tolerance,
                data_set,
                allow_unsealed,
                attempts,
                ..Default::default()
            };
            let onnx = dir.join("model.onnx");
            if let Ok(b) = read_bounded(&onnx, FileKind::Model) {
                if allow_unsealed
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
        Some(Command::Gallery {
            models,
            labels,
            tasks,
            split,
            seed,
            side,
            attempts,
            attempt_noise,
            png,
            json,
        }) => {
            if !labels.is_empty() && labels.len() != models.len() {
                return Err(icrl_runtime::Error::BadInput(format!(
                    "{} --label for {} --models: give one per model or none",
                    labels.len(),
                    models.len()
                ))
                .into());
            }
            let loaded = models
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    Ok((
                        labels
                            .get(i)
                            .cloned()
                            .unwrap_or_else(|| icrl_runtime::report::gallery::default_label(p)),
                        load_icrl(p, rule)?,
                    ))
                })
                .collect::<Result<Vec<_>>>()?;
            let spec = EvalSpec::new(split, tasks, seed);
            if let Some(n) = attempts {
                let (g, pic) = icrl_runtime::report::gallery::attempt_gallery(
                    &loaded,
                    &spec,
                    n,
                    attempt_noise,
                    side,
                )
                .context("while drawing the attempts gallery")?;
                icrl_env::shared::picture::save_png(&pic, &png)?;
                if json {
                    icrl_env::say!("{}", serde_json::to_string_pretty(&g)?);
                } else {
                    eprintln!("wrote {}", png.display());
                }
                return Ok(());
            }
            let (g, pic) = icrl_runtime::report::gallery::gallery(&loaded, &spec, side)
                .context("while drawing the gallery")?;
            icrl_env::shared::picture::save_png(&pic, &png)?;
            eprintln!("wrote {}", png.display());
            if json {
                icrl_env::say!("{}", serde_json::to_string_pretty(&g)?);
            } else {
                for (label, j) in g.models.iter().zip(0..) {
                    let mean =
                        g.distances.iter().map(|r| r[j]).sum::<f64>() / g.distances.len() as f64;
                    icrl_env::say!(
                        "{label}: mean distance {mean:.4} over {} tasks",
                        g.distances.len()
                    );
                }
            }
            Ok(())
        }
        Some(Command::Info { model }) => {
            let bytes = read_bounded(&model, FileKind::Model).map_err(|e| {
                icrl_runtime::Error::Io { path: model.display().to_string(), reason: e.to_string() }
            })?;
            let name = model.display().to_string();
            let info = &load_any(&bytes, &name, rule)?;
            warn_unsealed(info, &model);
            #[derive(Serialize)]
            struct Out<'a> {
                info: &'a icrl_runtime::ModelInfo,
                training_config: Option<serde_json::Value>,
            }
            let mut shown = info.clone();
            shown.metadata.remove("config");
            icrl_env::say!(
                "{}",
                serde_json::to_string_pretty(&Out {
                    info: &shown,
                    training_config: info.training_config()
                })?
            );
            Ok(())
        }
        Some(Command::Seal { models, without_data_set }) => seal(&models, without_data_set),
        Some(Command::Eval {
            model,
            split,
            tasks,
            source,
            n,
            pairing,
            seed,
            constant_reward,
            blank_goal,
            standard_augment,
            closeness,
            oracles,
            attempts,
            attempts_png,
            attempt_noise,
            attempt_noise_learned,
            ablate_rewards,
            demo_noise,
            order_free,
            json,
        }) => {
            let augment = standard_augment.then(icrl_env::AugmentConfig::default);
            let spec = EvalSpec {
                split,
                tasks,
                source,
                n,
                pairing,
                seed,
                constant_reward,
                blank_goal,
                augment,
                oracles,
                attempts,
                attempt_noise,
                attempt_noise_learned,
                attempts_reward_ablation: ablate_rewards,
                demo_noise,
                order_free,
            };
            if !(attempt_noise.is_finite() && attempt_noise >= 0.0) {
                return Err(icrl_runtime::Error::BadInput(format!(
                    "--attempt-noise must be finite and >= 0, got {attempt_noise}"
                ))
                .into());
            }
            if attempts_png.is_some() && attempts == 0 {
                return Err(icrl_runtime::Error::BadInput(
                    "--attempts-png needs --attempts N (N >= 1)".into(),
                )
                .into());
            }
            eval(&load(&model, rule)?, &spec, closeness, json, attempts_png.as_deref())
        }
        None => {
            let demo_path = cli
                .run
                .demo
                .context(
                    "give --demo FILE, or a subcommand: eval, maml, compare, check, bless, \
                     gallery, seal, info (see --help)",
                )
                .map_err(|e| anyhow::Error::from(icrl_runtime::Error::BadInput(e.to_string())))?;
            let demo = DemoFile::read(&demo_path)?;
            if let Some(n) = cli.run.attempts {
                let policy = match &cli.run.model {
                    Some(p) => load_icrl(p, rule)?,
                    None => icrl_runtime::attempts_policy()?,
                };
                return attempts(&policy, &demo, n, cli.run.png.as_deref(), cli.run.json);
            }
            let policy = load(&cli.run.model, rule)?;
            let out = icrl_runtime::run_demo(&policy, &demo)?;
            if let Some(png) = &cli.run.png {
                render(&demo, &out, png)?;
            }
            icrl_env::say!("{}", serde_json::to_string_pretty(&out)?);
            Ok(())
        }
    }
}

/// Exit code of `check` when a figure regressed (bad input is 2, as everywhere).
const EXIT_REGRESSED: u8 = 1;
/// Exit code of `check` when every model checked passed but some could not
/// be re-run here: a skip is not a pass.
const EXIT_SKIPPED: u8 = 3;

/// `--require-seal` (or ICRL_REQUIRE_SEAL=1) with `--allow-unsealed` asks for
/// two opposite things.
fn refuse_contradiction(rule: SealRule, allow_unsealed: bool) -> Result<()> {
    if allow_unsealed && rule == SealRule::Required {
        return Err(icrl_runtime::Error::BadInput(
            "--allow-unsealed contradicts --require-seal (or ICRL_REQUIRE_SEAL=1)".into(),
        )
        .into());
    }
    Ok(())
}

/// A failure that carries its own exit code.
#[derive(Debug)]
struct Exit(u8, String);

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.1)
    }
}

impl std::error::Error for Exit {}

fn check(
    dirs: &[PathBuf],
    opts: &icrl_runtime::report::check::CheckOptions,
    allow_skips: bool,
    json: bool,
) -> Result<()> {
    use icrl_runtime::report::check::{check_model, Status};
    // `icrl-run check models/*` also names models/README.md: files are not model folders.
    let (files, dirs): (Vec<&PathBuf>, Vec<&PathBuf>) = dirs.iter().partition(|d| d.is_file());
    for f in files {
        eprintln!("note: {} is a file, not a model folder: ignored", f.display());
    }
    if dirs.is_empty() {
        return Err(icrl_runtime::Error::BadInput("no model folder to check".into()).into());
    }
    let results: Vec<_> = dirs.iter().map(|d| check_model(d, opts)).collect();
    for r in results.iter().filter(|r| r.kind.is_some() && !r.sealed) {
        let file = Path::new(&r.dir).join("model.onnx").display().to_string();
        eprintln!("warning: {}", icrl_runtime::seal_rule::unsealed_warning(&file));
    }
    let count = |s: Status| results.iter().filter(|r| r.status == s).count();
    let (pass, regressed, bad, skipped) = (
        count(Status::Pass),
        count(Status::Regressed),
        count(Status::BadInput),
        count(Status::Skipped),
    );
    if json {
        let out = serde_json::json!({"models": results, "passed": pass, "regressed": regressed, "bad_input": bad, "skipped": skipped});
        icrl_env::say!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        for r in &results {
            for f in &r.figures {
                let verdict = if f.pass { "ok" } else { "REGRESSED" };
                icrl_env::say!(
                    "{:<9} {} {}: {:.6} now, {:.6} recorded, tolerance {:.1e}",
                    verdict,
                    r.dir,
                    f.figure,
                    f.now,
                    f.recorded,
                    f.tolerance
                );
            }
            let status = match r.status {
                Status::Pass => "PASS",
                Status::Regressed => "REGRESSED",
                Status::BadInput => "BAD INPUT",
                Status::Skipped => "SKIPPED",
            };
            icrl_env::say!(
                "{status} {}{}",
                r.dir,
                r.message.as_ref().map_or(String::new(), |m| format!(": {m}"))
            );
        }
        icrl_env::say!("{pass} passed, {regressed} regressed, {bad} bad input, {skipped} skipped");
    }
    if bad > 0 {
        return Err(icrl_runtime::Error::BadInput(format!(
            "{bad} model folder(s) could not be checked"
        ))
        .into());
    }
    if regressed > 0 {
        return Err(Exit(EXIT_REGRESSED, format!("{regressed} model(s) regressed")).into());
    }
    if skipped > 0 && !allow_skips {
        return Err(Exit(
            EXIT_SKIPPED,
            format!(
                "{skipped} model(s) skipped, not checked (set OMNIGLOT_DIR, or --allow-skips to \
                 accept the skips)"
            ),
        )
        .into());
    }
    Ok(())
}

fn eval(
    policy: &IcrlPolicy,
    spec: &EvalSpec,
    closeness: bool,
    json: bool,
    attempts_png: Option<&Path>,
) -> Result<()> {
    let mut r = evaluate_policy(policy, spec, true).context("while evaluating")?;
    if closeness {
        r.closeness =
            icrl_runtime::eval::closeness(policy, spec).context("while measuring closeness")?;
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
    }
    if !r.attempts.is_empty() {
        icrl_env::say!("attempts (no demonstration; each after the policy's own earlier attempts and rewards): distance ± 95% interval");
        let header: Vec<String> = (1..=spec.attempts).map(|k| format!("attempt {k}")).collect();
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
            if spec.attempt_noise_learned {
                icrl_env::say!(
                    "the same, exploring with the model's learned noise on all attempts but the last:"
                );
            } else {
                icrl_env::say!(
                    "the same, exploring (noise {} on all attempts but the last):",
                    spec.attempt_noise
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

/// `icrl-run --demo F --attempts N`: the attempts at the demo's query, as a
/// table (or JSON) and a picture.
fn attempts(
    policy: &IcrlPolicy,
    demo: &DemoFile,
    n: usize,
    png: Option<&Path>,
    json: bool,
) -> Result<()> {
    let out = icrl_runtime::run_attempts(policy, demo, n)?;
    if json {
        icrl_env::say!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        icrl_env::say!(
            "{n} attempts at the demo's query, no demonstration, each after the attempts before it and their rewards:"
        );
        for (k, a) in out.iter().enumerate() {
            icrl_env::say!(
                "attempt {}: mean distance {:.4} per step to the expert's actions",
                k + 1,
                a.distance.unwrap_or(f64::NAN)
            );
        }
    }
    if let Some(path) = png {
        use icrl_env::shared::caption::titled_row;
        use icrl_env::shared::picture::{panel, save_png};
        let side = 192u32;
        let lifts = |a: &icrl_runtime::DemoRollout| -> Vec<bool> {
            a.actions
                .iter()
                .enumerate()
                .map(|(t, x)| t == 0 || icrl_env::Action::from_array(*x).is_lift())
                .collect()
        };
        let all: Vec<Vec<bool>> = out.iter().map(lifts).collect();
        let titles: Vec<String> = (1..=n).map(|k| format!("attempt {k}")).collect();
        let mut panels = vec![(panel(&demo.query_goal(), side, None), "goal")];
        for ((a, l), t) in out.iter().zip(&all).zip(&titles) {
            panels.push((panel(&demo.query_goal(), side, Some((&a.pens, l))), t.as_str()));
        }
        let curve: Vec<String> =
            out.iter().map(|a| format!("{:.3}", a.distance.unwrap_or(f64::NAN))).collect();
        let caption = [format!(
            "mean distance per step, attempt 1 to {n}: {} (no demonstration; the rewards are its only teacher)",
            curve.join(", ")
        )];
        let strokes = all.iter().map(|l| l.iter().filter(|&&x| x).count()).max().unwrap_or(1);
        save_png(&titled_row(&panels, &caption, strokes), path)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

fn render(demo: &DemoFile, out: &icrl_runtime::DemoRollout, path: &Path) -> Result<()> {
    use icrl_env::shared::caption::titled_row;
    use icrl_env::shared::picture::{panel, save_png};
    let side = 256u32;
    let demo_lifts: Vec<bool> = demo
        .demonstration
        .actions
        .iter()
        .enumerate()
        .map(|(t, a)| t == 0 || icrl_env::Action::from_array(*a).is_lift())
        .collect();
    let lifts: Vec<bool> = out
        .actions
        .iter()
        .enumerate()
        .map(|(t, a)| t == 0 || icrl_env::Action::from_array(*a).is_lift())
        .collect();
    let written = match out.distance {
        Some(d) => format!("written: mean distance {d:.3} per step to the expert's actions"),
        None => "written: the query's drawing is unknown, so no distance".to_string(),
    };
    let caption =
        [written, format!("demonstration: {:.3} (its own stroke noise)", out.demo_distance)];
    let count = |l: &[bool]| l.iter().filter(|&&x| x).count();
    let strokes = count(&lifts).max(count(&demo_lifts));
    let pic = titled_row(
        &[
            (
                panel(&demo.demo_goal(), side, Some((&demo.demonstration.pens, &demo_lifts))),
                "demonstration",
            ),
            (panel(&demo.query_goal(), side, None), "goal"),
            (panel(&demo.query_goal(), side, Some((&out.pens, &lifts))), "written"),
        ],
        &caption,
        strokes,
    );
    save_png(&pic, path)?;
    eprintln!("wrote {}", path.display());
    Ok(())
}
