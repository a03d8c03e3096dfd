//! One tract plan per part of an exported graph: every graph input gets a
//! shape (size 0 along the batch axes of the inputs the part does not read),
//! only the part's outputs are kept, and the result is optimised.

use std::collections::BTreeMap;
use std::sync::Arc;

use tract_onnx::pb::ModelProto;
use tract_onnx::prelude::*;

use crate::error::{Error, Result};
use crate::guard::{guarded, Stage};
use crate::seal_rule::SealRule;

/// An optimised, runnable part.
pub(crate) type Plan = Arc<TypedRunnableModel>;

/// The graph's input names, in order.
pub(crate) fn input_names(proto: &ModelProto) -> Vec<String> {
    proto
        .graph
        .as_ref()
        .map(|g| g.input.iter().map(|i| i.name.clone()).collect())
        .unwrap_or_default()
}

/// The bytes of a model file and its name for errors.
pub(crate) fn read_file(path: &std::path::Path) -> Result<(Vec<u8>, String)> {
    let name = path.display().to_string();
    let bytes = icrl_env::shared::io::read_bounded(path, icrl_env::shared::io::FileKind::Model)
        .map_err(|e| Error::Io { path: name.clone(), reason: e.to_string() })?;
    Ok((bytes, name))
}

/// Checks the file's seal ([`icrl_model_file::integrity`]): its digest when it is
/// sealed, `None` for an unsealed (older) export where `rule` allows one; a
/// damaged file is an error under every rule.
pub(crate) fn check_seal(bytes: &[u8], name: &str, rule: SealRule) -> Result<Option<String>> {
    match icrl_model_file::integrity::verify(bytes) {
        Ok(icrl_model_file::integrity::Integrity::Verified { digest }) => Ok(Some(digest)),
        Ok(icrl_model_file::integrity::Integrity::Unsealed) => match rule {
            SealRule::Optional => Ok(None),
            SealRule::Required => Err(Error::Unsealed { path: name.to_string() }),
        },
        Err(damage) => Err(Error::Damaged { path: name.to_string(), reason: damage.to_string() }),
    }
}

/// The file's metadata, with a readable error when there is no graph.
pub(crate) fn read_proto(
    bytes: &[u8],
    name: &str,
) -> Result<(ModelProto, BTreeMap<String, String>)> {
    let proto = guarded(name, Stage::Load, || {
        tract_onnx::onnx()
            .proto_model_for_read(&mut &bytes[..])
            .map_err(|e| Error::NotOnnx { path: name.to_string(), reason: format!("{e:#}") })
    })?;
    if proto.graph.is_none() {
        return Err(Error::NotOnnx {
            path: name.to_string(),
            reason: "no graph (truncated or empty file)".into(),
        });
    }
    let metadata = proto.metadata_props.iter().map(|e| (e.key.clone(), e.value.clone())).collect();
    Ok((proto, metadata))
}

/// tract's model of a parsed file.
pub(crate) fn parse_model(proto: &ModelProto, name: &str) -> Result<InferenceModel> {
    crate::tract_kernels::apply()?;
    guarded(name, Stage::Load, || {
        tract_onnx::onnx().model_for_proto_model(proto).map_err(|e| Error::Model {
            path: name.to_string(),
            stage: Stage::Load,
            reason: format!("{e:#}"),
        })
    })
}

/// The outlet of the graph output `name`.
pub(crate) fn output_outlet(model: &InferenceModel, name: &str, file: &str) -> Result<OutletId> {
    for o in model.output_outlets()? {
        if model.outlet_label(*o) == Some(name) || model.node(o.node).name == name {
            return Ok(*o);
        }
    }
    Err(Error::Foreign {
        path: file.to_string(),
        reason: format!("the graph has no output {name:?}"),
    })
}

/// A plan computing `outputs` with input `i` of shape `shape_of(inputs[i])`.
pub(crate) fn plan(
    model: &InferenceModel,
    inputs: &[String],
    shape_of: impl Fn(&str) -> Vec<TDim>,
    outputs: &[String],
    file: &str,
) -> Result<Plan> {
    let failed = |e: TractError| Error::Model {
        path: file.to_string(),
        stage: Stage::Plan,
        reason: format!("{e:#}"),
    };
    guarded(file, Stage::Plan, || {
        let mut m = model.clone();
        for (ix, n) in inputs.iter().enumerate() {
            m.set_input_fact(ix, InferenceFact::dt_shape(f32::datum_type(), shape_of(n)))
                .map_err(failed)?;
        }
        let outs =
            outputs.iter().map(|o| output_outlet(&m, o, file)).collect::<Result<Vec<_>>>()?;
        m.select_output_outlets(&outs).map_err(failed)?;
        let typed = m.into_typed().map_err(failed)?;
        refuse_empty_operands(&typed, file)?;
        typed.into_optimized().and_then(|m| m.into_runnable()).map_err(failed)
    })
}

/// Refuses a binary arithmetic node with a constant operand of no element.
/// tract's optimiser reads such a constant as a scalar without checking
/// that it holds one (its pattern rules, the exact GELU's among them), which
/// reads past the tensor: a segfault the fuzz harness found in a re-sealed
/// graph whose folded constants came out empty. The exporter never writes one.
fn refuse_empty_operands(model: &TypedModel, file: &str) -> Result<()> {
    use tract_onnx::tract_core::ops::binary::TypedBinOp;
    for node in &model.nodes {
        if node.op_as::<TypedBinOp>().is_none() {
            continue;
        }
        for input in &node.inputs {
            let fact = model.outlet_fact(*input).map_err(|e| Error::Model {
                path: file.to_string(),
                stage: Stage::Plan,
                reason: format!("{e:#}"),
            })?;
            if fact.konst.as_ref().is_some_and(|k| k.len() == 0) {
                return Err(Error::Foreign {
                    path: file.to_string(),
                    reason: format!(
                        "node {:?} ({}) has a constant operand with no element: the exporter never writes one",
                        node.name,
                        node.op.name()
                    ),
                });
            }
        }
    }
    Ok(())
}

/// Runs a plan; a panic inside tract is an error naming `file`.
pub(crate) fn run(plan: &Plan, inputs: TVec<TValue>, file: &str) -> Result<TVec<TValue>> {
    guarded(file, Stage::Run, || Ok(plan.run(inputs)?))
}

/// An all-zero f32 tensor (the inputs a part does not read).
pub(crate) fn zeros(shape: &[usize]) -> TValue {
    Tensor::zero::<f32>(shape).expect("zero tensor").into_tvalue()
}
