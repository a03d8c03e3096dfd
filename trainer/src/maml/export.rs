//! The MAML policy as one ONNX file of four disconnected parts (documented in
//! docs/onnx-contract.md):
//!
//! - encoder: `image (N, 1, S, S) -> image_embedding (N, E)`;
//! - meta-learned starting point: no inputs -> `meta.mlp.{l}.weight|bias`,
//!   `meta.inner_lr (1)` (the initializers `mlp.*` and `exp(maml.log_inner_lr)`);
//! - policy: `embedding (R, E)`, `history (R, 16)` and the weights being adapted,
//!   `params.mlp.{l}.weight (in, out)`, `params.mlp.{l}.bias (out)` ->
//!   `actions (R, 3)`;
//! - adaptation step: the same inputs plus `targets (R, 3)` and `inner_lr (1)`
//!   -> `loss` (scalar MSE before the step) and `adapted.mlp.{l}.*`, one
//!   gradient step, with the MSE gradient written out as graph operations
//!   (MatMul, ReduceSum, Where on the ReLU masks) exactly as `maml::mlp` does.

use std::path::Path;

use candle_onnx::onnx::ModelProto;

use super::model::{layer_widths, weight_names};
use crate::config::TrainConfig;
use crate::error::Result;
use crate::export::common::{
    encoder_graph, meta, model_proto, policy_metadata, to_json, write_sealed, Ctx, F,
};
use crate::export::graph::{attr_i, attr_ints, Dim};
use crate::params::Params;

/// `metadata_props["kind"]` of a MAML policy.
pub const KIND: &str = icrl_model_file::contract::MAML_KIND;

/// The ONNX model of the current parameters.
pub fn maml_model_proto(params: &Params, cfg: &TrainConfig, step: usize) -> Result<ModelProto> {
    let weights = params.tensors();
    let q = &cfg.maml;
    let widths = layer_widths(q);
    let layers = widths.len() - 1;
    let (s, e, hd) = (cfg.env().image_size, q.embed_dim, icrl_env::HISTORY_DIM);
    let mut x = Ctx::new(&weights);

    encoder_graph(&mut x, &cfg.encoder, s, e, false)?;
    let rows = Dim::Named("rows");
    let emb = x.g.input("embedding", F, &[rows.clone(), Dim::Fixed(e)]);
    let hist = x.g.input("history", F, &[rows.clone(), Dim::Fixed(hd)]);
    let targets = x.g.input("targets", F, &[rows.clone(), Dim::Fixed(icrl_env::ACTION_DIM)]);
    let lr = x.g.input("inner_lr", F, &[Dim::Fixed(1)]);
    let names = weight_names(q);
    let mut ws = Vec::new();
    for (i, n) in names.iter().enumerate() {
        let l = i / 2;
        let dims = if i % 2 == 0 {
            vec![Dim::Fixed(widths[l]), Dim::Fixed(widths[l + 1])]
        } else {
            vec![Dim::Fixed(widths[l + 1])]
        };
        ws.push(x.g.input(&format!("params.{n}"), F, &dims));
    }

    // ---- the meta-learned starting point
    for (i, n) in names.iter().enumerate() {
        let p = x.p(n)?;
        let id = x.g.op("Identity", &[&p], vec![]);
        let l = i / 2;
        let dims = if i % 2 == 0 {
            vec![Dim::Fixed(widths[l]), Dim::Fixed(widths[l + 1])]
        } else {
            vec![Dim::Fixed(widths[l + 1])]
        };
        x.g.output(&id, &format!("meta.{n}"), F, &dims);
    }
    let log_lr = x.p("maml.log_inner_lr")?;
    let meta_lr = x.g.op("Exp", &[&log_lr], vec![]);
    x.g.output(&meta_lr, "meta.inner_lr", F, &[Dim::Fixed(1)]);

    // ---- policy: the MLP forward pass
    let mut h = x.g.op("Concat", &[&emb, &hist], vec![attr_i("axis", 1)]);
    let (mut inputs, mut pre) = (Vec::new(), Vec::new());
    for l in 0..layers {
        let m = x.g.op("MatMul", &[&h, &ws[2 * l]], vec![]);
        let z = x.g.op("Add", &[&m, &ws[2 * l + 1]], vec![]);
        inputs.push(h.clone());
        if l + 1 == layers {
            h = z;
        } else {
            h = x.g.op("Relu", &[&z], vec![]);
            pre.push(z);
        }
    }
    x.g.output(&h, "actions", F, &[rows.clone(), Dim::Fixed(icrl_env::ACTION_DIM)]);

    // ---- adaptation: loss, hand-written gradient, one step
    let diff = x.g.op("Sub", &[&h, &targets], vec![]);
    let sq = x.g.op("Mul", &[&diff, &diff], vec![]);
    let loss = x.g.op("ReduceMean", &[&sq], vec![attr_i("keepdims", 0)]);
    x.g.output(&loss, "loss", F, &[]);
    let size = x.g.op("Size", &[&diff], vec![]);
    let n = x.g.op("Cast", &[&size], vec![attr_i("to", F as i64)]);
    let two = x.g.const_f32("two", &[], &[2.0]);
    let scale = x.g.op("Div", &[&two, &n], vec![]);
    let mut d = x.g.op("Mul", &[&diff, &scale], vec![]); // dL/dz of the last layer
    let axis0 = x.g.const_i64("axis0", &[1], &[0]);
    let zero = x.g.const_f32("zero", &[], &[0.0]);
    let mut adapted = vec![String::new(); names.len()];
    for l in (0..layers).rev() {
        let ht = x.g.op("Transpose", &[&inputs[l]], vec![attr_ints("perm", &[1, 0])]);
        let dw = x.g.op("MatMul", &[&ht, &d], vec![]);
        let db = x.g.op("ReduceSum", &[&d, &axis0], vec![attr_i("keepdims", 0)]);
        for (j, g) in [(2 * l, dw), (2 * l + 1, db)] {
            let step = x.g.op("Mul", &[&g, &lr], vec![]);
            adapted[j] = x.g.op("Sub", &[&ws[j], &step], vec![]);
        }
        if l > 0 {
            let wt = x.g.op("Transpose", &[&ws[2 * l]], vec![attr_ints("perm", &[1, 0])]);
            let dh = x.g.op("MatMul", &[&d, &wt], vec![]);
            let active = x.g.op("Greater", &[&pre[l - 1], &zero], vec![]);
            d = x.g.op("Where", &[&active, &dh, &zero], vec![]);
        }
    }
    for (i, n) in names.iter().enumerate() {
        let l = i / 2;
        let dims = if i % 2 == 0 {
            vec![Dim::Fixed(widths[l]), Dim::Fixed(widths[l + 1])]
        } else {
            vec![Dim::Fixed(widths[l + 1])]
        };
        x.g.output(&adapted[i], &format!("adapted.{n}"), F, &dims);
    }

    let graph = x.g.finish("maml_policy")?;
    let lr0 = weights
        .get("maml.log_inner_lr")
        .map(|t| t.flatten_all().and_then(|t| t.to_vec1::<f32>()))
        .transpose()?
        .map_or(q.inner_lr, |v| (v[0] as f64).exp());
    let own = vec![
        meta("history_layout", to_json(&icrl_env::policies::maml_history::history_layout())?),
        meta("embed_dim", e),
        meta("mlp_widths", to_json(&widths)?),
        meta("inner_lr", lr0),
        meta("adapt_steps", q.eval_adapt_steps),
        meta("first_order", q.first_order),
    ];
    let metadata_props = policy_metadata(cfg, KIND, step, own)?;
    Ok(model_proto(graph, metadata_props, "MAML policy and its adaptation step for the Omniglot stroke environment; see docs/onnx-contract.md"))
}

/// Writes the policy as `path` (atomically).
pub fn export_onnx(params: &Params, cfg: &TrainConfig, step: usize, path: &Path) -> Result<()> {
    write_sealed(&maml_model_proto(params, cfg, step)?, path)
}

/// A deterministic input (a synthetic held-out episode: its goal image, its 50
/// rows of history and executed actions, the meta-learned weights and alpha)
/// and the expected outputs, in the graph's input / output order. The adapted
/// weights come from candle's autograd (`backward` of the MSE), not from the
/// hand-written gradient, so the check covers the exported gradient graph.
pub fn reference_io(
    model: &super::MamlModel,
    cfg: &TrainConfig,
) -> Result<(crate::export::verify::Named, crate::export::verify::Named)> {
    use candle_core::{Device, Tensor, Var};
    let dev = Device::Cpu;
    let b = crate::export::verify::reference_episode(cfg)?;
    let mb = super::MetaBatch::new(&b, &dev)?;
    let (s, h) = (b.image_size, b.horizon);
    let q = &cfg.maml;
    let emb = model.encoder.forward(&mb.images)?; // (1, E)
    let emb_rows = emb.broadcast_as((h, q.embed_dim))?.contiguous()?;
    let hist = mb.history.reshape((h, icrl_env::HISTORY_DIM))?;
    let y = mb.executed.reshape((h, icrl_env::ACTION_DIM))?;
    let lr = model.inner_lr()?.detach();
    let vars: Vec<Var> = model
        .weights
        .iter()
        .map(|w| Var::from_tensor(&w.detach()))
        .collect::<candle_core::Result<_>>()?;
    let ws: Vec<Tensor> = vars
        .iter()
        .map(|v| if v.rank() == 1 { v.unsqueeze(0) } else { Ok(v.as_tensor().clone()) })
        .collect::<candle_core::Result<_>>()?;
    let ws: Vec<Tensor> = ws.iter().map(|w| w.unsqueeze(0)).collect::<candle_core::Result<_>>()?;
    let x = Tensor::cat(&[&emb_rows, &hist], 1)?.unsqueeze(0)?; // (1, H, E + 16)
    let out = super::mlp::forward(&ws, &x)?.out;
    let loss = super::mlp::mse(&out, &y.unsqueeze(0)?)?.sum_all()?;
    let grads = loss.backward()?;
    let flat = |t: &Tensor| -> Result<Vec<f32>> { Ok(t.flatten_all()?.to_vec1()?) };
    let lr_v: f32 = lr.to_scalar()?;
    let names = weight_names(q);
    let mut inputs: crate::export::verify::Named = vec![
        ("image".into(), vec![1, 1, s, s], b.images[..s * s].to_vec()),
        ("embedding".into(), vec![h, q.embed_dim], flat(&emb_rows)?),
        ("history".into(), vec![h, icrl_env::HISTORY_DIM], flat(&hist)?),
        ("targets".into(), vec![h, icrl_env::ACTION_DIM], flat(&y)?),
        ("inner_lr".into(), vec![1], vec![lr_v]),
    ];
    let mut outputs: crate::export::verify::Named =
        vec![("image_embedding".into(), vec![1, q.embed_dim], flat(&emb)?)];
    for (n, v) in names.iter().zip(&vars) {
        inputs.push((format!("params.{n}"), v.dims().to_vec(), flat(v.as_tensor())?));
        outputs.push((format!("meta.{n}"), v.dims().to_vec(), flat(v.as_tensor())?));
    }
    outputs.push(("meta.inner_lr".into(), vec![1], vec![lr_v]));
    outputs.push(("actions".into(), vec![h, icrl_env::ACTION_DIM], flat(&out)?));
    outputs.push(("loss".into(), vec![], vec![loss.to_scalar::<f32>()?]));
    for (n, v) in names.iter().zip(&vars) {
        let g = grads
            .get(v.as_tensor())
            .ok_or_else(|| crate::Error::Export(format!("no gradient for {n}")))?;
        let updated = (v.as_tensor() - (g * lr_v as f64)?)?;
        outputs.push((format!("adapted.{n}"), v.dims().to_vec(), flat(&updated)?));
    }
    Ok((inputs, outputs))
}
