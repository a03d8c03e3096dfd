//! `EnvCore`: the task environment ([`icrl_env::TaskEnv`]) behind
//! `icrl.StrokeEnv`. Values cross as plain lists and tuples; `icrl/env.py`
//! turns them into numpy arrays and Gymnasium's dictionaries.

use std::path::PathBuf;
use std::sync::Arc;

use icrl_env::shared::picture::panel;
use icrl_env::world::render::GoalImage;
use icrl_env::{
    Action, Corpus, DataConfig, EnvConfig, NextTask, PoolSize, SourceKind, Split, TaskEnv,
    TaskSampler, OBS_DIM,
};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::errors::{env_error, guarded, value_error};

/// The stroke environment over a split's tasks, with Gymnasium's reset semantics.
#[pyclass(module = "icrl._icrl")]
pub struct EnvCore {
    env: TaskEnv,
    corpus: Arc<Corpus>,
    /// This episode's noisy goal image, the pen positions and lift flags so far (for `render`).
    goal: Option<GoalImage>,
    pens: Vec<[f32; 2]>,
    lifts: Vec<bool>,
}

fn parse<T: std::str::FromStr<Err = icrl_env::Error>>(s: &str) -> PyResult<T> {
    s.parse().map_err(env_error)
}

/// The environment settings (`config_json`: an `EnvConfig` as JSON), the
/// corpus of `source` (Omniglot from `data`, else `$OMNIGLOT_DIR`) and the
/// sampler of `split`'s tasks (pool size `n`, "all" or a number, drawn with
/// `pool_seed`): what one environment, or each of a vector's, is built on.
pub(crate) fn task_sampler(
    source: &str,
    split: &str,
    config_json: &str,
    n: &str,
    pool_seed: u64,
    data: Option<PathBuf>,
) -> PyResult<(EnvConfig, Arc<Corpus>, TaskSampler)> {
    let cfg: EnvConfig = serde_json::from_str(config_json)
        .map_err(|e| value_error(format!("environment settings: {e}")))?;
    cfg.validate().map_err(env_error)?;
    let data_cfg = DataConfig {
        source: parse::<SourceKind>(source)?,
        omniglot_dir: data,
        ..DataConfig::default()
    };
    let corpus = Arc::new(Corpus::from_config(&data_cfg, cfg.horizon).map_err(env_error)?);
    let sampler = TaskSampler::new(
        corpus.clone(),
        parse::<Split>(split)?,
        parse::<PoolSize>(n)?,
        pool_seed,
        cfg.augment.clone(),
    )
    .map_err(env_error)?;
    Ok((cfg, corpus, sampler))
}

#[pymethods]
impl EnvCore {
    /// `config_json` is an `EnvConfig` as JSON (horizon, image_size, pen_width,
    /// augment); `n` a pool size ("all" or a number); `data` the Omniglot folder
    /// (None: `$OMNIGLOT_DIR`).
    #[new]
    #[pyo3(signature = (source, split, config_json, n, pool_seed, data=None))]
    fn new(
        source: &str,
        split: &str,
        config_json: &str,
        n: &str,
        pool_seed: u64,
        data: Option<PathBuf>,
    ) -> PyResult<Self> {
        guarded(|| {
            let (cfg, corpus, sampler) =
                task_sampler(source, split, config_json, n, pool_seed, data)?;
            let env = TaskEnv::new(sampler, cfg).map_err(env_error)?;
            Ok(EnvCore { env, corpus, goal: None, pens: Vec::new(), lifts: Vec::new() })
        })
    }

    /// Starts an episode: `(goal pixels (S*S), first observation (7))`.
    /// `next` is fresh, same, cross or transfer.
    #[pyo3(signature = (seed=None, next="fresh"))]
    fn reset(&mut self, seed: Option<u64>, next: &str) -> PyResult<(Vec<f32>, [f32; OBS_DIM])> {
        guarded(|| {
            let next: NextTask = parse(next)?;
            let (start, _) = self.env.reset(seed, next).map_err(env_error)?;
            self.pens.clear();
            self.lifts.clear();
            let pixels = start.goal.pixels.clone();
            self.goal = Some(start.goal);
            Ok((pixels, start.obs.to_features()))
        })
    }

    /// One step: `(observation, reward, terminated, truncated, t, pen)`.
    fn step(
        &mut self,
        action: [f32; 3],
    ) -> PyResult<([f32; OBS_DIM], f32, bool, bool, usize, [f32; 2])> {
        guarded(|| {
            let a = Action::from_array(action);
            let s = self.env.step(&a).map_err(env_error)?;
            self.pens.push(s.info.pen);
            self.lifts.push(self.pens.len() == 1 || a.is_lift());
            Ok((s.obs.to_features(), s.reward, s.terminated, s.truncated, s.info.t, s.info.pen))
        })
    }

    /// Finite `(low, high)` of the step token for actions kept in the box
    /// `[low, high]`, under this environment's augmentation ranges.
    fn step_token_bounds(
        &self,
        action_low: [f32; 3],
        action_high: [f32; 3],
    ) -> PyResult<([f32; OBS_DIM], [f32; OBS_DIM])> {
        icrl_env::world::token_bounds::step_token_bounds(
            &self.env.config().augment,
            action_low,
            action_high,
        )
        .map_err(env_error)
    }

    /// The expert's actions for the current episode (hidden from the agent).
    fn expert_actions(&self) -> PyResult<Vec<[f32; 3]>> {
        let env =
            self.env.current().ok_or_else(|| value_error("no episode yet: call reset first"))?;
        Ok(env.expert_actions().iter().map(|a| a.to_array()).collect())
    }

    /// The current task's hidden dynamics: `(rotation in radians, shear, zoom, shift)`.
    fn dynamics(&self) -> PyResult<(f32, f32, f32, [f32; 2])> {
        let t = self.env.task().ok_or_else(|| value_error("no episode yet: call reset first"))?;
        let d = t.dynamics;
        Ok((d.rotation, d.shear, d.zoom, d.shift))
    }

    /// Where the current task's drawing comes from.
    fn task_description(&self) -> PyResult<String> {
        let t = self.env.task().ok_or_else(|| value_error("no episode yet: call reset first"))?;
        Ok(self.corpus.describe(t.id))
    }

    /// The goal image with what has been written so far drawn over it, as RGB
    /// bytes of a `side x side` picture.
    fn render<'py>(&self, py: Python<'py>, side: u32) -> PyResult<Bound<'py, PyBytes>> {
        guarded(|| {
            let goal = self
                .goal
                .as_ref()
                .ok_or_else(|| value_error("no episode yet: call reset first"))?;
            if !(16..=4096).contains(&side) {
                return Err(value_error(format!(
                    "render side must be in 16..=4096 pixels, got {side}"
                )));
            }
            let pic = panel(goal, side, Some((&self.pens, &self.lifts)));
            Ok(PyBytes::new(py, pic.as_raw()))
        })
    }

    /// Steps per episode H.
    #[getter]
    fn horizon(&self) -> usize {
        self.env.config().horizon
    }

    /// Goal-image side S.
    #[getter]
    fn image_size(&self) -> usize {
        self.env.config().image_size
    }
}
