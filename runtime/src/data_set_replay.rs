//! Regression checks for shipped models: replay an ONNX backend-test data set
//! (`test_data_set_0/input_*.pb`, `output_*.pb`) through tract.

use std::path::Path;

use prost::Message;
use tract_onnx::pb::TensorProto;
use tract_onnx::prelude::*;

use crate::error::{Error, Result};

fn read_tensor(path: &Path) -> Result<(String, Vec<usize>, Vec<f32>)> {
    let bytes = icrl_env::shared::io::read_bounded(path, icrl_env::shared::io::FileKind::Model)
        .map_err(|e| Error::Io { path: path.display().to_string(), reason: e.to_string() })?;
    let t = TensorProto::decode(&bytes[..])
        .map_err(|e| Error::NotOnnx { path: path.display().to_string(), reason: e.to_string() })?;
    let bad_dims = || Error::BadInput(format!("{}: a bad shape {:?}", path.display(), t.dims));
    let dims: Vec<usize> = t
        .dims
        .iter()
        .map(|&d| usize::try_from(d).map_err(|_| bad_dims()))
        .collect::<Result<_>>()?;
    let count = dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d)).ok_or_else(bad_dims)?;
    let data: Vec<f32> = if !t.raw_data.is_empty() {
        t.raw_data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    } else {
        t.float_data.clone()
    };
    if data.len() != count {
        return Err(Error::BadInput(format!(
            "{}: {} values for shape {dims:?}",
            path.display(),
            data.len()
        )));
    }
    Ok((t.name, dims, data))
}

fn read_set(dir: &Path, prefix: &str) -> Result<Vec<(String, Vec<usize>, Vec<f32>)>> {
    let mut out = Vec::new();
    for i in 0.. {
        let p = dir.join(format!("{prefix}_{i}.pb"));
        if !p.exists() {
            break;
        }
        out.push(read_tensor(&p)?);
    }
    Ok(out)
}

/// Runs `model_dir/model.onnx` in tract on `model_dir/test_data_set_0`'s inputs
/// and returns the worst relative error (`max |a - b| / max |b|` per output)
/// against the recorded outputs.
pub fn replay_test_data_set(model_dir: &Path) -> Result<f64> {
    replay_data_set(&model_dir.join("model.onnx"), &model_dir.join("test_data_set_0"))
}

/// A named tensor of a data set: `(name, shape, values)`.
pub type NamedTensor = (String, Vec<usize>, Vec<f32>);

/// Runs every output of `onnx` in tract on `inputs` (in graph-input order).
/// A panic inside tract (a damaged file, a data set that does not fit it) is
/// caught and reported, as at every other call into tract.
fn run_inputs(onnx: &Path, inputs: &[NamedTensor]) -> Result<Vec<NamedTensor>> {
    crate::guard::guarded(&onnx.display().to_string(), crate::guard::Stage::Run, || {
        run_inputs_unguarded(onnx, inputs)
    })
}

fn run_inputs_unguarded(onnx: &Path, inputs: &[NamedTensor]) -> Result<Vec<NamedTensor>> {
    crate::tract_kernels::apply()?;
    let mut model = tract_onnx::onnx().model_for_path(onnx)?;
    for (i, (_, dims, _)) in inputs.iter().enumerate() {
        model.set_input_fact(i, f32::fact(dims).into())?;
    }
    let labels: Vec<String> = model
        .output_outlets()?
        .iter()
        .map(|o| model.outlet_label(*o).unwrap_or_default().to_string())
        .collect();
    let plan = model.into_optimized()?.into_runnable()?;
    let feed: TVec<TValue> = inputs
        .iter()
        .map(|(_, d, v)| Ok(Tensor::from_shape(d, v)?.into_tvalue()))
        .collect::<Result<_>>()?;
    let got = plan.run(feed)?;
    labels
        .into_iter()
        .zip(got.iter())
        .map(|(name, t)| {
            Ok((
                name,
                t.shape().to_vec(),
                t.to_plain_array_view::<f32>()?.iter().copied().collect(),
            ))
        })
        .collect()
}

fn read_inputs_and_outputs(set: &Path) -> Result<(Vec<NamedTensor>, Vec<NamedTensor>)> {
    let inputs = read_set(set, "input")?;
    let outputs = read_set(set, "output")?;
    if inputs.is_empty() || outputs.is_empty() {
        return Err(Error::BadInput(format!(
            "{} holds no input_*.pb / output_*.pb",
            set.display()
        )));
    }
    Ok((inputs, outputs))
}

/// Runs `onnx` in tract on the inputs of the backend-test data set `set`
/// (`input_*.pb`, `output_*.pb`) and returns the worst relative error.
pub fn replay_data_set(onnx: &Path, set: &Path) -> Result<f64> {
    let (inputs, outputs) = read_inputs_and_outputs(set)?;
    let got = run_inputs(onnx, &inputs)?;
    // Every output of the model is checked: a data set missing one (a
    // deleted output_3.pb) would otherwise pass with that output unchecked.
    let unchecked: Vec<&str> = got
        .iter()
        .map(|(l, _, _)| l.as_str())
        .filter(|l| !outputs.iter().any(|(name, _, _)| name == l))
        .collect();
    if !unchecked.is_empty() {
        return Err(Error::BadInput(format!(
            "{} records {} of the model's {} outputs: {} unchecked",
            set.display(),
            outputs.len(),
            got.len(),
            unchecked.join(", ")
        )));
    }
    let mut worst = 0f64;
    for (name, _, want) in &outputs {
        let (_, _, g) = got
            .iter()
            .find(|(l, _, _)| l == name)
            .ok_or_else(|| Error::BadInput(format!("the model has no output {name}")))?;
        if g.len() != want.len() {
            return Err(Error::BadInput(format!(
                "output {name}: {} values, recorded {}",
                g.len(),
                want.len()
            )));
        }
        // NaN-aware: a non-finite output is an infinite error, never a match.
        let e = icrl_env::evaluation::nan_safe::relative_error(g, want);
        if !(e <= worst) {
            worst = e;
        }
    }
    Ok(worst)
}

fn write_tensor(path: &Path, (name, dims, data): &NamedTensor) -> Result<()> {
    let t = TensorProto {
        name: name.clone(),
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: 1, // FLOAT
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    };
    std::fs::write(path, t.encode_to_vec())
        .map_err(|e| Error::Io { path: path.display().to_string(), reason: e.to_string() })
}

/// Writes a new backend-test data set `to` holding the inputs of the data set
/// `from` and the outputs tract computes for them now: the runtime's own
/// outputs, so that a later runtime version or host is checked against this
/// one. The folder appears whole or not at all (written beside, then renamed).
pub fn record_data_set(onnx: &Path, from: &Path, to: &Path) -> Result<()> {
    let io = |p: &Path, e: std::io::Error| Error::Io {
        path: p.display().to_string(),
        reason: e.to_string(),
    };
    if to.exists() {
        return Err(Error::BadInput(format!("{} exists already", to.display())));
    }
    let (inputs, _) = read_inputs_and_outputs(from)?;
    let outputs = run_inputs(onnx, &inputs)?;
    let name = to.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = to.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    let written = (|| {
        for (i, t) in inputs.iter().enumerate() {
            write_tensor(&tmp.join(format!("input_{i}.pb")), t)?;
        }
        for (i, t) in outputs.iter().enumerate() {
            write_tensor(&tmp.join(format!("output_{i}.pb")), t)?;
        }
        std::fs::rename(&tmp, to).map_err(|e| io(to, e))
    })();
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    written
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nan_in_the_recorded_outputs_is_an_infinite_error_not_a_match() {
        let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic");
        let dir = tempfile::tempdir().unwrap();
        let set = dir.path().join("test_data_set_0");
        std::fs::create_dir_all(&set).unwrap();
        for e in std::fs::read_dir(model.join("test_data_set_0")).unwrap() {
            let p = e.unwrap().path();
            std::fs::copy(&p, set.join(p.file_name().unwrap())).unwrap();
        }
        let onnx = model.join("model.onnx");
        let clean = replay_data_set(&onnx, &set).unwrap();
        assert!(clean < 1e-4, "the shipped data set replays: {clean}");
        let (name, dims, mut values) = read_tensor(&set.join("output_0.pb")).unwrap();
        values[0] = f32::NAN;
        write_tensor(&set.join("output_0.pb"), &(name, dims, values)).unwrap();
        let e = replay_data_set(&onnx, &set).unwrap();
        assert!(e.is_infinite() && !(e < 1e-4), "a NaN output reads as error {e}");
    }
}
