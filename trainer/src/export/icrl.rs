//! The ICRL policy as an ONNX graph with two disconnected parts (DESIGN
//! section 7, option 2):
//!
//! - image encoder: `image (N, 1, S, S) -> image_embedding (N, C)`, or
//!   `(N, P, C)` with `encoder.spatial_tokens` (metadata `image_tokens` = P;
//!   each row is one image token) (a ceiling model, `model.dynamics_input`,
//!   also reads `dynamics (N, 6)`);
//! - decoder with cached keys and values: `token_features (B, T, 7)`,
//!   `token_is_image (B, T, 1)`, `token_image_embedding (B, T, C)`,
//!   `past_key_values.{i}.key|value (B, h, P, hd)` -> `actions (B, T, 3)`,
//!   `present.{i}.key|value (B, h, P + T, hd)`.
//!
//! A token's embedding is `is_image * image_embedding + (1 - is_image) *
//! wte(features)`; positions `P..P+T` are derived from the past length, so the
//! same graph serves one closed-loop step (T = 1) and the teacher-forced pass
//! over a whole sequence (P = 0). Initializers carry the candle parameter names.

use std::path::Path;

use candle_onnx::onnx::ModelProto;

use super::common::{
    encoder_graph, meta, model_proto, policy_metadata, to_json, write_sealed, Ctx, F,
};
use super::graph::{attr_i, attr_ints, Dim};
use crate::config::TrainConfig;
use crate::error::Result;
use crate::params::Params;

use icrl_model_file::contract::ICRL_KIND;
pub use icrl_model_file::contract::{FORMAT_NAME, FORMAT_VERSION};

use crate::model::MASK_VALUE;

/// The ONNX model of the current parameters.
pub fn icrl_model_proto(params: &Params, cfg: &TrainConfig, step: usize) -> Result<ModelProto> {
    let weights = params.tensors();
    let m = &cfg.model;
    let (c, nh) = (m.n_embd, m.n_head);
    let hd = c / nh;
    let s = cfg.env().image_size;
    let mut x = Ctx::new(&weights);

    encoder_graph(&mut x, &cfg.encoder, s, c, m.dynamics_input)?;

    // ---- decoder with KV cache
    let feats = x.g.input(
        "token_features",
        F,
        &[Dim::Named("batch"), Dim::Named("tokens"), Dim::Fixed(icrl_env::OBS_DIM)],
    );
    let is_img =
        x.g.input("token_is_image", F, &[Dim::Named("batch"), Dim::Named("tokens"), Dim::Fixed(1)]);
    let img_emb = x.g.input(
        "token_image_embedding",
        F,
        &[Dim::Named("batch"), Dim::Named("tokens"), Dim::Fixed(c)],
    );
    let past_dims = [Dim::Named("batch"), Dim::Fixed(nh), Dim::Named("past"), Dim::Fixed(hd)];
    let pasts: Vec<(String, String)> = (0..m.n_layer)
        .map(|i| {
            (
                x.g.input(&format!("past_key_values.{i}.key"), F, &past_dims),
                x.g.input(&format!("past_key_values.{i}.value"), F, &past_dims),
            )
        })
        .collect();
    let step_emb = x.linear(&feats, "wte")?; // (B, T, C)
    let one = x.g.const_f32("one", &[], &[1.0]);
    let not_img = x.g.op("Sub", &[&one, &is_img], vec![]);
    let a = x.g.op("Mul", &[&is_img, &img_emb], vec![]);
    let b = x.g.op("Mul", &[&not_img, &step_emb], vec![]);
    let tok = x.g.op("Add", &[&a, &b], vec![]);
    // positions P .. P + T
    let pshape = x.g.op("Shape", &[&pasts[0].0], vec![]);
    let i2 = x.g.const_i64("i2", &[], &[2]);
    let p = x.g.op("Gather", &[&pshape, &i2], vec![attr_i("axis", 0)]);
    let tshape = x.g.op("Shape", &[&feats], vec![]);
    let i1 = x.g.const_i64("i1", &[], &[1]);
    let t = x.g.op("Gather", &[&tshape, &i1], vec![attr_i("axis", 0)]);
    let pt = x.g.op("Add", &[&p, &t], vec![]);
    let step1 = x.g.const_i64("d1", &[], &[1]);
    let pos_ids = x.g.op("Range", &[&p, &pt, &step1], vec![]); // (T,)
    let wpe = x.p("wpe.weight")?;
    let pos = x.g.op("Gather", &[&wpe, &pos_ids], vec![attr_i("axis", 0)]); // (T, C)
    let mut hs = x.g.op("Add", &[&tok, &pos], vec![]);
    // additive causal mask (T, P + T): key j visible to query P + i when j <= P + i
    let zero = x.g.const_i64("z", &[], &[0]);
    let keys = x.g.op("Range", &[&zero, &pt, &step1], vec![]);
    let (ax0, ax1) = (x.g.const_i64("ax0", &[1], &[0]), x.g.const_i64("ax1", &[1], &[1]));
    let krow = x.g.op("Unsqueeze", &[&keys, &ax0], vec![]);
    let qcol = x.g.op("Unsqueeze", &[&pos_ids, &ax1], vec![]);
    let future = x.g.op("Greater", &[&krow, &qcol], vec![]);
    let neg = x.g.const_f32("neg", &[], &[MASK_VALUE]);
    let zf = x.g.const_f32("zf", &[], &[0.0]);
    let mask = x.g.op("Where", &[&future, &neg, &zf], vec![]);
    let scale = x.g.const_f32("scale", &[], &[1.0 / (hd as f32).sqrt()]);
    let heads_shape = x.g.const_i64("bthd", &[4], &[0, 0, nh as i64, hd as i64]);
    let merge_shape = x.g.const_i64("btc", &[3], &[0, 0, c as i64]);
    for (i, (pk, pv)) in pasts.iter().enumerate() {
        let pre = format!("h.{i}");
        let ln1 = x.layer_norm(&hs, &format!("{pre}.ln_1"))?;
        let qkv = x.linear(&ln1, &format!("{pre}.attn.c_attn"))?; // (B, T, 3C)
        let mut parts = Vec::new();
        for j in 0..3 {
            let st = x.g.const_i64("st", &[1], &[(j * c) as i64]);
            let en = x.g.const_i64("en", &[1], &[((j + 1) * c) as i64]);
            let ax = x.g.const_i64("ax", &[1], &[2]);
            let sl = x.g.op("Slice", &[&qkv, &st, &en, &ax], vec![]);
            let r = x.g.op("Reshape", &[&sl, &heads_shape], vec![]); // (B, T, h, hd)
            parts.push(x.g.op("Transpose", &[&r], vec![attr_ints("perm", &[0, 2, 1, 3])]));
            // (B, h, T, hd)
        }
        let k = x.g.op("Concat", &[pk, &parts[1]], vec![attr_i("axis", 2)]); // (B, h, P + T, hd)
        let v = x.g.op("Concat", &[pv, &parts[2]], vec![attr_i("axis", 2)]);
        x.g.output(
            &k,
            &format!("present.{i}.key"),
            F,
            &[Dim::Named("batch"), Dim::Fixed(nh), Dim::Named("past_plus_tokens"), Dim::Fixed(hd)],
        );
        x.g.output(
            &v,
            &format!("present.{i}.value"),
            F,
            &[Dim::Named("batch"), Dim::Fixed(nh), Dim::Named("past_plus_tokens"), Dim::Fixed(hd)],
        );
        let kt = x.g.op("Transpose", &[&k], vec![attr_ints("perm", &[0, 1, 3, 2])]);
        let att = x.g.op("MatMul", &[&parts[0], &kt], vec![]); // (B, h, T, P + T)
        let att = x.g.op("Mul", &[&att, &scale], vec![]);
        let att = x.g.op("Add", &[&att, &mask], vec![]);
        let att = x.g.op("Softmax", &[&att], vec![attr_i("axis", -1)]);
        let y = x.g.op("MatMul", &[&att, &v], vec![]); // (B, h, T, hd)
        let y = x.g.op("Transpose", &[&y], vec![attr_ints("perm", &[0, 2, 1, 3])]);
        let y = x.g.op("Reshape", &[&y, &merge_shape], vec![]); // (B, T, C)
        let y = x.linear(&y, &format!("{pre}.attn.c_proj"))?;
        hs = x.g.op("Add", &[&hs, &y], vec![]);
        let ln2 = x.layer_norm(&hs, &format!("{pre}.ln_2"))?;
        let f = x.linear(&ln2, &format!("{pre}.mlp.c_fc"))?;
        // exact GELU: 0.5 x (1 + erf(x / sqrt 2))
        let r2 = x.g.const_f32("rsqrt2", &[], &[std::f32::consts::FRAC_1_SQRT_2]);
        let half = x.g.const_f32("half", &[], &[0.5]);
        let u = x.g.op("Mul", &[&f, &r2], vec![]);
        let e = x.g.op("Erf", &[&u], vec![]);
        let e1 = x.g.op("Add", &[&e, &one], vec![]);
        let fe = x.g.op("Mul", &[&f, &e1], vec![]);
        let gel = x.g.op("Mul", &[&fe, &half], vec![]);
        let y = x.linear(&gel, &format!("{pre}.mlp.c_proj"))?;
        hs = x.g.op("Add", &[&hs, &y], vec![]);
    }
    let lnf = x.layer_norm(&hs, "ln_f")?;
    let head = x.linear(&lnf, "head")?;
    let actions = if m.action_bins == 0 {
        head
    } else {
        // discrete head: the expected bin centre per dimension, as IcrlModel::actions
        let n = m.action_bins;
        let binned = x.g.const_i64("binned", &[4], &[0, 0, icrl_env::ACTION_DIM as i64, n as i64]);
        let z = x.g.op("Reshape", &[&head, &binned], vec![]); // (B, T, 3, N)
        let p = x.g.op("Softmax", &[&z], vec![attr_i("axis", -1)]);
        let w = (m.bin_high - m.bin_low) / n as f32;
        let centres: Vec<f32> = (0..n).map(|i| m.bin_low + (i as f32 + 0.5) * w).collect();
        let centres = x.g.const_f32("bin_centres", &[n], &centres);
        let pc = x.g.op("Mul", &[&p, &centres], vec![]);
        let last = x.g.const_i64("bin_axis", &[1], &[3]); // candle-onnx rejects negative axes here
        x.g.op("ReduceSum", &[&pc, &last], vec![attr_i("keepdims", 0)]) // (B, T, 3)
    };
    x.g.output(
        &actions,
        "actions",
        F,
        &[Dim::Named("batch"), Dim::Named("tokens"), Dim::Fixed(icrl_env::ACTION_DIM)],
    );

    let graph = x.g.finish("icrl_policy")?;
    let mut own = vec![
        meta("episodes", cfg.data.sequence.episodes),
        meta(
            "token_order",
            "per episode: IMG (image_tokens of them), o_1..o_H, END; step tokens o_t predict a_t",
        ),
        meta("image_tokens", cfg.encoder.image_tokens(s)),
        meta("n_layer", m.n_layer),
        meta("n_head", nh),
        meta("n_embd", c),
        meta("head_dim", hd),
        meta("block_size", m.block_size),
        meta(
            "action_head",
            if m.action_bins == 0 {
                "linear".to_string()
            } else {
                format!(
                    "discrete-{} expected-centre [{}, {}]",
                    m.action_bins, m.bin_low, m.bin_high
                )
            },
        ),
        meta("pairing", to_json(&cfg.data.sequence.pairing)?.trim_matches('"')),
        meta("dynamics_input", m.dynamics_input),
    ];
    // The learned exploration: a deviation per attempt, beside the graph's mean action.
    if let Some(log_scale) = weights.get(crate::explore::SCALE_PARAM) {
        let scales: Vec<f32> = log_scale.exp()?.to_vec1()?;
        own.push(meta(icrl_model_file::contract::ATTEMPT_SCALES, to_json(&scales)?));
    }
    let metadata_props = policy_metadata(cfg, ICRL_KIND, step, own)?;
    Ok(model_proto(
        graph,
        metadata_props,
        "ICRL policy for the Omniglot stroke environment; see docs/onnx-contract.md",
    ))
}

/// Writes the policy as `path` (atomically).
pub fn export_onnx(params: &Params, cfg: &TrainConfig, step: usize, path: &Path) -> Result<()> {
    write_sealed(&icrl_model_proto(params, cfg, step)?, path)
}
