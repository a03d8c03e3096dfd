//! Convolution as im2col and one GEMM, on channels-last (NHWC) activations
//! (issue 5). candle's CPU conv2d backward goes through a transposed
//! convolution and thin matrix products; here a convolution is
//!
//! `cols = im2col(x)` `(N * Ho * Wo, k * k * Cin)` (a custom op whose backward
//! is the scatter-add col2im), then `cols @ W'^T` with `W'` the weight
//! `(Cout, Cin, k, k)` reordered to `(Cout, k * k * Cin)`, then the bias.
//! The product is one 2-D GEMM forward and one per gradient, and with
//! channels last the output rows are already NHWC, so no transposes follow.
//! The weight keeps the `(Cout, Cin, k, k)` layout of ONNX `Conv`, so the
//! export does not change.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use crate::fused::{add_bias_relu, f32_slice};

/// The geometry of one square-kernel convolution on an NHWC input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Geometry {
    n: usize,
    h: usize,
    w: usize,
    c: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

impl Geometry {
    fn new(dims: &[usize], k: usize, stride: usize, pad: usize) -> Result<Self> {
        let [n, h, w, c] = dims else { candle_core::bail!("im2col: expected an NHWC input of rank 4, got {dims:?}") };
        let g = Self { n: *n, h: *h, w: *w, c: *c, k, stride, pad };
        if k == 0 || stride == 0 || g.h + 2 * pad < k || g.w + 2 * pad < k {
            candle_core::bail!("im2col: kernel {k}, stride {stride}, padding {pad} do not fit a {}x{} input", g.h, g.w);
        }
        Ok(g)
    }

    fn out_h(&self) -> usize {
        (self.h + 2 * self.pad - self.k) / self.stride + 1
    }

    fn out_w(&self) -> usize {
        (self.w + 2 * self.pad - self.k) / self.stride + 1
    }

    /// Columns of the patch matrix: `(ky, kx, c)`, channels fastest.
    fn patch(&self) -> usize {
        self.k * self.k * self.c
    }

    /// Calls `f(patch_offset, pixel_offset)` for every kernel tap of every
    /// output position of one image that reads a real pixel (not padding):
    /// the `c` values at `patch_offset` of the image's patch rows pair with
    /// the `c` values at `pixel_offset` of its NHWC pixels.
    fn for_each_tap(&self, mut f: impl FnMut(usize, usize)) {
        let (wo, p, c) = (self.out_w(), self.patch(), self.c);
        for oy in 0..self.out_h() {
            for ox in 0..wo {
                for ky in 0..self.k {
                    for kx in 0..self.k {
                        if let Some((iy, ix)) = self.source(oy, ox, ky, kx) {
                            f((oy * wo + ox) * p + (ky * self.k + kx) * c, (iy * self.w + ix) * c);
                        }
                    }
                }
            }
        }
    }

    /// The input row and column that kernel tap `(ky, kx)` of output
    /// `(oy, ox)` reads, or `None` in the padding.
    fn source(&self, oy: usize, ox: usize, ky: usize, kx: usize) -> Option<(usize, usize)> {
        let iy = (oy * self.stride + ky).checked_sub(self.pad)?;
        let ix = (ox * self.stride + kx).checked_sub(self.pad)?;
        (iy < self.h && ix < self.w).then_some((iy, ix))
    }
}

struct Im2Col(Geometry);
struct Col2Im(Geometry);

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let x = f32_slice(s, l, self.name())?;
        let (ho, wo, p, c) = (g.out_h(), g.out_w(), g.patch(), g.c);
        let mut cols = vec![0f32; g.n * ho * wo * p];
        cols.par_chunks_mut(ho * wo * p).zip(x.par_chunks(g.h * g.w * c)).for_each(|(out, img)| {
            g.for_each_tap(|dst, src| out[dst..dst + c].copy_from_slice(&img[src..src + c]));
        });
        Ok((CpuStorage::F32(cols), Shape::from((g.n * ho * wo, p))))
    }

    fn bwd(&self, _x: &Tensor, _cols: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&Col2Im(self.0))?))
    }
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im"
    }

    /// The adjoint of im2col: every patch entry is added back to the input
    /// pixel it was copied from. Images are independent, so each thread owns
    /// whole images and no two threads write the same value.
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let cols = f32_slice(s, l, self.name())?;
        let (ho, wo, p, c) = (g.out_h(), g.out_w(), g.patch(), g.c);
        if cols.len() != g.n * ho * wo * p {
            candle_core::bail!("col2im: {} values do not match the geometry {g:?}", cols.len());
        }
        let mut dx = vec![0f32; g.n * g.h * g.w * c];
        dx.par_chunks_mut(g.h * g.w * c).zip(cols.par_chunks(ho * wo * p)).for_each(|(img, rows)| {
            g.for_each_tap(|src, dst| img[dst..dst + c].iter_mut().zip(&rows[src..src + c]).for_each(|(d, v)| *d += v));
        });
        Ok((CpuStorage::F32(dx), Shape::from((g.n, g.h, g.w, c))))
    }
}

/// The convolution's output rows `(N Ho Wo, Cout)` (with the bias when
/// given) and the output geometry `(N, Ho, Wo, Cout)`.
fn conv_rows(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, stride: usize, pad: usize) -> Result<(Tensor, (usize, usize, usize, usize))> {
    let (cout, cin, k, k2) = weight.dims4()?;
    if k != k2 {
        candle_core::bail!("conv2d_nhwc: only square kernels, got {k}x{k2}");
    }
    let g = Geometry::new(x.dims(), k, stride, pad)?;
    if g.c != cin {
        candle_core::bail!("conv2d_nhwc: the input has {} channels, the weight expects {cin}", g.c);
    }
    let cols = x.contiguous()?.apply_op1(Im2Col(g))?; // (N Ho Wo, k k Cin)
    let w = weight.permute((0, 2, 3, 1))?.reshape((cout, g.patch()))?; // (Cout, k k Cin)
    Ok((crate::dense::dense(&cols, &w, bias)?, (g.n, g.out_h(), g.out_w(), cout)))
}

/// A 2-D convolution on channels-last input, with a square kernel, zero
/// padding `pad` and `stride`.
///
/// # Shapes
/// `x: (N, H, W, Cin)`, `weight: (Cout, Cin, k, k)` (the ONNX / candle layout),
/// `bias: (Cout)` -> `(N, Ho, Wo, Cout)`.
pub fn conv2d_nhwc(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, stride: usize, pad: usize) -> Result<Tensor> {
    let (y, out) = conv_rows(x, weight, bias, stride, pad)?;
    y.reshape(out)
}

/// `relu(residual + conv(x) + bias)` in one epilogue pass after the GEMM
/// (`residual` of the output's shape, or none).
///
/// # Shapes
/// as [`conv2d_nhwc`]; `residual: (N, Ho, Wo, Cout)`.
pub fn conv2d_nhwc_relu(x: &Tensor, weight: &Tensor, bias: &Tensor, stride: usize, pad: usize, residual: Option<&Tensor>) -> Result<Tensor> {
    let (y, out) = conv_rows(x, weight, None, stride, pad)?;
    let y = match residual {
        Some(r) => {
            let r = r.reshape(y.shape())?;
            (y + r)?
        }
        None => y,
    };
    add_bias_relu(&y, bias)?.reshape(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::{check, var};
    use candle_core::Device;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Forward and the gradients of input, weight and bias match candle's
        /// own conv2d (NCHW) within 1e-4. Square images only: candle's conv2d
        /// backward takes the output padding of both axes from the height, so
        /// it fails on inputs whose axes leave different stride remainders.
        #[test]
        fn conv_matches_candle_conv2d(
            n in 1usize..4, h in 1usize..12, cin in 1usize..6, cout in 1usize..7,
            k in prop::sample::select(vec![1usize, 3]), stride in 1usize..3, pad in 0usize..2,
        ) {
            prop_assume!(h + 2 * pad >= k);
            let (x, wt, b) = (var(&[n, cin, h, h], 1.0), var(&[cout, cin, k, k], 0.5), var(&[cout], 1.0));
            check(
                &[x, wt, b],
                |t| {
                    let nhwc = t[0].permute((0, 2, 3, 1)).unwrap();
                    conv2d_nhwc(&nhwc, &t[1], Some(&t[2]), stride, pad).unwrap().permute((0, 3, 1, 2)).unwrap()
                },
                |t| {
                    let y = t[0].conv2d(&t[1], pad, stride, 1, 1).unwrap();
                    y.broadcast_add(&t[2].reshape((1, cout, 1, 1)).unwrap()).unwrap()
                },
            );
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        /// On any geometry (non-square too), col2im is the adjoint of im2col:
        /// `<im2col(x), c> = <x, col2im(c)>`, which is what makes it im2col's
        /// exact gradient.
        #[test]
        fn col2im_is_the_adjoint_of_im2col(
            n in 1usize..3, h in 1usize..10, w in 1usize..10, c in 1usize..5,
            k in 1usize..4, stride in 1usize..3, pad in 0usize..2,
        ) {
            prop_assume!(h + 2 * pad >= k && w + 2 * pad >= k);
            let g = Geometry::new(&[n, h, w, c], k, stride, pad).unwrap();
            let x = var(&[n, h, w, c], 1.0).as_tensor().clone();
            let cols = x.apply_op1_no_bwd(&Im2Col(g)).unwrap();
            let probe = var(cols.dims(), 1.0).as_tensor().clone();
            let back = probe.apply_op1_no_bwd(&Col2Im(g)).unwrap();
            let lhs: f32 = (cols * &probe).unwrap().sum_all().unwrap().to_scalar().unwrap();
            let rhs: f32 = (x * back).unwrap().sum_all().unwrap().to_scalar().unwrap();
            prop_assert!((lhs - rhs).abs() <= 1e-4 * lhs.abs().max(1.0), "{lhs} vs {rhs}");
        }
    }

    #[test]
    fn the_relu_epilogue_matches_conv_then_relu() {
        let (x, w, b, r) = (var(&[2, 6, 6, 3], 1.0), var(&[4, 3, 3, 3], 0.5), var(&[4], 1.0), var(&[2, 3, 3, 4], 1.0));
        check(
            &[x, w, b, r],
            |t| conv2d_nhwc_relu(&t[0], &t[1], &t[2], 2, 1, Some(&t[3])).unwrap(),
            |t| (conv2d_nhwc(&t[0], &t[1], Some(&t[2]), 2, 1).unwrap() + &t[3]).unwrap().relu().unwrap(),
        );
    }

    #[test]
    fn im2col_lays_out_patches_channels_fastest() {
        // One 2x2 image with 2 channels, kernel 2, no padding: one patch.
        let x = Tensor::new(&[1f32, 10., 2., 20., 3., 30., 4., 40.], &Device::Cpu).unwrap().reshape((1, 2, 2, 2)).unwrap();
        let cols = x.apply_op1(Im2Col(Geometry::new(x.dims(), 2, 1, 0).unwrap())).unwrap();
        assert_eq!(cols.to_vec2::<f32>().unwrap(), vec![vec![1., 10., 2., 20., 3., 30., 4., 40.]]);
    }

    #[test]
    fn impossible_geometry_is_an_error() {
        let x = Tensor::zeros((1, 2, 2, 1), candle_core::DType::F32, &Device::Cpu).unwrap();
        let w = Tensor::zeros((1, 1, 3, 3), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(conv2d_nhwc(&x, &w, None, 1, 0).unwrap_err().to_string().contains("do not fit"));
        let w2 = Tensor::zeros((1, 2, 3, 3), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(conv2d_nhwc(&x, &w2, None, 1, 1).unwrap_err().to_string().contains("channels"));
    }
}
