//! What the page computes for one drawing: the demo built as `icrl-env demo
//! --strokes` builds it, the one-shot and the zero-shot rollouts, and the
//! attempts model's own attempts with no demonstration.

use icrl_env::data::user_drawing::{
    demo_from_drawings, dynamics_or_sampled, parse_drawing, DrawingFormat,
};
use icrl_env::world::geometry::Point;
use icrl_env::{Dynamics, EnvConfig, Observation, Policy};
use icrl_runtime::demo_rollout::QueryWorld;
use icrl_runtime::IcrlPolicy;
use serde::{Deserialize, Serialize};

/// The page's request.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WriteRequest {
    /// The strokes as the page records them: `[[[x, y], ...], ...]`, y downward.
    pub strokes: serde_json::Value,
    /// `rotation=DEG,shear=S,zoom=Z,shift=X:Y`; absent: drawn from `seed`.
    #[serde(default)]
    pub dynamics: Option<String>,
    /// Draws the dynamics when none are given, and the noise of the goal
    /// images and the demonstration.
    #[serde(default)]
    pub seed: u64,
}

/// One written episode.
#[derive(Debug, Clone, Serialize)]
pub struct Written {
    /// The executed actions `(x, y, lift)`.
    pub actions: Vec<[f32; 3]>,
    /// The pen after each action (canvas).
    pub pens: Vec<Point>,
    /// Where a stroke starts (the first step, and each lifted action).
    pub lifts: Vec<bool>,
    /// The mean distance of the actions to the expert's.
    pub distance: f64,
}

/// Everything the page shows.
#[derive(Debug, Clone, Serialize)]
pub struct PageRun {
    /// The goal images' side S.
    pub image_size: usize,
    /// The demonstration's goal image (S * S, row-major).
    pub demo_goal: Vec<f32>,
    /// The demonstration's pens and stroke starts.
    pub demo_pens: Vec<Point>,
    /// Where the demonstration's strokes start.
    pub demo_lifts: Vec<bool>,
    /// The query's goal image.
    pub query_goal: Vec<f32>,
    /// The dynamics used (rotation in radians).
    pub dynamics: Dynamics,
    /// The policy after the demonstration.
    pub one_shot: Written,
    /// The policy without it.
    pub zero_shot: Written,
    /// The attempts model's own attempts at the query with no
    /// demonstration, each after its earlier attempts and their rewards (as
    /// many as its context holds): the learning curve from reward alone.
    pub attempts: Vec<Written>,
    /// Whether the attempts model was trained on its own attempts
    /// (`data.sequence.context = "attempts"`); others learn from
    /// demonstrations and leave the reward channel unused.
    pub trained_on_attempts: bool,
    /// The model that played the attempts, as the page labels it.
    pub attempts_model: String,
    /// The model's name and seal digest.
    pub model: String,
}

fn episode(
    session: &mut dyn Policy,
    world: &mut QueryWorld,
    goal: &icrl_env::GoalImage,
    horizon: usize,
) -> icrl_runtime::Result<Written> {
    session.begin_episode(goal)?;
    let mut obs = Observation::default();
    let (mut actions, mut pens, mut lifts) = (Vec::new(), Vec::new(), Vec::new());
    let mut distance = 0.0;
    for t in 0..horizon {
        let a = session.act(&obs)?;
        obs = world.step(&a)?;
        actions.push(a.to_array());
        pens.push(obs.prev_pen);
        lifts.push(t == 0 || a.is_lift());
        distance -= obs.prev_reward as f64;
    }
    session.end_episode(&obs)?;
    Ok(Written { actions, pens, lifts, distance: distance / horizon as f64 })
}

/// The demo the page builds from a request for `policy` (as `icrl-env demo
/// --strokes` builds it), and the environment it is played in.
pub fn demo_of(
    policy: &IcrlPolicy,
    request: &WriteRequest,
) -> icrl_runtime::Result<(icrl_env::DemoFile, EnvConfig)> {
    let info = policy.info();
    let cfg =
        EnvConfig { horizon: info.horizon, image_size: info.image_size, ..EnvConfig::default() };
    let drawing = parse_drawing(&request.strokes.to_string(), DrawingFormat::Json, "the drawing")?;
    let dynamics = dynamics_or_sampled(request.dynamics.as_deref(), &cfg.augment, request.seed)?;
    let description =
        format!("a drawing from the web page, dynamics {dynamics:?}, noise seed {}", request.seed);
    let demo = demo_from_drawings(&drawing, None, dynamics, &cfg, request.seed, description)?;
    Ok((demo, cfg))
}

/// Builds the demo from the request's drawing and lets `policy` write it
/// (one-shot and zero-shot), and `attempts` play its own attempts at it.
pub fn write(
    policy: &IcrlPolicy,
    attempts: &IcrlPolicy,
    request: &WriteRequest,
) -> icrl_runtime::Result<PageRun> {
    let info = policy.info();
    let (demo, cfg) = demo_of(policy, request)?;
    let dynamics = demo.query.dynamics;

    let one = icrl_runtime::run_demo(policy, &demo)?;
    let one_shot = Written {
        lifts: one.actions.iter().enumerate().map(|(t, a)| t == 0 || a[2] >= 0.5).collect(),
        actions: one.actions,
        pens: one.pens,
        distance: one.distance.unwrap_or(f64::NAN),
    };
    let mut session = policy.session();
    let zero_shot =
        episode(&mut session, &mut QueryWorld::new(&demo)?, &demo.query_goal(), cfg.horizon)?;
    let (player, played) = (attempts, attempts.info());
    if (played.horizon, played.image_size) != (info.horizon, info.image_size) {
        return Err(icrl_runtime::Error::BadInput(format!(
            "the attempts model writes {} steps at {} pixels, the model {} at {}",
            played.horizon, played.image_size, info.horizon, info.image_size
        )));
    }
    let mut session = player.session();
    let attempts = (0..played.episodes)
        .map(|_| {
            episode(&mut session, &mut QueryWorld::new(&demo)?, &demo.query_goal(), cfg.horizon)
        })
        .collect::<icrl_runtime::Result<Vec<_>>>()?;
    let trained_on_attempts = trained_on_attempts(player);
    let d = &demo.demonstration;
    Ok(PageRun {
        image_size: cfg.image_size,
        demo_goal: d.goal_image.clone(),
        demo_pens: d.pens.clone(),
        demo_lifts: d.actions.iter().enumerate().map(|(t, a)| t == 0 || a[2] >= 0.5).collect(),
        query_goal: demo.query.goal_image.clone(),
        dynamics,
        one_shot,
        zero_shot,
        attempts,
        trained_on_attempts,
        attempts_model: describe(player),
        model: describe(policy),
    })
}

/// Whether `policy` was trained on its own attempts
/// (`data.sequence.context = "attempts"`).
pub fn trained_on_attempts(policy: &IcrlPolicy) -> bool {
    policy
        .info()
        .training_config()
        .is_some_and(|c| c["data"]["sequence"]["context"].as_str() == Some("attempts"))
}

/// The model's name and seal, as the page labels it.
pub fn describe(policy: &IcrlPolicy) -> String {
    let info = policy.info();
    let name = info.metadata.get("name").map_or("model", String::as_str);
    match &info.digest {
        Some(d) => format!("{name} (sealed, sha256 {})", &d[..12.min(d.len())]),
        None => format!("{name} (unsealed)"),
    }
}
