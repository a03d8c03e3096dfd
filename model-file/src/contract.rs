//! The ONNX model contract, defined once: the format name and version, the
//! kinds of policy, the metadata keys both kinds share, and the names of the
//! graph inputs and outputs. The trainer's exporter writes files to it and the
//! runtime reads them by it (docs/onnx-contract.md describes it in prose).

/// `metadata_props["format"]` of every exported policy.
pub const FORMAT_NAME: &str = "icrl-onnx";
/// The newest format version: the exporter writes it, the runtime reads it and
/// every older one.
pub const FORMAT_VERSION: u32 = 1;

/// `metadata_props["kind"]` of an ICRL transformer.
pub const ICRL_KIND: &str = "icrl-policy";
/// `metadata_props["kind"]` of a MAML baseline.
pub const MAML_KIND: &str = "maml-policy";

/// `metadata_props[ATTEMPT_SCALES]`, in a model trained with a learned
/// exploration (`explore.learned`): the JSON list of the noise deviations of
/// its attempts, one per attempt before the trial. The graph computes the
/// mean action.
pub const ATTEMPT_SCALES: &str = "attempt_scales";

/// `metadata_props["action_layout"]`: the three action components, in order.
pub const ACTION_LAYOUT: [&str; 3] = ["x", "y", "lift"];

/// The goal image input `(N, 1, S, S)` of both kinds.
pub const IMAGE: &str = "image";
/// The encoder's output `(N, C)` of both kinds.
pub const IMAGE_EMBEDDING: &str = "image_embedding";
/// The input `(N, DYNAMICS_DIM)` of a model that reads the true dynamics
/// (`icrl_env::Dynamics::features`; metadata `dynamics_input = true`): added,
/// projected, to the image embedding. Ceiling references only.
pub const DYNAMICS: &str = "dynamics";
/// The predicted actions output.
pub const ACTIONS: &str = "actions";

/// ICRL decoder input: step-token features `(B, T, OBS_DIM)`.
pub const TOKEN_FEATURES: &str = "token_features";
/// ICRL decoder input: 1 where a token is a goal-image token `(B, T, 1)`.
pub const TOKEN_IS_IMAGE: &str = "token_is_image";
/// ICRL decoder input: the image embedding of image tokens `(B, T, C)`.
pub const TOKEN_IMAGE_EMBEDDING: &str = "token_image_embedding";

/// ICRL decoder input: the cached keys of layer `layer`, `(B, heads, P, head_dim)`.
pub fn past_key(layer: usize) -> String {
    format!("past_key_values.{layer}.key")
}

/// ICRL decoder input: the cached values of layer `layer`.
pub fn past_value(layer: usize) -> String {
    format!("past_key_values.{layer}.value")
}

/// ICRL decoder output: the keys of layer `layer` after the new tokens.
pub fn present_key(layer: usize) -> String {
    format!("present.{layer}.key")
}

/// ICRL decoder output: the values of layer `layer` after the new tokens.
pub fn present_value(layer: usize) -> String {
    format!("present.{layer}.value")
}

/// MAML input: the image embedding repeated per row `(R, E)`.
pub const MAML_EMBEDDING: &str = "embedding";
/// MAML input: history rows `(R, HISTORY_DIM)`.
pub const MAML_HISTORY: &str = "history";
/// MAML input: the executed actions the adaptation step regresses on.
pub const MAML_TARGETS: &str = "targets";
/// MAML input: the inner learning rate `(1)`.
pub const MAML_INNER_LR: &str = "inner_lr";
/// MAML output: the adaptation loss.
pub const MAML_LOSS: &str = "loss";

/// MAML input of weight `name`.
pub fn maml_param(name: &str) -> String {
    format!("params.{name}")
}

/// MAML output: the meta-learned value of weight `name`.
pub fn maml_meta(name: &str) -> String {
    format!("meta.{name}")
}

/// MAML output: weight `name` after one adaptation step.
pub fn maml_adapted(name: &str) -> String {
    format!("adapted.{name}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_names_follow_the_documented_pattern() {
        assert_eq!(past_key(0), "past_key_values.0.key");
        assert_eq!(past_value(3), "past_key_values.3.value");
        assert_eq!(present_key(1), "present.1.key");
        assert_eq!(present_value(2), "present.2.value");
        assert_eq!(maml_param("w0"), "params.w0");
        assert_eq!(maml_meta("b1"), "meta.b1");
        assert_eq!(maml_adapted("w2"), "adapted.w2");
    }
}
