//! The demonstration file (`icrl-demo`, version 1): one demonstrated episode and
//! the query task a policy should then perform. Documented in `docs/demo-format.md`.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::world::drawing::Resampled;
use crate::world::geometry::Dynamics;
use crate::world::render::GoalImage;
use crate::world::task::{Action, DrawingId, Task};

/// The `format` field of every demo file.
pub const DEMO_FORMAT: &str = "icrl-demo";
/// The newest version this crate reads and the one it writes.
pub const DEMO_VERSION: u32 = 1;
/// Largest accepted |coordinate| in a demo file (actions may leave the canvas, not by this much).
pub const MAX_COORDINATE: f32 = 10.0;

/// A demo file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoFile {
    /// Always `icrl-demo`.
    pub format: String,
    /// The schema version (1).
    pub version: u32,
    /// Steps per episode H.
    pub horizon: usize,
    /// Goal-image side S.
    pub image_size: usize,
    /// Free text: where the task came from.
    #[serde(default)]
    pub description: String,
    /// The demonstrated episode.
    pub demonstration: DemoEpisode,
    /// The task to perform next.
    pub query: Query,
}

/// A demonstrated episode, as the policy reads it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoEpisode {
    /// `S * S` pixels in `[0, 1]`, row-major.
    pub goal_image: Vec<f32>,
    /// `H` actions `[x, y, lift]`.
    pub actions: Vec<[f32; 3]>,
    /// `H` pen positions `[x, y]` after each action.
    pub pens: Vec<[f32; 2]>,
    /// `H` rewards.
    pub rewards: Vec<f32>,
}

/// The query: what the policy sees, and what the runtime needs to simulate it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Query {
    /// `S * S` pixels in `[0, 1]`, row-major.
    pub goal_image: Vec<f32>,
    /// The task's dynamics (to move the pen when actions are executed).
    pub dynamics: Dynamics,
    /// The true drawing, when known (gives rewards and distances).
    #[serde(default)]
    pub target: Option<Target>,
}

/// The query's ground truth: the resampled drawing the expert's pen follows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    /// `H` points in canvas coordinates.
    pub points: Vec<[f32; 2]>,
    /// `H` flags: true where a stroke starts.
    pub lifts: Vec<bool>,
}

impl DemoFile {
    /// Parses and validates a demo file's text. `path` names it in errors.
    pub fn parse(text: &str, path: &str) -> Result<DemoFile> {
        let bad = |reason: String| Error::BadDemo { path: path.to_string(), reason };
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| bad(format!("not valid JSON: {e}")))?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(DEMO_FORMAT) => {}
            Some(other) => {
                return Err(bad(format!("format is {other:?}, expected {DEMO_FORMAT:?}")))
            }
            None => {
                return Err(bad(format!(
                    "no \"format\": \"{DEMO_FORMAT}\" field (not a demo file)"
                )))
            }
        }
        match value.get("version").and_then(|v| v.as_u64()) {
            Some(v) if v == DEMO_VERSION as u64 => {}
            Some(v) => {
                return Err(bad(format!(
                    "unsupported version {v} (this build reads version {DEMO_VERSION})"
                )))
            }
            None => return Err(bad("no integer \"version\" field".into())),
        }
        let demo: DemoFile = serde_json::from_value(value).map_err(|e| bad(e.to_string()))?;
        demo.validate().map_err(bad)?;
        Ok(demo)
    }

    /// Reads and validates a demo file.
    pub fn read(path: impl AsRef<std::path::Path>) -> Result<DemoFile> {
        let path = path.as_ref();
        let text = crate::shared::io::read_text_bounded(path, crate::shared::io::FileKind::Json)
            .map_err(|e| Error::io(path, e))?;
        DemoFile::parse(&text, &path.display().to_string())
    }

    /// The file as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a demo file always serialises")
    }

    /// Checks every invariant; the error says which field is wrong.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let (h, s) = (self.horizon, self.image_size);
        if h == 0 || h > 1000 {
            return Err(format!("horizon {h} is outside 1..=1000"));
        }
        if s == 0 || s > crate::world::render::MAX_IMAGE_SIZE {
            return Err(format!(
                "image_size {s} is outside 1..={}",
                crate::world::render::MAX_IMAGE_SIZE
            ));
        }
        check_image(&self.demonstration.goal_image, s, "demonstration.goal_image")?;
        check_image(&self.query.goal_image, s, "query.goal_image")?;
        let d = &self.demonstration;
        for (name, len) in
            [("actions", d.actions.len()), ("pens", d.pens.len()), ("rewards", d.rewards.len())]
        {
            if len != h {
                return Err(format!(
                    "demonstration.{name} has {len} entries, expected horizon {h}"
                ));
            }
        }
        for (t, a) in d.actions.iter().enumerate() {
            check_coords(a, &format!("demonstration.actions[{t}]"))?;
        }
        for (t, p) in d.pens.iter().enumerate() {
            check_coords(p, &format!("demonstration.pens[{t}]"))?;
        }
        if let Some(t) = d.rewards.iter().position(|r| !r.is_finite() || *r > 0.0) {
            return Err(format!(
                "demonstration.rewards[{t}] = {} is not a finite value <= 0",
                d.rewards[t]
            ));
        }
        if !self.query.dynamics.is_valid() {
            return Err(format!(
                "query.dynamics {:?} are not finite with a positive zoom",
                self.query.dynamics
            ));
        }
        if let Some(target) = &self.query.target {
            if target.points.is_empty() {
                return Err("query.target.points is empty (no strokes)".into());
            }
            if target.points.len() != h || target.lifts.len() != h {
                return Err(format!(
                    "query.target has {} points and {} lifts, expected horizon {h}",
                    target.points.len(),
                    target.lifts.len()
                ));
            }
            for (t, p) in target.points.iter().enumerate() {
                check_coords(p, &format!("query.target.points[{t}]"))?;
            }
            if !target.lifts[0] {
                return Err(
                    "query.target.lifts[0] must be true (the first point starts a stroke)".into()
                );
            }
        }
        Ok(())
    }

    /// The query as a task, when its target is known.
    pub fn query_task(&self) -> Result<Option<Task>> {
        let Some(target) = &self.query.target else { return Ok(None) };
        let r = Resampled { points: target.points.clone(), lifts: target.lifts.clone() };
        Task::new(DrawingId::External, r, self.query.dynamics).map(Some)
    }

    /// The demonstration's goal image.
    pub fn demo_goal(&self) -> GoalImage {
        GoalImage { size: self.image_size, pixels: self.demonstration.goal_image.clone() }
    }

    /// The query's goal image.
    pub fn query_goal(&self) -> GoalImage {
        GoalImage { size: self.image_size, pixels: self.query.goal_image.clone() }
    }

    /// The demonstrated actions.
    pub fn demo_actions(&self) -> Vec<Action> {
        self.demonstration.actions.iter().map(|&a| Action::from_array(a)).collect()
    }
}

fn check_image(px: &[f32], s: usize, name: &str) -> std::result::Result<(), String> {
    if px.len() != s * s {
        return Err(format!("{name} has {} pixels, expected image_size^2 = {}", px.len(), s * s));
    }
    if let Some(i) = px.iter().position(|v| !v.is_finite() || !(0.0..=1.0).contains(v)) {
        return Err(format!("{name}[{i}] = {} is outside [0, 1]", px[i]));
    }
    Ok(())
}

fn check_coords(v: &[f32], name: &str) -> std::result::Result<(), String> {
    if let Some(x) = v.iter().find(|x| !x.is_finite() || x.abs() > MAX_COORDINATE) {
        return Err(format!("{name} has {x}, outside ±{MAX_COORDINATE} (or not finite)"));
    }
    Ok(())
}
