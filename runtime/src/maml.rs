//! An exported MAML baseline run by tract, adaptation included: the file's
//! adaptation step (one gradient step as graph operations) is run `steps`
//! times on demonstrations of the task, then the adapted MLP acts closed loop.
//! Nothing here needs candle.

use std::path::Path;

use icrl_env::{Action, DemoEpisode, GoalImage, MamlAgent, MamlBackend, ACTION_DIM, HISTORY_DIM};
use serde::{Deserialize, Serialize};
use tract_onnx::prelude::*;

use crate::error::{Error, Result};
use crate::info::{ModelInfo, MAML_KIND};
use crate::seal_rule::SealRule;
use crate::tract_plan::{
    check_seal, input_names, parse_model, plan, read_file, read_proto, run, zeros, Plan,
};
use icrl_model_file::contract::{
    self, IMAGE, IMAGE_EMBEDDING, MAML_EMBEDDING, MAML_HISTORY, MAML_INNER_LR, MAML_TARGETS,
};

/// How a MAML policy adapts to a task.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdaptConfig {
    /// Gradient steps (the paper: 16).
    pub steps: usize,
    /// Demonstrated episodes per step: all of them when there are at most this
    /// many, else consecutive windows of this many, cycling (the paper: 16).
    pub batch_episodes: usize,
    /// The inner learning rate; `None`: the meta-learned one in the file.
    pub inner_lr: Option<f32>,
}

impl Default for AdaptConfig {
    fn default() -> Self {
        Self { steps: 16, batch_episodes: 16, inner_lr: None }
    }
}

/// A loaded MAML policy: metadata, the meta-learned weights and four plans.
pub struct MamlPolicy {
    info: ModelInfo,
    /// The file's name, for errors.
    file: String,
    /// `[E + 16, hidden.., 3]`.
    widths: Vec<usize>,
    embed_dim: usize,
    meta: Vec<TValue>,
    meta_lr: f32,
    /// What each graph input is, in graph order (resolved once at load).
    slots: Vec<Slot>,
    encoder: Plan,
    policy: Plan,
    adapt: Plan,
}

fn weight_names(layers: usize) -> Vec<String> {
    (0..layers).flat_map(|l| [format!("mlp.{l}.weight"), format!("mlp.{l}.bias")]).collect()
}

/// The shape of weight `i` (`W_l (in, out)` at even `i`, `b_l (out)` at odd).
fn weight_shape(widths: &[usize], i: usize) -> Vec<usize> {
    let l = i / 2;
    if i.is_multiple_of(2) {
        vec![widths[l], widths[l + 1]]
    } else {
        vec![widths[l + 1]]
    }
}

/// One graph input of a MAML file.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Slot {
    Image,
    Embedding,
    History,
    Targets,
    InnerLr,
    /// `params.*`: the index into the weight list.
    Weight(usize),
}

impl MamlPolicy {
    /// Loads and validates an exported MAML policy, under the seal rule of
    /// the environment ([`SealRule::from_env`]).
    pub fn load(path: impl AsRef<Path>) -> Result<MamlPolicy> {
        MamlPolicy::load_with(path, SealRule::from_env()?)
    }

    /// [`MamlPolicy::load`] under an explicit seal rule.
    pub fn load_with(path: impl AsRef<Path>, rule: SealRule) -> Result<MamlPolicy> {
        let (bytes, name) = read_file(path.as_ref())?;
        MamlPolicy::from_bytes_with(&bytes, &name, rule)
    }

    /// Loads a MAML policy from the bytes of an ONNX file; `name` labels
    /// errors. The seal is checked as by [`crate::IcrlPolicy::from_bytes`].
    pub fn from_bytes(bytes: &[u8], name: &str) -> Result<MamlPolicy> {
        MamlPolicy::from_bytes_with(bytes, name, SealRule::from_env()?)
    }

    /// [`MamlPolicy::from_bytes`] under an explicit seal rule.
    pub fn from_bytes_with(bytes: &[u8], name: &str, rule: SealRule) -> Result<MamlPolicy> {
        let foreign = |reason: String| Error::Foreign { path: name.to_string(), reason };
        let digest = check_seal(bytes, name, rule)?;
        let (proto, metadata) = read_proto(bytes, name)?;
        let info = ModelInfo::from_metadata(name, metadata)?.with_digest(digest);
        if info.kind != MAML_KIND {
            return Err(foreign(format!(
                "a {} file, not a MAML policy: run it with `icrl-run eval` or `--demo`",
                info.kind
            )));
        }
        let widths: Vec<usize> =
            info.metadata.get("mlp_widths").and_then(|s| serde_json::from_str(s).ok()).ok_or_else(
                || {
                    foreign(
                        "metadata_props[\"mlp_widths\"] is missing or not a JSON list of numbers"
                            .into(),
                    )
                },
            )?;
        let history: Vec<String> = info
            .metadata
            .get("history_layout")
            .and_then(|s| serde_json::from_str(s).ok())
            .unwrap_or_default();
        if history != icrl_env::policies::maml_history::history_layout() {
            return Err(foreign(format!(
                "history layout {history:?} differs from this environment's"
            )));
        }
        if widths.len() < 2
            || widths[0] <= HISTORY_DIM
            || widths.last() != Some(&ACTION_DIM)
            || widths.contains(&0)
        {
            return Err(foreign(format!("impossible MLP widths {widths:?}")));
        }
        let embed_dim = widths[0] - HISTORY_DIM;
        let inputs = input_names(&proto);
        let layers = widths.len() - 1;
        let names = weight_names(layers);
        for w in [IMAGE, MAML_EMBEDDING, MAML_HISTORY, MAML_TARGETS, MAML_INNER_LR]
            .into_iter()
            .map(String::from)
            .chain(names.iter().map(|n| contract::maml_param(n)))
        {
            if !inputs.contains(&w) {
                return Err(foreign(format!("the graph has no input {w:?}")));
            }
        }
        // The graph is held to its contract before tract builds anything
        // (a re-sealed file can carry an extra output or a constant bomb).
        let mut outputs = vec![IMAGE_EMBEDDING.to_string()];
        outputs.extend(names.iter().map(|n| contract::maml_meta(n)));
        outputs.push(contract::maml_meta("inner_lr"));
        outputs.push(contract::ACTIONS.to_string());
        outputs.push(contract::MAML_LOSS.to_string());
        outputs.extend(names.iter().map(|n| contract::maml_adapted(n)));
        crate::graph_contract::check_graph(&proto, &outputs, name)?;
        let model = parse_model(&proto, name)?;
        let s = info.image_size;
        let slots = inputs
            .iter()
            .map(|n| {
                Ok(match n.as_str() {
                    IMAGE => Slot::Image,
                    MAML_EMBEDDING => Slot::Embedding,
                    MAML_HISTORY => Slot::History,
                    MAML_TARGETS => Slot::Targets,
                    MAML_INNER_LR => Slot::InnerLr,
                    other => match names.iter().position(|m| *other == contract::maml_param(m)) {
                        Some(i) => Slot::Weight(i),
                        None => return Err(foreign(format!("unexpected graph input {other:?}"))),
                    },
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let param_shape = |n: &str| -> Vec<TDim> {
            let i = names.iter().position(|m| n == contract::maml_param(m)).expect("checked above");
            weight_shape(&widths, i).into_iter().map(TDim::from).collect()
        };
        // rows: the row count of the parts that read embedding / history / targets.
        let facts = |images: usize, rows: TDim, target_rows: TDim| {
            move |n: &str| -> Vec<TDim> {
                match n {
                    IMAGE => vec![images.into(), 1.into(), s.into(), s.into()],
                    MAML_EMBEDDING => vec![rows.clone(), embed_dim.into()],
                    MAML_HISTORY => vec![rows.clone(), HISTORY_DIM.into()],
                    MAML_TARGETS => vec![target_rows.clone(), ACTION_DIM.into()],
                    MAML_INNER_LR => vec![1.into()],
                    other => param_shape(other),
                }
            }
        };
        let none = 0usize.to_dim();
        let r: TDim = model.sym("R").into();
        let encoder = plan(
            &model,
            &inputs,
            facts(1, none.clone(), none.clone()),
            &[IMAGE_EMBEDDING.to_string()],
            name,
        )?;
        let mut meta_out: Vec<String> = names.iter().map(|n| contract::maml_meta(n)).collect();
        meta_out.push(contract::maml_meta(MAML_INNER_LR));
        let meta_plan =
            plan(&model, &inputs, facts(0, none.clone(), none.clone()), &meta_out, name)?;
        let policy = plan(
            &model,
            &inputs,
            facts(0, r.clone(), none),
            &[contract::ACTIONS.to_string()],
            name,
        )?;
        let mut adapt_out = vec![contract::MAML_LOSS.to_string()];
        adapt_out.extend(names.iter().map(|n| contract::maml_adapted(n)));
        let adapt = plan(&model, &inputs, facts(0, r.clone(), r), &adapt_out, name)?;

        let mut me = MamlPolicy {
            info,
            file: name.to_string(),
            widths,
            embed_dim,
            meta: Vec::new(),
            meta_lr: 0.0,
            slots,
            encoder,
            policy,
            adapt,
        };
        let feed = me.feed(&[], &[], &[], 0.0, None, 0)?;
        let mut out = me.run_plan(&meta_plan, feed)?;
        let lr_t = out.pop().expect("meta.inner_lr");
        me.meta_lr = lr_t.to_plain_array_view::<f32>()?.iter().copied().next().unwrap_or(f32::NAN);
        if !(me.meta_lr.is_finite() && me.meta_lr > 0.0) {
            return Err(foreign(format!(
                "the meta-learned inner learning rate {} is not a positive number",
                me.meta_lr
            )));
        }
        me.meta = out.into_iter().collect();
        Ok(me)
    }

    fn run_plan(&self, p: &Plan, feed: TVec<TValue>) -> Result<Vec<TValue>> {
        Ok(run(p, feed, &self.file)?.into_iter().collect())
    }

    /// The inputs in graph order: rows of embedding / history / targets,
    /// the learning rate, and the weights (`None`: the meta-learned ones, or
    /// zeros before they are known).
    fn feed(
        &self,
        emb: &[f32],
        hist: &[f32],
        targets: &[f32],
        lr: f32,
        weights: Option<&[TValue]>,
        images: usize,
    ) -> Result<TVec<TValue>> {
        let s = self.info.image_size;
        let rows = hist.len() / HISTORY_DIM;
        let known = weights.or((!self.meta.is_empty()).then_some(self.meta.as_slice()));
        self.slots
            .iter()
            .map(|slot| -> Result<TValue> {
                Ok(match *slot {
                    Slot::Image => zeros(&[images, 1, s, s]),
                    Slot::Embedding => {
                        Tensor::from_shape(&[rows, self.embed_dim], emb)?.into_tvalue()
                    }
                    Slot::History => Tensor::from_shape(&[rows, HISTORY_DIM], hist)?.into_tvalue(),
                    Slot::Targets => {
                        Tensor::from_shape(&[targets.len() / ACTION_DIM, ACTION_DIM], targets)?
                            .into_tvalue()
                    }
                    Slot::InnerLr => Tensor::from_shape(&[1], &[lr])?.into_tvalue(),
                    Slot::Weight(i) => match known {
                        Some(w) => w[i].clone(),
                        None => zeros(&weight_shape(&self.widths, i)),
                    },
                })
            })
            .collect()
    }

    /// The model's metadata.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The meta-learned inner learning rate.
    pub fn meta_inner_lr(&self) -> f32 {
        self.meta_lr
    }

    /// The gradient steps the model was evaluated with in training (metadata `adapt_steps`).
    pub fn trained_adapt_steps(&self) -> Option<usize> {
        self.info.metadata.get("adapt_steps").and_then(|s| s.parse().ok())
    }

    /// The goal image's embedding `(E)`.
    pub fn encode(&self, goal: &GoalImage) -> Result<Vec<f32>> {
        let s = self.info.image_size;
        self.info.check_goal(goal)?;
        let mut feed = self.feed(&[], &[], &[], 0.0, None, 1)?;
        let ix = self.slots.iter().position(|&n| n == Slot::Image).expect("checked at load");
        feed[ix] = Tensor::from_shape(&[1, 1, s, s], &goal.pixels)?.into_tvalue();
        let out = self.run_plan(&self.encoder, feed)?;
        Ok(out[0].to_plain_array_view::<f32>()?.iter().copied().collect())
    }

    /// Actions `(R, 3)` for rows of embedding `(R, E)` and history `(R, 16)`.
    fn actions(&self, weights: &[TValue], emb: &[f32], hist: &[f32]) -> Result<Vec<f32>> {
        let out = self.run_plan(&self.policy, self.feed(emb, hist, &[], 0.0, Some(weights), 0)?)?;
        Ok(out[0].to_plain_array_view::<f32>()?.iter().copied().collect())
    }

    /// One adaptation step on rows: the MSE before the step and the new weights.
    fn adapt_step(
        &self,
        weights: &[TValue],
        emb: &[f32],
        hist: &[f32],
        targets: &[f32],
        lr: f32,
    ) -> Result<(f32, Vec<TValue>)> {
        let mut out =
            self.run_plan(&self.adapt, self.feed(emb, hist, targets, lr, Some(weights), 0)?)?;
        let loss =
            out.remove(0).to_plain_array_view::<f32>()?.iter().copied().next().unwrap_or(f32::NAN);
        Ok((loss, out))
    }

    /// The meta-learned weights (the starting point of every adaptation), in
    /// `mlp.0.weight, mlp.0.bias, ..` order, flat.
    pub fn meta_weights(&self) -> Vec<Vec<f32>> {
        self.meta
            .iter()
            .map(|t| {
                t.to_plain_array_view::<f32>()
                    .map(|v| v.iter().copied().collect())
                    .unwrap_or_default()
            })
            .collect()
    }

    /// A closed-loop agent (an [`icrl_env::Policy`]) that adapts as `cfg` says.
    pub fn agent(&self, cfg: AdaptConfig) -> MamlAgent<TractMaml<'_>> {
        let name = format!("maml ({} steps)", cfg.steps);
        MamlAgent::new(TractMaml {
            policy: self,
            weights: self.meta.clone(),
            cfg,
            name,
            losses: Vec::new(),
        })
    }
}

/// The tract backend of a [`MamlAgent`]: the current weights of one task.
pub struct TractMaml<'p> {
    policy: &'p MamlPolicy,
    weights: Vec<TValue>,
    cfg: AdaptConfig,
    name: String,
    /// The support loss before each step of the last adaptation.
    pub losses: Vec<f32>,
}

fn env_err(e: Error) -> icrl_env::Error {
    match e {
        Error::Env(e) => e,
        other => icrl_env::Error::Policy(other.to_string()),
    }
}

impl MamlBackend for TractMaml<'_> {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn encode(&mut self, goal: &GoalImage) -> icrl_env::Result<Vec<f32>> {
        self.policy.encode(goal).map_err(env_err)
    }

    fn reset_weights(&mut self) -> icrl_env::Result<()> {
        self.weights = self.policy.meta.clone();
        Ok(())
    }

    fn adapt(&mut self, demos: &[DemoEpisode]) -> icrl_env::Result<()> {
        self.losses.clear();
        if demos.is_empty() || self.cfg.steps == 0 {
            return Ok(());
        }
        let lr = self.cfg.inner_lr.unwrap_or(self.policy.meta_lr);
        let per = self.cfg.batch_episodes.clamp(1, demos.len());
        let (mut emb, mut hist, mut tgt) = (Vec::new(), Vec::new(), Vec::new());
        for step in 0..self.cfg.steps {
            emb.clear();
            hist.clear();
            tgt.clear();
            for j in 0..per {
                let d = &demos[(step * per + j) % demos.len()];
                for _ in 0..d.len() {
                    emb.extend_from_slice(&d.embedding);
                }
                hist.extend_from_slice(&d.history);
                tgt.extend_from_slice(&d.actions);
            }
            let (loss, next) =
                self.policy.adapt_step(&self.weights, &emb, &hist, &tgt, lr).map_err(env_err)?;
            if !loss.is_finite() {
                return Err(icrl_env::Error::Policy(format!("adaptation diverged at step {step} (support loss {loss}); try a smaller inner learning rate")));
            }
            self.losses.push(loss);
            self.weights = next;
        }
        Ok(())
    }

    fn act(&mut self, embedding: &[f32], history: &[f32; HISTORY_DIM]) -> icrl_env::Result<Action> {
        let a = self.policy.actions(&self.weights, embedding, history).map_err(env_err)?;
        let a = Action { x: a[0], y: a[1], lift: a[2] };
        if !a.is_finite() {
            return Err(icrl_env::Error::Policy(format!(
                "the adapted policy produced a non-finite action {a:?}"
            )));
        }
        Ok(a)
    }
}
