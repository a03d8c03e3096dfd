//! What the exported graphs share: parameters as named initializers, linear
//! layers, layer norm, convolutions, the goal-image encoder, metadata and the
//! model wrapper.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::Tensor;
use candle_onnx::onnx::{
    tensor_proto::DataType, GraphProto, ModelProto, OperatorSetIdProto, StringStringEntryProto,
};

use icrl_model_file::contract::{ACTION_LAYOUT, FORMAT_NAME, FORMAT_VERSION};
use prost::Message;

use super::graph::{attr_i, attr_ints, Dim, GraphBuilder};
use crate::config::{EncoderConfig, TrainConfig};
use crate::error::{Error, Result};

/// The ONNX opset the graphs use.
pub const OPSET: i64 = 17;

pub(crate) const F: DataType = DataType::Float;

/// A graph under construction with the parameters it may read.
pub(crate) struct Ctx<'a> {
    pub g: GraphBuilder,
    pub w: &'a BTreeMap<String, Tensor>,
}

impl<'a> Ctx<'a> {
    pub fn new(w: &'a BTreeMap<String, Tensor>) -> Self {
        Ctx { g: GraphBuilder::default(), w }
    }

    pub fn p(&mut self, name: &str) -> Result<String> {
        let t = self
            .w
            .get(name)
            .ok_or_else(|| Error::Export(format!("missing parameter {name}")))?
            .clone();
        self.g.param(name, &t)
    }

    /// `x @ W^T + b` for a candle Linear named `prefix` (W stored as (out, in)).
    pub fn linear(&mut self, x: &str, prefix: &str) -> Result<String> {
        let w = self.p(&format!("{prefix}.weight"))?;
        let b = self.p(&format!("{prefix}.bias"))?;
        let wt = self.g.op("Transpose", &[&w], vec![attr_ints("perm", &[1, 0])]);
        let y = self.g.op("MatMul", &[x, &wt], vec![]);
        Ok(self.g.op("Add", &[&y, &b], vec![]))
    }

    /// Layer norm over the last axis from primitive ops (eps 1e-5).
    pub fn layer_norm(&mut self, x: &str, prefix: &str) -> Result<String> {
        let w = self.p(&format!("{prefix}.weight"))?;
        let b = self.p(&format!("{prefix}.bias"))?;
        let mean =
            self.g.op("ReduceMean", &[x], vec![attr_ints("axes", &[-1]), attr_i("keepdims", 1)]);
        let xc = self.g.op("Sub", &[x, &mean], vec![]);
        let sq = self.g.op("Mul", &[&xc, &xc], vec![]);
        let var =
            self.g.op("ReduceMean", &[&sq], vec![attr_ints("axes", &[-1]), attr_i("keepdims", 1)]);
        let eps = self.g.const_f32("eps", &[], &[1e-5]);
        let ve = self.g.op("Add", &[&var, &eps], vec![]);
        let sd = self.g.op("Sqrt", &[&ve], vec![]);
        let xn = self.g.op("Div", &[&xc, &sd], vec![]);
        let y = self.g.op("Mul", &[&xn, &w], vec![]);
        Ok(self.g.op("Add", &[&y, &b], vec![]))
    }

    pub fn conv(&mut self, x: &str, prefix: &str, stride: i64) -> Result<String> {
        let w = self.p(&format!("{prefix}.weight"))?;
        let b = self.p(&format!("{prefix}.bias"))?;
        Ok(self.g.op(
            "Conv",
            &[x, &w, &b],
            vec![
                attr_ints("kernel_shape", &[3, 3]),
                attr_ints("pads", &[1, 1, 1, 1]),
                attr_ints("strides", &[stride, stride]),
                attr_ints("dilations", &[1, 1]),
            ],
        ))
    }
}

/// Adds the goal-image encoder: input `image (N, 1, S, S)`, output
/// `image_embedding (N, C)`, parameters under `enc.`. With `dynamics`, the
/// input `dynamics (N, DYNAMICS_DIM)` projected by `dyn.` is added to the
/// embedding (the ceiling models of `model.dynamics_input`).
pub(crate) fn encoder_graph(
    x: &mut Ctx,
    cfg: &EncoderConfig,
    s: usize,
    c: usize,
    dynamics: bool,
) -> Result<String> {
    // ---- image encoder: image (N, 1, S, S) -> image_embedding (N, C), or (N, P, C) with spatial tokens
    let image = x.g.input(
        "image",
        F,
        &[Dim::Named("n_images"), Dim::Fixed(1), Dim::Fixed(s), Dim::Fixed(s)],
    );
    let mut h = image.clone();
    if cfg.coord_channels {
        let coords = crate::encoder::coord_channels(s, &candle_core::Device::Cpu)?;
        let coords = x.g.param("enc.coords", &coords)?; // (1, 2, S, S), a constant
        let shape = x.g.op("Shape", &[&image], vec![]);
        let (s0, s1) = (x.g.const_i64("s0", &[1], &[0]), x.g.const_i64("s1", &[1], &[1]));
        let n = x.g.op("Slice", &[&shape, &s0, &s1], vec![]);
        let rest = x.g.const_i64("rest", &[3], &[2, s as i64, s as i64]);
        let target = x.g.op("Concat", &[&n, &rest], vec![attr_i("axis", 0)]);
        let ce = x.g.op("Expand", &[&coords, &target], vec![]);
        h = x.g.op("Concat", &[&image, &ce], vec![attr_i("axis", 1)]);
    }
    h = x.conv(&h, "enc.stem", 1)?;
    h = x.g.op("Relu", &[&h], vec![]);
    for (si, &nb) in cfg.blocks_per_stage.iter().enumerate() {
        h = x.conv(&h, &format!("enc.stages.{si}.down"), 2)?;
        h = x.g.op("Relu", &[&h], vec![]);
        for b in 0..nb {
            let pre = format!("enc.stages.{si}.blocks.{b}");
            let y = x.conv(&h, &format!("{pre}.conv1"), 1)?;
            let y = x.g.op("Relu", &[&y], vec![]);
            let y = x.conv(&y, &format!("{pre}.conv2"), 1)?;
            let sum = x.g.op("Add", &[&h, &y], vec![]);
            h = x.g.op("Relu", &[&sum], vec![]);
        }
    }
    let cells = cfg.image_tokens(s);
    let mut emb = if cfg.spatial_tokens {
        // (N, C_map, side, side) -> (N, C_map, P) -> (N, P, C_map): one token per cell, row-major
        let map_channels = *cfg.stage_channels.last().unwrap_or(&cfg.stem_channels) as i64;
        let shape = x.g.const_i64("cells_shape", &[3], &[0, map_channels, cells as i64]);
        let r = x.g.op("Reshape", &[&h, &shape], vec![]);
        let t = x.g.op("Transpose", &[&r], vec![attr_ints("perm", &[0, 2, 1])]);
        let projected = x.linear(&t, "enc.proj")?;
        let cell = x.p("enc.cell.weight")?; // (P, C)
        x.g.op("Add", &[&projected, &cell], vec![])
    } else {
        let flat = x.g.op("Flatten", &[&h], vec![attr_i("axis", 1)]);
        x.linear(&flat, "enc.proj")?
    };
    if dynamics {
        let d = x.g.input(
            icrl_model_file::contract::DYNAMICS,
            F,
            &[Dim::Named("n_images"), Dim::Fixed(icrl_env::DYNAMICS_DIM)],
        );
        let mut projected = x.linear(&d, "dyn")?;
        if cfg.spatial_tokens {
            let ax = x.g.const_i64("cells_axis", &[1], &[1]);
            projected = x.g.op("Unsqueeze", &[&projected, &ax], vec![]);
        }
        emb = x.g.op("Add", &[&emb, &projected], vec![]);
    }
    let dims: Vec<Dim> = if cfg.spatial_tokens {
        vec![Dim::Named("n_images"), Dim::Fixed(cells), Dim::Fixed(c)]
    } else {
        vec![Dim::Named("n_images"), Dim::Fixed(c)]
    };
    x.g.output(&emb, "image_embedding", F, &dims);

    Ok(emb)
}

/// A metadata entry.
pub(crate) fn meta(k: &str, v: impl ToString) -> StringStringEntryProto {
    StringStringEntryProto { key: k.to_string(), value: v.to_string() }
}

/// The metadata of a policy of `kind` (the contract in
/// [`icrl_model_file::contract`]): what every kind carries first, then the kind's own
/// entries, then the provenance (data, seed, step, name and configuration).
pub(crate) fn policy_metadata(
    cfg: &TrainConfig,
    kind: &str,
    step: usize,
    own: Vec<StringStringEntryProto>,
) -> Result<Vec<StringStringEntryProto>> {
    let env = cfg.env();
    let mut out = vec![
        meta("format", FORMAT_NAME),
        meta("format_version", FORMAT_VERSION),
        meta("kind", kind),
        meta("horizon", env.horizon),
        meta("image_size", env.image_size),
        meta("obs_layout", to_json(&icrl_env::OBS_LAYOUT)?),
        meta("action_layout", to_json(&ACTION_LAYOUT)?),
    ];
    out.extend(own);
    out.extend([
        meta("source", to_json(&cfg.data.corpus.source)?.trim_matches('"')),
        meta("n_tasks", cfg.data.n),
        meta("seed", cfg.seed),
        meta("step", step),
        meta("name", &cfg.name),
        meta("config", to_json(cfg)?),
    ]);
    Ok(out)
}

/// A metadata value as JSON.
pub(crate) fn to_json<T: serde::Serialize + ?Sized>(v: &T) -> Result<String> {
    serde_json::to_string(v).map_err(|e| Error::Export(e.to_string()))
}

/// Writes `proto` to `path` sealed with its digest ([`icrl_model_file::integrity`]),
/// atomically.
pub(crate) fn write_sealed(proto: &ModelProto, path: &Path) -> Result<()> {
    let sealed = icrl_model_file::integrity::seal(&proto.encode_to_vec())
        .map_err(|e| Error::Export(format!("sealing {}: {e}", path.display())))?;
    icrl_env::shared::io::write_atomic(path, &sealed)?;
    Ok(())
}

/// Wraps a graph as a model of [`OPSET`] with its metadata.
pub(crate) fn model_proto(
    graph: GraphProto,
    metadata_props: Vec<StringStringEntryProto>,
    doc: &str,
) -> ModelProto {
    ModelProto {
        ir_version: 8,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: OPSET }],
        producer_name: "icrl-trainer".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: doc.into(),
        graph: Some(graph),
        metadata_props,
        ..Default::default()
    }
}
