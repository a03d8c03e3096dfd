//! The shipped default model (`models/tiny-synthetic`) and the shipped
//! attempts model (`models/tiny-attempts-synthetic`), compiled into the
//! library so that `icrl-run` and the Python package run without a model file.

use crate::error::Result;
use crate::icrl::IcrlPolicy;

/// The bytes of `models/tiny-synthetic/model.onnx` (sealed).
pub const DEFAULT_MODEL_BYTES: &[u8] =
    include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/tiny-synthetic/model.onnx"));

/// How errors and tables name the default model.
pub const DEFAULT_MODEL_NAME: &str = "<shipped default model>";

/// Loads the shipped default model.
pub fn default_policy() -> Result<IcrlPolicy> {
    IcrlPolicy::from_bytes(DEFAULT_MODEL_BYTES, DEFAULT_MODEL_NAME)
}

/// The bytes of `models/tiny-attempts-synthetic/model.onnx` (sealed): the
/// shipped model that learns from its own attempts and rewards.
pub const ATTEMPTS_MODEL_BYTES: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/tiny-attempts-synthetic/model.onnx"
));

/// How errors and tables name the shipped attempts model.
pub const ATTEMPTS_MODEL_NAME: &str = "<shipped attempts model>";

/// Loads the shipped attempts model.
pub fn attempts_policy() -> Result<IcrlPolicy> {
    IcrlPolicy::from_bytes(ATTEMPTS_MODEL_BYTES, ATTEMPTS_MODEL_NAME)
}
