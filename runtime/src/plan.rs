//! One tract plan per part of an exported graph: every graph input gets a
//! shape (size 0 along the batch axes of the inputs the part does not read),
//! only the part's outputs are kept, and the result is optimised.

use std::collections::BTreeMap;
use std::sync::Arc;

use tract_onnx::pb::ModelProto;
use tract_onnx::prelude::*;

use crate::error::{Error, Result};

/// An optimised, runnable part.
pub(crate) type Plan = Arc<TypedRunnableModel>;

/// The graph's input names, in order.
pub(crate) fn input_names(proto: &ModelProto) -> Vec<String> {
    proto.graph.as_ref().map(|g| g.input.iter().map(|i| i.name.clone()).collect()).unwrap_or_default()
}

/// The bytes of a model file and its name for errors.
pub(crate) fn read_file(path: &std::path::Path) -> Result<(Vec<u8>, String)> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::Io { path: name.clone(), reason: e.to_string() })?;
    Ok((bytes, name))
}

/// The file's metadata, with a readable error when there is no graph.
pub(crate) fn read_proto(bytes: &[u8], name: &str) -> Result<(ModelProto, BTreeMap<String, String>)> {
    let proto = tract_onnx::onnx()
        .proto_model_for_read(&mut &bytes[..])
        .map_err(|e| Error::NotOnnx { path: name.to_string(), reason: format!("{e:#}") })?;
    if proto.graph.is_none() {
        return Err(Error::NotOnnx { path: name.to_string(), reason: "no graph (truncated or empty file)".into() });
    }
    let metadata = proto.metadata_props.iter().map(|e| (e.key.clone(), e.value.clone())).collect();
    Ok((proto, metadata))
}

/// The outlet of the graph output `name`.
pub(crate) fn output_outlet(model: &InferenceModel, name: &str, file: &str) -> Result<OutletId> {
    for o in model.output_outlets()? {
        if model.outlet_label(*o) == Some(name) || model.node(o.node).name == name {
            return Ok(*o);
        }
    }
    Err(Error::Foreign { path: file.to_string(), reason: format!("the graph has no output {name:?}") })
}

/// A plan computing `outputs` with input `i` of shape `shape_of(inputs[i])`.
pub(crate) fn plan(model: &InferenceModel, inputs: &[String], shape_of: impl Fn(&str) -> Vec<TDim>, outputs: &[String], file: &str) -> Result<Plan> {
    let mut m = model.clone();
    for (ix, n) in inputs.iter().enumerate() {
        m.set_input_fact(ix, InferenceFact::dt_shape(f32::datum_type(), shape_of(n)))?;
    }
    let outs = outputs.iter().map(|o| output_outlet(&m, o, file)).collect::<Result<Vec<_>>>()?;
    m.select_output_outlets(&outs)?;
    Ok(m.into_optimized()?.into_runnable()?)
}

/// An all-zero f32 tensor (the inputs a part does not read).
pub(crate) fn zeros(shape: &[usize]) -> TValue {
    Tensor::zero::<f32>(shape).expect("zero tensor").into_tvalue()
}
