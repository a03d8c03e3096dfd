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

use crate::dense::{gemm, View};
use crate::fused::f32_slice;

/// Causal softmax of each row of the `t x t` scores in place: row `i` keeps
/// keys `0..=i`, the rest become 0.
fn causal_softmax(s: &mut [f32], t: usize) {
    for (i, row) in s.chunks_mut(t).enumerate() {
        let (live, masked) = row.split_at_mut(i + 1);
        let m = live.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let inv = 1.0 / crate::vector_math::exp_shifted(live, m);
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

    /// The attention weights `P = softmax(scale Q K^T + mask)` of one head.
    fn weights(&self, qkv: &[f32], head: usize, p: &mut [f32]) {
        let t = self.t;
        gemm(t, t, self.hd, p, View::rows(0, t), qkv, self.q(head), qkv, self.k(head).t(), self.scale, false);
        causal_softmax(p, t);
    }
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
        Ok((CpuStorage::F32(attention_forward(qkv, d)), Shape::from((b, d.t, d.c))))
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
        Ok((CpuStorage::F32(attention_backward(qkv, g, d)), l1.shape().clone()))
    }
}

/// `y (B, T, C)` from packed `qkv (B, T, 3C)`, one sequence per task.
pub(crate) fn attention_forward(qkv: &[f32], d: Dims) -> Vec<f32> {
    let t = d.t;
    let mut y = vec![0f32; qkv.len() / 3];
    y.par_chunks_mut(t * d.c).zip(qkv.par_chunks(t * 3 * d.c)).for_each(|(y, x)| {
        let mut p = vec![0f32; t * t];
        for head in 0..d.heads {
            d.weights(x, head, &mut p);
            gemm(t, d.hd, t, y, d.out(head), &p, View::rows(0, t), x, d.v(head), 1.0, false);
        }
    });
    y
}

/// `dqkv (B, T, 3C)` from `qkv` and the output gradient `g (B, T, C)`, the
/// weights recomputed (see [`CausalAttentionBackward`]).
pub(crate) fn attention_backward(qkv: &[f32], g: &[f32], d: Dims) -> Vec<f32> {
    let t = d.t;
    let mut dx = vec![0f32; qkv.len()];
    dx.par_chunks_mut(t * 3 * d.c).zip(qkv.par_chunks(t * 3 * d.c).zip(g.par_chunks(t * d.c))).for_each(|(dx, (x, g))| {
        let (mut p, mut dp) = (vec![0f32; t * t], vec![0f32; t * t]);
        let square = View::rows(0, t);
        for head in 0..d.heads {
            d.weights(x, head, &mut p);
            gemm(t, d.hd, t, dx, d.v(head), &p, square.t(), g, d.out(head), 1.0, false);
            gemm(t, t, d.hd, &mut dp, square, g, d.out(head), x, d.v(head).t(), 1.0, false);
            for (pr, dr) in p.chunks(t).zip(dp.chunks_mut(t)) {
                let dot: f32 = pr.iter().zip(dr.iter()).map(|(a, b)| a * b).sum();
                dr.iter_mut().zip(pr).for_each(|(dv, &pv)| *dv = pv * (*dv - dot));
            }
            gemm(t, d.hd, t, dx, d.q(head), &dp, square, x, d.k(head), d.scale, false);
            gemm(t, d.hd, t, dx, d.k(head), &dp, square.t(), x, d.q(head), d.scale, false);
        }
    });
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
    use crate::fused::testing::{check, var};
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
        #![proptest_config(ProptestConfig::with_cases(24))]

        #[test]
        fn attention_matches_the_composite(b in 1usize..4, t in 1usize..40, heads in 1usize..5, hd in 1usize..12, scale in 0.1f32..3.0) {
            let qkv = var(&[b, t, 3 * heads * hd], scale);
            check(&[qkv], |x| causal_attention(&x[0], heads).unwrap(), |x| composite(&x[0], heads));
        }
    }

    #[test]
    fn packed_features_must_split_into_heads() {
        let x = Tensor::zeros((1, 2, 9), candle_core::DType::F32, &candle_core::Device::Cpu).unwrap();
        assert!(causal_attention(&x, 2).unwrap_err().to_string().contains("3 x 2 heads"));
    }
}
