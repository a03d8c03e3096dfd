//! Runs an exported file with tract and with candle-onnx, compares against
//! candle's own outputs, and writes the ONNX backend-test layout
//! (`test_data_set_0/input_*.pb`, `output_*.pb`).

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use prost::Message;
use tract_onnx::prelude::*;

use super::graph::tensor_proto;
use crate::error::{Error, Result};

/// Named f32 arrays: (name, dims, values).
pub type Named = Vec<(String, Vec<usize>, Vec<f32>)>;

fn exp(e: impl std::fmt::Display) -> Error {
    Error::Export(e.to_string())
}

/// Runs `path` with tract on `inputs` (in graph-input order) and returns every output.
pub fn run_tract(path: &Path, inputs: &Named) -> Result<Named> {
    let mut model = tract_onnx::onnx().model_for_path(path).map_err(exp)?;
    for (i, (_, dims, _)) in inputs.iter().enumerate() {
        model = model.with_input_fact(i, f32::fact(dims).into()).map_err(exp)?;
    }
    let names: Vec<String> = model
        .output_outlets()
        .map_err(exp)?
        .iter()
        .map(|o| model.outlet_label(*o).map(String::from).unwrap_or_else(|| model.node(o.node).name.clone()))
        .collect();
    let plan = model.into_optimized().map_err(exp)?.into_runnable().map_err(exp)?;
    let tensors: TVec<TValue> = inputs
        .iter()
        .map(|(_, dims, data)| Ok(tract_onnx::prelude::Tensor::from_shape(dims, data).map_err(exp)?.into_tvalue()))
        .collect::<Result<_>>()?;
    let outs = plan.run(tensors).map_err(exp)?;
    outs.iter()
        .zip(names)
        .map(|(t, n)| {
            let v = t.cast_to::<f32>().map_err(exp)?;
            Ok((n, t.shape().to_vec(), v.to_plain_array_view::<f32>().map_err(exp)?.iter().copied().collect()))
        })
        .collect()
}

/// Runs `path` with candle-onnx's evaluator and returns its outputs by name.
pub fn run_candle_onnx(path: &Path, inputs: &Named) -> Result<HashMap<String, (Vec<usize>, Vec<f32>)>> {
    let model = candle_onnx::read_file(path).map_err(exp)?;
    let feed: HashMap<String, Tensor> = inputs
        .iter()
        .map(|(n, d, v)| Ok((n.clone(), Tensor::from_slice(v, d.as_slice(), &Device::Cpu)?)))
        .collect::<Result<_>>()?;
    let outs = candle_onnx::simple_eval(&model, feed).map_err(exp)?;
    outs.into_iter()
        .map(|(n, t)| Ok((n, (t.dims().to_vec(), t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?))))
        .collect()
}

/// `max |a - b| / max(max |b|, 1e-6)`: the error relative to the reference's scale.
pub fn relative_error(a: &[f32], b: &[f32]) -> f64 {
    let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6) as f64;
    let diff = a.iter().zip(b).fold(0f32, |m, (x, y)| m.max((x - y).abs())) as f64;
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    diff / scale
}

/// Writes `dir/test_data_set_0/input_{i}.pb` and `output_{j}.pb` as serialised
/// `TensorProto`s named like the graph's inputs and outputs.
pub fn write_test_data_set(dir: &Path, inputs: &Named, outputs: &Named) -> Result<()> {
    let set = dir.join("test_data_set_0");
    std::fs::create_dir_all(&set).map_err(|e| Error::File { path: set.display().to_string(), reason: e.to_string() })?;
    for (prefix, list) in [("input", inputs), ("output", outputs)] {
        for (i, (name, dims, data)) in list.iter().enumerate() {
            let t = Tensor::from_slice(data, dims.as_slice(), &Device::Cpu)?;
            let proto = tensor_proto(name, &t)?;
            icrl_env::io::write_atomic(set.join(format!("{prefix}_{i}.pb")), &proto.encode_to_vec())?;
        }
    }
    Ok(())
}
