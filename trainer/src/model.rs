//! The ICRL policy: a GPT-2 style decoder over the token stream
//! `[IMG_1, o_1..o_H, END_1, IMG_2, ..., END_K]`, with the goal-image encoder for
//! IMG tokens, a linear step projection (`wte`) for step and END tokens, learned
//! positions (`wpe`), pre-LayerNorm blocks, a GELU MLP, causal self-attention and
//! a linear action head (MSE).
//!
//! Parameter names follow GPT-2 (`wte`, `wpe`, `h.{i}.ln_1`, `h.{i}.attn.c_attn`,
//! `h.{i}.attn.c_proj`, `h.{i}.ln_2`, `h.{i}.mlp.c_fc`, `h.{i}.mlp.c_proj`,
//! `ln_f`, `head`), the encoder's live under `enc.`; the ONNX initializers use the
//! same names.

use candle_core::{DType, Device, Module, Result, Tensor, D};
use candle_nn::{Init, VarBuilder};
use icrl_env::{ACTION_DIM, OBS_DIM};

use crate::config::{EncoderConfig, GptConfig};

/// The additive mask value for future positions (the exported graph uses it too).
pub const MASK_VALUE: f32 = -1e9;
use crate::encoder::ImageEncoder;
use crate::kernels::attention::causal_attention;
use crate::ops::{fused_on, gelu, softmax_last, LayerNorm, Linear};

/// Cached keys and values per layer, each `(B, n_head, past, head_dim)`.
pub type KvCache = Vec<(Tensor, Tensor)>;

/// How one decoder pass runs. The three paths compute the same function
/// (trainer/tests/fused_against_plain.rs holds them to it); the choice between
/// them is made here and nowhere else in the model, from whether the fused
/// kernels run on this input at all ([`fused_on`]: on, and a CPU tensor) and
/// from what the pass needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// Each block as one op ([`crate::kernels::block`]): a teacher-forced pass
    /// from no past, with no cache wanted and dropout inactive (the block op
    /// neither returns keys and values nor draws masks).
    FusedBlocks,
    /// Layer by layer, the full-sequence causal attention as one op
    /// ([`causal_attention`]); the keys and values still feed the cache.
    FusedAttention,
    /// Layer by layer, attention as composite candle ops: extending a cache
    /// (the incremental rollout step), or the fused kernels off or not
    /// available on the device.
    Composite,
}

impl Pass {
    fn choose(x: &Tensor, past: Option<&KvCache>, want_cache: bool, dropout: bool) -> Self {
        let extends_cache = past.is_some_and(|c| !c.is_empty());
        if !fused_on(x) || extends_cache {
            Pass::Composite
        } else if past.is_none() && !want_cache && !dropout {
            Pass::FusedBlocks
        } else {
            Pass::FusedAttention
        }
    }
}

fn linear(cin: usize, cout: usize, stdev: f64, vb: VarBuilder) -> Result<Linear> {
    let w = vb.get_with_hints((cout, cin), "weight", Init::Randn { mean: 0.0, stdev })?;
    let b = vb.get_with_hints(cout, "bias", Init::Const(0.0))?;
    Ok(Linear::new(w, Some(b)))
}

struct Attention {
    c_attn: Linear,
    c_proj: Linear,
    n_head: usize,
    head_dim: usize,
}

impl Attention {
    fn new(cfg: &GptConfig, vb: VarBuilder) -> Result<Self> {
        let c = cfg.n_embd;
        let proj_std = 0.02 / (2.0 * cfg.n_layer as f64).sqrt();
        Ok(Self {
            c_attn: linear(c, 3 * c, 0.02, vb.pp("c_attn"))?,
            c_proj: linear(c, c, proj_std, vb.pp("c_proj"))?,
            n_head: cfg.n_head,
            head_dim: c / cfg.n_head,
        })
    }

    /// With `fused` (the [`Pass::FusedAttention`] pass, no `past`) the
    /// attention runs as one op; else as candle's composite ops.
    ///
    /// # Shapes
    /// `x: (B, T, C)`, `mask: (T, P + T)` additive, `past: (B, h, P, hd)` twice
    /// -> `(B, T, C)` and the new `(B, h, P + T, hd)` keys and values.
    fn forward(
        &self,
        x: &Tensor,
        mask: &Tensor,
        past: Option<&(Tensor, Tensor)>,
        fused: bool,
    ) -> Result<(Tensor, (Tensor, Tensor))> {
        let (b, t, c) = x.dims3()?;
        let qkv = self.c_attn.forward(x)?; // (B, T, 3C)
        let split = |i: usize| -> Result<Tensor> {
            qkv.narrow(D::Minus1, i * c, c)?
                .reshape((b, t, self.n_head, self.head_dim))?
                .transpose(1, 2)?
                .contiguous()
        }; // (B, h, T, hd)
        if fused && past.is_none() {
            // Full sequence: the fused causal attention (the mask is causal by
            // construction here, P = 0); keys and values still feed the cache.
            let y = causal_attention(&qkv, self.n_head)?;
            return Ok((self.c_proj.forward(&y)?, (split(1)?, split(2)?)));
        }
        let (q, mut k, mut v) = (split(0)?, split(1)?, split(2)?);
        if let Some((pk, pv)) = past {
            k = Tensor::cat(&[pk, &k], 2)?; // (B, h, P + T, hd)
            v = Tensor::cat(&[pv, &v], 2)?;
        }
        let scale = 1.0 / (self.head_dim as f64).sqrt();
        let att = (q.matmul(&k.t()?)? * scale)?.broadcast_add(mask)?; // (B, h, T, P + T)
        let att = softmax_last(&att)?;
        let y = att.matmul(&v)?; // (B, h, T, hd)
        let y = y.transpose(1, 2)?.reshape((b, t, c))?; // (B, T, C)
        Ok((self.c_proj.forward(&y)?, (k, v)))
    }
}

struct Mlp {
    c_fc: Linear,
    c_proj: Linear,
}

impl Mlp {
    fn new(cfg: &GptConfig, vb: VarBuilder) -> Result<Self> {
        let c = cfg.n_embd;
        let proj_std = 0.02 / (2.0 * cfg.n_layer as f64).sqrt();
        Ok(Self {
            c_fc: linear(c, 4 * c, 0.02, vb.pp("c_fc"))?,
            c_proj: linear(4 * c, c, proj_std, vb.pp("c_proj"))?,
        })
    }

    /// # Shapes
    /// `(B, T, C) -> (B, T, C)`
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.c_proj.forward(&gelu(&self.c_fc.forward(x)?)?)
    }
}

struct Block {
    ln_1: LayerNorm,
    attn: Attention,
    ln_2: LayerNorm,
    mlp: Mlp,
}

impl Block {
    fn new(cfg: &GptConfig, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            ln_1: LayerNorm::new(cfg.n_embd, vb.pp("ln_1"))?,
            attn: Attention::new(cfg, vb.pp("attn"))?,
            ln_2: LayerNorm::new(cfg.n_embd, vb.pp("ln_2"))?,
            mlp: Mlp::new(cfg, vb.pp("mlp"))?,
        })
    }

    /// The block as one op ([`crate::kernels::block`]): its parameters packed in
    /// [`crate::kernels::block::Layout`] order.
    fn forward_fused(&self, x: &Tensor) -> Result<Tensor> {
        let (w1, b1, eps) = self.ln_1.parts();
        let (w2, b2, _) = self.ln_2.parts();
        let mut parts = vec![w1.clone(), b1.clone()];
        for lin in [&self.attn.c_attn, &self.attn.c_proj] {
            let (w, b) = lin.parts();
            parts.push(w.flatten_all()?);
            parts.extend(b.cloned());
        }
        parts.extend([w2.clone(), b2.clone()]);
        for lin in [&self.mlp.c_fc, &self.mlp.c_proj] {
            let (w, b) = lin.parts();
            parts.push(w.flatten_all()?);
            parts.extend(b.cloned());
        }
        crate::kernels::block::block(x, &Tensor::cat(&parts, 0)?, self.attn.n_head, eps)
    }
}

/// The ICRL policy model.
/// One transformer block's layers, borrowed ([`IcrlModel::decoder_layers`]).
pub(crate) struct BlockLayers<'a> {
    pub ln_1: &'a LayerNorm,
    pub c_attn: &'a Linear,
    pub attn_proj: &'a Linear,
    pub ln_2: &'a LayerNorm,
    pub c_fc: &'a Linear,
    pub mlp_proj: &'a Linear,
}

/// The decoder's layers, borrowed ([`IcrlModel::decoder_layers`]).
pub(crate) struct DecoderLayers<'a> {
    pub wte: &'a Linear,
    pub wpe: &'a Tensor,
    pub blocks: Vec<BlockLayers<'a>>,
    pub ln_f: &'a LayerNorm,
    pub head: &'a Linear,
    pub n_head: usize,
    pub n_embd: usize,
}

pub struct IcrlModel {
    cfg: GptConfig,
    wte: Linear,
    wpe: Tensor,
    h: Vec<Block>,
    ln_f: LayerNorm,
    head: Linear,
    enc: ImageEncoder,
    /// The projection of the true dynamics onto the image token
    /// (`dynamics_input` models only).
    dyn_proj: Option<Linear>,
    image_size: usize,
    /// Dropout's random state: the seed of the current draw and the number of
    /// masks drawn from it (see [`IcrlModel::set_dropout_draw`]).
    dropout_state: std::sync::Mutex<(u64, u64)>,
}

impl IcrlModel {
    /// Builds the model; checks `n_embd % n_head == 0`.
    pub fn new(
        cfg: &GptConfig,
        enc: &EncoderConfig,
        image_size: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        if !cfg.n_embd.is_multiple_of(cfg.n_head) {
            candle_core::bail!("n_embd {} is not divisible by n_head {}", cfg.n_embd, cfg.n_head);
        }
        let c = cfg.n_embd;
        Ok(Self {
            cfg: cfg.clone(),
            wte: linear(OBS_DIM, c, 0.02, vb.pp("wte"))?,
            wpe: vb.get_with_hints(
                (cfg.block_size, c),
                "wpe.weight",
                Init::Randn { mean: 0.0, stdev: 0.01 },
            )?,
            h: (0..cfg.n_layer)
                .map(|i| Block::new(cfg, vb.pp(format!("h.{i}"))))
                .collect::<Result<_>>()?,
            ln_f: LayerNorm::new(c, vb.pp("ln_f"))?,
            head: linear(c, ACTION_DIM * cfg.action_bins.max(1), 0.02, vb.pp("head"))?,
            enc: ImageEncoder::new(enc, image_size, c, vb.pp("enc"))?,
            dyn_proj: if cfg.dynamics_input {
                Some(linear(icrl_env::DYNAMICS_DIM, c, 0.02, vb.pp("dyn"))?)
            } else {
                None
            },
            image_size,
            dropout_state: std::sync::Mutex::new((0, 0)),
        })
    }

    /// The decoder configuration.
    pub fn config(&self) -> &GptConfig {
        &self.cfg
    }

    /// The goal-image side S.
    pub fn image_size(&self) -> usize {
        self.image_size
    }

    /// The device its parameters live on.
    pub fn device(&self) -> &Device {
        self.wpe.device()
    }

    /// The encoder.
    pub fn encoder(&self) -> &ImageEncoder {
        &self.enc
    }

    /// Image tokens per episode: 1, or the encoder's cells with
    /// `encoder.spatial_tokens`.
    pub fn image_tokens(&self) -> usize {
        self.enc.tokens()
    }

    /// Whether the model reads the true dynamics (`dynamics_input`).
    pub fn reads_dynamics(&self) -> bool {
        self.dyn_proj.is_some()
    }

    /// The image tokens' embeddings: the encoder's output, plus the projected
    /// true dynamics for a model that reads them (then `dynamics` is required;
    /// other models ignore it).
    ///
    /// # Shapes
    /// `images: (N, 1, S, S)`, `dynamics: (N, DYNAMICS_DIM) -> (N, C)`, or
    /// `(N, P, C)` with `encoder.spatial_tokens` ([`Self::image_tokens`] = P;
    /// the dynamics added to each)
    pub fn encode_images(&self, images: &Tensor, dynamics: Option<&Tensor>) -> Result<Tensor> {
        let emb = self.enc.forward(images)?;
        match (&self.dyn_proj, dynamics) {
            (None, _) => Ok(emb),
            (Some(proj), Some(d)) if emb.rank() == 3 => emb.broadcast_add(&proj.forward(d)?.unsqueeze(1)?),
            (Some(proj), Some(d)) => emb + proj.forward(d)?,
            (Some(_), None) => candle_core::bail!("this model reads the true dynamics (model.dynamics_input): pass them with the images"),
        }
    }

    /// # Shapes
    /// `features: (.., OBS_DIM) -> (.., C)`
    pub fn embed_steps(&self, features: &Tensor) -> Result<Tensor> {
        self.wte.forward(features)
    }

    /// Runs the decoder on token embeddings that follow `past` cached tokens.
    /// Returns the actions and the updated cache.
    ///
    /// # Shapes
    /// `x: (B, T, C)` (without positions), cache `(B, h, P, hd)` per layer ->
    /// `(B, T, ACTION_DIM)`, cache `(B, h, P + T, hd)`.
    pub fn decode(
        &self,
        x: &Tensor,
        past: Option<&KvCache>,
        train: bool,
    ) -> Result<(Tensor, KvCache)> {
        let (raw, cache) = self.decode_head(x, past, train)?;
        Ok((self.actions(&raw)?, cache))
    }

    /// As [`Self::decode`], but returns the head's raw output: the actions
    /// themselves for the linear head, the bin logits `(B, T, ACTION_DIM * N)`
    /// (dimension-major) for the discrete one.
    pub fn decode_head(
        &self,
        x: &Tensor,
        past: Option<&KvCache>,
        train: bool,
    ) -> Result<(Tensor, KvCache)> {
        self.decode_head_with(x, past, train, true)
    }

    /// The full-sequence pass without a cache (teacher forcing): as
    /// [`Self::decode_head`] from no past, the head's raw output only.
    ///
    /// # Shapes
    /// `x: (B, T, C)` -> `(B, T, ACTION_DIM * max(N, 1))`
    pub fn decode_sequence(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        Ok(self.decode_head_with(x, None, train, false)?.0)
    }

    /// [`Self::decode_head`]; without `want_cache` (the teacher-forced pass)
    /// the returned cache is empty and, with the fused ops on and dropout
    /// inactive, each block runs as one op ([`crate::kernels::block`]).
    pub(crate) fn decode_head_with(
        &self,
        x: &Tensor,
        past: Option<&KvCache>,
        train: bool,
        want_cache: bool,
    ) -> Result<(Tensor, KvCache)> {
        let (_, t, _) = x.dims3()?;
        let p = match past {
            Some(c) if !c.is_empty() => c[0].0.dim(2)?,
            _ => 0,
        };
        if p + t > self.cfg.block_size {
            candle_core::bail!(
                "context of {} tokens exceeds block_size {}",
                p + t,
                self.cfg.block_size
            );
        }
        let dropout = train && self.cfg.dropout > 0.0;
        let pass = Pass::choose(x, past, want_cache, dropout);
        let pos = self.wpe.narrow(0, p, t)?; // (T, C)
                                             // Adding the positions is one of the element-wise fused ops, whatever
                                             // the pass (as the layer norms and GELUs of every pass are).
        let mut x = if fused_on(x) {
            crate::kernels::fused::add_positions(x, &pos)?
        } else {
            x.broadcast_add(&pos)?
        }; // (B, T, C)
        if dropout {
            x = self.dropout(&x)?;
        }
        if pass == Pass::FusedBlocks {
            for blk in &self.h {
                x = blk.forward_fused(&x)?;
            }
            return Ok((self.head.forward(&self.ln_f.forward(&x)?)?, Vec::new()));
        }
        let fused_attention = pass == Pass::FusedAttention;
        let mask = causal_mask(t, p, x.device())?; // (T, P + T)
        let mut present = Vec::with_capacity(self.h.len());
        for (i, blk) in self.h.iter().enumerate() {
            let layer_past = past.and_then(|c| c.get(i));
            let (a, kv) =
                blk.attn.forward(&blk.ln_1.forward(&x)?, &mask, layer_past, fused_attention)?;
            let a = if dropout { self.dropout(&a)? } else { a };
            x = (x + a)?;
            let m = blk.mlp.forward(&blk.ln_2.forward(&x)?)?;
            let m = if dropout { self.dropout(&m)? } else { m };
            x = (x + m)?;
            present.push(kv);
        }
        let out = self.head.forward(&self.ln_f.forward(&x)?)?; // (B, T, 3) or (B, T, 3 N)
        Ok((out, present))
    }

    /// The decoder's layers, borrowed: what a copy of its weights outside
    /// candle reads ([`crate::player::Player`]).
    pub(crate) fn decoder_layers(&self) -> DecoderLayers<'_> {
        DecoderLayers {
            wte: &self.wte,
            wpe: &self.wpe,
            blocks: self
                .h
                .iter()
                .map(|blk| BlockLayers {
                    ln_1: &blk.ln_1,
                    c_attn: &blk.attn.c_attn,
                    attn_proj: &blk.attn.c_proj,
                    ln_2: &blk.ln_2,
                    c_fc: &blk.mlp.c_fc,
                    mlp_proj: &blk.mlp.c_proj,
                })
                .collect(),
            ln_f: &self.ln_f,
            head: &self.head,
            n_head: self.cfg.n_head,
            n_embd: self.cfg.n_embd,
        }
    }

    /// Seeds dropout for one draw of the run seeded `run_seed` (the trainer
    /// calls it per optimiser step and micro-batch): the masks then depend on
    /// the seed and the draw only, so the same seed gives the same run, and a
    /// resumed run the masks of an uninterrupted one.
    pub fn set_dropout_draw(&self, run_seed: u64, draw: u64) {
        *self.dropout_state.lock().unwrap_or_else(|p| p.into_inner()) =
            (icrl_env::world::seed::DROPOUT.at(run_seed, draw), 0);
    }

    /// Inverted dropout with rate `cfg.dropout`, its mask drawn from the
    /// model's seeded state (ChaCha8, one stream per mask).
    fn dropout(&self, x: &Tensor) -> Result<Tensor> {
        use rand::{Rng, SeedableRng};
        let p = self.cfg.dropout;
        let (seed, stream) = {
            let mut st = self.dropout_state.lock().unwrap_or_else(|p| p.into_inner());
            st.1 += 1;
            (st.0, st.1)
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let keep = 1.0 / (1.0 - p);
        let mask: Vec<f32> =
            (0..x.elem_count()).map(|_| if rng.gen::<f32>() < p { 0.0 } else { keep }).collect();
        x * Tensor::from_vec(mask, x.shape(), x.device())?
    }

    /// The bin centres of the discrete head, `(N)`.
    fn bin_centres(&self, dev: &Device) -> Result<Tensor> {
        let (n, lo, hi) = (self.cfg.action_bins, self.cfg.bin_low, self.cfg.bin_high);
        let w = (hi - lo) / n as f32;
        let c: Vec<f32> = (0..n).map(|i| lo + (i as f32 + 0.5) * w).collect();
        Tensor::from_vec(c, n, dev)
    }

    /// Actions from the head's raw output: itself for the linear head, the
    /// expected bin centre under the softmax over each dimension's bins for
    /// the discrete one.
    ///
    /// # Shapes
    /// `(.., ACTION_DIM * max(N, 1)) -> (.., ACTION_DIM)`
    pub fn actions(&self, raw: &Tensor) -> Result<Tensor> {
        let n = self.cfg.action_bins;
        if n == 0 {
            return Ok(raw.clone());
        }
        let mut dims = raw.dims().to_vec();
        let last = dims.len() - 1;
        dims[last] = ACTION_DIM;
        let mut binned = dims.clone();
        binned.push(n);
        let probs = softmax_last(&raw.reshape(binned)?)?; // (.., 3, N)
        probs.broadcast_mul(&self.bin_centres(raw.device())?)?.sum(D::Minus1)?.reshape(dims)
    }

    /// The teacher-forced pass over whole sequences: the predicted actions;
    /// `dynamics: (B, K, DYNAMICS_DIM)` for a model that reads them.
    ///
    /// # Shapes
    /// `images: (B, K, S, S)`, `steps: (B, K, H + 1, OBS_DIM)` ->
    /// predicted actions for the step tokens `(B, K, H, ACTION_DIM)`.
    pub fn forward_sequences(
        &self,
        images: &Tensor,
        steps: &Tensor,
        dynamics: Option<&Tensor>,
        train: bool,
    ) -> Result<Tensor> {
        self.actions(&self.sequences_head(images, steps, dynamics, train)?)
    }

    /// As [`Self::forward_sequences`], with the head's raw output
    /// `(B, K, H, ACTION_DIM * max(N, 1))`: what the objectives score.
    fn sequences_head(
        &self,
        images: &Tensor,
        steps: &Tensor,
        dynamics: Option<&Tensor>,
        train: bool,
    ) -> Result<Tensor> {
        self.head_on(&self.episode_image_tokens(images, dynamics)?, steps, train)
    }

    /// [`Self::sequences_head`] from the episodes' image tokens `(B, K, P, C)`.
    fn head_on(&self, image_tokens: &Tensor, steps: &Tensor, train: bool) -> Result<Tensor> {
        let (b, k, p, _) = image_tokens.dims4()?;
        let (_, _, h1, _) = steps.dims4()?;
        let tokens = self.tokens_with(image_tokens, steps)?; // (B, T, C)
        let out = self.decode_sequence(&tokens, train)?; // (B, T, 3 max(N, 1))
        let width = out.dim(2)?;
        out.reshape((b, k, h1 + p, width))?.narrow(2, p, h1 - 1) // (B, K, H, ..)
    }

    /// The token embeddings of whole sequences, in the model's order
    /// `[IMG_1 (P tokens), o_1..o_H, END_1, IMG_2, ...]`, before positions.
    ///
    /// # Shapes
    /// `images: (B, K, S, S)`, `steps: (B, K, H + 1, OBS_DIM)`,
    /// `dynamics: (B, K, DYNAMICS_DIM)` -> `(B, K (P + H + 1), C)`
    pub fn sequence_tokens(
        &self,
        images: &Tensor,
        steps: &Tensor,
        dynamics: Option<&Tensor>,
    ) -> Result<Tensor> {
        self.tokens_with(&self.episode_image_tokens(images, dynamics)?, steps)
    }

    /// Every episode's image tokens.
    ///
    /// # Shapes
    /// `images: (B, K, S, S)`, `dynamics: (B, K, DYNAMICS_DIM)` -> `(B, K, P, C)`
    pub fn episode_image_tokens(
        &self,
        images: &Tensor,
        dynamics: Option<&Tensor>,
    ) -> Result<Tensor> {
        let (b, k, s, _) = images.dims4()?;
        let dynamics = dynamics.map(|d| d.reshape((b * k, icrl_env::DYNAMICS_DIM))).transpose()?;
        self.encode_images(&images.reshape((b * k, 1, s, s))?, dynamics.as_ref())?.reshape((
            b,
            k,
            self.image_tokens(),
            self.cfg.n_embd,
        ))
    }

    /// The sequences' tokens from their image tokens `(B, K, P, C)` and
    /// steps `(B, K, H + 1, OBS_DIM)`: `(B, K (P + H + 1), C)`.
    fn tokens_with(&self, image_tokens: &Tensor, steps: &Tensor) -> Result<Tensor> {
        let (b, k, p, c) = image_tokens.dims4()?;
        let (_, _, h1, _) = steps.dims4()?;
        let st = self.embed_steps(steps)?; // (B, K, H + 1, C)
        Tensor::cat(&[image_tokens, &st], 2)?.reshape((b, k * (h1 + p), c))
    }

    /// The training objective on a batch: masked MSE of the actions (linear
    /// head) or masked cross-entropy of the target bins (discrete head);
    /// `dynamics: (B, K, DYNAMICS_DIM)` for a model that reads them.
    ///
    /// # Shapes
    /// `images: (B, K, S, S)`, `steps: (B, K, H + 1, OBS_DIM)`,
    /// `targets: (B, K, H, 3)`, `mask: (B, K, H)` -> scalar
    pub fn objective(
        &self,
        images: &Tensor,
        steps: &Tensor,
        dynamics: Option<&Tensor>,
        targets: &Tensor,
        mask: &Tensor,
        train: bool,
    ) -> Result<Tensor> {
        self.objective_on(
            &self.episode_image_tokens(images, dynamics)?,
            steps,
            targets,
            mask,
            train,
        )
    }

    /// [`Self::objective`] from image tokens already encoded
    /// ([`Self::episode_image_tokens`], with their graph): a batch whose
    /// closed loops were played with this model's current weights has had
    /// its images encoded once already, and the gradient flows through
    /// those tokens into the encoder as through fresh ones.
    ///
    /// # Shapes
    /// `image_tokens: (B, K, P, C)`, the rest as [`Self::objective`]
    pub fn objective_on(
        &self,
        image_tokens: &Tensor,
        steps: &Tensor,
        targets: &Tensor,
        mask: &Tensor,
        train: bool,
    ) -> Result<Tensor> {
        let raw = self.head_on(image_tokens, steps, train)?;
        if self.cfg.action_bins == 0 {
            Self::mse(&raw, targets, mask)
        } else {
            self.bin_cross_entropy(&raw, targets, mask)
        }
    }

    /// The objective of each episode position apart (episode 1, then 2, ...):
    /// the paper's per-episode loss curves. One forward pass, no gradient.
    ///
    /// # Shapes
    /// as [`Self::objective`] -> K values
    pub fn objective_by_episode(
        &self,
        images: &Tensor,
        steps: &Tensor,
        dynamics: Option<&Tensor>,
        targets: &Tensor,
        mask: &Tensor,
    ) -> Result<Vec<f64>> {
        let raw = self.sequences_head(images, steps, dynamics, false)?;
        let k = mask.dim(1)?;
        (0..k)
            .map(|e| {
                let (raw, targets, mask) =
                    (raw.narrow(1, e, 1)?, targets.narrow(1, e, 1)?, mask.narrow(1, e, 1)?);
                let loss = if self.cfg.action_bins == 0 {
                    Self::mse(&raw, &targets, &mask)?
                } else {
                    self.bin_cross_entropy(&raw, &targets, &mask)?
                };
                Ok(loss.to_scalar::<f32>()? as f64)
            })
            .collect()
    }

    /// Masked MSE of `forward_sequences` against the targets.
    ///
    /// # Shapes
    /// `pred, targets: (B, K, H, 3)`, `mask: (B, K, H)` -> scalar
    pub fn mse(pred: &Tensor, targets: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let se = (pred - targets)?.sqr()?.broadcast_mul(&mask.unsqueeze(D::Minus1)?)?;
        let denom = (mask.sum_all()?.to_dtype(DType::F32)? * ACTION_DIM as f64)?;
        se.sum_all()?.broadcast_div(&denom)
    }

    /// Mean cross-entropy of each action dimension's target bin (targets
    /// outside `[bin_low, bin_high]` fall in the edge bins), over the masked
    /// steps.
    ///
    /// # Shapes
    /// `logits: (B, K, H, 3 N)`, `targets: (B, K, H, 3)`, `mask: (B, K, H)` -> scalar
    pub fn bin_cross_entropy(
        &self,
        logits: &Tensor,
        targets: &Tensor,
        mask: &Tensor,
    ) -> Result<Tensor> {
        let (n, lo, hi) = (self.cfg.action_bins, self.cfg.bin_low, self.cfg.bin_high);
        let (b, k, h, _) = targets.dims4()?;
        let tv: Vec<f32> = targets.flatten_all()?.to_vec1()?;
        let mv: Vec<f32> = mask.flatten_all()?.to_vec1()?;
        let count: f32 = mv.iter().sum::<f32>() * ACTION_DIM as f32;
        // weights: 1 / count at each (step, dimension)'s target bin, 0 elsewhere
        let mut w = vec![0f32; tv.len() * n];
        for (i, &t) in tv.iter().enumerate() {
            let m = mv[i / ACTION_DIM];
            if m > 0.0 && count > 0.0 {
                let bin = (((t - lo) / (hi - lo) * n as f32).floor().max(0.0) as usize).min(n - 1);
                w[i * n + bin] = m / count;
            }
        }
        let w = Tensor::from_vec(w, (b, k, h, ACTION_DIM, n), logits.device())?;
        let z = logits.reshape((b, k, h, ACTION_DIM, n))?;
        let zmax = z.max_keepdim(D::Minus1)?.detach();
        let zc = z.broadcast_sub(&zmax)?;
        let log_p = zc.broadcast_sub(&zc.exp()?.sum_keepdim(D::Minus1)?.log()?)?;
        (log_p * w)?.sum_all()?.neg()
    }
}

/// The additive causal mask `(T, P + T)`: query `i` (absolute position `P + i`)
/// sees keys `j <= P + i`.
pub fn causal_mask(t: usize, p: usize, dev: &Device) -> Result<Tensor> {
    let data: Vec<f32> = (0..t)
        .flat_map(|i| (0..p + t).map(move |j| if j <= p + i { 0.0 } else { MASK_VALUE }))
        .collect();
    Tensor::from_vec(data, (t, p + t), dev)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Params;

    #[test]
    fn dropout_masks_follow_the_run_seed_and_draw() {
        let cfg = GptConfig { dropout: 0.3, ..GptConfig::tiny() };
        let params = Params::new(1);
        let model =
            IcrlModel::new(&cfg, &EncoderConfig::tiny(), 8, params.var_builder(&Device::Cpu))
                .unwrap();
        let x = crate::kernels::testing::randn(0.0, 1.0, (2, 10, cfg.n_embd));
        let run = |seed: u64, draw: u64| -> Vec<f32> {
            model.set_dropout_draw(seed, draw);
            model.decode_sequence(&x, true).unwrap().flatten_all().unwrap().to_vec1().unwrap()
        };
        assert_eq!(run(5, 3), run(5, 3), "the same seed and draw give the same masks");
        assert_ne!(run(5, 3), run(5, 4), "another draw, other masks");
        assert_ne!(run(5, 3), run(6, 3), "another seed, other masks");
        let eval: Vec<f32> =
            model.decode_sequence(&x, false).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        model.set_dropout_draw(9, 9);
        let again: Vec<f32> =
            model.decode_sequence(&x, false).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(eval, again, "no dropout outside training");
    }
}
