//! `icrl-env`: inspect the stroke environment — data statistics, demo files,
//! rendered goal images and trajectories, and the reference policies' table.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use icrl_env::evaluation::one_shot::{evaluate, reference_policies, sample_eval_tasks, EvalResult};
use icrl_env::shared::caption::titled_row;
use icrl_env::shared::picture::{panel, save_png};
use icrl_env::{
    AugmentConfig, Corpus, DataConfig, DemoFile, EnvConfig, Omniglot, Pairing, PoolSize,
    SourceKind, Split, StrokeEnv, TaskSampler,
};
use image::RgbImage;
use serde::Serialize;

/// Inspect the Omniglot stroke environment.
#[derive(Parser)]
#[command(name = "icrl-env", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Alphabets, characters and drawings per split of the Omniglot data.
    Stats {
        /// The Omniglot folder (default: $OMNIGLOT_DIR).
        #[arg(long)]
        data: Option<PathBuf>,
        /// Alphabets held out for testing, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "Korean,Tagalog")]
        test_alphabets: Vec<String>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Write a demo file: an expert demonstration of a task and the same task as the query
    /// (or, with --strokes, of your own drawing).
    Demo {
        #[command(flatten)]
        task: TaskArgs,
        /// Pairing of the query with the demonstration.
        #[arg(long, default_value = "same", conflicts_with = "strokes")]
        pairing: Pairing,
        /// Your own drawing instead of a corpus task: an Omniglot stroke file
        /// (START, x,y,t lines with y upward, BREAK), an SVG file (paths, lines,
        /// polylines; each subpath a stroke) or a JSON list of strokes
        /// [[[x, y], ...], ...] with y downward. It is scaled and centred like an
        /// Omniglot drawing and resampled to the horizon.
        #[arg(long)]
        strokes: Option<PathBuf>,
        /// With --strokes: the query is this other drawing under the same dynamics.
        #[arg(long, requires = "strokes")]
        query_strokes: Option<PathBuf>,
        /// With --strokes: the hidden dynamics, `rotation=DEG,shear=S,zoom=Z,shift=X:Y`
        /// (degrees, shear factor, zoom factor, shift in canvas units; missing keys are
        /// the identity's). Without it they are drawn from --seed like a task's.
        #[arg(long, requires = "strokes")]
        dynamics: Option<String>,
        /// Output JSON file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Render a PNG: the goal image and the expert's trajectory over it (strokes coloured by order, blue first).
    Render {
        #[command(flatten)]
        task: TaskArgs,
        /// Render this demo file instead (demonstration, query goal, query target).
        #[arg(long)]
        demo: Option<PathBuf>,
        /// Side of each panel in pixels.
        #[arg(long, default_value_t = 256)]
        panel: u32,
        /// Output PNG file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Episodes of the task environment (what Python's icrl/Strokes-v0 runs) with
    /// the expert's actions, as JSON: the same seed gives the same episodes there.
    Episodes {
        #[command(flatten)]
        data: DataArgs,
        /// Which split the tasks come from.
        #[arg(long, default_value = "test")]
        split: Split,
        /// Number of tasks N in the pool (a number or "all").
        #[arg(long, default_value = "all")]
        n: PoolSize,
        /// Seed of the task pool (with a finite N).
        #[arg(long, default_value_t = 0)]
        pool_seed: u64,
        /// Seed of the first reset.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Number of episodes.
        #[arg(long, default_value_t = 2)]
        episodes: usize,
        /// The task of every episode after the first: fresh, same, cross or transfer.
        #[arg(long, default_value = "fresh")]
        next: icrl_env::NextTask,
    },
    /// The reference policies' distances (expert, copy, mean, F-PS, and the drawing-order
    /// oracles order-blind, order-mean, order-demo, order-search and
    /// order-canonical) on training and held-out tasks.
    Baselines {
        #[command(flatten)]
        data: DataArgs,
        /// Number of pretraining tasks N (a number or "all").
        #[arg(long, default_value = "64")]
        n: PoolSize,
        /// Pairing of the episodes.
        #[arg(long, default_value = "same")]
        pairing: Pairing,
        /// Evaluation tasks per split.
        #[arg(long, default_value_t = 200)]
        tasks: usize,
        /// Seed of the task pool.
        #[arg(long, default_value_t = 0)]
        pool_seed: u64,
        /// Seed of the evaluation tasks and noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Args, Clone)]
struct DataArgs {
    /// Data source: synthetic or omniglot.
    #[arg(long, default_value = "synthetic")]
    source: SourceKind,
    /// The Omniglot folder (default: $OMNIGLOT_DIR).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Goal-image side S.
    #[arg(long, default_value_t = 32)]
    image_size: usize,
    /// Switch every augmentation off (identity dynamics, no noise).
    #[arg(long)]
    no_augment: bool,
}

#[derive(Args, Clone)]
struct TaskArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Which split the drawing comes from.
    #[arg(long, default_value = "test")]
    split: Split,
    /// Which drawing of the split (Omniglot: loading order; synthetic: seed offset).
    #[arg(long, default_value_t = 0)]
    index: usize,
    /// Seed of the dynamics and the noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

impl DataArgs {
    fn env_config(&self) -> EnvConfig {
        let augment =
            if self.no_augment { AugmentConfig::none() } else { AugmentConfig::default() };
        EnvConfig { image_size: self.image_size, augment, ..EnvConfig::default() }
    }

    fn corpus(&self, horizon: usize) -> Result<Arc<Corpus>> {
        let cfg = DataConfig {
            source: self.source,
            omniglot_dir: self.data.clone(),
            ..DataConfig::default()
        };
        Ok(Arc::new(Corpus::from_config(&cfg, horizon).context("while loading the data")?))
    }
}

impl TaskArgs {
    /// The chosen task twice (same pairing) or with another drawer (cross).
    fn tasks(&self, pairing: Pairing) -> Result<(Arc<Corpus>, EnvConfig, [icrl_env::Task; 2])> {
        use rand::SeedableRng;
        let cfg = self.data.env_config();
        cfg.validate()?;
        let corpus = self.data.corpus(cfg.horizon)?;
        let id = corpus.indexed_drawing(self.split, self.index)?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let task =
            icrl_env::Task::new(id, corpus.resampled(id)?, cfg.augment.sample_dynamics(&mut rng))?;
        let sampler = TaskSampler::new(
            corpus.clone(),
            self.split,
            PoolSize::All,
            self.seed,
            cfg.augment.clone(),
        )?;
        let eps = sampler.episode_tasks(&task, pairing, 2, &mut rng)?;
        Ok((corpus, cfg, [eps[0].clone(), eps[1].clone()]))
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            // A file that cannot be read or written is the user's input, as
            // in every binary of the project: exit 2.
            let bad_input = e.chain().any(|c| c.downcast_ref::<icrl_env::Error>().is_some());
            ExitCode::from(if bad_input { 2 } else { 1 })
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Stats { data, test_alphabets, json } => stats(data, &test_alphabets, json),
        Command::Demo { task, strokes: Some(strokes), query_strokes, dynamics, out, .. } => {
            let demo = user_demo(&task, &strokes, query_strokes.as_deref(), dynamics.as_deref())?;
            icrl_env::shared::io::write_atomic(&out, demo.to_json().as_bytes())?;
            eprintln!("wrote {}", out.display());
            Ok(())
        }
        Command::Demo { task, pairing, out, .. } => {
            let (corpus, cfg, tasks) = task.tasks(pairing)?;
            let desc = format!(
                "{} ({} split, index {}), dynamics seed {}, pairing {:?}; query: {}",
                corpus.describe(tasks[0].id),
                task.split,
                task.index,
                task.seed,
                pairing,
                corpus.describe(tasks[1].id)
            );
            let demo = DemoFile::from_tasks(&tasks, &cfg, task.seed, desc)?;
            icrl_env::shared::io::write_atomic(&out, demo.to_json().as_bytes())?;
            eprintln!("wrote {}", out.display());
            Ok(())
        }
        Command::Render { task, demo, panel: side, out } => {
            let pic = match demo {
                Some(path) => render_demo(&DemoFile::read(&path)?, side)?,
                None => {
                    let (_, cfg, tasks) = task.tasks(Pairing::Same)?;
                    let mut env = StrokeEnv::new(tasks[0].clone(), cfg)?;
                    let (start, _) = env.reset(task.seed);
                    let t = &tasks[0].target;
                    let strokes = t.lifts.iter().filter(|&&l| l).count();
                    titled_row(
                        &[
                            (panel(&start.goal, side, None), "goal image"),
                            (
                                panel(&start.goal, side, Some((&t.points, &t.lifts))),
                                "expert trajectory",
                            ),
                        ],
                        &[format!(
                            "{} split, drawing {}, dynamics seed {}",
                            task.split, task.index, task.seed
                        )],
                        strokes,
                    )
                }
            };
            save_png(&pic, &out)?;
            eprintln!("wrote {}", out.display());
            Ok(())
        }
        Command::Episodes { data, split, n, pool_seed, seed, episodes, next } => {
            print_episodes(&data, split, n, pool_seed, seed, episodes, next)
        }
        Command::Baselines { data, n, pairing, tasks, pool_seed, seed, json } => {
            baselines(&data, n, pairing, tasks, pool_seed, seed, json)
        }
    }
}

/// One episode as `icrl-env episodes` prints it.
#[derive(Serialize)]
struct EpisodeJson {
    task: String,
    dynamics: icrl_env::Dynamics,
    goal_image: Vec<f32>,
    actions: Vec<[f32; 3]>,
    /// The observation after each step (the last is the END token).
    observations: Vec<[f32; icrl_env::OBS_DIM]>,
    rewards: Vec<f32>,
}

fn print_episodes(
    data: &DataArgs,
    split: Split,
    n: PoolSize,
    pool_seed: u64,
    seed: u64,
    episodes: usize,
    next: icrl_env::NextTask,
) -> Result<()> {
    let cfg = data.env_config();
    cfg.validate()?;
    let corpus = data.corpus(cfg.horizon)?;
    let sampler = TaskSampler::new(corpus.clone(), split, n, pool_seed, cfg.augment.clone())?;
    let mut env = icrl_env::TaskEnv::new(sampler, cfg)?;
    let mut out = Vec::with_capacity(episodes);
    for k in 0..episodes {
        let (start, _) = if k == 0 {
            env.reset(Some(seed), icrl_env::NextTask::Fresh)?
        } else {
            env.reset(None, next)?
        };
        let stroke_env = env.current().expect("reset succeeded");
        let (task, actions) = (stroke_env.task().clone(), stroke_env.expert_actions().to_vec());
        let steps = actions.iter().map(|a| env.step(a)).collect::<icrl_env::Result<Vec<_>>>()?;
        out.push(EpisodeJson {
            task: corpus.describe(task.id),
            dynamics: task.dynamics,
            goal_image: start.goal.pixels,
            actions: actions.iter().map(|a| a.to_array()).collect(),
            observations: steps.iter().map(|s| s.obs.to_features()).collect(),
            rewards: steps.iter().map(|s| s.reward).collect(),
        });
    }
    icrl_env::say!("{}", serde_json::to_string(&out)?);
    Ok(())
}

/// A demo file from the user's drawing (and query drawing) files.
fn user_demo(
    task: &TaskArgs,
    strokes: &std::path::Path,
    query: Option<&std::path::Path>,
    dynamics: Option<&str>,
) -> Result<DemoFile> {
    use icrl_env::data::user_drawing::{demo_from_drawings, dynamics_or_sampled, read_drawing};
    let cfg = task.data.env_config();
    let drawing = read_drawing(strokes)?;
    let query_drawing = query.map(read_drawing).transpose()?;
    let dynamics = dynamics_or_sampled(dynamics, &cfg.augment, task.seed)?;
    let desc = format!(
        "drawing {}{}, dynamics {dynamics:?}, noise seed {}",
        strokes.display(),
        query.map(|q| format!(", query drawing {}", q.display())).unwrap_or_default(),
        task.seed
    );
    Ok(demo_from_drawings(&drawing, query_drawing.as_ref(), dynamics, &cfg, task.seed, desc)?)
}

fn stats(data: Option<PathBuf>, test_alphabets: &[String], json: bool) -> Result<()> {
    let dir = match data {
        Some(d) => d,
        None => DataConfig::default().omniglot_path()?,
    };
    let o = Omniglot::load(&dir)?;
    let (train, test) = o.split(test_alphabets)?;
    let all: Vec<usize> = (0..o.drawings.len()).collect();
    #[derive(Serialize)]
    struct Stats {
        all: icrl_env::data::omniglot::SplitStats,
        train: icrl_env::data::omniglot::SplitStats,
        test: icrl_env::data::omniglot::SplitStats,
    }
    let s = Stats { all: o.stats(&all), train: o.stats(&train), test: o.stats(&test) };
    if json {
        icrl_env::say!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        icrl_env::say!(
            "{:<6} {:>9} {:>10} {:>8}  names",
            "split",
            "alphabets",
            "characters",
            "drawings"
        );
        for (name, st) in [("all", &s.all), ("train", &s.train), ("test", &s.test)] {
            icrl_env::say!(
                "{:<6} {:>9} {:>10} {:>8}  {}",
                name,
                st.alphabets.len(),
                st.characters,
                st.drawings,
                st.alphabets.join(", ")
            );
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn baselines(
    data: &DataArgs,
    n: PoolSize,
    pairing: Pairing,
    tasks: usize,
    pool_seed: u64,
    seed: u64,
    json: bool,
) -> Result<()> {
    let cfg = data.env_config();
    cfg.validate()?;
    let corpus = data.corpus(cfg.horizon)?;
    let train = TaskSampler::new(corpus.clone(), Split::Train, n, pool_seed, cfg.augment.clone())?;
    let test = TaskSampler::new(corpus, Split::Test, PoolSize::All, seed, cfg.augment.clone())?;
    let train_tasks = sample_eval_tasks(&train, pairing, tasks, seed)?;
    let test_tasks = sample_eval_tasks(&test, pairing, tasks, seed.wrapping_add(1))?;
    #[derive(Serialize)]
    struct Row {
        split: &'static str,
        #[serde(flatten)]
        result: EvalResult,
    }
    let mut rows = Vec::new();
    let mut policies = reference_policies(&train, pairing, &cfg, pool_seed)?;
    policies.extend(
        icrl_env::OrderOracle::all(seed)
            .into_iter()
            .map(|o| Box::new(o) as Box<dyn icrl_env::Policy>),
    );
    for mut policy in policies {
        for (split, set) in [("train", &train_tasks), ("test", &test_tasks)] {
            rows.push(Row { split, result: evaluate(policy.as_mut(), set, &cfg, seed)? });
        }
    }
    if json {
        #[derive(Serialize)]
        struct Out<'a> {
            source: SourceKind,
            n: String,
            pairing: Pairing,
            tasks: usize,
            rows: &'a [Row],
        }
        icrl_env::say!(
            "{}",
            serde_json::to_string_pretty(&Out {
                source: data.source,
                n: n.to_string(),
                pairing,
                tasks,
                rows: &rows
            })?
        );
        return Ok(());
    }
    icrl_env::say!("source {:?}, N = {n}, pairing {pairing:?}, {tasks} tasks per split, mean per-step distance ± 95% interval", data.source);
    icrl_env::say!(
        "{:<16} {:<6} {:>20} {:>20}",
        "policy",
        "split",
        "zero-shot (ep. 1)",
        "one-shot (ep. 2)"
    );
    let fmt = |i: &Option<icrl_env::Interval>| i.map_or("n/a".to_string(), |i| i.to_string());
    for r in &rows {
        icrl_env::say!(
            "{:<16} {:<6} {:>20} {:>20}",
            r.result.policy,
            r.split,
            fmt(&r.result.zero_shot),
            fmt(&r.result.one_shot)
        );
    }
    Ok(())
}

fn render_demo(demo: &DemoFile, side: u32) -> Result<RgbImage> {
    let pens = &demo.demonstration.pens;
    let lifts = icrl_env::stroke_starts(&demo.demonstration.actions);
    let mut panels = vec![
        (panel(&demo.demo_goal(), side, Some((pens, &lifts))), "demonstration"),
        (panel(&demo.query_goal(), side, None), "query goal"),
    ];
    let mut strokes = lifts.iter().filter(|&&l| l).count();
    if let Some(t) = &demo.query.target {
        panels.push((panel(&demo.query_goal(), side, Some((&t.points, &t.lifts))), "query target"));
        strokes = strokes.max(t.lifts.iter().filter(|&&l| l).count());
    }
    let demo_distance = -demo.demonstration.rewards.iter().map(|&r| r as f64).sum::<f64>()
        / demo.horizon.max(1) as f64;
    Ok(titled_row(&panels, &[format!("demonstration: mean distance {demo_distance:.3} per step to the expert (its stroke noise)")], strokes))
}
