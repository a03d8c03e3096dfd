//! Batch evaluation of a policy over a task set, with the reference policies
//! (expert, copy, mean, F-PS) on the same tasks (DESIGN section 3).

use std::sync::Arc;

use icrl_env::evaluation::one_shot::{
    evaluate, evaluate_demos, reference_policies, sample_eval_sequences,
};
use icrl_env::{
    attempt_references, evaluate_attempts, evaluate_order_free, AttemptCurve, AugmentConfig,
    BlankGoal, Corpus, DataConfig, EnvConfig, EvalResult, Explore, Interval, OrderOracle, Pairing,
    PoolSize, Shadowed, SourceKind, Split, Task, TaskSampler,
};
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::eval_measures::EvalMeasures;
use crate::icrl::IcrlPolicy;
use crate::info::ModelInfo;

/// Which tasks to evaluate on. `None` fields default to the model's training settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSpec {
    /// Training-pool tasks or held-out tasks.
    pub split: Split,
    /// Number of tasks.
    pub tasks: usize,
    /// Data source.
    pub source: Option<SourceKind>,
    /// Pool size N (train tasks and F-PS).
    pub n: Option<PoolSize>,
    /// Pairing.
    pub pairing: Option<Pairing>,
    /// Seed of the evaluation tasks and their noise.
    pub seed: u64,
    /// The held-out split's augmentations (its tasks' dynamics and the
    /// image and stroke noise of its episodes) instead of the model's trained
    /// ones: an ablation trained without, say, rotation is scored on the
    /// standard held-out tasks (`Some(AugmentConfig::default())`). The
    /// training split and the references' training pool keep the trained
    /// augmentations (they are what the model saw).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augment: Option<AugmentConfig>,
    /// What the evaluation measures beyond the table (flattened: the same
    /// keys as before in JSON).
    #[serde(flatten)]
    pub measures: EvalMeasures,
}

impl EvalSpec {
    /// `tasks` tasks of `split` drawn with `seed`, every other setting the
    /// model's own (no reward replacement, goal images shown).
    pub fn new(split: Split, tasks: usize, seed: u64) -> EvalSpec {
        EvalSpec {
            split,
            tasks,
            source: None,
            n: None,
            pairing: None,
            seed,
            augment: None,
            measures: EvalMeasures::default(),
        }
    }
}

/// The evaluation table: the model's row first, then the references.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// The spec with defaults resolved.
    pub split: Split,
    /// Number of tasks.
    pub tasks: usize,
    /// Data source used.
    pub source: SourceKind,
    /// Pool size used.
    pub n: String,
    /// Pairing used.
    pub pairing: Pairing,
    /// Seed.
    pub seed: u64,
    /// The augmentations the evaluated tasks were drawn with.
    pub augment: AugmentConfig,
    /// One row per policy.
    pub rows: Vec<EvalResult>,
    /// With `--closeness`: the mean (x, y) distance per step between the model's
    /// one-shot actions and those of F-PS / copy reading the same tokens.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub closeness: Vec<(String, Interval)>,
    /// With [`EvalSpec::attempts`]: the distance per attempt, the model's
    /// curve first, then the references' ([`icrl_env::attempt_references`]),
    /// then (with 2 attempts or more) `reward-continuity` after the model's
    /// own attempt 1 ([`icrl_env::Handover`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub attempts: Vec<AttemptCurve>,
    /// With [`EvalSpec::attempt_noise`]: the same curves played exploring.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub attempts_explored: Vec<AttemptCurve>,
    /// With [`EvalSpec::attempts_reward_ablation`]: the model's curve with
    /// every reward replaced by the mean reward of its own curve (played
    /// deterministically, as [`EvalReport::attempts`]' first).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attempts_rewards_replaced: Option<AttemptCurve>,
    /// With [`EvalSpec::demo_noise`]: the trial after suboptimal
    /// demonstrations, one entry per level.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub suboptimal_demos: Vec<SuboptimalDemo>,
    /// With [`EvalSpec::order_free`]: each policy's order-free one-shot
    /// distance, the model first.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub order_free: Vec<(String, Interval)>,
}

/// The data settings a model was trained with, from its metadata.
pub fn trained_on(info: &ModelInfo) -> (DataConfig, EnvConfig, PoolSize, u64, Pairing) {
    let cfg = info.training_config().unwrap_or_default();
    let data = &cfg["data"];
    let corpus: DataConfig = serde_json::from_value(data["corpus"].clone()).unwrap_or_default();
    let env: EnvConfig = serde_json::from_value(data["env"].clone()).unwrap_or_default();
    let n: PoolSize = serde_json::from_value(data["n"].clone()).unwrap_or(PoolSize::All);
    let pool_seed = data["pool_seed"].as_u64().unwrap_or(0);
    let pairing: Pairing =
        serde_json::from_value(data["sequence"]["pairing"].clone()).unwrap_or_default();
    (corpus, env, n, pool_seed, pairing)
}

/// The tasks an [`EvalSpec`] names for a model, with what produced them.
pub struct TaskSet {
    /// Evaluation sequences (demonstration task, trial task).
    pub tasks: Vec<Vec<Task>>,
    /// The environment the tasks are played in: the model's training
    /// environment, with the spec's augmentations on the held-out split.
    pub env: EnvConfig,
    /// The training pool's sampler (for the reference policies).
    pub train: TaskSampler,
    /// The data source used.
    pub source: SourceKind,
    /// The pool size used.
    pub n: PoolSize,
    /// The pool's seed.
    pub pool_seed: u64,
    /// The pairing used.
    pub pairing: Pairing,
}

/// Resolves `spec` against the training settings in `info` and draws the tasks.
pub fn task_set(info: &ModelInfo, spec: &EvalSpec) -> Result<TaskSet> {
    let (mut corpus_cfg, mut env, model_n, pool_seed, model_pairing) = trained_on(info);
    if let Some(s) = spec.source {
        corpus_cfg.source = s;
    }
    corpus_cfg.omniglot_dir = None; // this machine's OMNIGLOT_DIR, not the trainer's path
    let n = spec.n.unwrap_or(model_n);
    let pairing = spec.pairing.unwrap_or(model_pairing);
    let corpus = Arc::new(Corpus::from_config(&corpus_cfg, env.horizon)?);
    let train = TaskSampler::new(corpus.clone(), Split::Train, n, pool_seed, env.augment.clone())?;
    let sampler = match spec.split {
        Split::Train => train.clone(),
        Split::Test => {
            if let Some(augment) = &spec.augment {
                env.augment = augment.clone();
            }
            TaskSampler::new(corpus, Split::Test, PoolSize::All, spec.seed, env.augment.clone())?
        }
    };
    // A model trained on K + 1 episodes is evaluated after K demonstrations.
    let tasks =
        sample_eval_sequences(&sampler, pairing, info.episodes.max(2), spec.tasks, spec.seed)?;
    Ok(TaskSet { tasks, env, train, source: corpus_cfg.source, n, pool_seed, pairing })
}

/// The policy an evaluation scores (its report's first row and curves):
/// fresh contexts of it, and the model whose training settings the tasks are
/// drawn with. An [`IcrlPolicy`] is its own settings model
/// ([`evaluate_policy`]); a policy from elsewhere (a Python object through
/// the policy protocol) borrows one's, so that it is scored on the very
/// tasks of that model's committed tables.
pub struct Evaluand<'a> {
    /// Whose settings (source, pool, pairing, episodes, environment) the
    /// tasks use, and whose learned exploration an exploring curve plays.
    pub settings: &'a ModelInfo,
    /// A player with an empty context.
    pub open: &'a dyn Fn() -> Box<dyn icrl_env::Policy + 'a>,
    /// How many episodes one context holds, when it is bounded (a model's
    /// block size): more attempts than that are refused up front.
    pub holds_episodes: Option<usize>,
}

/// Evaluates `policy` closed loop (and, with `references`, the reference
/// policies) on the tasks `spec` names.
pub fn evaluate_policy(
    policy: &IcrlPolicy,
    spec: &EvalSpec,
    references: bool,
) -> Result<EvalReport> {
    let info = policy.info();
    let open = || Box::new(policy.session()) as Box<dyn icrl_env::Policy + '_>;
    let holds = info.episodes_held();
    evaluate_evaluand(
        &Evaluand { settings: info, open: &open, holds_episodes: Some(holds) },
        spec,
        references,
    )
}

/// Evaluates any [`Evaluand`] as [`evaluate_policy`] does a model: the same
/// tasks, seeds, references and report.
pub fn evaluate_evaluand(
    model: &Evaluand<'_>,
    spec: &EvalSpec,
    references: bool,
) -> Result<EvalReport> {
    spec.measures.validate()?;
    let TaskSet { tasks: set, env, train, source, n, pool_seed, pairing } =
        task_set(model.settings, spec)?;
    let split = format!("{:?}", spec.split).to_lowercase();
    let laps = crate::progress::Laps::start(format!("eval on {} {split} tasks", spec.tasks));
    let mut rows = vec![evaluate((model.open)().as_mut(), &set, &env, spec.seed)?];
    laps.done(&format!("{}: one-shot and zero-shot", rows[0].policy));
    if spec.measures.constant_reward {
        let value = icrl_env::ConstantReward::<()>::expert_value(env.augment.stroke_noise);
        let mut player = (model.open)();
        rows.push(evaluate(
            &mut icrl_env::ConstantReward { inner: player.as_mut(), value },
            &set,
            &env,
            spec.seed,
        )?);
        laps.done("the constant-reward row");
    }
    if let Some(which) = spec.measures.blank_goal {
        let mut player = (model.open)();
        rows.push(evaluate(
            &mut BlankGoal { inner: player.as_mut(), which },
            &set,
            &env,
            spec.seed,
        )?);
        laps.done("the blank-goal row");
    }
    if references {
        for mut r in reference_policies(&train, pairing, &env, pool_seed)? {
            rows.push(evaluate(r.as_mut(), &set, &env, spec.seed)?);
            laps.done(&format!("the reference {}", r.name()));
        }
    }
    if spec.measures.oracles {
        for mut oracle in OrderOracle::all(spec.seed) {
            rows.push(evaluate(&mut oracle, &set, &env, spec.seed)?);
        }
        laps.done("the order oracles");
    }
    let mut order_free = Vec::new();
    if spec.measures.order_free {
        order_free.push((
            rows[0].policy.clone(),
            evaluate_order_free((model.open)().as_mut(), &set, &env, spec.seed)?,
        ));
        if references {
            for mut r in reference_policies(&train, pairing, &env, pool_seed)? {
                if r.name() == "expert" {
                    continue;
                }
                order_free
                    .push((r.name(), evaluate_order_free(r.as_mut(), &set, &env, spec.seed)?));
            }
        }
        laps.done("the order-free scores");
    }
    let attempts = if spec.measures.attempts > 0 {
        let none = Exploration::default();
        let curves = attempt_curves(model, &set, &env, &train, pool_seed, spec, references, none)?;
        laps.done(&format!("the curves of {} attempts", spec.measures.attempts));
        curves
    } else {
        Vec::new()
    };
    let attempts_rewards_replaced = match attempts.first() {
        Some(own) if spec.measures.attempts_reward_ablation => {
            let replaced = rewards_replaced(model, own, &set, &env, spec)?;
            laps.done("the attempts with their rewards replaced");
            Some(replaced)
        }
        _ => None,
    };
    let suboptimal_demos = spec
        .measures
        .demo_noise
        .iter()
        .map(|&sd| {
            let level = suboptimal_demo(model, &set, &env, sd, spec.seed)?;
            laps.done(&format!("the demonstrations at noise {sd}"));
            Ok(level)
        })
        .collect::<Result<Vec<_>>>()?;
    let attempts_explored = match exploration(model.settings, spec)? {
        Some(explore) => {
            let curves =
                attempt_curves(model, &set, &env, &train, pool_seed, spec, references, explore)?;
            laps.done("the exploring curves");
            curves
        }
        None => Vec::new(),
    };
    Ok(EvalReport {
        split: spec.split,
        tasks: spec.tasks,
        source,
        n: n.to_string(),
        pairing,
        seed: spec.seed,
        augment: env.augment,
        rows,
        closeness: Vec::new(),
        attempts,
        attempts_explored,
        attempts_rewards_replaced,
        suboptimal_demos,
        order_free,
    })
}

/// The trial after suboptimal demonstrations at one noise level
/// ([`EvalSpec::demo_noise`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuboptimalDemo {
    /// The deviation of the noise on the demonstrations' executed actions.
    pub demo_noise: f32,
    /// The demonstrations' own distance (their mean per task): what copying
    /// them would score.
    pub demonstration: Interval,
    /// The model's trial after them.
    pub trial: Interval,
    /// Per task, the trial's distance less the demonstrations' (paired;
    /// negative: the model wrote better than its demonstrator).
    pub trial_less_demonstration: Interval,
    /// The trial with every reward the model reads (the demonstrations' and
    /// its own) replaced by [`SuboptimalDemo::replaced_by`].
    pub trial_rewards_replaced: Interval,
    /// The constant: the demonstrations' mean reward over all tasks.
    pub replaced_by: f32,
    /// The trial of the reward-learning floors told what the model is told
    /// (`reward-image`, `reward-continuity`) after the same demonstrations:
    /// what they can teach.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub floors: Vec<(String, Interval)>,
}

/// Plays [`SuboptimalDemo`] at deviation `sd` on `set` (each sequence's
/// earlier episodes demonstrated, its last the model's trial). Task `i` is
/// played with seed `seed + i`, as [`icrl_env::evaluation::one_shot::evaluate`]
/// does, so the tasks, images and noise are those of the one-shot figure,
/// the demonstrations' noise excepted.
pub fn suboptimal_demo(
    model: &Evaluand<'_>,
    set: &[Vec<Task>],
    env: &EnvConfig,
    sd: f32,
    seed: u64,
) -> Result<SuboptimalDemo> {
    // The executed-action noise of a demonstration is the environment's
    // stroke noise, which acts on demonstrated episodes only.
    let mut noisy = env.clone();
    noisy.augment.stroke_noise = sd;
    let play = |p: &mut dyn icrl_env::Policy| -> Result<Vec<(f64, f64)>> {
        set.iter()
            .enumerate()
            .map(|(i, seq)| {
                let mut actors = vec![icrl_env::Actor::Demonstrator; seq.len().saturating_sub(1)];
                actors.push(icrl_env::Actor::Policy);
                let s = seed.wrapping_add(i as u64);
                let recs =
                    icrl_env::rollout(seq, &actors, p, &noisy, s).map_err(|e| e.at_task(i, s))?;
                let (demos, trial) = recs.split_at(recs.len() - 1);
                let demo =
                    demos.iter().map(|r| r.distance()).sum::<f64>() / demos.len().max(1) as f64;
                Ok((demo, trial[0].distance()))
            })
            .collect()
    };
    let own = play((model.open)().as_mut())?;
    let demo: Vec<f64> = own.iter().map(|p| p.0).collect();
    let trial: Vec<f64> = own.iter().map(|p| p.1).collect();
    let diff: Vec<f64> = own.iter().map(|p| p.1 - p.0).collect();
    let replaced_by = -(demo.iter().sum::<f64>() / demo.len().max(1) as f64) as f32;
    let mut player = (model.open)();
    let mut ablated = icrl_env::ConstantReward { inner: player.as_mut(), value: replaced_by };
    let replaced: Vec<f64> = play(&mut ablated)?.iter().map(|p| p.1).collect();
    let floors: [Box<dyn icrl_env::Policy>; 2] = [
        Box::new(icrl_env::ImageOracle::default()),
        Box::new(icrl_env::ContinuityOracle::default()),
    ];
    let floors = floors
        .into_iter()
        .map(|mut p| {
            let trial: Vec<f64> = play(p.as_mut())?.iter().map(|p| p.1).collect();
            Ok((p.name(), Interval::of(&trial)))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(SuboptimalDemo {
        demo_noise: sd,
        demonstration: Interval::of(&demo),
        trial: Interval::of(&trial),
        trial_less_demonstration: Interval::of(&diff),
        trial_rewards_replaced: Interval::of(&replaced),
        replaced_by,
        floors,
    })
}

/// The model's attempts curve again with every reward it reads replaced by
/// the mean reward of `own` (its curve with true rewards, over every attempt
/// and task): the reward tokens then carry nothing but their usual level.
fn rewards_replaced(
    model: &Evaluand<'_>,
    own: &AttemptCurve,
    set: &[Vec<Task>],
    env: &EnvConfig,
    spec: &EvalSpec,
) -> Result<AttemptCurve> {
    let means = own.means();
    let value = -(means.iter().sum::<f64>() / means.len().max(1) as f64) as f32;
    if !value.is_finite() {
        return Err(crate::Error::BadInput(format!(
            "the model's own attempts curve has a non-finite mean reward ({value}): nothing to replace the rewards with"
        )));
    }
    let tasks: Vec<Task> = set.iter().map(|s| s[0].clone()).collect();
    let mut player = (model.open)();
    let mut ablated = icrl_env::ConstantReward { inner: player.as_mut(), value };
    let mut curve =
        evaluate_attempts(&mut ablated, &tasks, spec.measures.attempts, env, spec.seed)?;
    curve.policy = format!("{} (rewards replaced by {value:.4})", own.policy);
    Ok(curve)
}

/// How the exploring attempts curves explore: a deviation per attempt, and
/// whether those are the model's own.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Exploration {
    /// The deviation of each attempt's noise (the trial's is 0).
    pub sds: Vec<f32>,
    /// Whether they are the model's learned ones.
    pub learned: bool,
}

/// The exploration [`EvalSpec`] asks for, if any: `attempt_noise` on every
/// attempt but the last, or the model's learned deviations
/// (`attempt_noise_learned`). Asking for both, or for learned deviations a
/// model lacks or has too few of, is an error.
pub fn exploration(info: &ModelInfo, spec: &EvalSpec) -> Result<Option<Exploration>> {
    let noisy = spec.measures.attempts.saturating_sub(1);
    spec.measures.validate()?;
    if !spec.measures.attempt_noise_learned {
        return Ok((spec.measures.attempts > 0 && spec.measures.attempt_noise > 0.0).then(|| {
            Exploration { sds: vec![spec.measures.attempt_noise; noisy], learned: false }
        }));
    }
    let Some(scales) = info.attempt_scales()? else {
        return Err(crate::Error::BadInput(
            "the model has no learned attempt noise (metadata attempt_scales; trained without explore.learned)".into(),
        ));
    };
    if noisy > scales.len() {
        return Err(crate::Error::BadInput(format!(
            "{} attempts explore in {noisy}, but the model learned deviations for {}",
            spec.measures.attempts,
            scales.len()
        )));
    }
    Ok((spec.measures.attempts > 0)
        .then(|| Exploration { sds: scales[..noisy].to_vec(), learned: true }))
}

/// The attempts curves of [`EvalSpec::attempts`]: each sequence's first task
/// played `spec.measures.attempts` times, the model's curve first; with a non-empty
/// `explore` every policy explores in all attempts but the last ([`Explore`]).
#[allow(clippy::too_many_arguments)]
fn attempt_curves(
    model: &Evaluand<'_>,
    set: &[Vec<Task>],
    env: &EnvConfig,
    train: &TaskSampler,
    pool_seed: u64,
    spec: &EvalSpec,
    references: bool,
    explore: Exploration,
) -> Result<Vec<AttemptCurve>> {
    if let Some(fits) = model.holds_episodes.filter(|&fits| spec.measures.attempts > fits) {
        let info = model.settings;
        let per_episode = info.horizon + 1 + info.image_tokens;
        return Err(crate::Error::BadInput(format!(
            "{} attempts need {} tokens, but the model's block_size is {}: it holds {fits} episodes",
            spec.measures.attempts,
            spec.measures.attempts * per_episode,
            info.block_size
        )));
    }
    let tasks: Vec<Task> = set.iter().map(|s| s[0].clone()).collect();
    let (n, seed) = (spec.measures.attempts, spec.seed);
    let play = |p: &mut dyn icrl_env::Policy| -> Result<AttemptCurve> {
        if explore.sds.iter().any(|&sd| sd > 0.0) {
            let mut e = Explore::with_deviations(p, explore.sds.clone(), explore.learned, seed)?;
            Ok(evaluate_attempts(&mut e, &tasks, n, env, seed)?)
        } else {
            Ok(evaluate_attempts(p, &tasks, n, env, seed)?)
        }
    };
    let mut out = vec![play((model.open)().as_mut())?];
    if references {
        for mut r in attempt_references(train, env, pool_seed)? {
            out.push(play(r.as_mut())?);
        }
        if n >= 2 {
            // What the model's own first attempt can teach a floor told what
            // the model is told.
            let mut first = (model.open)();
            let then = icrl_env::ContinuityOracle::default();
            out.push(play(&mut icrl_env::Handover::new(first.as_mut(), then))?);
        }
    }
    Ok(out)
}

/// How close the model's one-shot actions are to those of F-PS (when the pool
/// is finite) and of copy, each reading exactly the model's token stream (its
/// own closed-loop steps included): per task the mean (x, y) distance over the
/// trial's steps, then a 95% interval over tasks.
pub fn closeness(policy: &IcrlPolicy, spec: &EvalSpec) -> Result<Vec<(String, Interval)>> {
    let TaskSet { tasks, env, train, pool_seed, pairing, .. } = task_set(policy.info(), spec)?;
    let mut out = Vec::new();
    for mut reference in reference_policies(&train, pairing, &env, pool_seed)? {
        let name = reference.name();
        if name != "copy" && name != "F-PS" {
            continue;
        }
        let mut session = policy.session();
        let mut shadowed = Shadowed::new(&mut session, reference.as_mut());
        evaluate_demos(&mut shadowed, &tasks, 1, &env, spec.seed)?;
        let per_task: Vec<f64> = shadowed
            .distances()
            .chunks(env.horizon)
            .map(|c| c.iter().sum::<f64>() / c.len() as f64)
            .collect();
        out.push((name, Interval::of(&per_task)));
    }
    Ok(out)
}
