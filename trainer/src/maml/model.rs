//! The MAML baseline in candle: the goal-image encoder of the ICRL model
//! (`enc.*`), an MLP over `[embedding, history]` (`mlp.{l}.weight` stored
//! `(in, out)`, `mlp.{l}.bias`), and the log of the inner learning rate
//! (`maml.log_inner_lr`).

use candle_core::{DType, Device, Result, Tensor};
use candle_nn::{Init, VarBuilder};
use icrl_env::policies::maml_history::{episode_history, executed_actions};
use icrl_env::{Batch, ACTION_DIM, HISTORY_DIM, OBS_DIM};

use super::mlp;
use crate::config::{EncoderConfig, MamlConfig};
use crate::encoder::ImageEncoder;

/// The MAML policy's parameters and its meta-objective.
pub struct MamlModel {
    /// The goal-image encoder.
    pub encoder: ImageEncoder,
    /// `[W_0, b_0, W_1, b_1, ..]`, `W_l: (in, out)`, `b_l: (out)`.
    pub weights: Vec<Tensor>,
    /// `log alpha`, shape `(1)`.
    pub log_inner_lr: Tensor,
    cfg: MamlConfig,
}

/// The widths of the MLP's layers, input first: `[E + HISTORY_DIM, hidden.., 3]`.
pub fn layer_widths(cfg: &MamlConfig) -> Vec<usize> {
    let mut w = vec![cfg.embed_dim + HISTORY_DIM];
    w.extend(&cfg.hidden);
    w.push(ACTION_DIM);
    w
}

/// The names of the MLP's weights, in [`MamlModel::weights`] order.
pub fn weight_names(cfg: &MamlConfig) -> Vec<String> {
    (0..layer_widths(cfg).len() - 1)
        .flat_map(|l| [format!("mlp.{l}.weight"), format!("mlp.{l}.bias")])
        .collect()
}

/// A meta-training batch as tensors: per task, its support episodes' inputs and
/// executed actions, and its query episode's inputs and clean expert actions.
pub struct MetaBatch {
    /// `(B K, 1, S, S)`.
    pub images: Tensor,
    /// `(B, K, H, HISTORY_DIM)`.
    pub history: Tensor,
    /// `(B, K, H, 3)`: the actions the episode executed (expert plus stroke noise).
    pub executed: Tensor,
    /// `(B, K, H, 3)`: the clean expert actions.
    pub targets: Tensor,
}

impl MetaBatch {
    /// Rearranges a sequence batch (`K` episodes per task) into MAML's rows.
    pub fn new(b: &Batch, dev: &Device) -> Result<MetaBatch> {
        let (n, k, h, s) = (b.batch, b.episodes, b.horizon, b.image_size);
        let (mut history, mut executed) = (
            Vec::with_capacity(n * k * h * HISTORY_DIM),
            Vec::with_capacity(n * k * h * ACTION_DIM),
        );
        for tokens in b.steps.chunks_exact((h + 1) * OBS_DIM) {
            episode_history(tokens, h, &mut history);
            executed_actions(tokens, h, &mut executed);
        }
        Ok(MetaBatch {
            images: Tensor::from_slice(&b.images, (n * k, 1, s, s), dev)?,
            history: Tensor::from_vec(history, (n, k, h, HISTORY_DIM), dev)?,
            executed: Tensor::from_vec(executed, (n, k, h, ACTION_DIM), dev)?,
            targets: Tensor::from_slice(&b.targets, (n, k, h, ACTION_DIM), dev)?,
        })
    }
}

impl MamlModel {
    /// Builds (or binds) the parameters under `vb`.
    pub fn new(
        cfg: &MamlConfig,
        encoder: &EncoderConfig,
        image_size: usize,
        vb: VarBuilder,
    ) -> Result<MamlModel> {
        let enc = ImageEncoder::new(encoder, image_size, cfg.embed_dim, vb.pp("enc"))?;
        let widths = layer_widths(cfg);
        let mut weights = Vec::new();
        for (l, p) in widths.windows(2).enumerate() {
            let last = l + 2 == widths.len();
            // He initialisation for ReLU layers, a small head.
            let stdev = if last { 0.1 / (p[0] as f64).sqrt() } else { (2.0 / p[0] as f64).sqrt() };
            let v = vb.pp(format!("mlp.{l}"));
            weights.push(v.get_with_hints(
                (p[0], p[1]),
                "weight",
                Init::Randn { mean: 0.0, stdev },
            )?);
            weights.push(v.get_with_hints(p[1], "bias", Init::Const(0.0))?);
        }
        let log_inner_lr =
            vb.pp("maml").get_with_hints(1, "log_inner_lr", Init::Const(cfg.inner_lr.ln()))?;
        Ok(MamlModel { encoder: enc, weights, log_inner_lr, cfg: cfg.clone() })
    }

    /// The configuration.
    pub fn config(&self) -> &MamlConfig {
        &self.cfg
    }

    /// The inner learning rate alpha as a scalar tensor (constant unless learned).
    pub fn inner_lr(&self) -> Result<Tensor> {
        let lr = self.log_inner_lr.exp()?.reshape(())?;
        Ok(if self.cfg.learn_inner_lr { lr } else { lr.detach() })
    }

    /// The meta-learned weights with a leading task axis of size `t`, as
    /// [`mlp`] takes them: `W (t, in, out)`, `b (t, 1, out)`.
    pub fn task_weights(&self, t: usize) -> Result<Vec<Tensor>> {
        self.weights
            .iter()
            .map(|w| {
                let w = if w.rank() == 1 { w.unsqueeze(0)? } else { w.clone() };
                let mut dims = vec![t];
                dims.extend(w.dims());
                w.unsqueeze(0)?.broadcast_as(dims)?.contiguous()
            })
            .collect()
    }

    /// The MLP inputs `(.., H, E + HISTORY_DIM)` of episodes with embeddings
    /// `(.., E)` and history `(.., H, HISTORY_DIM)`.
    pub fn inputs(embedding: &Tensor, history: &Tensor) -> Result<Tensor> {
        let mut dims = history.dims().to_vec();
        let last = dims.len() - 1;
        dims[last] = embedding.dim(embedding.rank() - 1)?;
        let e = embedding.unsqueeze(embedding.rank() - 1)?.broadcast_as(dims)?;
        Tensor::cat(&[&e, history], last)
    }

    /// The meta-loss of a batch: per task, adapt on its support episodes (all
    /// but the last) by `inner_steps` steps, then the MSE of the adapted policy
    /// on the query episode against the clean expert actions; mean over tasks.
    pub fn meta_loss(&self, b: &MetaBatch) -> Result<Tensor> {
        let (n, k, h, _) = b.history.dims4()?;
        let e = self.encoder.forward(&b.images)?.reshape((n, k, self.cfg.embed_dim))?;
        let x = Self::inputs(&e, &b.history)?.to_dtype(DType::F32)?; // (B, K, H, D)
        let d = x.dim(3)?;
        let xs = x.narrow(1, 0, k - 1)?.reshape((n, (k - 1) * h, d))?;
        let ys = b.executed.narrow(1, 0, k - 1)?.reshape((n, (k - 1) * h, ACTION_DIM))?;
        let xq = x.narrow(1, k - 1, 1)?.reshape((n, h, d))?;
        let yq = b.targets.narrow(1, k - 1, 1)?.reshape((n, h, ACTION_DIM))?;
        let (adapted, _) = mlp::adapt(
            &self.task_weights(n)?,
            &xs,
            &ys,
            &self.inner_lr()?,
            self.cfg.inner_steps,
            self.cfg.first_order,
        )?;
        mlp::mse(&mlp::forward(&adapted, &xq)?.out, &yq)?.mean(0)
    }
}
