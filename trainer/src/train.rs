//! The training loop, as a straight line: setup, `lr_at(step)`, batches from the
//! background thread, evaluation and checkpoint every `eval.every` steps.
//!
//! Output folder layout:
//! - `config.toml`: the resolved configuration;
//! - `metrics.jsonl`: one JSON object per evaluation (and per training-loss window);
//! - `checkpoints/step_{N}/model.onnx` (self-describing, see docs/onnx-contract.md),
//!   `weights.safetensors`, `optimizer.safetensors`, `state.json`;
//! - `latest.json`: the step of the newest complete checkpoint (written last, atomically);
//! - `curves.png`: the evaluation curves at the end;
//! - `pretext.json`, `pretext.png`: the pretext stage's report, when it ran.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use candle_core::Tensor;
use icrl_env::{
    sample_eval_sequences, Batch, Context, Corpus, Interval, PoolSize, PretextBuilder,
    SequenceBuilder, Split, Task, TaskSampler, TrialPolicy,
};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

pub use crate::batch_stream::batch_tensors;
use crate::config::TrainConfig;
use crate::error::{Error, Result};
use crate::learner::Learner;
pub use crate::metrics::EvalRecord;
use crate::model::IcrlModel;
use crate::optim::{lr_at, AdamW};
use crate::params::Params;

/// What a finished run reports.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainSummary {
    /// The last evaluation.
    pub last: EvalRecord,
    /// Its ONNX file.
    pub onnx: PathBuf,
    /// Steps per second over the run.
    pub steps_per_s: f64,
}

#[derive(Serialize, Deserialize)]
struct StateFile {
    step: usize,
    optimizer_t: usize,
    batches_drawn: usize,
    config: TrainConfig,
}

#[derive(Serialize, Deserialize)]
struct Latest {
    step: usize,
    dir: String,
}

/// Everything the loop needs besides the model.
struct Setup {
    builder: SequenceBuilder,
    test_sampler: TaskSampler,
    train_eval: Vec<Vec<Task>>,
    test_eval: Vec<Vec<Task>>,
    test_loss_batch: Batch,
    /// A fixed batch of training-task sequences for the per-episode loss.
    train_loss_batch: Batch,
}

fn setup(cfg: &TrainConfig) -> Result<Setup> {
    let env = cfg.env().clone();
    let corpus = Arc::new(Corpus::from_config(&cfg.data.corpus, env.horizon)?);
    let train = TaskSampler::new(
        corpus.clone(),
        Split::Train,
        cfg.data.n,
        cfg.data.pool_seed,
        env.augment.clone(),
    )?;
    let test = TaskSampler::new(
        corpus.clone(),
        Split::Test,
        PoolSize::All,
        cfg.eval.seed,
        env.augment.clone(),
    )?;
    let pairing = cfg.data.sequence.pairing;
    let episodes = cfg.data.sequence.episodes.max(2);
    let train_eval =
        sample_eval_sequences(&train, pairing, episodes, cfg.eval.tasks, cfg.eval.seed)?;
    let test_eval =
        sample_eval_sequences(&test, pairing, episodes, cfg.eval.tasks, cfg.eval.seed + 1)?;
    let test_builder = SequenceBuilder::new(test.clone(), env.clone(), cfg.data.sequence.clone())?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.eval.seed + 2);
    let test_loss_batch = test_builder.build(cfg.eval.loss_sequences.max(1), &mut rng)?;
    // The stream's builder, as icrl.data builds it (its pool is `train`'s).
    let builder = cfg.data.training_builder_on(corpus)?;
    let train_loss_batch = builder.build(
        cfg.eval.loss_sequences.max(1),
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(cfg.eval.seed + 3),
    )?;
    Ok(Setup {
        builder,
        test_sampler: test,
        train_eval,
        test_eval,
        test_loss_batch,
        train_loss_batch,
    })
}

/// Closed-loop figures on the evaluation task sets and the held-out loss.
fn evaluate_model(
    learner: &Learner,
    s: &Setup,
    cfg: &TrainConfig,
    step: usize,
) -> Result<(Interval, Interval, Interval, Interval, f64)> {
    let tr = learner.evaluate(cfg, &s.train_eval, cfg.eval.seed)?;
    let te = learner.evaluate(cfg, &s.test_eval, cfg.eval.seed + 1)?;
    let loss = learner.loss(&s.test_loss_batch, false)?.to_scalar::<f32>()? as f64;
    let get = |i: Option<Interval>| {
        i.ok_or_else(|| Error::Config(format!("evaluation at step {step} produced no figure")))
    };
    Ok((get(tr.zero_shot)?, get(tr.one_shot)?, get(te.zero_shot)?, get(te.one_shot)?, loss))
}

/// Builds a model whose parameters live in `params`, on the config's device.
pub fn build_model(cfg: &TrainConfig, params: &Params) -> Result<IcrlModel> {
    let vb = params.var_builder(&cfg.device.open()?);
    Ok(IcrlModel::new(&cfg.model, &cfg.encoder, cfg.env().image_size, vb)?)
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::File { path: path.display().to_string(), reason: e.to_string() }
}

fn save_tensors(map: &HashMap<String, Tensor>, path: &Path) -> Result<()> {
    let tmp = path.with_extension("safetensors.tmp");
    candle_core::safetensors::save(map, &tmp).map_err(|e| file_err(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| file_err(path, e))
}

#[allow(clippy::too_many_arguments)]
fn write_checkpoint(
    out: &Path,
    cfg: &TrainConfig,
    learner: &Learner,
    params: &Params,
    opt: &AdamW,
    step: usize,
    batches: usize,
) -> Result<PathBuf> {
    let dir = out.join("checkpoints").join(format!("step_{step:06}"));
    std::fs::create_dir_all(&dir).map_err(|e| file_err(&dir, e))?;
    let onnx = learner.export_verified(params, cfg, step, &dir)?;
    let weights: HashMap<String, Tensor> = params.tensors().into_iter().collect();
    save_tensors(&weights, &dir.join("weights.safetensors"))?;
    save_tensors(&opt.state()?, &dir.join("optimizer.safetensors"))?;
    let state = StateFile { step, optimizer_t: opt.t, batches_drawn: batches, config: cfg.clone() };
    icrl_env::shared::io::write_atomic(
        dir.join("state.json"),
        serde_json::to_string_pretty(&state).expect("state serialises").as_bytes(),
    )?;
    crate::checkpoint_digests::write(&dir)?;
    // Only now does the checkpoint become the one to resume from.
    let latest = Latest { step, dir: format!("checkpoints/step_{step:06}") };
    icrl_env::shared::io::write_atomic(
        out.join("latest.json"),
        serde_json::to_string(&latest).expect("serialises").as_bytes(),
    )?;
    Ok(onnx)
}

/// The parameters the main training updates: all of them, or all but the
/// encoder's (`enc.`) when `pretext.freeze_encoder` keeps it fixed.
pub fn trainable(params: &Params, cfg: &TrainConfig) -> Vec<(String, candle_core::Var)> {
    params
        .named()
        .into_iter()
        .filter(|(name, _)| !(cfg.pretext.freeze_encoder && name.starts_with("enc.")))
        .collect()
}

/// Runs the pretext stage on the learner's encoder and writes its report
/// (`pretext.json`) and picture (`pretext.png`) to `out`.
fn pretext_stage(
    cfg: &TrainConfig,
    learner: &Learner,
    params: &Params,
    s: &Setup,
    out: &Path,
    progress: bool,
) -> Result<()> {
    let env = cfg.env().clone();
    let train = PretextBuilder::new(s.builder.sampler().clone(), env.clone())?;
    let test = PretextBuilder::new(s.test_sampler.clone(), env)?;
    let encoder_vars =
        params.named().into_iter().filter(|(name, _)| name.starts_with("enc.")).collect();
    let (report, sample) =
        crate::pretext_stage::run(cfg, learner.encoder(), encoder_vars, &train, &test, progress)?;
    eprintln!(
        "pretext: {} steps in {:.0} s, held-out point distance {:.4} -> {:.4} (mean baseline {:.4}), lifts {:.1}% right",
        report.steps, report.seconds, report.test_distance_before, report.test_distance_after, report.test_distance_mean_baseline, 100.0 * report.test_lift_accuracy
    );
    icrl_env::shared::io::write_atomic(
        out.join("pretext.json"),
        serde_json::to_string_pretty(&report).expect("report serialises").as_bytes(),
    )?;
    if let Err(e) = icrl_env::shared::picture::save_png(
        &crate::pretext_stage::picture(&sample, 4),
        &out.join("pretext.png"),
    ) {
        eprintln!("warning: could not draw pretext.png: {e}");
    }
    Ok(())
}

/// Called after every optimiser step with `(steps done, steps in the run)`.
pub type StepCallback = std::sync::Arc<dyn Fn(usize, usize) + Send + Sync>;

/// How to run [`train`].
#[derive(Clone, Default)]
pub struct TrainOptions {
    /// Continue the run in `out` from `out/latest.json` when it exists (and
    /// start it there when it has no checkpoint yet); the settings must be
    /// the run's own, up to [`crate::run_folder::RESUMABLE_CHANGES`].
    pub resume: bool,
    /// A fresh run (not `resume`) into a folder that holds another run
    /// replaces that run's files; without it such a folder is refused.
    pub overwrite: bool,
    /// Show progress: a bar on a terminal, a plain line every 30 s in a log.
    pub progress: bool,
    /// Stop (after checkpointing) once this many steps are done, as if
    /// interrupted; the schedule still follows `cfg.steps`. For tests.
    pub stop_after: Option<usize>,
    /// Reports progress to a caller that draws its own (a sweep's children).
    pub on_step: Option<StepCallback>,
}

impl std::fmt::Debug for TrainOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrainOptions")
            .field("resume", &self.resume)
            .field("overwrite", &self.overwrite)
            .field("progress", &self.progress)
            .field("stop_after", &self.stop_after)
            .field("on_step", &self.on_step.as_ref().map(|_| "callback"))
            .finish()
    }
}

/// The newest complete checkpoint of a run folder, as `latest.json` names it.
#[derive(Debug, Clone, PartialEq)]
pub struct LatestCheckpoint {
    /// Optimiser steps done at the checkpoint.
    pub step: usize,
    /// Its folder (`out/checkpoints/step_N`), holding `model.onnx`.
    pub dir: PathBuf,
}

/// Reads `out/latest.json`: `None` when the run has no checkpoint yet.
pub fn latest_checkpoint(out: &Path) -> Result<Option<LatestCheckpoint>> {
    let path = out.join("latest.json");
    if !path.exists() {
        return Ok(None);
    }
    let text = icrl_env::shared::io::read_text_bounded(&path, icrl_env::shared::io::FileKind::Json)
        .map_err(|e| file_err(&path, e))?;
    let latest: Latest = serde_json::from_str(&text).map_err(|e| file_err(&path, e))?;
    Ok(Some(LatestCheckpoint { step: latest.step, dir: out.join(latest.dir) }))
}

/// Trains (or resumes, when `opts.resume` and `out/latest.json` exists) and
/// returns the final evaluation.
pub fn train(cfg: &TrainConfig, out: &Path, opts: &TrainOptions) -> Result<TrainSummary> {
    cfg.validate()?;
    // The whole run on a worker of the pool its kernels use (crate::parallel):
    // a pool of its own with `threads` workers, or rayon's global one.
    if cfg.threads == 0 {
        return crate::parallel::on_workers(|| train_on_workers(cfg, out, opts));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .map_err(|e| Error::Config(format!("cannot start {} worker threads: {e}", cfg.threads)))?;
    pool.install(|| train_on_workers(cfg, out, opts))
}

/// A run opened in its folder: the folder locked, the data set up, the
/// model and its optimiser at the step the run starts from (0, or its latest
/// checkpoint's).
struct OpenRun {
    /// Held until the run returns: its checks and writes are one process's.
    _lock: icrl_env::shared::lock::FileLock,
    s: Setup,
    params: Params,
    learner: Learner,
    /// The learned exploration's log-deviations (`explore.learned`).
    log_scale: Option<candle_core::Var>,
    trained: Vec<(String, candle_core::Var)>,
    opt: AdamW,
    /// The first step to run.
    start: usize,
    /// Batches drawn from the stream so far (the stream resumes after them).
    batches: usize,
    /// Training time before this process (a resumed run's), in seconds.
    elapsed_before: f64,
}

/// Opens `out` for the run of `cfg`: checks and locks the folder, sets up
/// the data, builds the model, and either starts afresh (writing the config)
/// or resumes from the latest checkpoint, verified against its digests and
/// its config.
fn open_or_resume(cfg: &TrainConfig, out: &Path, opts: &TrainOptions) -> Result<OpenRun> {
    if out.exists() && !out.is_dir() {
        return Err(Error::Config(format!(
            "the output folder {} is a file: choose a folder for --out",
            out.display()
        )));
    }
    std::fs::create_dir_all(out)
        .map_err(|e| file_err(out, format!("cannot create the output folder: {e}")))?;
    let probe = out.join(".write-probe");
    std::fs::write(&probe, b"")
        .map_err(|e| file_err(out, format!("the output folder is not writable: {e}")))?;
    let _ = std::fs::remove_file(&probe);
    let lock = crate::run_folder::lock(out)?;
    let stale = crate::run_folder::remove_stale_temp_files(out);
    if stale > 0 {
        eprintln!("removed {stale} temporary file(s) a killed run left in {}", out.display());
    }
    // The data first: a source that cannot be read (a wrong OMNIGLOT_DIR)
    // fails before the run writes anything, so its folder needs no --force.
    let s = setup(cfg)?;

    let params = Params::new(cfg.seed);
    let learner = Learner::build(cfg, &params)?;
    let dev = learner.device().clone();
    let log_scale = crate::explore::scale_param(cfg, &params, &dev)?;
    let trained = trainable(&params, cfg);
    let mut opt = AdamW::new(trained.clone(), cfg.optim.clone())?;
    if log_scale.is_some() {
        opt.set_lr_factor(crate::explore::SCALE_PARAM, cfg.explore.lr_factor)?;
    }
    let mut run = OpenRun {
        _lock: lock,
        s,
        params,
        learner,
        log_scale,
        trained,
        opt,
        start: 0,
        batches: 0,
        elapsed_before: 0.0,
    };
    let latest = if opts.resume { latest_checkpoint(out)? } else { None };
    if !opts.resume {
        crate::run_folder::prepare_fresh(out, opts.overwrite)?;
    } else if latest.is_none() && out.join("config.toml").exists() {
        // A run stopped before its first checkpoint: it starts again in its
        // folder, under its own settings only.
        let path = out.join("config.toml");
        let stopped = TrainConfig::read(&path)?;
        crate::run_folder::check_resume(out, &stopped, cfg)?;
    }
    match latest {
        Some(latest) => resume_from(&mut run, cfg, out, &latest.dir, latest.step, &dev)?,
        None => {
            let text = toml::to_string(cfg).map_err(|e| Error::Config(e.to_string()))?;
            icrl_env::shared::io::write_atomic(out.join("config.toml"), text.as_bytes())?;
            let _ = std::fs::remove_file(out.join("metrics.jsonl"));
        }
    }
    Ok(run)
}

/// Loads the checkpoint in `dir` (of step `step`) into `run`: its digests and
/// state checked, the weights and optimiser state read, the metrics after it
/// dropped.
fn resume_from(
    run: &mut OpenRun,
    cfg: &TrainConfig,
    out: &Path,
    dir: &Path,
    step: usize,
    dev: &candle_core::Device,
) -> Result<()> {
    if crate::checkpoint_digests::verify(dir)? == crate::checkpoint_digests::Verified::Unrecorded {
        eprintln!(
            "warning: {} records no digests of its files (written before they were): resuming from it unchecked",
            dir.display()
        );
    }
    let state_path = dir.join("state.json");
    let state: StateFile = serde_json::from_str(
        &icrl_env::shared::io::read_text_bounded(&state_path, icrl_env::shared::io::FileKind::Json)
            .map_err(|e| file_err(&state_path, e))?,
    )
    .map_err(|e| file_err(&state_path, e))?;
    if state.step != step {
        return Err(file_err(
            &state_path,
            format!(
                "says step {}, but latest.json names the checkpoint of step {step}",
                state.step
            ),
        ));
    }
    crate::run_folder::check_resume(out, &state.config, cfg)?;
    let load = |name: &str| {
        let path = dir.join(name);
        candle_core::safetensors::load(&path, dev).map_err(|e| file_err(&path, e))
    };
    run.params.load(&load("weights.safetensors")?)?;
    run.opt.load_state(&load("optimizer.safetensors")?, state.optimizer_t)?;
    run.start = state.step;
    run.batches = state.batches_drawn;
    crate::metrics::truncate_metrics(&out.join("metrics.jsonl"), run.start)?;
    // Training time carries over: the records after a resume count from the time already spent.
    run.elapsed_before =
        crate::plot::read_records(&out.join("metrics.jsonl"))?.last().map_or(0.0, |r| r.elapsed_s);
    eprintln!("resuming {} from step {}", out.display(), run.start);
    Ok(())
}

/// Plays what the recipe has the model play in batch `b` before its loss
/// (its own attempts, exploring when the exploration is learned, or its own
/// trials); returns what the loss adds or reuses.
fn play(cfg: &TrainConfig, run: &OpenRun, b: &mut icrl_env::Batch, draw: u64) -> Result<Played> {
    let Learner::Icrl(m) = &run.learner else { return Ok(Played::default()) };
    if cfg.data.sequence.context == Context::Attempts {
        return match &run.log_scale {
            Some(ls) => {
                let (pg, tokens) =
                    crate::explore::play_exploring(m, &run.s.builder, b, ls, cfg, draw)?;
                Ok(Played { explore_loss: Some(pg), image_tokens: Some(tokens) })
            }
            None => Ok(Played {
                explore_loss: None,
                image_tokens: Some(crate::on_policy::play_attempts(m, &run.s.builder, b)?),
            }),
        };
    }
    if cfg.data.sequence.trial_policy == TrialPolicy::Model {
        crate::on_policy::play_trials(m, &run.s.builder, b, cfg.data.sequence.model_trial_share)?;
    }
    Ok(Played::default())
}

/// What playing a batch leaves for its loss.
#[derive(Default)]
struct Played {
    /// The learned exploration's policy-gradient loss, added to the objective.
    explore_loss: Option<Tensor>,
    /// The episodes' image tokens the play encoded with the current weights
    /// (with their graph), which the objective reads instead of encoding the
    /// images again.
    image_tokens: Option<Tensor>,
}

/// One optimiser step (`step`, 0-based): the micro-batches drawn and played,
/// their gradients summed, clipped and applied at the step's learning rate.
/// Returns the mean loss.
fn optimiser_step(
    cfg: &TrainConfig,
    run: &mut OpenRun,
    stream: &crate::batch_stream::BatchStream,
    step: usize,
    lr: f64,
) -> Result<f64> {
    let mut grads: Option<Vec<Option<Tensor>>> = None;
    let mut loss_sum = 0.0f64;
    for micro in 0..cfg.optim.accumulation {
        let mut b = stream.next_batch()?;
        run.batches += 1;
        let draw = (step * cfg.optim.accumulation + micro) as u64;
        let played = play(cfg, run, &mut b, draw)?;
        run.learner.set_dropout_draw(cfg.seed, draw);
        let mut loss = run.learner.loss_on(&b, played.image_tokens.as_ref(), true)?;
        if let Some(pg) = played.explore_loss {
            loss = (loss + pg)?;
        }
        let lv = loss.to_scalar::<f32>()?;
        if !lv.is_finite() {
            return Err(Error::NonFinite { step, loss: lv });
        }
        loss_sum += lv as f64;
        let g = loss.backward()?;
        let these: Vec<Option<Tensor>> =
            run.trained.iter().map(|(_, v)| g.get(v.as_tensor()).cloned()).collect();
        grads = Some(match grads {
            None => these,
            Some(acc) => acc
                .into_iter()
                .zip(these)
                .map(|(a, b)| match (a, b) {
                    (Some(a), Some(b)) => Ok(Some((a + b)?)),
                    (a, b) => Ok(a.or(b)),
                })
                .collect::<Result<_>>()?,
        });
    }
    let grads = grads.expect("at least one micro-batch");
    let acc = cfg.optim.accumulation as f64;
    let norm = crate::optim::global_norm(&grads)? / acc;
    if !norm.is_finite() {
        return Err(Error::NonFinite { step, loss: norm as f32 });
    }
    let clip = crate::optim::clip_factor(norm, cfg.optim.grad_clip);
    run.opt.step_with(&grads, lr, clip / acc)?;
    Ok(loss_sum / acc)
}

/// After step `done`: the model evaluated closed loop on the host (a copy of
/// a GPU's weights), the record appended to `metrics.jsonl`, the checkpoint
/// written. A diverged model leaves no record and no checkpoint.
fn evaluate_and_checkpoint(
    cfg: &TrainConfig,
    out: &Path,
    run: &OpenRun,
    done: usize,
    train_loss: f64,
    log: &mut RunLog,
) -> Result<(EvalRecord, PathBuf)> {
    let copy = run.learner.host_copy(cfg, &run.params)?;
    let (host, host_params) = copy.as_ref().map_or((&run.learner, &run.params), |(l, p)| (l, p));
    // Before anything of this step is recorded: a diverged step leaves
    // no metrics record and no checkpoint, only the last good ones.
    if let Some((name, _)) = host_params.named().iter().find(|(_, v)| {
        !v.as_tensor().sum_all().and_then(|t| t.to_scalar::<f32>()).is_ok_and(f32::is_finite)
    }) {
        return Err(Error::NonFiniteParameter { name: name.to_string(), step: done });
    }
    let s = &run.s;
    let (trz, tro, tez, teo, tl) = evaluate_model(host, s, cfg, done)?;
    let rec = EvalRecord {
        step: done,
        train_zero_shot: trz.mean,
        train_one_shot: tro.mean,
        test_zero_shot: tez.mean,
        test_one_shot: teo.mean,
        test_one_shot_ci: teo.half_width,
        test_loss_teacher_forced: tl,
        train_loss,
        test_loss_by_episode: host.loss_by_episode(&s.test_loss_batch)?,
        train_loss_by_episode: host.loss_by_episode(&s.train_loss_batch)?,
        elapsed_s: run.elapsed_before + log.t0.elapsed().as_secs_f64(),
    };
    crate::metrics::append_record(&mut log.metrics, &rec)
        .map_err(|e| file_err(&out.join("metrics.jsonl"), e))?;
    log.bar.println(format!(
        "step {done}: closed loop train {:.3}/{:.3}, test zero-shot {:.3}, one-shot {:.3} ± {:.3}; teacher-forced test loss {:.5}",
        rec.train_zero_shot, rec.train_one_shot, rec.test_zero_shot, rec.test_one_shot, rec.test_one_shot_ci, tl
    ));
    let onnx = write_checkpoint(out, cfg, host, host_params, &run.opt, done, run.batches)?;
    Ok((rec, onnx))
}

/// Where a run records its progress: `metrics.jsonl`, the progress bar (or
/// lines), and the clock its records' `elapsed_s` counts from.
struct RunLog {
    metrics: std::fs::File,
    bar: crate::progress::StepProgress,
    t0: Instant,
}

/// [`train`] after validation, on a rayon worker: open or resume the run,
/// then step, evaluating and checkpointing when due.
fn train_on_workers(cfg: &TrainConfig, out: &Path, opts: &TrainOptions) -> Result<TrainSummary> {
    let mut run = open_or_resume(cfg, out, opts)?;
    let start = run.start;
    if start == 0 && cfg.pretext.steps > 0 {
        pretext_stage(cfg, &run.learner, &run.params, &run.s, out, opts.progress)?;
    }
    if cfg.pretext.freeze_encoder {
        run.learner.encoder().freeze(); // after the pretext stage, which trains it
    }
    let stream = crate::batch_stream::BatchStream::start(
        run.s.builder.clone(),
        cfg.data.batch_size,
        cfg.data.prefetch,
        cfg.seed,
        run.batches,
    );
    let metrics_path = out.join("metrics.jsonl");
    let metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .map_err(|e| file_err(&metrics_path, e))?;
    let mut bar = crate::progress::StepProgress::new(opts.progress, cfg.steps, "");
    bar.set_position(start as u64);
    eprintln!(
        "{} ({:?}): {} parameters, {} tokens per sequence, on {}",
        cfg.name,
        cfg.kind,
        run.params.count(),
        run.s.builder.tokens_per_sequence(),
        cfg.device
    );

    let mut log = RunLog { metrics, bar, t0: Instant::now() };
    let mut window = (0.0f64, 0usize);
    let mut last: Option<(EvalRecord, PathBuf)> = None;
    for step in start..cfg.steps {
        let lr = lr_at(&cfg.optim, step, cfg.steps);
        let loss = optimiser_step(cfg, &mut run, &stream, step, lr)?;
        window.0 += loss;
        window.1 += 1;
        log.bar.step(format!("loss {loss:.5} lr {lr:.2e}"));
        if let Some(report) = &opts.on_step {
            report(step + 1, cfg.steps);
        }
        let done = step + 1;
        if (cfg.eval.every > 0 && done % cfg.eval.every == 0) || done == cfg.steps {
            let train_loss = window.0 / window.1.max(1) as f64;
            last = Some(evaluate_and_checkpoint(cfg, out, &run, done, train_loss, &mut log)?);
            window = (0.0, 0);
            if opts.stop_after.is_some_and(|n| done >= n) {
                break;
            }
        }
    }
    log.bar.finish();
    let (last, onnx) = match last {
        Some(l) => l,
        None => {
            return Err(Error::Config(format!(
                "nothing to do: the run in {} is already at step {}",
                out.display(),
                cfg.steps
            )))
        }
    };
    if let Err(e) = crate::plot::plot_curves(&metrics_path, &out.join("curves.png")) {
        eprintln!("warning: could not draw curves.png: {e}");
    }
    let ran = (last.step - start) as f64;
    Ok(TrainSummary { last, onnx, steps_per_s: ran / log.t0.elapsed().as_secs_f64() })
}
