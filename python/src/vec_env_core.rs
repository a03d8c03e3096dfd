//! `VecEnvCore`: N task environments stepped in one call, behind
//! `icrl.StrokeVectorEnv` (`gymnasium.make_vec("icrl/Strokes-v0", ...)`).
//! Each environment is the one `EnvCore` holds, built the same way, so that
//! its episodes are those of a single environment with the same seeds.
//! Values cross as byte arrays of the batch (float32, or one byte per flag),
//! which numpy reads without a copy; actions come in as the bytes of an
//! `(N, 3)` float32 array.
//!
//! Gymnasium 1.x's autoreset ("next step"): the step after an environment's
//! last one resets it instead, returning its first observation with reward
//! 0 and neither flag set.

use std::path::PathBuf;

use icrl_env::{Action, NextTask, TaskEnv, OBS_DIM};
use pyo3::prelude::*;
use pyo3::types::PyByteArray;

use crate::errors::{env_error, guarded, value_error};
use crate::numpy_bytes::{f32_bytes, FiveArrays};

/// N environments over one split's tasks.
#[pyclass(module = "icrl._icrl")]
pub struct VecEnvCore {
    envs: Vec<TaskEnv>,
    /// Each environment's goal image, `(N, S, S)`.
    goals: Vec<f32>,
    /// Each environment's latest step token, `(N, 7)`.
    tokens: Vec<f32>,
    /// Environments whose episode ended at the last step: reset at the next.
    ended: Vec<bool>,
    size: usize,
}

impl VecEnvCore {
    fn start(&mut self, i: usize, seed: Option<u64>) -> PyResult<()> {
        let (start, _) = self.envs[i].reset(seed, NextTask::Fresh).map_err(env_error)?;
        let s2 = self.size * self.size;
        self.goals[i * s2..(i + 1) * s2].copy_from_slice(&start.goal.pixels);
        self.tokens[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&start.obs.to_features());
        self.ended[i] = false;
        Ok(())
    }
}

#[pymethods]
impl VecEnvCore {
    /// `num_envs` environments, each as `EnvCore(source, split, config_json,
    /// n, pool_seed, data)` builds one.
    #[new]
    #[pyo3(signature = (num_envs, source, split, config_json, n, pool_seed, data=None))]
    fn new(
        num_envs: usize,
        source: &str,
        split: &str,
        config_json: &str,
        n: &str,
        pool_seed: u64,
        data: Option<PathBuf>,
    ) -> PyResult<Self> {
        guarded(|| {
            if num_envs == 0 {
                return Err(value_error("num_envs must be at least 1"));
            }
            let (cfg, _, sampler) =
                crate::env_core::task_sampler(source, split, config_json, n, pool_seed, data)?;
            let size = cfg.image_size;
            let envs = (0..num_envs)
                .map(|_| TaskEnv::new(sampler.clone(), cfg.clone()).map_err(env_error))
                .collect::<PyResult<Vec<_>>>()?;
            Ok(VecEnvCore {
                envs,
                goals: vec![0.0; num_envs * size * size],
                tokens: vec![0.0; num_envs * OBS_DIM],
                ended: vec![false; num_envs],
                size,
            })
        })
    }

    /// Starts every environment (environment `i` with `seeds[i]`, or its own
    /// stream): `(goal images, step tokens)` as float32 bytes.
    #[pyo3(signature = (seeds=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Option<Vec<u64>>,
    ) -> PyResult<(Bound<'py, PyByteArray>, Bound<'py, PyByteArray>)> {
        guarded(|| {
            if let Some(s) = &seeds {
                if s.len() != self.envs.len() {
                    return Err(value_error(format!(
                        "{} seeds for {} environments",
                        s.len(),
                        self.envs.len()
                    )));
                }
            }
            for i in 0..self.envs.len() {
                self.start(i, seeds.as_ref().map(|s| s[i]))?;
            }
            Ok((f32_bytes(py, &self.goals), f32_bytes(py, &self.tokens)))
        })
    }

    /// One step of every environment with the `(N, 3)` float32 `actions`
    /// (their bytes): `(goal images, step tokens, rewards, terminated,
    /// truncated)`, an environment whose episode ended at the last step
    /// starting its next episode instead.
    fn step<'py>(&mut self, py: Python<'py>, actions: &[u8]) -> PyResult<FiveArrays<'py>> {
        guarded(|| {
            let n = self.envs.len();
            if actions.len() != n * 3 * 4 {
                return Err(value_error(format!(
                    "actions: {} bytes, expected {n} x 3 float32 ({})",
                    actions.len(),
                    n * 12
                )));
            }
            let values: Vec<f32> = bytemuck::pod_collect_to_vec(actions);
            // Every action is checked before any environment moves, so that a
            // refused step leaves them all where they were.
            if let Some(i) = (0..n).find(|&i| {
                !self.ended[i] && values[i * 3..i * 3 + 3].iter().any(|v| !v.is_finite())
            }) {
                return Err(value_error(format!(
                    "environment {i}: invalid action {:?}: every component must be finite",
                    &values[i * 3..i * 3 + 3]
                )));
            }
            let mut rewards = vec![0f32; n];
            let (mut terminated, mut truncated) = (vec![0u8; n], vec![0u8; n]);
            for i in 0..n {
                if self.ended[i] {
                    self.start(i, None)?;
                    continue;
                }
                let a = Action::from_array([values[i * 3], values[i * 3 + 1], values[i * 3 + 2]]);
                let s = self.envs[i]
                    .step(&a)
                    .map_err(|e| value_error(format!("environment {i}: {e}")))?;
                self.tokens[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&s.obs.to_features());
                rewards[i] = s.reward;
                terminated[i] = u8::from(s.terminated);
                truncated[i] = u8::from(s.truncated);
                self.ended[i] = s.terminated || s.truncated;
            }
            Ok((
                f32_bytes(py, &self.goals),
                f32_bytes(py, &self.tokens),
                f32_bytes(py, &rewards),
                PyByteArray::new(py, &terminated),
                PyByteArray::new(py, &truncated),
            ))
        })
    }

    /// Finite `(low, high)` of the step token for actions kept in the box
    /// `[low, high]`, under these environments' augmentation ranges.
    fn step_token_bounds(
        &self,
        action_low: [f32; 3],
        action_high: [f32; 3],
    ) -> PyResult<([f32; OBS_DIM], [f32; OBS_DIM])> {
        icrl_env::world::token_bounds::step_token_bounds(
            &self.envs[0].config().augment,
            action_low,
            action_high,
        )
        .map_err(env_error)
    }

    /// Steps per episode H.
    #[getter]
    fn horizon(&self) -> usize {
        self.envs[0].config().horizon
    }

    /// Goal-image side S.
    #[getter]
    fn image_size(&self) -> usize {
        self.size
    }

    /// Number of environments N.
    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }
}
