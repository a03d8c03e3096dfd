//! `icrl-run info`: a model's metadata and training configuration.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use icrl_env::shared::io::{read_bounded, FileKind};
use icrl_runtime::SealRule;
use serde::Serialize;

use crate::load::{load_any, warn_unsealed};

/// The arguments of `icrl-run info`.
#[derive(Args)]
pub struct InfoArgs {
    /// The policy (.onnx).
    model: PathBuf,
}

/// Runs `icrl-run info`.
pub fn run(args: InfoArgs, rule: SealRule) -> Result<()> {
    let InfoArgs { model } = args;
    crate::load::check_trust(&model)?;

    let bytes = read_bounded(&model, FileKind::Model).map_err(|e| icrl_runtime::Error::Io {
        path: model.display().to_string(),
        reason: e.to_string(),
    })?;
    let name = model.display().to_string();
    let (info, decoder) = &load_any(&bytes, &name, rule)?;
    warn_unsealed(info, &model);
    #[derive(Serialize)]
    struct Out<'a> {
        info: &'a icrl_runtime::ModelInfo,
        /// Which decoder runs an ICRL policy here, and why.
        #[serde(skip_serializing_if = "Option::is_none")]
        decoder: Option<&'a str>,
        training_config: Option<serde_json::Value>,
    }
    let mut shown = info.clone();
    shown.metadata.remove("config");
    icrl_env::say!(
        "{}",
        serde_json::to_string_pretty(&Out {
            info: &shown,
            decoder: decoder.as_deref(),
            training_config: info.training_config()
        })?
    );
    Ok(())
}
