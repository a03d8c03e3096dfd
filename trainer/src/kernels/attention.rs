//! Fused causal self-attention for the full-sequence (training) pass
//! (issue 5): `qkv (B, T, 3C) -> y (B, T, C)` in one custom op.
//!
//! candle's composite version splits the heads into contiguous copies, runs
//! the two batched products, scales, adds the mask, takes the softmax and
//! transposes back, each a separate node with its own allocation and backward
//! pass. Here every (sequence, head) pair runs its products as strided GEMMs
//! straight on the packed `qkv` rows, the causal mask and softmax in place,
//! and writes `y` in its final `(B, T, C)` layout. The backward pass
//! recomputes the attention weights (as flash attention does) instead of
//! keeping a `(B, h, T, T)` tensor alive between the passes.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use crate::kernels::dense::{gemm, View};
use crate::kernels::buffers::f32_slice;

/// Causal softmax of each row of the `t x t` scores in place: row `i` keeps
/// keys `0..=i`, the rest become 0.
fn causal_softmax(s: &mut [f32], t: usize) {
    for (i, row) in s.chunks_mut(t).enumerate() {
        let (live, masked) = row.split_at_mut(i + 1);
        let m = live.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let inv = 1.0 / crate::kernels::vector_math::exp_shifted(live, m);
        live.iter_mut().for_each(|v| *v *= inv);
        masked.fill(0.0);
    }
}

/// Shapes of one call: `B` sequences of `T` tokens, `h` heads of `hd` each.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dims {
    t: usize,
    c: usize,
    heads: usize,
    hd: usize,
    scale: f32,
}

impl Dims {
    /// `T` tokens of `C` features in `heads` heads (`heads` must divide `C`).
    pub(crate) fn new(t: usize, c: usize, heads: usize) -> Result<Self> {
        if heads == 0 || c % heads != 0 {
            candle_core::bail!("causal attention: {c} features do not split into {heads} heads");
        }
        Ok(Self { t, c, heads, hd: c / heads, scale: 1.0 / ((c / heads) as f32).sqrt() })
    }

    fn of(l: &Layout, heads: usize) -> Result<(usize, Self)> {
        let [b, t, c3] = l.dims() else { candle_core::bail!("causal attention: expected qkv of rank 3, got {:?}", l.dims()) };
        if heads == 0 || *c3 % (3 * heads) != 0 {
            candle_core::bail!("causal attention: {c3} packed features are not 3 x {heads} heads");
        }
        let c = c3 / 3;
        let hd = c / heads;
        Ok((*b, Self { t: *t, c, heads, hd, scale: 1.0 / (hd as f32).sqrt() }))
    }

    fn q(&self, head: usize) -> View {
        View::rows(head * self.hd, 3 * self.c)
    }

    fn k(&self, head: usize) -> View {
        View::rows(self.c + head * self.hd, 3 * self.c)
    }

    fn v(&self, head: usize) -> View {
        View::rows(2 * self.c + head * self.hd, 3 * self.c)
    }

    /// The head's columns of a `(T, C)` output or gradient.
    fn out(&self, head: usize) -> View {
        View::rows(head * self.hd, self.c)
    }

    /// The attention weights `P = softmax(scale Q K^T + mask)` of one head,
    /// 0 right of the diagonal. Only the scores a query block can see are
    /// computed (see [`causal_blocks`]).
    fn weights(&self, qkv: &[f32], head: usize, p: &mut [f32]) {
        let (t, sq) = (self.t, View::rows(0, self.t));
        for (r0, r1) in causal_blocks(t) {
            gemm(r1 - r0, r1, self.hd, p, sq.at(r0, 0), qkv, self.q(head).at(r0, 0), qkv, self.k(head).t(), self.scale, false);
        }
        causal_softmax(p, t);
    }
}

/// Query rows per block of the causal products.
const CAUSAL_BLOCK: usize = 32;

/// The query blocks `[r0, r1)` of a `t`-token sequence. Block `[r0, r1)`
/// sees keys `0..r1` only, so its products skip the masked columns `r1..t`
/// (and, transposed, a key block `[c0, c1)` is seen by queries `c0..t`
/// only): about 64% of the full products at 104 tokens.
fn causal_blocks(t: usize) -> impl Iterator<Item = (usize, usize)> {
    (0..t).step_by(CAUSAL_BLOCK).map(move |r0| (r0, (r0 + CAUSAL_BLOCK).min(t)))
}

struct CausalAttention {
    heads: usize,
}

struct CausalAttentionBackward {
    heads: usize,
}

impl CustomOp1 for CausalAttention {
    fn name(&self) -> &'static str {
        "fused-causal-attention"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let qkv = f32_slice(s, l, self.name())?;
        let (b, d) = Dims::of(l, self.heads)?;
        Ok((CpuStorage::F32(attention_forward(qkv, d, false).0), Shape::from((b, d.t, d.c))))
    }

    fn bwd(&self, qkv: &Tensor, _y: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(qkv.apply_op2_no_bwd(&grad.contiguous()?, &CausalAttentionBackward { heads: self.heads })?))
    }
}

impl candle_core::CustomOp2 for CausalAttentionBackward {
    fn name(&self) -> &'static str {
        "fused-causal-attention-backward"
    }

    /// With `P` recomputed and `G = dY`: `dV = P^T G`, `dP = G V^T`,
    /// `dS = P * (dP - rowsum(dP * P))`, `dQ = scale dS K`, `dK = scale dS^T Q`.
    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let (qkv, g) = (f32_slice(s1, l1, self.name())?, f32_slice(s2, l2, self.name())?);
        let (b, d) = Dims::of(l1, self.heads)?;
        if g.len() != b * d.t * d.c {
            candle_core::bail!("{}: the gradient has {} values, expected {}", self.name(), g.len(), b * d.t * d.c);
        }
        Ok((CpuStorage::F32(attention_backward(qkv, g, d, None)), l1.shape().clone()))
    }
}

/// `y (B, T, C)` from packed `qkv (B, T, 3C)`, one sequence per task; with
/// `keep`, also the attention weights `(B, h, T, T)` for
/// [`attention_backward`].
pub(crate) fn attention_forward(qkv: &[f32], d: Dims, keep: bool) -> (Vec<f32>, Option<Vec<f32>>) {
    let (t, sq) = (d.t, View::rows(0, d.t));
    if t * d.c == 0 {
        return (Vec::new(), keep.then(Vec::new));
    }
    let b = qkv.len() / (t * 3 * d.c);
    let mut y = vec![0f32; qkv.len() / 3];
    let mut kept = keep.then(|| vec![0f32; b * d.heads * t * t]);
    // `p` holds the weights of every head at `head * stride` (kept), or of one
    // head at a time (stride 0, a scratch buffer reused across heads).
    let work = |y: &mut [f32], x: &[f32], p: &mut [f32], stride: usize| {
        for head in 0..d.heads {
            let p = &mut p[head * stride..][..t * t];
            d.weights(x, head, p);
            for (r0, r1) in causal_blocks(t) {
                gemm(r1 - r0, d.hd, r1, y, d.out(head).at(r0, 0), p, sq.at(r0, 0), x, d.v(head), 1.0, false);
            }
        }
    };
    let chunks = y.par_chunks_mut(t * d.c).zip(qkv.par_chunks(t * 3 * d.c));
    match kept.as_mut() {
        Some(k) => chunks.zip(k.par_chunks_mut(d.heads * t * t)).for_each(|((y, x), p)| work(y, x, p, t * t)),
        None => chunks.for_each(|(y, x)| work(y, x, &mut vec![0f32; t * t], 0)),
    }
    (y, kept)
}

/// `dqkv (B, T, 3C)` from `qkv` and the output gradient `g (B, T, C)`, with
/// the weights the forward kept, or recomputed when `kept` is `None` (see
/// [`CausalAttentionBackward`]).
pub(crate) fn attention_backward(qkv: &[f32], g: &[f32], d: Dims, kept: Option<&[f32]>) -> Vec<f32> {
    let t = d.t;
    let per_seq = d.heads * t * t;
    let mut dx = vec![0f32; qkv.len()];
    if t * d.c == 0 {
        return dx;
    }
    let work = |dx: &mut [f32], x: &[f32], g: &[f32], kept: Option<&[f32]>| {
        let (mut p, mut dp) = (vec![0f32; if kept.is_some() { 0 } else { t * t }], vec![0f32; t * t]);
        let sq = View::rows(0, t);
        for head in 0..d.heads {
            let p: &[f32] = match kept {
                Some(k) => &k[head * t * t..(head + 1) * t * t],
                None => {
                    d.weights(x, head, &mut p);
                    &p
                }
            };
            // dV = P^T G: key block [c0, c1) gathers from queries c0..t.
            for (c0, c1) in causal_blocks(t) {
                gemm(c1 - c0, d.hd, t - c0, dx, d.v(head).at(c0, 0), p, sq.t().at(c0, c0), g, d.out(head).at(c0, 0), 1.0, false);
            }
            // dP = G V^T on the visible scores, then dS = P (dP - rowsum(dP P)).
            for (r0, r1) in causal_blocks(t) {
                gemm(r1 - r0, r1, d.hd, &mut dp, sq.at(r0, 0), g, d.out(head).at(r0, 0), x, d.v(head).t(), 1.0, false);
            }
            for (i, (pr, dr)) in p.chunks(t).zip(dp.chunks_mut(t)).enumerate() {
                let (live, masked) = dr.split_at_mut(i + 1);
                let dot = crate::kernels::vector_math::dot(&pr[..i + 1], live);
                live.iter_mut().zip(pr).for_each(|(dv, &pv)| *dv = pv * (*dv - dot));
                masked.fill(0.0);
            }
            // dQ = scale dS K and dK = scale dS^T Q, over the visible blocks.
            for (r0, r1) in causal_blocks(t) {
                gemm(r1 - r0, d.hd, r1, dx, d.q(head).at(r0, 0), &dp, sq.at(r0, 0), x, d.k(head), d.scale, false);
                gemm(r1 - r0, d.hd, t - r0, dx, d.k(head).at(r0, 0), &dp, sq.t().at(r0, r0), x, d.q(head).at(r0, 0), d.scale, false);
            }
        }
    };
    let chunks = dx.par_chunks_mut(t * 3 * d.c).zip(qkv.par_chunks(t * 3 * d.c).zip(g.par_chunks(t * d.c)));
    match kept {
        Some(k) => chunks.zip(k.par_chunks(per_seq)).for_each(|((dx, (x, g)), k)| work(dx, x, g, Some(k))),
        None => chunks.for_each(|(dx, (x, g))| work(dx, x, g, None)),
    }
    dx
}

/// Causal self-attention over a packed projection, without a cache.
///
/// # Shapes
/// `qkv: (B, T, 3C)` (queries, keys, values side by side, heads of `C / heads`
/// within each) -> `(B, T, C)`, heads side by side, as
/// `softmax(Q K^T / sqrt(hd) + causal mask) V` transposed back.
pub fn causal_attention(qkv: &Tensor, heads: usize) -> Result<Tensor> {
    qkv.contiguous()?.apply_op1(CausalAttention { heads })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testing::{check, var};
    use candle_core::D;
    use proptest::prelude::*;

    /// The composite version the model runs with fused ops off.
    fn composite(qkv: &Tensor, heads: usize) -> Tensor {
        let (b, t, c3) = qkv.dims3().unwrap();
        let (c, hd) = (c3 / 3, c3 / 3 / heads);
        let split = |i: usize| qkv.narrow(D::Minus1, i * c, c).unwrap().reshape((b, t, heads, hd)).unwrap().transpose(1, 2).unwrap().contiguous().unwrap();
        let (q, k, v) = (split(0), split(1), split(2));
        let mask = crate::model::causal_mask(t, 0, qkv.device()).unwrap();
        let att = (q.matmul(&k.t().unwrap()).unwrap() * (1.0 / (hd as f64).sqrt())).unwrap().broadcast_add(&mask).unwrap();
        let att = crate::ops::softmax_last(&att).unwrap();
        att.matmul(&v).unwrap().transpose(1, 2).unwrap().reshape((b, t, c)).unwrap()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn attention_matches_the_composite(b in 1usize..4, t in 1usize..40, heads in 1usize..5, hd in 1usize..12, scale in 0.1f32..3.0, seed in any::<u64>()) {
            crate::kernels::testing::reseed(seed);
            let qkv = var(&[b, t, 3 * heads * hd], scale);
            check(&[qkv], |x| causal_attention(&x[0], heads).unwrap(), |x| composite(&x[0], heads));
        }
    }

    #[test]
    fn an_empty_sequence_gives_an_empty_output_and_gradient() {
        let x = candle_core::Var::zeros((2, 0, 6), candle_core::DType::F32, &candle_core::Device::Cpu).unwrap();
        let y = causal_attention(x.as_tensor(), 2).unwrap();
        assert_eq!(y.dims(), &[2, 0, 2]);
        let g = y.sum_all().unwrap().backward().unwrap();
        assert_eq!(g.get(x.as_tensor()).unwrap().dims(), &[2, 0, 6]);
    }

    #[test]
    fn packed_features_must_split_into_heads() {
        let x = Tensor::zeros((1, 2, 9), candle_core::DType::F32, &candle_core::Device::Cpu).unwrap();
        assert!(causal_attention(&x, 2).unwrap_err().to_string().contains("3 x 2 heads"));
    }
}
