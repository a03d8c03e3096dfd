//! Fused CPU operations with hand-written backward passes, as candle custom
//! ops: softmax over the last axis, layer norm and the exact GELU
//! (linear layers are in [`crate::dense`], the image encoder's convolutions
//! in [`crate::trunk`]). candle's composite versions build many small nodes
//! whose backward passes reduce over leading axes on one thread; these run
//! each pass as one loop over rows, split across threads, and reduce scale
//! gradients with per-thread partial sums.
//!
//! Every op is checked against the composite candle version (forward and
//! gradients within 1e-4 relative error) by the property tests below.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor};

use crate::buffers::f32_slice;
use crate::vector_math::{dot, gelu_and_slope_into, gelu_into, sum, sum_sq_dev};
use rayon::prelude::*;

/// Rows per parallel task: small enough to spread work, large enough to amortise.
pub(crate) const ROWS_PER_TASK: usize = 64;
/// Elements per parallel task of an elementwise op.
const ELEMS_PER_TASK: usize = 16 * 1024;

fn last_dim(l: &Layout) -> usize {
    l.dims().last().copied().unwrap_or(1).max(1)
}

// ---------------------------------------------------------------- softmax

struct Softmax;
struct SoftmaxBackward;

impl CustomOp1 for Softmax {
    fn name(&self) -> &'static str {
        "fused-softmax"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l, self.name())?;
        let c = last_dim(l);
        let mut y = vec![0f32; x.len()];
        y.par_chunks_mut(c * ROWS_PER_TASK).zip(x.par_chunks(c * ROWS_PER_TASK)).for_each(
            |(yc, xc)| {
                for (yr, xr) in yc.chunks_mut(c).zip(xc.chunks(c)) {
                    let m = xr.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let mut sum = 0f32;
                    for (o, &v) in yr.iter_mut().zip(xr) {
                        *o = (v - m).exp();
                        sum += *o;
                    }
                    let inv = 1.0 / sum;
                    yr.iter_mut().for_each(|o| *o *= inv);
                }
            },
        );
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(res.apply_op2_no_bwd(&grad_res.contiguous()?, &SoftmaxBackward)?))
    }
}

impl CustomOp2 for SoftmaxBackward {
    fn name(&self) -> &'static str {
        "fused-softmax-backward"
    }

    /// `dx = y * (g - sum(g * y))` per row.
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (y, g) = (f32_slice(s1, l1, self.name())?, f32_slice(s2, l2, self.name())?);
        let c = last_dim(l1);
        let mut dx = vec![0f32; y.len()];
        dx.par_chunks_mut(c * ROWS_PER_TASK)
            .zip(y.par_chunks(c * ROWS_PER_TASK).zip(g.par_chunks(c * ROWS_PER_TASK)))
            .for_each(|(dc, (yc, gc))| {
                for ((dr, yr), gr) in dc.chunks_mut(c).zip(yc.chunks(c)).zip(gc.chunks(c)) {
                    let dot: f32 = yr.iter().zip(gr).map(|(a, b)| a * b).sum();
                    for ((d, &yv), &gv) in dr.iter_mut().zip(yr).zip(gr) {
                        *d = yv * (gv - dot);
                    }
                }
            });
        Ok((CpuStorage::F32(dx), l1.shape().clone()))
    }
}

/// Softmax over the last axis (f32), differentiable.
pub fn softmax_last(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Softmax)
}

// ------------------------------------------------------------- layer norm

struct LayerNormOp {
    eps: f32,
}
struct LayerNormBackward {
    eps: f32,
}

/// Per row: mean and 1 / sqrt(var + eps).
fn moments(xr: &[f32], eps: f32) -> (f32, f32) {
    let c = xr.len() as f32;
    let mean = sum(xr) / c;
    let var = sum_sq_dev(xr, mean) / c;
    (mean, 1.0 / (var + eps).sqrt())
}

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "fused-layer-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, w, b) = (
            f32_slice(s1, l1, self.name())?,
            f32_slice(s2, l2, self.name())?,
            f32_slice(s3, l3, self.name())?,
        );
        let c = last_dim(l1);
        if w.len() != c || b.len() != c {
            candle_core::bail!("{}: weight and bias must have {c} values", self.name());
        }
        Ok((CpuStorage::F32(layer_norm_rows(x, w, b, self.eps)), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let c = w.elem_count();
        let n = x.elem_count() / c;
        let packed =
            x.apply_op3_no_bwd(w, &g.contiguous()?, &LayerNormBackward { eps: self.eps })?; // (n + 2, c)
        let dx = packed.narrow(0, 0, n)?.reshape(x.shape())?;
        let dw = packed.narrow(0, n, 1)?.reshape(w.shape())?;
        let db = packed.narrow(0, n + 1, 1)?.reshape(w.shape())?;
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

impl CustomOp3 for LayerNormBackward {
    fn name(&self) -> &'static str {
        "fused-layer-norm-backward"
    }

    /// Rows `0..n`: `dx = rstd * (g w - mean(g w) - xhat * mean(g w xhat))`;
    /// row `n`: `dw = sum(g * xhat)`; row `n + 1`: `db = sum(g)`.
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, w, g) = (
            f32_slice(s1, l1, self.name())?,
            f32_slice(s2, l2, self.name())?,
            f32_slice(s3, l3, self.name())?,
        );
        let c = last_dim(l1);
        let n = x.len() / c;
        if g.len() != x.len() || w.len() != c {
            candle_core::bail!(
                "{}: {} inputs, {} gradients, {} weights for rows of {c}",
                self.name(),
                x.len(),
                g.len(),
                w.len()
            );
        }
        Ok((CpuStorage::F32(layer_norm_backward_rows(x, w, g, self.eps)), Shape::from((n + 2, c))))
    }
}

/// Layer norm of each row of `x` (rows of `w.len()` values): the fused
/// op's forward, which the trainer's host player also runs so that its
/// arithmetic is the training pass's.
pub fn layer_norm_rows(x: &[f32], w: &[f32], b: &[f32], eps: f32) -> Vec<f32> {
    let c = w.len();
    let mut y = vec![0f32; x.len()];
    y.par_chunks_mut(c * ROWS_PER_TASK).zip(x.par_chunks(c * ROWS_PER_TASK)).for_each(
        |(yc, xc)| {
            for (yr, xr) in yc.chunks_mut(c).zip(xc.chunks(c)) {
                let (mean, rstd) = moments(xr, eps);
                for (j, (o, &v)) in yr.iter_mut().zip(xr).enumerate() {
                    *o = (v - mean) * rstd * w[j] + b[j];
                }
            }
        },
    );
    y
}

/// The layer norm's gradients for upstream `g`: rows `0..n` hold `dx`, row
/// `n` `dw`, row `n + 1` `db` (see [`LayerNormBackward`]).
pub(crate) fn layer_norm_backward_rows(x: &[f32], w: &[f32], g: &[f32], eps: f32) -> Vec<f32> {
    let c = w.len();
    let n = x.len() / c;
    let mut out = vec![0f32; (n + 2) * c];
    let (dx, sums) = out.split_at_mut(n * c);
    let partial: Vec<Vec<f32>> = dx
        .par_chunks_mut(c * ROWS_PER_TASK)
        .zip(x.par_chunks(c * ROWS_PER_TASK).zip(g.par_chunks(c * ROWS_PER_TASK)))
        .map(|(dc, (xc, gc))| {
            let (mut dw, mut db) = (vec![0f32; c], vec![0f32; c]);
            let (mut xhat, mut gw) = (vec![0f32; c], vec![0f32; c]);
            for ((dr, xr), gr) in dc.chunks_mut(c).zip(xc.chunks(c)).zip(gc.chunks(c)) {
                let (mean, rstd) = moments(xr, eps);
                // Each pass over the row is a plain element-wise loop (vectorised);
                // the two row sums use lane reductions.
                xhat.iter_mut().zip(xr).for_each(|(h, &v)| *h = (v - mean) * rstd);
                gw.iter_mut().zip(gr).zip(w).for_each(|((o, &gv), &wv)| *o = gv * wv);
                let (m1, m2) = (sum(&gw) / c as f32, dot(&gw, &xhat) / c as f32);
                for (((a, b), &gv), &h) in dw.iter_mut().zip(db.iter_mut()).zip(gr).zip(&xhat) {
                    *a += gv * h;
                    *b += gv;
                }
                for ((d, &gwv), &h) in dr.iter_mut().zip(&gw).zip(&xhat) {
                    *d = rstd * (gwv - m1 - h * m2);
                }
            }
            dw.extend_from_slice(&db);
            dw
        })
        .collect();
    for p in partial {
        sums.iter_mut().zip(&p).for_each(|(s, v)| *s += v);
    }
    out
}

/// Layer norm over the last axis with scale `w` and shift `b` (both `(C)`).
pub fn layer_norm(x: &Tensor, w: &Tensor, b: &Tensor, eps: f64) -> Result<Tensor> {
    x.contiguous()?.apply_op3(&w.contiguous()?, &b.contiguous()?, LayerNormOp { eps: eps as f32 })
}

/// `a += b` elementwise, split across threads.
pub(crate) fn add_into(a: &mut [f32], b: &[f32]) {
    a.par_chunks_mut(ELEMS_PER_TASK)
        .zip(b.par_chunks(ELEMS_PER_TASK))
        .for_each(|(x, y)| x.iter_mut().zip(y).for_each(|(u, v)| *u += v));
}

// ------------------------------------------------------------------- GELU

struct Gelu;
struct GeluBackward;

impl CustomOp1 for Gelu {
    fn name(&self) -> &'static str {
        "fused-gelu"
    }

    /// `x Phi(x)` elementwise.
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l, self.name())?;
        Ok((CpuStorage::F32(gelu_values(x)), l.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(x.apply_op2_no_bwd(&grad.contiguous()?, &GeluBackward)?))
    }
}

impl CustomOp2 for GeluBackward {
    fn name(&self) -> &'static str {
        "fused-gelu-backward"
    }

    /// `dx = g (Phi(x) + x phi(x))`.
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, g) = (f32_slice(s1, l1, self.name())?, f32_slice(s2, l2, self.name())?);
        Ok((CpuStorage::F32(gelu_gradient(x, g, self.name())?), l1.shape().clone()))
    }
}

/// `x Phi(x)` of every value, in parallel.
pub(crate) fn gelu_values(x: &[f32]) -> Vec<f32> {
    let mut y = vec![0f32; x.len()];
    y.par_chunks_mut(ELEMS_PER_TASK)
        .zip(x.par_chunks(ELEMS_PER_TASK))
        .for_each(|(yc, xc)| gelu_into(xc, None, yc));
    y
}

/// `(x Phi(x), Phi(x) + x phi(x))` at `x = u + b` (the bias `b` added to every
/// row of `u`, whose rows are `b.len()` long): the GELU and its slope, in
/// parallel. The bias is added to each task's rows while they are in cache,
/// so the product before it can be written without a bias fill.
pub(crate) fn gelu_values_and_slopes(u: &mut [f32], b: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (n, width) = (u.len(), b.len().max(1));
    assert_eq!(n % width, 0, "gelu: {n} values are not rows of {width}");
    let per = (ELEMS_PER_TASK / width).max(1) * width; // whole rows per task
    let (mut y, mut slope) = (Vec::with_capacity(n), Vec::with_capacity(n));
    y.spare_capacity_mut()[..n]
        .par_chunks_mut(per)
        .zip(slope.spare_capacity_mut()[..n].par_chunks_mut(per))
        .zip(u.par_chunks_mut(per))
        .for_each(|((yc, sc), uc)| {
            if !b.is_empty() {
                uc.chunks_mut(width)
                    .for_each(|row| row.iter_mut().zip(b).for_each(|(v, bv)| *v += bv));
            }
            gelu_and_slope_into(uc, yc, sc)
        });
    // SAFETY: the chunks cover the first n slots of both, and
    // `gelu_and_slope_into` writes every value of its outputs.
    unsafe {
        y.set_len(n);
        slope.set_len(n);
    }
    (y, slope)
}

/// `y += x + b` with the bias `b` added to every row (rows are `b.len()`
/// long): a residual connection and the bias of the product that wrote `y`,
/// in one pass.
pub(crate) fn add_residual_and_bias(y: &mut [f32], x: &[f32], b: &[f32]) {
    let width = b.len().max(1);
    assert!(
        y.len() == x.len() && y.len().is_multiple_of(width),
        "residual: {} outputs, {} inputs, rows of {width}",
        y.len(),
        x.len()
    );
    let per = (ELEMS_PER_TASK / width).max(1) * width;
    y.par_chunks_mut(per).zip(x.par_chunks(per)).for_each(|(yc, xc)| {
        for (yr, xr) in yc.chunks_mut(width).zip(xc.chunks(width)) {
            yr.iter_mut().zip(xr).zip(b).for_each(|((o, &xv), &bv)| *o += xv + bv);
        }
    });
}

/// `g * slope` in place: the GELU's backward from the slopes its forward kept.
pub(crate) fn mul_into(g: &mut [f32], slope: &[f32]) {
    g.par_chunks_mut(ELEMS_PER_TASK)
        .zip(slope.par_chunks(ELEMS_PER_TASK))
        .for_each(|(a, b)| a.iter_mut().zip(b).for_each(|(u, v)| *u *= v));
}

/// `dx = g (Phi(x) + x phi(x))`; `what` names the caller in the length error.
pub(crate) fn gelu_gradient(x: &[f32], g: &[f32], what: &str) -> Result<Vec<f32>> {
    if x.len() != g.len() {
        candle_core::bail!("{what}: {} inputs but {} gradients", x.len(), g.len());
    }
    let mut dx = vec![0f32; x.len()];
    dx.par_chunks_mut(ELEMS_PER_TASK)
        .zip(x.par_chunks(ELEMS_PER_TASK).zip(g.par_chunks(ELEMS_PER_TASK)))
        .for_each(|(dc, (xc, gc))| gelu_into(xc, Some(gc), dc));
    Ok(dx)
}

/// The exact (erf) GELU `x Phi(x)`, as candle's `gelu_erf` and ONNX `Gelu`.
pub fn gelu(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Gelu)
}

// --------------------------------------------------------- positions

struct AddPositions;
struct SumLeading;

impl CustomOp2 for AddPositions {
    fn name(&self) -> &'static str {
        "fused-add-positions"
    }

    /// `x (B, T, C) + pos (T, C)` for every sequence (one leading axis: the
    /// one the backward's [`SumLeading`] sums over).
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, pos) = (f32_slice(s1, l1, self.name())?, f32_slice(s2, l2, self.name())?);
        if l1.dims().split_first().map(|(_, rest)| rest) != Some(l2.dims()) {
            candle_core::bail!(
                "{}: positions {:?} do not match the trailing dimensions of {:?}",
                self.name(),
                l2.dims(),
                l1.dims()
            );
        }
        let mut y = vec![0f32; x.len()];
        if !pos.is_empty() {
            y.par_chunks_mut(pos.len()).zip(x.par_chunks(pos.len())).for_each(|(o, xr)| {
                o.iter_mut().zip(xr).zip(pos).for_each(|((o, &v), &p)| *o = v + p)
            });
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        pos: &Tensor,
        _y: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let dpos = grad.apply_op1_no_bwd(&SumLeading)?.reshape(pos.shape())?;
        Ok((Some(grad), Some(dpos)))
    }
}

/// Parallel tasks of [`SumLeading`]: column blocks of the summed rows.
const SUM_COLUMNS_PER_TASK: usize = 1024;

impl CustomOp1 for SumLeading {
    fn name(&self) -> &'static str {
        "fused-sum-leading"
    }

    /// `g (B, ..)` -> the sum over its first axis, flattened: each task sums
    /// a block of columns down all `B` rows (contiguous reads, no shared sums).
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = f32_slice(s, l, self.name())?;
        let b = l.dims().first().copied().unwrap_or(1);
        let width = g.len().checked_div(b).unwrap_or(0);
        let mut out = vec![0f32; width];
        out.par_chunks_mut(SUM_COLUMNS_PER_TASK).enumerate().for_each(|(i, o)| {
            let (c0, n) = (i * SUM_COLUMNS_PER_TASK, o.len());
            for row in g.chunks(width.max(1)) {
                o.iter_mut().zip(&row[c0..c0 + n]).for_each(|(s, v)| *s += v);
            }
        });
        Ok((CpuStorage::F32(out), Shape::from(width)))
    }
}

/// `x (B, T, C) + pos (T, C)` (learned positions added to every sequence),
/// whose backward sums the positions' gradient over the sequences in
/// parallel: candle's broadcast add reduces over the leading axis on one
/// thread, which took as long as the rest of the add's backward.
pub fn add_positions(x: &Tensor, pos: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op2(&pos.contiguous()?, AddPositions)
}

/// A linear layer `x W^T + b` (W stored `(out, in)` as candle-nn holds it),
/// as one [`crate::dense::dense`] product over all rows: the weight gradient
/// is then one reduction instead of a batch of GEMMs summed over the leading axis.
pub fn linear(x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
    let dims = x.dims().to_vec();
    let cin = *dims.last().unwrap_or(&1);
    let rows = x.elem_count() / cin.max(1);
    let y = crate::dense::dense(&x.reshape((rows, cin))?, w, b)?;
    let mut out = dims;
    *out.last_mut().expect("rank >= 1") = w.dim(0)?;
    y.reshape(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{check, var};
    use candle_core::{Device, Var, D};
    use proptest::prelude::*;

    fn composite_softmax(x: &Tensor) -> Tensor {
        let m = x.max_keepdim(D::Minus1).unwrap();
        let e = x.broadcast_sub(&m).unwrap().exp().unwrap();
        e.broadcast_div(&e.sum_keepdim(D::Minus1).unwrap()).unwrap()
    }

    fn composite_layer_norm(x: &Tensor, w: &Tensor, b: &Tensor) -> Tensor {
        let mean = x.mean_keepdim(D::Minus1).unwrap();
        let xc = x.broadcast_sub(&mean).unwrap();
        let var = xc.sqr().unwrap().mean_keepdim(D::Minus1).unwrap();
        let xn = xc.broadcast_div(&(var + 1e-5).unwrap().sqrt().unwrap()).unwrap();
        xn.broadcast_mul(w).unwrap().broadcast_add(b).unwrap()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn softmax_matches_the_composite(rows in 1usize..300, c in 1usize..130, scale in 0.1f32..8.0, seed in any::<u64>()) {
            crate::testing::reseed(seed);
            let x = var(&[rows, c], scale);
            // The reference runs in f64: the f32 composite's own rounding alone
            // reached 1.6e-4 on large logits.
            check(&[x], |t| softmax_last(&t[0]).unwrap(), |t| {
                composite_softmax(&t[0].to_dtype(candle_core::DType::F64).unwrap()).to_dtype(candle_core::DType::F32).unwrap()
            });
        }

        #[test]
        fn positions_add_as_broadcast_add(b in 1usize..5, t in 1usize..40, c in 1usize..70, seed in any::<u64>()) {
            crate::testing::reseed(seed);
            let (x, pos) = (var(&[b, t, c], 1.0), var(&[t, c], 1.0));
            check(&[x, pos], |v| add_positions(&v[0], &v[1]).unwrap(), |v| v[0].broadcast_add(&v[1]).unwrap());
        }

        #[test]
        fn layer_norm_matches_the_composite(b in 1usize..4, rows in 1usize..200, c in 3usize..130, scale in 0.1f32..5.0, seed in any::<u64>()) {
            crate::testing::reseed(seed);
            // Not c = 2: there x_hat is +-1 whatever x is, the input gradient is
            // zero up to epsilon's effect, and both versions return only rounding
            // noise, so a relative comparison measures nothing.
            // Rows whose values nearly coincide (likely with 2 or 3 features) are
            // ill-conditioned in any f32 layer norm: x - mean keeps few digits,
            // and both versions' gradients drifted apart by up to 1e-2. So the
            // features are a ramp of step `scale` (centred) plus noise of a fifth
            // of it: neighbours stay apart by five standard deviations.
            let ramp = Tensor::arange(0u32, c as u32, &Device::Cpu).unwrap().to_dtype(candle_core::DType::F32).unwrap();
            let ramp = ((ramp - (c as f64 - 1.0) / 2.0).unwrap() * scale as f64).unwrap();
            let x = Var::from_tensor(&var(&[b, rows, c], 0.2 * scale).as_tensor().broadcast_add(&ramp).unwrap()).unwrap();
            let (w, bias) = (var(&[c], 1.0), var(&[c], 1.0));
            // The reference runs in f64, free of the composite's own rounding.
            let f64s = |t: &Tensor| t.to_dtype(candle_core::DType::F64).unwrap();
            check(&[x, w, bias], |t| layer_norm(&t[0], &t[1], &t[2], 1e-5).unwrap(), |t| {
                composite_layer_norm(&f64s(&t[0]), &f64s(&t[1]), &f64s(&t[2])).to_dtype(candle_core::DType::F32).unwrap()
            });
        }

        #[test]
        fn gelu_matches_candle_gelu_erf(rows in 1usize..200, c in 1usize..100, scale in 0.1f32..6.0, seed in any::<u64>()) {
            crate::testing::reseed(seed);
            let x = var(&[rows, c], scale);
            check(&[x], |t| gelu(&t[0]).unwrap(), |t| t[0].gelu_erf().unwrap());
        }

        #[test]
        fn linear_matches_candle_nn(b in 1usize..4, rows in 1usize..100, cin in 1usize..70, cout in 1usize..70, seed in any::<u64>()) {
            crate::testing::reseed(seed);
            let (x, w, bias) = (var(&[b, rows, cin], 1.0), var(&[cout, cin], 0.3), var(&[cout], 1.0));
            check(
                &[x, w, bias],
                |t| linear(&t[0], &t[1], Some(&t[2])).unwrap(),
                |t| candle_core::Module::forward(&candle_nn::Linear::new(t[1].clone(), Some(t[2].clone())), &t[0]).unwrap(),
            );
        }
    }

    #[test]
    fn positions_of_another_shape_are_an_error() {
        let x = Tensor::zeros((2, 3, 4), candle_core::DType::F32, &Device::Cpu).unwrap();
        let pos = Tensor::zeros((4, 4), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(add_positions(&x, &pos).unwrap_err().to_string().contains("do not match"));
    }

    #[test]
    fn a_row_of_huge_logits_stays_finite() {
        let x = Tensor::new(&[[1e30f32, 0.0, -1e30], [80.0, 80.0, 80.0]], &Device::Cpu).unwrap();
        let y: Vec<Vec<f32>> = softmax_last(&x).unwrap().to_vec2().unwrap();
        assert_eq!(y[0], vec![1.0, 0.0, 0.0]);
        assert!(y[1].iter().all(|v| (v - 1.0 / 3.0).abs() < 1e-6));
    }
}
