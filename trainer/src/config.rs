//! Training configuration: `TrainConfig { model, encoder, optim, data, eval, .. }`
//! nests the smaller configs. Presets live in `trainer/configs/*.toml`; every
//! field has a default, unknown fields are errors, and `validate` rejects
//! impossible values before anything runs.

use std::path::Path;

pub use icrl_env::pretraining::data_section::DataSection;
use icrl_env::EnvConfig;
use serde::{Deserialize, Serialize};

use crate::device::DeviceChoice;
use crate::error::{Error, Result};

/// The GPT-2 style decoder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GptConfig {
    /// Transformer blocks. Default 2 (tiny).
    pub n_layer: usize,
    /// Attention heads; must divide `n_embd`. Default 4.
    pub n_head: usize,
    /// Width C. Default 64.
    pub n_embd: usize,
    /// Dropout on embeddings, attention output and MLP output (training only). Default 0.
    pub dropout: f32,
    /// Most tokens in a context (learned positions). Default 104 = 2 x (50 + 2).
    pub block_size: usize,
    /// The action head. 0 (the default): linear, trained with MSE. N > 0:
    /// the discrete head of the paper's appendix B.1, each action dimension
    /// in N uniform bins over `[bin_low, bin_high]` trained with
    /// cross-entropy; the action it emits is the expected bin centre.
    pub action_bins: usize,
    /// Lower edge of the first bin (discrete head). Default -1 (expert
    /// actions leave the unit square under the dynamics' rotation and zoom).
    pub bin_low: f32,
    /// Upper edge of the last bin (discrete head). Default 2.
    pub bin_high: f32,
    /// Experimental (docs/USAGE.md, "Experimental settings"). The ceiling
    /// reference: the model is given each episode's true dynamics ([`icrl_env::Dynamics::features`]), projected
    /// and added to the episode's image token, so it need not infer them.
    /// Its ONNX file takes them as the input `dynamics`; it runs only where
    /// the task is known (evaluation). Default false.
    pub dynamics_input: bool,
}

impl Default for GptConfig {
    fn default() -> Self {
        Self::tiny()
    }
}

impl GptConfig {
    /// 2 layers x 64 wide, 4 heads: trains on 2 CPU cores in minutes.
    pub fn tiny() -> Self {
        Self {
            n_layer: 2,
            n_head: 4,
            n_embd: 64,
            dropout: 0.0,
            block_size: 104,
            action_bins: 0,
            bin_low: -1.0,
            bin_high: 2.0,
            dynamics_input: false,
        }
    }
    /// 4 layers x 128, 4 heads: the PyTorch prototype's size.
    pub fn small() -> Self {
        Self {
            n_layer: 4,
            n_head: 4,
            n_embd: 128,
            dropout: 0.0,
            block_size: 104,
            action_bins: 0,
            bin_low: -1.0,
            bin_high: 2.0,
            dynamics_input: false,
        }
    }
    /// The paper's 8 layers x 512, 8 heads.
    pub fn paper() -> Self {
        Self {
            n_layer: 8,
            n_head: 8,
            n_embd: 512,
            dropout: 0.1,
            block_size: 104,
            action_bins: 0,
            bin_low: -1.0,
            bin_high: 2.0,
            dynamics_input: false,
        }
    }
}

/// The goal-image encoder: a ResNet without normalisation layers (residual
/// branches start at zero), with coordinate channels, whose final feature map is
/// flattened so that where the ink is survives (DESIGN section 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EncoderConfig {
    /// Channels of the stem convolution. Default 16.
    pub stem_channels: usize,
    /// Channels per stage; each stage halves the resolution. Default [16, 32, 32].
    pub stage_channels: Vec<usize>,
    /// Residual blocks per stage. Default [1, 1, 1].
    pub blocks_per_stage: Vec<usize>,
    /// Add x and y coordinate channels to the input. Default true.
    pub coord_channels: bool,
    /// Experimental (docs/USAGE.md, "Experimental settings"). Give the
    /// decoder each cell of the final map as its own image token
    /// (`final_side^2` of them: 16 at S = 32, in row-major order), its
    /// channels projected by `enc.proj` plus a learned cell embedding
    /// `enc.cell`, so that attention can look up the ink near the pen; instead
    /// of one token of the flattened map. Default false (one token).
    pub spatial_tokens: bool,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        Self::tiny()
    }
}

impl EncoderConfig {
    /// Three stages of one block: 32 x 32 -> 4 x 4 x 32.
    pub fn tiny() -> Self {
        Self {
            stem_channels: 16,
            stage_channels: vec![16, 32, 32],
            blocks_per_stage: vec![1, 1, 1],
            coord_channels: true,
            spatial_tokens: false,
        }
    }
    /// The ResNet-18 layout (2, 2, 2, 2 blocks of 64, 128, 256, 512 channels).
    pub fn resnet18() -> Self {
        Self {
            stem_channels: 64,
            stage_channels: vec![64, 128, 256, 512],
            blocks_per_stage: vec![2, 2, 2, 2],
            coord_channels: true,
            spatial_tokens: false,
        }
    }
    /// The ResNet-34 layout (3, 4, 6, 3 blocks).
    pub fn resnet34() -> Self {
        Self {
            stem_channels: 64,
            stage_channels: vec![64, 128, 256, 512],
            blocks_per_stage: vec![3, 4, 6, 3],
            coord_channels: true,
            spatial_tokens: false,
        }
    }

    /// Side of the final feature map for an input of side `s`.
    pub fn final_side(&self, s: usize) -> usize {
        self.stage_channels.iter().fold(s, |side, _| side.div_ceil(2))
    }

    /// Image tokens per episode for an input of side `s`: 1, or the final
    /// map's cells with [`Self::spatial_tokens`].
    pub fn image_tokens(&self, s: usize) -> usize {
        if self.spatial_tokens {
            self.final_side(s).pow(2)
        } else {
            1
        }
    }
}

/// The optimiser and schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimConfig {
    /// Peak learning rate. Default 1e-3.
    pub lr: f64,
    /// Learning rate at the end of the cosine decay. Default 1e-4.
    pub min_lr: f64,
    /// Linear warmup steps. Default 100.
    pub warmup_steps: usize,
    /// Decoupled weight decay on matrices and kernels (not biases, norms, positions). Default 0.01.
    pub weight_decay: f64,
    /// Adam beta1. Default 0.9.
    pub beta1: f64,
    /// Adam beta2. Default 0.95.
    pub beta2: f64,
    /// Adam epsilon. Default 1e-8.
    pub eps: f64,
    /// Clip the global gradient norm to this (0 = off). Default 1.0.
    pub grad_clip: f64,
    /// Micro-batches accumulated per optimiser step. Default 1.
    pub accumulation: usize,
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            min_lr: 1e-4,
            warmup_steps: 100,
            weight_decay: 0.01,
            beta1: 0.9,
            beta2: 0.95,
            eps: 1e-8,
            grad_clip: 1.0,
            accumulation: 1,
        }
    }
}

/// Periodic closed-loop evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalSection {
    /// Evaluate (and checkpoint) every this many steps (0 = only at the end). Default 250.
    pub every: usize,
    /// Tasks per split for the closed-loop distances. Default 50.
    pub tasks: usize,
    /// Held-out sequences for the teacher-forced held-out loss. Default 64.
    pub loss_sequences: usize,
    /// Seed of the evaluation tasks. Default 12345.
    pub seed: u64,
}

impl Default for EvalSection {
    fn default() -> Self {
        Self { every: 250, tasks: 50, loss_sequences: 64, seed: 12345 }
    }
}

/// The optional pretext stage (the paper's encoder pretraining): before the
/// main training, the image encoder and a linear head learn to locate the
/// task's stroke points `g_1..g_H` in its goal image (canvas coordinates and
/// lifts, MSE; `icrl_env::pretraining::pretext`), on the same training pool. The head is
/// dropped afterwards; the encoder keeps what it learned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PretextConfig {
    /// Optimiser steps of the stage (0 = no pretext stage, the default).
    pub steps: usize,
    /// Peak learning rate (AdamW, 10% warmup, cosine to a tenth). Default 1e-3.
    pub lr: f64,
    /// Images per step. Default 64 (as many as a main batch of 32 two-episode sequences).
    pub batch_size: usize,
    /// Held-out images for the stage's report (point distance, `pretext.json`). Default 256.
    pub eval_images: usize,
    /// Keep the encoder fixed during the main training (only the rest learns).
    /// Default false: the pretext stage only initialises it.
    pub freeze_encoder: bool,
}

impl Default for PretextConfig {
    fn default() -> Self {
        Self { steps: 0, lr: 1e-3, batch_size: 64, eval_images: 256, freeze_encoder: false }
    }
}

/// Which policy a run trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// The ICRL transformer (`model` and `encoder`).
    #[default]
    Icrl,
    /// The MAML baseline (`maml` and `encoder`).
    Maml,
}

/// The MAML baseline of DESIGN section 4: an MLP over `[goal-image embedding,
/// history]` (history: the last 5 actions and the time, `icrl_env::policies::maml_history`),
/// meta-trained so that a few gradient steps on demonstrations adapt it.
///
/// Meta-training reads sequences of `data.sequence.episodes` episodes per task:
/// all but the last are the support set (the inner steps imitate their executed
/// actions, as a learner that only sees a demonstration must), the last is the
/// query (its loss against the clean expert actions is the meta-loss).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MamlConfig {
    /// Width of the goal-image embedding. Default 64.
    pub embed_dim: usize,
    /// Hidden layer widths of the MLP (ReLU between layers). Default [256, 256]
    /// (the paper: four of 1024).
    pub hidden: Vec<usize>,
    /// Inner-loop learning rate alpha (its starting value when learned). Default 0.1.
    pub inner_lr: f64,
    /// Learn alpha in the outer loop (as log alpha, Meta-SGD with one scalar). Default true.
    pub learn_inner_lr: bool,
    /// Inner gradient steps during meta-training. Default 1.
    pub inner_steps: usize,
    /// First-order MAML (the inner gradient is treated as a constant). Default
    /// false: second order, exact through the inner steps.
    pub first_order: bool,
    /// Gradient steps on the demonstration when evaluating during training. Default 16.
    pub eval_adapt_steps: usize,
}

impl Default for MamlConfig {
    fn default() -> Self {
        Self {
            embed_dim: 64,
            hidden: vec![256, 256],
            inner_lr: 0.1,
            learn_inner_lr: true,
            inner_steps: 1,
            first_order: false,
            eval_adapt_steps: 16,
        }
    }
}

/// Exploration learned by policy gradient, for the attempts context
/// (`data.sequence.context = "attempts"`): the attempts are played with
/// Gaussian noise whose deviation, one per attempt, is a parameter trained by
/// REINFORCE on the return of the later episodes (their mean reward), with a
/// leave-one-out baseline over `group` plays of each task in the batch. The
/// mean action keeps its imitation targets; the trial is played without
/// noise. The learned deviations travel in the exported file's metadata
/// (`attempt_scales`); the graph still computes the mean action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExploreConfig {
    /// Learn the attempts' noise deviations (off by default).
    pub learned: bool,
    /// Plays of each task per batch (the baseline's group); `data.batch_size`
    /// must be a multiple of it. Default 2.
    pub group: usize,
    /// The deviation every attempt starts from. Default 0.15, the mean of
    /// `attempt_noise_max = 0.3`'s uniform draw.
    pub init_scale: f32,
    /// The policy-gradient loss's weight beside the imitation loss. Default 1.
    pub weight: f64,
    /// The deviations' learning rate as a multiple of the schedule's. Adam
    /// moves a parameter by about the rate per step at best, and a noisy
    /// gradient by a fraction of it: at the tiny preset's 1e-3 a
    /// log-deviation could move by little more than 0.2 in 2,000 steps.
    /// Default 10.
    pub lr_factor: f64,
}

impl Default for ExploreConfig {
    fn default() -> Self {
        Self { learned: false, group: 2, init_scale: 0.15, weight: 1.0, lr_factor: 10.0 }
    }
}

/// Everything a training run needs; travels inside every exported ONNX file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// A name for the run (metadata, file names). Default "tiny".
    pub name: String,
    /// Optimiser steps. Default 2000.
    pub steps: usize,
    /// Seed of the weights, the data stream and dropout. Default 0.
    pub seed: u64,
    /// Worker threads for candle's kernels (0 = all cores). Default 0.
    pub threads: usize,
    /// Where the model trains: `"cpu"` (default), `"cuda"` or `"cuda:N"`
    /// (a GPU, in a trainer built with the `cuda` feature; evaluation and
    /// export read the weights back to the host).
    pub device: DeviceChoice,
    /// The policy trained: `icrl` (default) or `maml`.
    pub kind: ModelKind,
    /// The decoder (ICRL).
    pub model: GptConfig,
    /// The MLP and its inner loop (MAML).
    pub maml: MamlConfig,
    /// The image encoder.
    pub encoder: EncoderConfig,
    /// The optional pretext stage of the encoder (off by default).
    pub pretext: PretextConfig,
    /// Optimiser and schedule.
    pub optim: OptimConfig,
    /// Data.
    pub data: DataSection,
    /// Evaluation.
    pub eval: EvalSection,
    /// Exploration learned by policy gradient (attempts context; off by default).
    pub explore: ExploreConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            name: "tiny".into(),
            steps: 2000,
            seed: 0,
            threads: 0,
            device: DeviceChoice::Cpu,
            kind: ModelKind::Icrl,
            model: GptConfig::tiny(),
            maml: MamlConfig::default(),
            encoder: EncoderConfig::tiny(),
            pretext: PretextConfig::default(),
            optim: OptimConfig::default(),
            data: DataSection::default(),
            eval: EvalSection::default(),
            explore: ExploreConfig::default(),
        }
    }
}

impl TrainConfig {
    /// Parses TOML text and validates it. `origin` names the text in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<TrainConfig> {
        let cfg: TrainConfig = toml::from_str(text).map_err(|e| {
            Error::Config(format!(
                "{origin}: {}",
                icrl_env::shared::io::bounded_message(&e.to_string(), 2000)
            ))
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads a TOML preset.
    pub fn read(path: &Path) -> Result<TrainConfig> {
        let text =
            icrl_env::shared::io::read_text_bounded(path, icrl_env::shared::io::FileKind::Config)
                .map_err(|e| Error::Config(format!("cannot read {}: {e}", path.display())))?;
        TrainConfig::from_toml(&text, &path.display().to_string())
    }

    /// Applies `key=value` overrides (dotted paths, TOML values; bare words are
    /// strings), e.g. `optim.lr=3e-4`, `data.n=16`, `data.corpus.source=omniglot`.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<TrainConfig> {
        let cfg = self.with_overrides_unvalidated(overrides)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// [`TrainConfig::with_overrides`] without [`TrainConfig::validate`]: the
    /// keys must exist and the values have their field's type, but values that
    /// only make sense together (`optim.min_lr` above the base's `optim.lr`)
    /// are not judged one by one.
    pub fn with_overrides_unvalidated(&self, overrides: &[String]) -> Result<TrainConfig> {
        let mut doc: toml::Value =
            toml::Value::try_from(self).map_err(|e| Error::Config(e.to_string()))?;
        for ov in overrides {
            let (key, raw) = ov
                .split_once('=')
                .ok_or_else(|| Error::Config(format!("override {ov:?} is not key=value")))?;
            let key = renamed(key);
            let value: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
                Ok(mut t) => t.remove("v").expect("parsed table has v"),
                Err(_) => toml::Value::String(raw.to_string()),
            };
            let mut node = &mut doc;
            let parts: Vec<&str> = key.split('.').collect();
            for (i, part) in parts.iter().enumerate() {
                let table = node.as_table_mut().ok_or_else(|| {
                    Error::Config(format!("override {key}: {part} is not a section"))
                })?;
                if i + 1 == parts.len() {
                    table.insert(part.to_string(), value.clone());
                    break;
                }
                node = table
                    .entry(part.to_string())
                    .or_insert_with(|| toml::Value::Table(Default::default()));
            }
        }
        let text = toml::to_string(&doc).map_err(|e| Error::Config(e.to_string()))?;
        toml::from_str(&text).map_err(|e| Error::Config(format!("overrides: {e}")))
    }

    /// Rejects impossible values with a message naming the field, and an
    /// Omniglot source whose data folder is not there.
    pub fn validate(&self) -> Result<()> {
        self.validate_settings()?;
        self.check_data_folder()
    }

    /// [`TrainConfig::validate`] without looking for the data folder: what a
    /// program that only reads finished results (a sweep's report) needs.
    pub fn validate_settings(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        self.device.check_built()?;
        if self.threads > crate::process::MAX_THREADS {
            return bad(format!(
                "threads = {}: at most {} (0: all cores)",
                self.threads,
                crate::process::MAX_THREADS
            ));
        }
        let m = &self.model;
        if m.n_layer == 0 || m.n_head == 0 || m.n_embd == 0 {
            return bad(format!(
                "model.n_layer, n_head and n_embd must be positive (got {}, {}, {})",
                m.n_layer, m.n_head, m.n_embd
            ));
        }
        if !m.n_embd.is_multiple_of(m.n_head) {
            return bad(format!(
                "model.n_embd = {} is not divisible by model.n_head = {}",
                m.n_embd, m.n_head
            ));
        }
        if !(0.0..1.0).contains(&m.dropout) {
            return bad(format!("model.dropout must be in [0, 1), got {}", m.dropout));
        }
        if m.action_bins == 1
            || m.action_bins > 4096
            || !(m.bin_low.is_finite() && m.bin_high.is_finite() && m.bin_low < m.bin_high)
        {
            return bad(format!(
                "model.action_bins must be 0 (linear head) or 2..=4096, and bin_low < bin_high finite (got {}, [{}, {}])",
                m.action_bins, m.bin_low, m.bin_high
            ));
        }
        let tokens = self.data.sequence.episodes
            * (self.data.env.horizon + 1 + self.encoder.image_tokens(self.data.env.image_size));
        if self.kind == ModelKind::Icrl && m.block_size < tokens {
            return bad(format!(
                "model.block_size = {} is shorter than a sequence ({tokens} tokens)",
                m.block_size
            ));
        }
        if self.kind == ModelKind::Maml && self.encoder.spatial_tokens {
            return bad("encoder.spatial_tokens is for the ICRL transformer; the MAML policy reads one image embedding".into());
        }
        if self.kind == ModelKind::Maml
            && self.data.sequence.trial_policy == icrl_env::TrialPolicy::Model
        {
            return bad("data.sequence.trial_policy = \"model\" is for the ICRL transformer; MAML adapts on demonstrations".into());
        }
        if self.kind == ModelKind::Maml && self.data.sequence.context == icrl_env::Context::Attempts
        {
            return bad("data.sequence.context = \"attempts\" is for the ICRL transformer; MAML adapts on demonstrations".into());
        }
        if self.data.sequence.context == icrl_env::Context::Attempts
            && self.data.sequence.episodes < 2
        {
            return bad("data.sequence.context = \"attempts\" needs at least 2 episodes (an attempt and the trial)".into());
        }
        if self.kind == ModelKind::Maml && self.device != DeviceChoice::Cpu {
            return bad(format!("kind = \"maml\" trains on the CPU only (device = \"{}\"); the GPU path is the ICRL transformer's", self.device));
        }
        let q = &self.maml;
        if q.embed_dim == 0
            || q.hidden.contains(&0)
            || q.inner_steps == 0
            || !(q.inner_lr > 0.0 && q.inner_lr.is_finite())
        {
            return bad(format!(
                "maml.embed_dim, hidden widths and inner_steps must be positive and inner_lr positive and finite (got {}, {:?}, {}, {})",
                q.embed_dim, q.hidden, q.inner_steps, q.inner_lr
            ));
        }
        let e = &self.encoder;
        if e.stage_channels.is_empty()
            || e.stage_channels.len() != e.blocks_per_stage.len()
            || e.stem_channels == 0
            || e.stage_channels.contains(&0)
        {
            return bad("encoder.stage_channels and blocks_per_stage must be non-empty, equally long, with positive channels".into());
        }
        let p = &self.pretext;
        if p.steps > 0
            && (!(p.lr > 0.0 && p.lr.is_finite()) || p.batch_size == 0 || p.eval_images == 0)
        {
            return bad(format!("pretext.lr must be positive and finite, batch_size and eval_images positive (got {}, {}, {})", p.lr, p.batch_size, p.eval_images));
        }
        let o = &self.optim;
        if !(o.lr > 0.0 && o.lr.is_finite() && o.min_lr >= 0.0 && o.min_lr <= o.lr) {
            return bad(format!(
                "optim.lr must be positive and min_lr in [0, lr] (got {}, {})",
                o.lr, o.min_lr
            ));
        }
        if o.accumulation == 0 {
            return bad("optim.accumulation must be at least 1".into());
        }
        if !(0.0..1.0).contains(&o.beta1)
            || !(0.0..1.0).contains(&o.beta2)
            || o.grad_clip < 0.0
            || o.weight_decay < 0.0
        {
            return bad(
                "optim.beta1 and beta2 must be in [0, 1); grad_clip and weight_decay non-negative"
                    .into(),
            );
        }
        if self.data.batch_size == 0 || self.steps == 0 {
            return bad("data.batch_size and steps must be positive".into());
        }
        if self.data.sequence.episodes < 2 {
            return bad(
                "data.sequence.episodes must be at least 2 (a demonstration and a trial)".into()
            );
        }
        self.data.env.validate().map_err(Error::from)?;
        self.data.sequence.validate().map_err(Error::from)?;
        self.validate_explore()
    }

    fn validate_explore(&self) -> Result<()> {
        let (x, seq) = (&self.explore, &self.data.sequence);
        if !x.learned {
            return Ok(());
        }
        let bad = |m: String| Err(Error::Config(m));
        if seq.context != icrl_env::Context::Attempts {
            return bad("explore.learned is for data.sequence.context = \"attempts\"".into());
        }
        if seq.attempt_noise_max > 0.0 {
            return bad(
                "explore.learned replaces data.sequence.attempt_noise_max; set it to 0".into()
            );
        }
        if x.group < 2 || !self.data.batch_size.is_multiple_of(x.group) {
            return bad(format!(
                "explore.group must be at least 2 and divide data.batch_size ({}), got {}",
                self.data.batch_size, x.group
            ));
        }
        if !(x.init_scale > 0.0
            && x.init_scale <= 1.0
            && x.weight.is_finite()
            && x.weight >= 0.0
            && x.lr_factor.is_finite()
            && x.lr_factor > 0.0)
        {
            return bad(format!(
                "explore.init_scale must be in (0, 1], explore.weight finite and >= 0 and explore.lr_factor finite and > 0, got {}, {} and {}",
                x.init_scale, x.weight, x.lr_factor
            ));
        }
        Ok(())
    }

    /// An Omniglot source must name a folder that exists (`OMNIGLOT_DIR` or
    /// `data.corpus.omniglot_dir`); the synthetic source needs none.
    fn check_data_folder(&self) -> Result<()> {
        if self.data.corpus.source == icrl_env::SourceKind::Omniglot {
            let dir = self.data.corpus.omniglot_path().map_err(Error::from)?;
            if !dir.is_dir() {
                return Err(Error::Config(format!(
                    "the Omniglot folder {} does not exist",
                    dir.display()
                )));
            }
        }
        Ok(())
    }

    /// The environment settings.
    pub fn env(&self) -> &EnvConfig {
        &self.data.env
    }
}

/// Config keys read under the name they had before, so that sweep files and
/// overrides written then still run (and keep their point ids).
const RENAMED_KEYS: [(&str, &str); 1] =
    [("data.sequence.attempt_noise", "data.sequence.attempt_noise_max")];

/// The key an override names now.
fn renamed(key: &str) -> &str {
    RENAMED_KEYS.iter().find(|(old, _)| *old == key).map_or(key, |(_, new)| new)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_training_bound_is_read_under_its_old_name_too() {
        let set = |k: &str| {
            TrainConfig::default()
                .with_overrides(&[
                    "data.sequence.context=\"attempts\"".into(),
                    "data.sequence.episodes=4".into(),
                    "model.block_size=208".into(),
                    format!("{k}=0.3"),
                ])
                .unwrap()
                .data
                .sequence
                .attempt_noise_max
        };
        assert_eq!(set("data.sequence.attempt_noise"), 0.3);
        assert_eq!(set("data.sequence.attempt_noise_max"), 0.3);
        // A run folder's config.toml written under the old name.
        let text = toml::to_string(&TrainConfig::default()).unwrap();
        let old = text.replace("attempt_noise_max = 0.0", "attempt_noise = 0.2");
        assert_ne!(old, text, "the key is in the written config");
        let read: TrainConfig = toml::from_str(&old).unwrap();
        assert_eq!(read.data.sequence.attempt_noise_max, 0.2);
    }

    #[test]
    fn presets_parse_and_validate() {
        for p in ["tiny", "small", "paper", "maml-tiny", "maml-paper"] {
            let path =
                Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(format!("{p}.toml"));
            let cfg = TrainConfig::read(&path).unwrap_or_else(|e| panic!("{p}: {e}"));
            assert_eq!(cfg.name, p);
        }
    }

    #[test]
    fn impossible_values_are_rejected_with_the_field() {
        let base = TrainConfig::default();
        let err = |ovs: &[&str]| {
            base.with_overrides(&ovs.iter().map(|s| s.to_string()).collect::<Vec<_>>())
                .unwrap_err()
                .to_string()
        };
        assert!(err(&["model.n_embd=65"]).contains("not divisible"));
        assert!(err(&["data.n=0"]).contains("at least 1"));
        assert!(err(&["model.unknown=1"]).contains("unknown field"));
        assert!(err(&["data.corpus.source=omniglot", "data.corpus.omniglot_dir=\"/nonexistent\""])
            .contains("/nonexistent"));
        // Reading results needs the settings only, not the data folder.
        let cfg = TrainConfig::default()
            .with_overrides_unvalidated(&[
                "data.corpus.source=omniglot".into(),
                "data.corpus.omniglot_dir=\"/nonexistent\"".into(),
            ])
            .unwrap();
        cfg.validate_settings().unwrap();
        assert!(cfg.validate().unwrap_err().to_string().contains("/nonexistent"));
        assert!(err(&["optim.lr=-1"]).contains("optim.lr"));
        assert!(err(&["data.sequence.input_noise_max=2.0"]).contains("input_noise_max"));
        assert!(err(&["model.action_bins=1"]).contains("action_bins"));
        assert!(err(&["pretext.steps=10", "pretext.lr=0.0"]).contains("pretext.lr"));
        assert!(err(&["pretext.steps=10", "pretext.batch_size=0"]).contains("batch_size"));
        assert!(err(&["pretext.nonsense=1"]).contains("unknown field"));
        assert!(err(&["model.action_bins=256", "model.bin_low=3.0"]).contains("bin_low < bin_high"));
        assert!(TrainConfig::from_toml("bogus = 1", "x.toml")
            .unwrap_err()
            .to_string()
            .contains("x.toml"));
        assert!(err(&["device=\"tpu\""]).contains("cuda:N"));
        if !DeviceChoice::CUDA_BUILT {
            assert!(err(&["device=\"cuda:1\""]).contains("`cuda` feature"));
        }
        assert!(err(&["kind=\"maml\"", "device=\"cuda\""]).contains(if DeviceChoice::CUDA_BUILT {
            "CPU only"
        } else {
            "`cuda` feature"
        }));
        assert_eq!(
            base.with_overrides(&["device=\"cpu\"".into()]).unwrap().device,
            DeviceChoice::Cpu
        );
        let ok = base
            .with_overrides(&["data.n=16".into(), "optim.lr=3e-4".into(), "name=run".into()])
            .unwrap();
        assert_eq!(ok.data.n, icrl_env::PoolSize::Finite(16));
        assert_eq!(ok.optim.lr, 3e-4);
        assert_eq!(ok.name, "run");
    }

    #[test]
    fn the_default_config_is_the_tiny_preset_file() {
        let file =
            TrainConfig::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml"))
                .unwrap();
        assert_eq!(
            TrainConfig::default(),
            file,
            "TrainConfig::default() is documented as configs/tiny.toml"
        );
    }
}
