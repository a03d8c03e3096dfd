//! The image encoder's convolution stack as one custom op with a
//! hand-written backward.
//!
//! Built from per-layer candle ops, every convolution costs several graph
//! nodes (im2col, product, residual add, bias and ReLU), and candle's
//! backward allocates a zero tensor for each node's input gradient and adds
//! into it. That zero-and-add traffic, with the page faults of the fresh
//! buffers, was a third of the encoder's time. Here the whole stack, from the
//! image (plus coordinate channels) to the flattened final map, is one node:
//! the forward keeps each layer's patch matrix and output, and the backward
//! walks the layers in reverse over plain buffers (ReLU mask, bias and weight
//! gradients from per-thread partial sums, input gradient as a convolution
//! of the gradient with the flipped weight for stride 1, by GEMM and col2im
//! for stride 2), returning the gradient of all parameters packed in one vector.
//!
//! Parameters travel packed: per convolution, in order, its weight
//! `(Cout, Cin, 3, 3)` (the ONNX layout) then its bias `(Cout)`; candle's
//! `cat` backward hands each piece of the packed gradient to its variable.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use crate::buffers::f32_slice;
use crate::dense::{rows_times, weight_and_bias_gradients_into, View};
use crate::fused::add_into;
use crate::im2col::Geometry;

/// Kernel side of every convolution of the encoder.
const K: usize = 3;

/// One convolution: where it reads, what it adds, where its parameters are.
/// Activation 0 is the input; convolution `l` writes activation `l + 1`.
#[derive(Debug, Clone)]
struct Layer {
    g: Geometry,
    cout: usize,
    w_off: usize,
    b_off: usize,
    input: usize,
    residual: Option<usize>,
}

impl Layer {
    fn rows(&self) -> usize {
        self.g.n * self.g.out_h() * self.g.out_w()
    }
}

/// The shape of an encoder's convolution stack: what [`Plan::new`] lays out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channels {
    /// Output channels of the stem convolution.
    pub stem: usize,
    /// Per stage: its output channels and its residual blocks.
    pub stages: Vec<(usize, usize)>,
    /// Two coordinate channels (x, y) beside the image.
    pub coords: bool,
}

/// The layers of an encoder for `n` images of side `s`, in forward order.
#[derive(Debug, Clone)]
pub struct Plan {
    n: usize,
    s: usize,
    coords: bool,
    layers: Vec<Layer>,
    params: usize,
}

impl Plan {
    /// The stem, then per stage a stride-2 convolution and its residual
    /// blocks (two convolutions, the second adding the block's input).
    pub fn new(cfg: &Channels, n: usize, s: usize) -> Result<Plan> {
        let mut plan = Plan { n, s, coords: cfg.coords, layers: Vec::new(), params: 0 };
        let (mut side, mut c) = (s, if cfg.coords { 3 } else { 1 });
        let push = |plan: &mut Plan,
                    cin: usize,
                    cout: usize,
                    side: usize,
                    stride: usize,
                    residual: Option<usize>|
         -> Result<()> {
            let g = Geometry::new(&[n, side, side, cin], K, stride, 1)?;
            let w_off = plan.params;
            plan.params += cout * cin * K * K + cout;
            let input = plan.layers.len();
            plan.layers.push(Layer {
                g,
                cout,
                w_off,
                b_off: w_off + cout * cin * K * K,
                input,
                residual,
            });
            Ok(())
        };
        push(&mut plan, c, cfg.stem, side, 1, None)?;
        c = cfg.stem;
        for &(cout, blocks) in &cfg.stages {
            push(&mut plan, c, cout, side, 2, None)?;
            side = side.div_ceil(2);
            c = cout;
            for _ in 0..blocks {
                let block_input = plan.layers.len();
                push(&mut plan, c, c, side, 1, None)?;
                push(&mut plan, c, c, side, 1, Some(block_input))?;
            }
        }
        Ok(plan)
    }

    /// Values in the packed parameter vector.
    pub fn param_count(&self) -> usize {
        self.params
    }

    fn last(&self) -> &Layer {
        self.layers.last().expect("a plan has the stem at least")
    }

    /// Side and channels of the final map.
    fn final_shape(&self) -> (usize, usize) {
        (self.last().g.out_h(), self.last().cout)
    }

    /// `(N, 1, S, S)` images -> NHWC input `(N, S, S, 1 or 3)` with the
    /// coordinate channels x, y (pixel centres in `[0, 1]`).
    fn input(&self, images: &[f32]) -> Vec<f32> {
        let (s, c) = (self.s, self.layers[0].g.c);
        let mut x = vec![0f32; self.n * s * s * c];
        x.par_chunks_mut(s * s * c).zip(images.par_chunks(s * s)).for_each(|(out, img)| {
            for (p, (o, v)) in out.chunks_mut(c).zip(img).enumerate() {
                o[0] = *v;
                if self.coords {
                    o[1] = ((p % s) as f32 + 0.5) / s as f32;
                    o[2] = ((p / s) as f32 + 0.5) / s as f32;
                }
            }
        });
        x
    }
}

/// Weight `(Cout, Cin, k, k)` -> `(Cout, k k Cin)`, patch order `(ky, kx, c)`.
fn patch_weight(w: &[f32], cout: usize, cin: usize) -> Vec<f32> {
    let mut out = vec![0f32; w.len()];
    for co in 0..cout {
        for ci in 0..cin {
            for t in 0..K * K {
                out[co * K * K * cin + t * cin + ci] = w[(co * cin + ci) * K * K + t];
            }
        }
    }
    out
}

/// A patch-order weight `(Cout, (ky, kx, Cin))` flipped in space with its
/// channel axes swapped, `(Cin, (ky', kx', Cout))` with `(ky', kx') = (k - 1 -
/// ky, k - 1 - kx)`: the weight of the transposed convolution.
fn flipped(w: &[f32], cout: usize, cin: usize) -> Vec<f32> {
    let kk = K * K;
    let mut out = vec![0f32; w.len()];
    for co in 0..cout {
        for t in 0..kk {
            for ci in 0..cin {
                out[ci * kk * cout + (kk - 1 - t) * cout + co] = w[co * kk * cin + t * cin + ci];
            }
        }
    }
    out
}

/// `(N, side, side, C)` <-> `(N, C, side, side)`: `to_nchw` picks the direction.
fn permute(x: &[f32], n: usize, side: usize, c: usize, to_nchw: bool) -> Vec<f32> {
    let per = side * side * c;
    let mut out = vec![0f32; n * per];
    out.par_chunks_mut(per.max(1)).zip(x.par_chunks(per.max(1))).for_each(|(o, i)| {
        for p in 0..side * side {
            for ch in 0..c {
                let (hwc, chw) = (p * c + ch, ch * side * side + p);
                if to_nchw {
                    o[chw] = i[hwc];
                } else {
                    o[hwc] = i[chw];
                }
            }
        }
    });
    out
}

/// What the forward keeps for the backward.
struct Saved {
    /// Activation 0 is the NHWC input; `l + 1` is convolution `l`'s output (after ReLU).
    acts: Vec<Vec<f32>>,
    /// Each convolution's patch matrix `(rows, k k Cin)`.
    cols: Vec<Vec<f32>>,
    /// Each convolution's weight in patch order.
    weights: Vec<Vec<f32>>,
}

/// The forward op: `(images (N, 1, S, S), packed parameters (P)) -> (N, C S' S')`.
struct Trunk {
    plan: Plan,
    saved: Arc<Mutex<Option<Saved>>>,
}

/// The backward op: `dY (N, C S' S') -> dP (P)` (the weights it needs were saved by the forward).
struct TrunkBackward {
    plan: Plan,
    saved: Arc<Mutex<Option<Saved>>>,
}

impl CustomOp2 for Trunk {
    fn name(&self) -> &'static str {
        "encoder-trunk"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (images, params) = (f32_slice(s1, l1, self.name())?, f32_slice(s2, l2, self.name())?);
        let p = &self.plan;
        if images.len() != p.n * p.s * p.s || params.len() != p.params {
            candle_core::bail!(
                "{}: {} image values and {} parameters, expected {} images of {}x{} and {} parameters",
                self.name(),
                images.len(),
                params.len(),
                p.n,
                p.s,
                p.s,
                p.params
            );
        }
        let mut acts = vec![p.input(images)];
        let (mut cols, mut weights) = (Vec::new(), Vec::new());
        for l in &p.layers {
            let c = l.g.patch();
            let w = patch_weight(&params[l.w_off..l.b_off], l.cout, l.g.c);
            let x = l.g.im2col(&acts[l.input]);
            let mut y = rows_times(
                l.rows(),
                l.cout,
                c,
                &x,
                &w,
                View::rows(0, c).t(),
                Some(&params[l.b_off..l.b_off + l.cout]),
            );
            if let Some(r) = l.residual {
                add_into(&mut y, &acts[r]);
            }
            y.par_chunks_mut(16 * 1024).for_each(|v| v.iter_mut().for_each(|u| *u = u.max(0.0)));
            acts.push(y);
            cols.push(x);
            weights.push(w);
        }
        let (side, c) = p.final_shape();
        let out = permute(acts.last().expect("at least the stem"), p.n, side, c, true);
        *self
            .saved
            .lock()
            .map_err(|_| candle_core::Error::Msg("encoder trunk: poisoned state".into()))? =
            Some(Saved { acts, cols, weights });
        Ok((CpuStorage::F32(out), Shape::from((p.n, c * side * side))))
    }

    fn bwd(
        &self,
        _images: &Tensor,
        _params: &Tensor,
        _out: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let op = TrunkBackward { plan: self.plan.clone(), saved: self.saved.clone() };
        Ok((None, Some(grad.contiguous()?.apply_op1_no_bwd(&op)?)))
    }
}

impl CustomOp1 for TrunkBackward {
    fn name(&self) -> &'static str {
        "encoder-trunk-backward"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout) -> Result<(CpuStorage, Shape)> {
        let grad = f32_slice(s1, l1, self.name())?;
        let p = &self.plan;
        let guard = self
            .saved
            .lock()
            .map_err(|_| candle_core::Error::Msg("encoder trunk: poisoned state".into()))?;
        let Some(saved) = guard.as_ref() else {
            candle_core::bail!("{}: no forward pass to differentiate", self.name())
        };
        let (side, c) = p.final_shape();
        if grad.len() != p.n * c * side * side {
            candle_core::bail!(
                "{}: {} gradient values, expected {}",
                self.name(),
                grad.len(),
                p.n * c * side * side
            );
        }
        let mut d_acts: Vec<Option<Vec<f32>>> = vec![None; saved.acts.len()];
        d_acts[p.layers.len()] = Some(permute(grad, p.n, side, c, false));
        let mut dp = vec![0f32; p.params];
        for (i, l) in p.layers.iter().enumerate().rev() {
            let Some(mut d) = d_acts[i + 1].take() else {
                candle_core::bail!("{}: activation {} has no gradient", self.name(), i + 1)
            };
            // Through the ReLU: only where the output was positive.
            // A select, not a conditional store, so that it vectorises.
            d.par_chunks_mut(16 * 1024).zip(saved.acts[i + 1].par_chunks(16 * 1024)).for_each(
                |(g, y)| {
                    g.iter_mut().zip(y).for_each(|(gv, yv)| *gv = if *yv > 0.0 { *gv } else { 0.0 })
                },
            );
            if let Some(r) = l.residual {
                match &mut d_acts[r] {
                    Some(acc) => add_into(acc, &d),
                    slot => *slot = Some(d.clone()),
                }
            }
            let (rows, patch, cin) = (l.rows(), l.g.patch(), l.g.c);
            // dW over the patch's (tap, channel) order, permuted into the weight's (channel, tap) one.
            let mut dw = vec![0f32; l.cout * patch];
            weight_and_bias_gradients_into(
                &d,
                &saved.cols[i],
                rows,
                l.cout,
                patch,
                &mut dw,
                &mut dp[l.b_off..l.b_off + l.cout],
            );
            for co in 0..l.cout {
                for ci in 0..cin {
                    for t in 0..K * K {
                        dp[l.w_off + (co * cin + ci) * K * K + t] = dw[co * patch + t * cin + ci];
                    }
                }
            }
            if l.input > 0 {
                let dx = match l.g.input_gradient(l.cout) {
                    // Stride 1: one convolution of the gradient with the flipped weight.
                    Some(gt) => {
                        let cols = gt.im2col(&d);
                        rows_times(
                            gt.n * gt.out_h() * gt.out_w(),
                            cin,
                            gt.patch(),
                            &cols,
                            &flipped(&saved.weights[i], l.cout, cin),
                            View::rows(0, gt.patch()).t(),
                            None,
                        )
                    }
                    // Strided: the patch-matrix gradient, scattered back.
                    None => l.g.col2im(&rows_times(
                        rows,
                        patch,
                        l.cout,
                        &d,
                        &saved.weights[i],
                        View::rows(0, patch),
                        None,
                    )),
                };
                match &mut d_acts[l.input] {
                    Some(acc) => add_into(acc, &dx),
                    slot => *slot = Some(dx),
                }
            }
        }
        Ok((CpuStorage::F32(dp), Shape::from(p.params)))
    }
}

/// The convolution stack on `images (N, 1, S, S)` with the packed
/// parameters of [`Plan`] order -> the final map flattened in NCHW order
/// `(N, C_last S' S')`.
pub fn trunk(images: &Tensor, params: &Tensor, plan: Plan) -> Result<Tensor> {
    images
        .contiguous()?
        .apply_op2(&params.contiguous()?, Trunk { plan, saved: Arc::new(Mutex::new(None)) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    // The one-op stack against candle's conv2d layers, gradients included, is
    // tested where the encoder is built: trainer/tests/fused_against_plain.rs.

    /// The tiny preset's stack: stem 16, stages 16, 32, 32 of one block each.
    fn tiny() -> Channels {
        Channels { stem: 16, stages: vec![(16, 1), (32, 1), (32, 1)], coords: true }
    }

    #[test]
    fn wrong_inputs_are_errors() {
        let plan = Plan::new(&tiny(), 2, 8).unwrap();
        let images = Tensor::zeros((3, 1, 8, 8), candle_core::DType::F32, &Device::Cpu).unwrap();
        let params =
            Tensor::zeros(plan.param_count(), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(trunk(&images, &params, plan)
            .unwrap_err()
            .to_string()
            .contains("expected 2 images"));
    }

    #[test]
    fn the_parameter_count_is_every_convolution_s_weights_and_biases() {
        // Stem 3 -> 16, then per stage a stride-2 convolution and two per block.
        let conv = |cin: usize, cout: usize| cout * cin * 9 + cout;
        let want = conv(3, 16)
            + conv(16, 16)
            + 2 * conv(16, 16)
            + conv(16, 32)
            + 2 * conv(32, 32)
            + conv(32, 32)
            + 2 * conv(32, 32);
        assert_eq!(Plan::new(&tiny(), 1, 32).unwrap().param_count(), want);
    }
}
