//! What the training loop trains: the ICRL transformer or the MAML baseline
//! (`kind` in the config). Both are built from the same seeded parameters,
//! read the same sequence batches, are evaluated by the same closed-loop
//! protocol (as `icrl_env::Policy`s) and exported as verified ONNX files, so
//! the loop in [`crate::train`] is one piece of code for both.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use icrl_env::{evaluate, Batch, EvalResult, Task};

use crate::candle_policy::CandlePolicy;
use crate::config::{ModelKind, TrainConfig};
use crate::error::Result;
use crate::maml::{candle_maml::CandleMaml, MamlModel, MetaBatch};
use crate::model::IcrlModel;
use crate::params::Params;

/// The tolerance of the export check (max relative error, DESIGN section 5).
pub const EXPORT_TOLERANCE: f64 = 1e-4;

/// A model being trained.
pub enum Learner {
    /// The ICRL transformer.
    Icrl(IcrlModel),
    /// The MAML baseline.
    Maml(MamlModel),
}

impl Learner {
    /// Builds the model `cfg.kind` names with its parameters in `params`, on
    /// the config's device.
    pub fn build(cfg: &TrainConfig, params: &Params) -> Result<Learner> {
        Self::build_on(cfg, params, &cfg.device.open()?)
    }

    /// [`Learner::build`] on `dev`.
    pub fn build_on(cfg: &TrainConfig, params: &Params, dev: &Device) -> Result<Learner> {
        let vb = params.var_builder(dev);
        let s = cfg.env().image_size;
        Ok(match cfg.kind {
            ModelKind::Icrl => Learner::Icrl(IcrlModel::new(&cfg.model, &cfg.encoder, s, vb)?),
            ModelKind::Maml => Learner::Maml(MamlModel::new(&cfg.maml, &cfg.encoder, s, vb)?),
        })
    }

    /// Seeds dropout for one draw (an optimiser step's micro-batch) of the run
    /// seeded `run_seed`; MAML has no dropout.
    pub fn set_dropout_draw(&self, run_seed: u64, draw: u64) {
        if let Learner::Icrl(m) = self {
            m.set_dropout_draw(run_seed, draw);
        }
    }

    /// The device its parameters live on.
    pub fn device(&self) -> &Device {
        self.encoder().device()
    }

    /// The same model on the host, with a host copy of `params`: `None` when
    /// it already is there. Evaluation and export run on the host.
    pub fn host_copy(
        &self,
        cfg: &TrainConfig,
        params: &Params,
    ) -> Result<Option<(Learner, Params)>> {
        if self.device().is_cpu() {
            return Ok(None);
        }
        let host = params.to_device(&Device::Cpu)?;
        Ok(Some((Learner::build_on(cfg, &host, &Device::Cpu)?, host)))
    }

    /// The goal-image encoder (the pretext stage trains it).
    pub fn encoder(&self) -> &crate::encoder::ImageEncoder {
        match self {
            Learner::Icrl(m) => m.encoder(),
            Learner::Maml(m) => &m.encoder,
        }
    }

    /// The training objective on a batch: the teacher-forced MSE (or, with
    /// the discrete head, the bins' cross-entropy) of the ICRL model, the meta-loss (query MSE after adaptation) of MAML.
    pub fn loss(&self, b: &Batch, train: bool) -> Result<Tensor> {
        self.loss_on(b, None, train)
    }

    /// [`Self::loss`] with the batch's image tokens already encoded by the
    /// ICRL model (with their graph: what
    /// [`crate::on_policy::play_attempts`] returns), or encoded here when
    /// `None`. MAML has no image tokens and ignores them.
    pub fn loss_on(&self, b: &Batch, image_tokens: Option<&Tensor>, train: bool) -> Result<Tensor> {
        let dev = self.device();
        Ok(match self {
            Learner::Icrl(m) => {
                let (img, steps, tgt, mask) = crate::batch_stream::batch_tensors(b, dev)?;
                match image_tokens {
                    Some(tokens) => m.objective_on(tokens, &steps, &tgt, &mask, train)?,
                    None => {
                        let dynamics = if m.reads_dynamics() {
                            Some(crate::batch_stream::dynamics_tensor(b, dev)?)
                        } else {
                            None
                        };
                        m.objective(&img, &steps, dynamics.as_ref(), &tgt, &mask, train)?
                    }
                }
            }
            Learner::Maml(m) => m.meta_loss(&MetaBatch::new(b, dev)?)?,
        })
    }

    /// The teacher-forced objective per episode position (episode 1, 2, ...)
    /// of the ICRL model; empty for MAML, whose meta-loss has no episodes.
    pub fn loss_by_episode(&self, b: &Batch) -> Result<Vec<f64>> {
        let dev = self.device();
        Ok(match self {
            Learner::Icrl(m) => {
                let (img, steps, tgt, mask) = crate::batch_stream::batch_tensors(b, dev)?;
                let dynamics = if m.reads_dynamics() {
                    Some(crate::batch_stream::dynamics_tensor(b, dev)?)
                } else {
                    None
                };
                m.objective_by_episode(&img, &steps, dynamics.as_ref(), &tgt, &mask)?
            }
            Learner::Maml(_) => Vec::new(),
        })
    }

    /// Closed-loop zero-shot and one-shot figures on a task set.
    pub fn evaluate(
        &self,
        cfg: &TrainConfig,
        tasks: &[Vec<Task>],
        seed: u64,
    ) -> Result<EvalResult> {
        let env = cfg.env();
        Ok(match self {
            // Attempts: "zero-shot" is attempt 1, "one-shot" the trial after the
            // model's own K attempts (no demonstration anywhere).
            Learner::Icrl(m) if cfg.data.sequence.context == icrl_env::Context::Attempts => {
                let first: Vec<Task> = tasks.iter().map(|s| s[0].clone()).collect();
                let mut policy = CandlePolicy::new(m, cfg.name.clone());
                let k = cfg.data.sequence.episodes;
                let curve = icrl_env::evaluate_attempts(&mut policy, &first, k, env, seed)?;
                let (zero, last) = (curve.distance[0], curve.distance[k - 1]);
                EvalResult {
                    policy: curve.policy,
                    zero_shot: Some(zero),
                    one_shot: Some(last),
                    one_shot_by_step: Vec::new(),
                    zero_shot_success: curve.success[0].clone(),
                    one_shot_success: curve.success[k - 1].clone(),
                    one_shot_return: None,
                }
            }
            Learner::Icrl(m) => {
                evaluate(&mut CandlePolicy::new(m, cfg.name.clone()), tasks, env, seed)?
            }
            Learner::Maml(m) => evaluate(
                &mut CandleMaml::agent(m, cfg.maml.eval_adapt_steps, cfg.name.clone())?,
                tasks,
                env,
                seed,
            )?,
        })
    }

    /// Writes `dir/model.onnx` and its backend-test data set from candle's
    /// outputs, and checks that tract and candle-onnx reproduce them.
    pub fn export_verified(
        &self,
        params: &Params,
        cfg: &TrainConfig,
        step: usize,
        dir: &Path,
    ) -> Result<PathBuf> {
        let onnx = dir.join("model.onnx");
        let (inputs, outputs) = match self {
            Learner::Icrl(m) => {
                crate::export::export_onnx(params, cfg, step, &onnx)?;
                crate::export::verify::reference_io(m, cfg)?
            }
            Learner::Maml(m) => {
                crate::maml::export::export_onnx(params, cfg, step, &onnx)?;
                crate::maml::export::reference_io(m, cfg)?
            }
        };
        crate::export::verify::write_test_data_set(dir, &inputs, &outputs)?;
        crate::export::verify::verify_export(&onnx, &inputs, &outputs, EXPORT_TOLERANCE)?;
        Ok(onnx)
    }
}
