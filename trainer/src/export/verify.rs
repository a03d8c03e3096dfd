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
        .map(|o| {
            model
                .outlet_label(*o)
                .map(String::from)
                .unwrap_or_else(|| model.node(o.node).name.clone())
        })
        .collect();
    let plan = model.into_optimized().map_err(exp)?.into_runnable().map_err(exp)?;
    let tensors: TVec<TValue> = inputs
        .iter()
        .map(|(_, dims, data)| {
            Ok(tract_onnx::prelude::Tensor::from_shape(dims, data).map_err(exp)?.into_tvalue())
        })
        .collect::<Result<_>>()?;
    let outs = plan.run(tensors).map_err(exp)?;
    outs.iter()
        .zip(names)
        .map(|(t, n)| {
            let v = t.cast_to::<f32>().map_err(exp)?;
            Ok((
                n,
                t.shape().to_vec(),
                v.to_plain_array_view::<f32>().map_err(exp)?.iter().copied().collect(),
            ))
        })
        .collect()
}

/// Runs `path` with candle-onnx's evaluator and returns its outputs by name.
pub fn run_candle_onnx(
    path: &Path,
    inputs: &Named,
) -> Result<HashMap<String, (Vec<usize>, Vec<f32>)>> {
    let model = candle_onnx::read_file(path).map_err(exp)?;
    let feed: HashMap<String, Tensor> = inputs
        .iter()
        .map(|(n, d, v)| Ok((n.clone(), Tensor::from_slice(v, d.as_slice(), &Device::Cpu)?)))
        .collect::<Result<_>>()?;
    let outs = candle_onnx::simple_eval(&model, feed).map_err(exp)?;
    outs.into_iter()
        .map(|(n, t)| {
            Ok((n, (t.dims().to_vec(), t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?)))
        })
        .collect()
}

/// `max |a - b| / max(max |b|, 1e-6)`: the error relative to the reference's
/// scale, infinite on a NaN or infinity on either side
/// ([`icrl_env::evaluation::nan_safe::relative_error`]).
pub use icrl_env::evaluation::nan_safe::relative_error;

/// Writes `dir/test_data_set_0/input_{i}.pb` and `output_{j}.pb` as serialised
/// `TensorProto`s named like the graph's inputs and outputs.
pub fn write_test_data_set(dir: &Path, inputs: &Named, outputs: &Named) -> Result<()> {
    let set = dir.join("test_data_set_0");
    std::fs::create_dir_all(&set)
        .map_err(|e| Error::File { path: set.display().to_string(), reason: e.to_string() })?;
    for (prefix, list) in [("input", inputs), ("output", outputs)] {
        for (i, (name, dims, data)) in list.iter().enumerate() {
            let t = Tensor::from_slice(data, dims.as_slice(), &Device::Cpu)?;
            let proto = tensor_proto(name, &t)?;
            icrl_env::shared::io::write_atomic(
                set.join(format!("{prefix}_{i}.pb")),
                &proto.encode_to_vec(),
            )?;
        }
    }
    Ok(())
}

/// The deterministic episode every export check reads: one held-out synthetic
/// glyph in the model's environment (a one-episode batch).
pub fn reference_episode(cfg: &crate::TrainConfig) -> Result<icrl_env::Batch> {
    use rand::SeedableRng;
    let env = cfg.env().clone();
    let corpus = std::sync::Arc::new(icrl_env::Corpus::synthetic(Default::default(), env.horizon)?);
    let sampler = icrl_env::TaskSampler::new(
        corpus,
        icrl_env::Split::Test,
        icrl_env::PoolSize::All,
        11,
        env.augment.clone(),
    )?;
    let seq = icrl_env::SequenceConfig { episodes: 1, ..Default::default() };
    Ok(icrl_env::SequenceBuilder::new(sampler, env, seq)?
        .build(1, &mut rand_chacha::ChaCha8Rng::seed_from_u64(5))?)
}

/// A deterministic input for a model (a synthetic held-out sequence: the first
/// 10 tokens as the cache, the next 3 as new tokens, and its first goal image)
/// and candle's outputs for it, both in the graph's input / output order.
pub fn reference_io(
    model: &crate::model::IcrlModel,
    cfg: &crate::TrainConfig,
) -> Result<(Named, Named)> {
    let dev = Device::Cpu;
    let b = reference_episode(cfg)?;
    let (s, c, h) = (b.image_size, cfg.model.n_embd, b.horizon);
    let image = Tensor::from_slice(&b.images[..s * s], (1, 1, s, s), &dev)?;
    let dynamics = &b.dynamics[..icrl_env::DYNAMICS_DIM];
    let dynamics_t = if model.reads_dynamics() {
        Some(Tensor::from_slice(dynamics, (1, icrl_env::DYNAMICS_DIM), &dev)?)
    } else {
        None
    };
    let emb = model.encode_images(&image, dynamics_t.as_ref())?; // (1, C) or (1, P, C)
                                                                 // Episode tokens: the P image tokens, then o_1..o_H, END; features zero on the image tokens.
    let n_img = model.image_tokens();
    let t_all = n_img + h + 1;
    let mut feats = vec![0f32; t_all * icrl_env::OBS_DIM];
    feats[n_img * icrl_env::OBS_DIM..].copy_from_slice(&b.steps[..(h + 1) * icrl_env::OBS_DIM]);
    let mut is_img = vec![0f32; t_all];
    is_img[..n_img].fill(1.0);
    let emb_v: Vec<f32> = emb.flatten_all()?.to_vec1()?;
    let mut img_emb = vec![0f32; t_all * c];
    img_emb[..n_img * c].copy_from_slice(&emb_v);
    let ft = Tensor::from_vec(feats, (1, t_all, icrl_env::OBS_DIM), &dev)?;
    let it = Tensor::from_vec(is_img, (1, t_all, 1), &dev)?;
    let et = Tensor::from_vec(img_emb, (1, t_all, c), &dev)?;
    let tok = (et.broadcast_mul(&it)? + model.embed_steps(&ft)?.broadcast_mul(&(1.0 - &it)?)?)?;
    // The cache ends inside the episode's steps; with spatial tokens the new
    // tokens start after the image's.
    let (p, t) = (10 + n_img - 1, 3);
    let (_, past) = model.decode(&tok.narrow(1, 0, p)?, None, false)?;
    let (actions, present) = model.decode(&tok.narrow(1, p, t)?, Some(&past), false)?;
    let flat = |x: &Tensor| -> Result<Vec<f32>> { Ok(x.flatten_all()?.to_vec1()?) };
    // In the graph's input order: the image, the dynamics where the model
    // reads them, then the new tokens.
    let mut inputs: Named = vec![("image".into(), vec![1, 1, s, s], b.images[..s * s].to_vec())];
    if model.reads_dynamics() {
        inputs.push((
            icrl_model_file::contract::DYNAMICS.into(),
            vec![1, icrl_env::DYNAMICS_DIM],
            dynamics.to_vec(),
        ));
    }
    inputs.extend([
        ("token_features".into(), vec![1, t, icrl_env::OBS_DIM], flat(&ft.narrow(1, p, t)?)?),
        ("token_is_image".into(), vec![1, t, 1], flat(&it.narrow(1, p, t)?)?),
        ("token_image_embedding".into(), vec![1, t, c], flat(&et.narrow(1, p, t)?)?),
    ]);
    let mut outputs: Named = vec![("image_embedding".into(), emb.dims().to_vec(), emb_v)];
    for (i, ((pk, pv), (k, v))) in past.iter().zip(&present).enumerate() {
        inputs.push((format!("past_key_values.{i}.key"), pk.dims().to_vec(), flat(pk)?));
        inputs.push((format!("past_key_values.{i}.value"), pv.dims().to_vec(), flat(pv)?));
        outputs.push((format!("present.{i}.key"), k.dims().to_vec(), flat(k)?));
        outputs.push((format!("present.{i}.value"), v.dims().to_vec(), flat(v)?));
    }
    outputs.push(("actions".into(), actions.dims().to_vec(), flat(&actions)?));
    Ok((inputs, outputs))
}

/// The export check: tract and candle-onnx reproduce candle's outputs on
/// [`reference_io`] within `tol` relative error. Returns the worst error seen.
pub fn verify_export(path: &Path, inputs: &Named, want: &Named, tol: f64) -> Result<f64> {
    let tract = run_tract(path, inputs)?;
    let conx = run_candle_onnx(path, inputs)?;
    let mut worst = 0f64;
    for (name, _, data) in want {
        let t = tract
            .iter()
            .find(|(n, _, _)| n == name)
            .ok_or_else(|| Error::Export(format!("tract gave no output {name}")))?;
        let c = conx
            .get(name)
            .ok_or_else(|| Error::Export(format!("candle-onnx gave no output {name}")))?;
        for (who, got) in [("tract", &t.2), ("candle-onnx", &c.1)] {
            let e = relative_error(got, data);
            worst = worst.max(e);
            if e > tol {
                return Err(Error::Export(format!(
                    "{who} output {name} differs from candle by {e:.2e} (tolerance {tol:.0e})"
                )));
            }
        }
    }
    Ok(worst)
}
