//! The goal-image encoder: a small ResNet trained from scratch.
//!
//! `[image, x, y] -> stem conv 3x3 -> ReLU -> per stage: conv 3x3 stride 2 ->
//! ReLU -> residual blocks -> flatten -> enc.proj -> (N, C)`; with
//! `spatial_tokens`, `-> cells (N, P, C_map) -> enc.proj + enc.cell -> (N, P, C)`,
//! one token per cell of the final map (`P = side^2`, row-major).
//! Residual blocks are `relu(x + conv2(relu(conv1(x))))` with `conv2` zero at
//! init, so every block starts as the identity and no normalisation layer is
//! needed (nothing to keep in sync between training and export). Flattening the
//! final map (4 x 4 at S = 32) and the coordinate channels keep where the ink is.

use candle_core::{DType, Device, Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::ops::{fused_on, Linear};

use crate::config::EncoderConfig;

/// A 3x3 convolution with padding 1 and its weight `(Cout, Cin, 3, 3)` (the
/// layout [`crate::kernels::trunk`] packs and ONNX `Conv` reads).
struct Conv {
    weight: Tensor,
    bias: Tensor,
    stride: usize,
}

impl Conv {
    /// On NCHW input: candle's conv2d (the composite baseline).
    fn forward_nchw(&self, x: &Tensor) -> Result<Tensor> {
        let y = x.conv2d(&self.weight, 1, self.stride, 1, 1)?;
        y.broadcast_add(&self.bias.reshape((1, self.bias.dim(0)?, 1, 1))?)
    }

    /// `relu(residual + conv(x))` on NCHW input, through candle's conv2d.
    fn forward_relu(&self, x: &Tensor, residual: Option<&Tensor>) -> Result<Tensor> {
        let y = self.forward_nchw(x)?;
        match residual {
            Some(r) => (y + r)?.relu(),
            None => y.relu(),
        }
    }
}

struct ResBlock {
    conv1: Conv,
    conv2: Conv,
}

impl ResBlock {
    fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            conv1: conv(c, c, 1, false, vb.pp("conv1"))?,
            conv2: conv(c, c, 1, true, vb.pp("conv2"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.conv1.forward_relu(x, None)?;
        self.conv2.forward_relu(&y, Some(x))
    }
}

struct Stage {
    down: Conv,
    blocks: Vec<ResBlock>,
}

/// A 3x3 convolution with padding 1. `zero` initialises it to output zeros.
fn conv(cin: usize, cout: usize, stride: usize, zero: bool, vb: VarBuilder) -> Result<Conv> {
    let init = if zero { Init::Const(0.0) } else { candle_nn::init::DEFAULT_KAIMING_NORMAL };
    let weight = vb.get_with_hints((cout, cin, 3, 3), "weight", init)?;
    let bias = vb.get_with_hints(cout, "bias", Init::Const(0.0))?;
    Ok(Conv { weight, bias, stride })
}

/// The coordinate channels `(1, 2, S, S)`: x then y, pixel centres in `[0, 1]`.
pub fn coord_channels(s: usize, dev: &Device) -> Result<Tensor> {
    let c: Vec<f32> = (0..s).map(|i| (i as f32 + 0.5) / s as f32).collect();
    let xs = Tensor::new(c.as_slice(), dev)?.reshape((1, 1, 1, s))?.broadcast_as((1, 1, s, s))?;
    let ys = Tensor::new(c.as_slice(), dev)?.reshape((1, 1, s, 1))?.broadcast_as((1, 1, s, s))?;
    Tensor::cat(&[xs, ys], 1)?.contiguous()
}

/// The goal-image encoder (parameters under `enc.`).
pub struct ImageEncoder {
    cfg: EncoderConfig,
    image_size: usize,
    out_dim: usize,
    frozen: std::sync::atomic::AtomicBool,
    coords: Option<Tensor>,
    stem: Conv,
    stages: Vec<Stage>,
    proj: Linear,
    /// The cells' learned embeddings `(P, C)` (`spatial_tokens` only).
    cell: Option<Tensor>,
}

impl ImageEncoder {
    /// An encoder for `image_size`-sided images producing `n_embd` features.
    pub fn new(
        cfg: &EncoderConfig,
        image_size: usize,
        n_embd: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let cin = if cfg.coord_channels { 3 } else { 1 };
        let stem = conv(cin, cfg.stem_channels, 1, false, vb.pp("stem"))?;
        let mut c = cfg.stem_channels;
        let mut stages = Vec::new();
        for (s, (&cout, &n)) in cfg.stage_channels.iter().zip(&cfg.blocks_per_stage).enumerate() {
            let vs = vb.pp(format!("stages.{s}"));
            let down = conv(c, cout, 2, false, vs.pp("down"))?;
            let blocks = (0..n)
                .map(|b| ResBlock::new(cout, vs.pp(format!("blocks.{b}"))))
                .collect::<Result<_>>()?;
            stages.push(Stage { down, blocks });
            c = cout;
        }
        let side = cfg.final_side(image_size);
        let flat = if cfg.spatial_tokens { c } else { c * side * side };
        let w = vb.pp("proj").get_with_hints(
            (n_embd, flat),
            "weight",
            Init::Randn { mean: 0.0, stdev: (1.0 / flat as f64).sqrt() },
        )?;
        let b = vb.pp("proj").get_with_hints(n_embd, "bias", Init::Const(0.0))?;
        let cell = if cfg.spatial_tokens {
            Some(vb.pp("cell").get_with_hints(
                (side * side, n_embd),
                "weight",
                Init::Randn { mean: 0.0, stdev: 0.02 },
            )?)
        } else {
            None
        };
        let coords =
            if cfg.coord_channels { Some(coord_channels(image_size, vb.device())?) } else { None };
        Ok(Self {
            cfg: cfg.clone(),
            image_size,
            out_dim: n_embd,
            frozen: Default::default(),
            coords,
            stem,
            stages,
            proj: Linear::new(w, Some(b)),
            cell,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EncoderConfig {
        &self.cfg
    }

    /// Keep the encoder fixed: its output is detached from the graph, so a
    /// backward pass neither computes nor returns its parameters' gradients
    /// (`pretext.freeze_encoder`).
    pub fn freeze(&self) {
        self.frozen.store(true, std::sync::atomic::Ordering::Relaxed);
    }

    /// Width of the embedding it produces.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }

    /// Tokens per image: 1, or the final map's cells with `spatial_tokens`.
    pub fn tokens(&self) -> usize {
        self.cfg.image_tokens(self.image_size)
    }

    /// The device its parameters live on.
    pub fn device(&self) -> &candle_core::Device {
        self.proj.parts().0.device()
    }

    /// # Shapes
    /// `images: (N, 1, S, S) -> (N, C)`, or `(N, P, C)` with `spatial_tokens`
    ///
    /// With the fused ops on (the default) the convolution stack is one
    /// custom op ([`crate::kernels::trunk`]); otherwise it is candle's conv2d layer by
    /// layer. Both flatten the final map in NCHW order, so `enc.proj` keeps
    /// its meaning in the export.
    pub fn forward(&self, images: &Tensor) -> Result<Tensor> {
        let y = if fused_on(images) {
            self.forward_fused(images)?
        } else {
            self.forward_composite(images)?
        };
        Ok(if self.frozen.load(std::sync::atomic::Ordering::Relaxed) { y.detach() } else { y })
    }

    /// The convolution stack's shape, as the one-op kernel lays it out.
    fn channels(&self) -> crate::kernels::trunk::Channels {
        crate::kernels::trunk::Channels {
            stem: self.cfg.stem_channels,
            stages: self
                .cfg
                .stage_channels
                .iter()
                .copied()
                .zip(self.cfg.blocks_per_stage.iter().copied())
                .collect(),
            coords: self.cfg.coord_channels,
        }
    }

    /// The convolutions' parameters packed in [`crate::kernels::trunk::Plan`] order.
    fn packed_params(&self) -> Result<Tensor> {
        let mut parts = Vec::new();
        let convs = std::iter::once(&self.stem).chain(self.stages.iter().flat_map(|st| {
            std::iter::once(&st.down).chain(st.blocks.iter().flat_map(|b| [&b.conv1, &b.conv2]))
        }));
        for c in convs {
            parts.push(c.weight.flatten_all()?);
            parts.push(c.bias.clone());
        }
        Tensor::cat(&parts, 0)
    }

    /// [`Self::forward`] through the one-op convolution stack.
    pub fn forward_fused(&self, images: &Tensor) -> Result<Tensor> {
        let plan =
            crate::kernels::trunk::Plan::new(&self.channels(), images.dim(0)?, self.image_size)?;
        let x = crate::kernels::trunk::trunk(images, &self.packed_params()?, plan)?;
        self.project(&x)
    }

    /// `enc.proj` of the flattened final map `(N, C_map * P)` (NCHW order):
    /// one embedding, or one per cell plus its cell embedding.
    fn project(&self, flat: &Tensor) -> Result<Tensor> {
        let Some(cell) = &self.cell else { return self.proj.forward(flat) };
        let (n, p) = (flat.dim(0)?, cell.dim(0)?);
        let cells = flat.reshape((n, flat.dim(1)? / p, p))?.transpose(1, 2)?.contiguous()?; // (N, P, C_map)
        self.proj.forward(&cells)?.broadcast_add(cell) // (N, P, C)
    }

    /// [`Self::forward`] through candle's conv2d, layer by layer (NCHW).
    pub fn forward_composite(&self, images: &Tensor) -> Result<Tensor> {
        let n = images.dim(0)?;
        let s = self.image_size;
        let mut x = match &self.coords {
            Some(c) => {
                Tensor::cat(&[images.clone(), c.broadcast_as((n, 2, s, s))?.contiguous()?], 1)?
            }
            None => images.clone(),
        };
        x = self.stem.forward_relu(&x, None)?;
        for st in &self.stages {
            x = st.down.forward_relu(&x, None)?;
            for b in &st.blocks {
                x = b.forward(&x)?;
            }
        }
        self.project(&x.flatten_from(1)?.to_dtype(DType::F32)?)
    }
}
