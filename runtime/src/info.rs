//! The metadata an exported policy carries (`metadata_props`), validated.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::error::{Error, Result};

pub use icrl_model_file::contract::{FORMAT_NAME, FORMAT_VERSION, ICRL_KIND, MAML_KIND};

/// What an exported policy says about itself.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelInfo {
    /// `icrl-policy` or `maml-policy` ([`ICRL_KIND`], [`MAML_KIND`]). The
    /// decoder fields below (`episodes` to `block_size`) are 0 for a MAML policy.
    pub kind: String,
    /// The format version.
    pub format_version: u32,
    /// Steps per episode H.
    pub horizon: usize,
    /// Goal-image side S.
    pub image_size: usize,
    /// Episodes per context.
    pub episodes: usize,
    /// Decoder layers.
    pub n_layer: usize,
    /// Attention heads.
    pub n_head: usize,
    /// Width C.
    pub n_embd: usize,
    /// Most tokens in a context.
    pub block_size: usize,
    /// Image tokens per episode: 1, or the encoder's cells for a model
    /// trained with `encoder.spatial_tokens` (metadata `image_tokens`; files
    /// without it have 1).
    pub image_tokens: usize,
    /// Step-token feature names, in order.
    pub obs_layout: Vec<String>,
    /// Every metadata entry, raw (the training configuration is under `config`).
    pub metadata: BTreeMap<String, String>,
    /// The SHA-256 the file is sealed with and matches (see
    /// [`icrl_model_file::integrity`]); `None` for an unsealed export, which cannot be
    /// checked for damage.
    pub digest: Option<String>,
}

impl ModelInfo {
    /// How many whole episodes (image tokens, steps, END) its context holds:
    /// a model trained on K episodes reads up to K - 1 demonstrations or
    /// attempts before the episode it plays. 0 for a MAML policy.
    pub fn episodes_held(&self) -> usize {
        self.block_size / (self.horizon + 1 + self.image_tokens).max(1)
    }

    /// Whether the model reads its task's true dynamics (a ceiling reference
    /// trained with `model.dynamics_input`; its graph has the input `dynamics`).
    pub fn reads_dynamics(&self) -> bool {
        self.metadata.get("dynamics_input").is_some_and(|v| v == "true")
    }

    /// Validates the metadata of `path`: format name, version, kind, and the
    /// observation layout this build of the environment produces.
    pub fn from_metadata(path: &str, metadata: BTreeMap<String, String>) -> Result<ModelInfo> {
        let foreign = |reason: String| Error::Foreign { path: path.to_string(), reason };
        match metadata.get("format").map(String::as_str) {
            Some(FORMAT_NAME) => {}
            Some(other) => {
                return Err(foreign(format!("format is {other:?}, not {FORMAT_NAME:?}")))
            }
            None => {
                return Err(foreign(format!(
                "no metadata_props[\"format\"] = \"{FORMAT_NAME}\": not an exported ICRL policy"
            )))
            }
        }
        let num = |key: &str| -> Result<usize> {
            metadata
                .get(key)
                .ok_or_else(|| foreign(format!("metadata_props lacks {key:?}")))?
                .parse::<usize>()
                .map_err(|_| foreign(format!("metadata_props[{key:?}] is not a number")))
        };
        let version = num("format_version")? as u32;
        if version > FORMAT_VERSION {
            return Err(foreign(format!("format version {version} is newer than this runtime reads ({FORMAT_VERSION}); upgrade icrl-runtime")));
        }
        let kind = metadata
            .get("kind")
            .cloned()
            .ok_or_else(|| foreign("metadata_props lacks \"kind\"".into()))?;
        if kind != ICRL_KIND && kind != MAML_KIND {
            return Err(foreign(format!(
                "kind {kind:?} is not supported (expected {ICRL_KIND:?} or {MAML_KIND:?})"
            )));
        }
        let is_icrl = kind == ICRL_KIND;
        let decoder = |key: &str| if is_icrl { num(key) } else { Ok(0) };
        let obs_layout: Vec<String> =
            metadata.get("obs_layout").and_then(|s| serde_json::from_str(s).ok()).ok_or_else(
                || foreign("metadata_props[\"obs_layout\"] is missing or not a JSON list".into()),
            )?;
        let ours: Vec<String> = icrl_env::OBS_LAYOUT.iter().map(|s| s.to_string()).collect();
        if obs_layout != ours {
            return Err(foreign(format!(
                "observation layout {obs_layout:?} differs from this environment's {ours:?}"
            )));
        }
        let info = ModelInfo {
            kind,
            format_version: version,
            horizon: num("horizon")?,
            image_size: num("image_size")?,
            episodes: decoder("episodes")?,
            n_layer: decoder("n_layer")?,
            n_head: decoder("n_head")?,
            n_embd: decoder("n_embd")?,
            block_size: decoder("block_size")?,
            image_tokens: if metadata.contains_key("image_tokens") {
                num("image_tokens")?
            } else {
                1
            },
            obs_layout,
            metadata,
            digest: None,
        };
        if info.kind != ICRL_KIND {
            return Ok(info);
        }
        if info.n_head == 0 || !info.n_embd.is_multiple_of(info.n_head) || info.n_layer == 0 {
            return Err(foreign(format!(
                "impossible decoder shape: {} layers, {} heads, width {}",
                info.n_layer, info.n_head, info.n_embd
            )));
        }
        if info.image_tokens == 0 || info.image_tokens > info.block_size {
            return Err(foreign(format!(
                "image_tokens {} is not a possible number of image tokens per episode",
                info.image_tokens
            )));
        }
        if info.block_size < 2 * (info.horizon + 1 + info.image_tokens) {
            return Err(foreign(format!(
                "block_size {} cannot hold a demonstration and a trial of horizon {}",
                info.block_size, info.horizon
            )));
        }
        Ok(info)
    }

    /// The same, with the digest its file was verified against.
    pub fn with_digest(self, digest: Option<String>) -> ModelInfo {
        ModelInfo { digest, ..self }
    }

    /// The noise deviations of a model trained with a learned exploration
    /// (metadata [`icrl_model_file::contract::ATTEMPT_SCALES`]), one
    /// per attempt before the trial; `None` for every other model. A
    /// malformed, negative or non-finite entry is an error.
    pub fn attempt_scales(&self) -> Result<Option<Vec<f32>>> {
        let key = icrl_model_file::contract::ATTEMPT_SCALES;
        let Some(text) = self.metadata.get(key) else {
            return Ok(None);
        };
        let scales: Vec<f32> = serde_json::from_str(text).map_err(|e| {
            Error::BadInput(format!("the model's metadata {key} is not a list of numbers: {e}"))
        })?;
        if scales.is_empty() || scales.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
            return Err(Error::BadInput(format!(
                "the model's metadata {key} must list finite deviations >= 0, got {text}"
            )));
        }
        Ok(Some(scales))
    }

    /// The training configuration, as JSON, when present.
    pub fn training_config(&self) -> Option<serde_json::Value> {
        self.metadata.get("config").and_then(|s| serde_json::from_str(s).ok())
    }

    /// Rejects a goal image of the wrong size or with a non-finite pixel.
    pub fn check_goal(&self, goal: &icrl_env::GoalImage) -> Result<()> {
        let s = self.image_size;
        if goal.size != s || goal.pixels.len() != s * s {
            return Err(Error::BadInput(format!(
                "goal image is {0}x{0}, the model expects {s}x{s}",
                goal.size
            )));
        }
        if goal.pixels.iter().any(|p| !p.is_finite()) {
            return Err(Error::BadInput("goal image has a non-finite pixel".into()));
        }
        Ok(())
    }

    /// Per-head width.
    pub fn head_dim(&self) -> usize {
        self.n_embd / self.n_head
    }
}

/// The `kind` a model file declares in its metadata (`icrl-policy`,
/// `maml-policy`), read without building a plan; `name` labels errors.
pub fn declared_kind(bytes: &[u8], name: &str) -> Result<String> {
    let (_, metadata) = crate::tract_plan::read_proto(bytes, name)?;
    Ok(ModelInfo::from_metadata(name, metadata)?.kind)
}
