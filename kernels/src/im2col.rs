//! Convolution as im2col and one GEMM, on channels-last (NHWC) activations
//!. candle's CPU conv2d backward goes through a transposed
//! convolution and thin matrix products; here a convolution is
//!
//! `cols = im2col(x)` `(N * Ho * Wo, k * k * Cin)`, then `cols @ W'^T` with
//! `W'` the weight `(Cout, Cin, k, k)` reordered to `(Cout, k * k * Cin)`,
//! then the bias. The product is one 2-D GEMM forward and one per gradient,
//! the input gradient goes back through col2im (the adjoint scatter-add),
//! and with channels last the output rows are already NHWC, so no transposes
//! follow. [`crate::trunk`] runs the encoder's stack of them as one op; the
//! weight keeps the `(Cout, Cin, k, k)` layout of ONNX `Conv`, so the export
//! does not change.

use std::mem::MaybeUninit;

use candle_core::Result;
use rayon::prelude::*;

/// The geometry of one square-kernel convolution on an NHWC input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Geometry {
    pub(crate) n: usize,
    h: usize,
    w: usize,
    pub(crate) c: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

impl Geometry {
    pub(crate) fn new(dims: &[usize], k: usize, stride: usize, pad: usize) -> Result<Self> {
        let [n, h, w, c] = dims else {
            candle_core::bail!("im2col: expected an NHWC input of rank 4, got {dims:?}")
        };
        let g = Self { n: *n, h: *h, w: *w, c: *c, k, stride, pad };
        if k == 0 || stride == 0 || g.h + 2 * pad < k || g.w + 2 * pad < k {
            candle_core::bail!(
                "im2col: kernel {k}, stride {stride}, padding {pad} do not fit a {}x{} input",
                g.h,
                g.w
            );
        }
        Ok(g)
    }

    pub(crate) fn out_h(&self) -> usize {
        (self.h + 2 * self.pad - self.k) / self.stride + 1
    }

    pub(crate) fn out_w(&self) -> usize {
        (self.w + 2 * self.pad - self.k) / self.stride + 1
    }

    /// For a stride-1 convolution producing `cout` channels: the geometry on
    /// its output gradient `(N, Ho, Wo, cout)` whose patch matrix, times the
    /// weight flipped in space with its channel axes swapped, is the input
    /// gradient (a transposed convolution is then one more convolution,
    /// padded by `k - 1 - pad`). `None` for other strides.
    pub(crate) fn input_gradient(&self, cout: usize) -> Option<Geometry> {
        (self.stride == 1 && self.pad < self.k).then(|| Geometry {
            n: self.n,
            h: self.out_h(),
            w: self.out_w(),
            c: cout,
            k: self.k,
            stride: 1,
            pad: self.k - 1 - self.pad,
        })
    }

    /// Columns of the patch matrix: `(ky, kx, c)`, channels fastest.
    pub(crate) fn patch(&self) -> usize {
        self.k * self.k * self.c
    }

    /// Calls `f(patch_offset, pixel_offset, len)` for every run of kernel
    /// taps of one image that read real pixels (not padding): the `len`
    /// values at `patch_offset` of the image's patch rows pair with the `len`
    /// values at `pixel_offset` of its NHWC pixels. Taps along a kernel row
    /// read consecutive pixels, so each kernel row inside the image is one
    /// run of up to `k c` values.
    fn for_each_tap(&self, mut f: impl FnMut(usize, usize, usize)) {
        let (wo, p, c) = (self.out_w(), self.patch(), self.c);
        for oy in 0..self.out_h() {
            for ox in 0..wo {
                let (kx0, kx1) = self.inside_columns(ox);
                if kx0 == kx1 {
                    continue;
                }
                for ky in 0..self.k {
                    if let Some((iy, ix)) = self.source(oy, ox, ky, kx0) {
                        f(
                            (oy * wo + ox) * p + (ky * self.k + kx0) * c,
                            (iy * self.w + ix) * c,
                            (kx1 - kx0) * c,
                        );
                    }
                }
            }
        }
    }

    /// The patch matrix `(N Ho Wo, k k C)` of NHWC pixels `x` (padding reads
    /// 0). Every value is written once: the copied runs, and zeros only where
    /// a kernel row reaches into the padding.
    pub(crate) fn im2col(&self, x: &[f32]) -> Vec<f32> {
        let (ho, wo, p, c, k) = (self.out_h(), self.out_w(), self.patch(), self.c, self.k);
        let total = self.n * ho * wo * p;
        assert!(
            x.len() >= self.n * self.h * self.w * c,
            "im2col: {} values for the geometry {self:?}",
            x.len()
        );
        let mut cols: Vec<f32> = Vec::with_capacity(total);
        if total == 0 {
            return cols;
        }
        let zero = |d: &mut [MaybeUninit<f32>]| {
            d.iter_mut().for_each(|v| {
                v.write(0.0);
            })
        };
        cols.spare_capacity_mut()[..total]
            .par_chunks_mut(ho * wo * p)
            .zip(x.par_chunks(self.h * self.w * c))
            .for_each(|(out, img)| {
                for oy in 0..ho {
                    for ox in 0..wo {
                        let (kx0, kx1) = self.inside_columns(ox);
                        for ky in 0..k {
                            let row = &mut out[(oy * wo + ox) * p + ky * k * c..][..k * c];
                            match self.source(oy, ox, ky, kx0).filter(|_| kx0 < kx1) {
                                Some((iy, ix)) => {
                                    let src = &img[(iy * self.w + ix) * c..][..(kx1 - kx0) * c];
                                    zero(&mut row[..kx0 * c]);
                                    row[kx0 * c..kx1 * c].iter_mut().zip(src).for_each(|(d, v)| {
                                        d.write(*v);
                                    });
                                    zero(&mut row[kx1 * c..]);
                                }
                                None => zero(row),
                            }
                        }
                    }
                }
            });
        // SAFETY: the loops above write every one of the `total` values: each
        // output position's `k` kernel rows of `k c` values, as a copied run
        // between zeros, or all zeros.
        unsafe { cols.set_len(total) };
        cols
    }

    /// The adjoint of [`Geometry::im2col`]: every patch entry is added back to
    /// the input pixel it was copied from. Images are independent, so each
    /// thread owns whole images and no two threads write the same value.
    pub(crate) fn col2im(&self, cols: &[f32]) -> Vec<f32> {
        let (ho, wo, p, c) = (self.out_h(), self.out_w(), self.patch(), self.c);
        let mut dx = vec![0f32; self.n * self.h * self.w * c];
        dx.par_chunks_mut(self.h * self.w * c).zip(cols.par_chunks(ho * wo * p)).for_each(
            |(img, rows)| {
                self.for_each_tap(|src, dst, len| {
                    img[dst..dst + len]
                        .iter_mut()
                        .zip(&rows[src..src + len])
                        .for_each(|(d, v)| *d += v)
                });
            },
        );
        dx
    }

    /// The kernel columns `kx0..kx1` of output column `ox` that land inside
    /// the image (`ix = ox stride + kx - pad`); empty (`kx0 == kx1`) when all
    /// of them fall in the padding.
    fn inside_columns(&self, ox: usize) -> (usize, usize) {
        let x0 = ox * self.stride;
        let kx0 = self.pad.saturating_sub(x0).min(self.k);
        (kx0, self.k.min((self.w + self.pad).saturating_sub(x0)).max(kx0))
    }

    /// The input row and column that kernel tap `(ky, kx)` of output
    /// `(oy, ox)` reads, or `None` in the padding.
    fn source(&self, oy: usize, ox: usize, ky: usize, kx: usize) -> Option<(usize, usize)> {
        let iy = (oy * self.stride + ky).checked_sub(self.pad)?;
        let ix = (ox * self.stride + kx).checked_sub(self.pad)?;
        (iy < self.h && ix < self.w).then_some((iy, ix))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// On any geometry (non-square too), col2im is the adjoint of im2col:
        /// `<im2col(x), c> = <x, col2im(c)>`, which is what makes it im2col's
        /// exact gradient.
        #[test]
        fn col2im_is_the_adjoint_of_im2col(
            n in 1usize..3, h in 1usize..10, w in 1usize..10, c in 1usize..5,
            k in 1usize..4, stride in 1usize..3, pad in 0usize..2, seed in any::<u64>(),
        ) {
            crate::testing::reseed(seed);
            prop_assume!(h + 2 * pad >= k && w + 2 * pad >= k);
            let g = Geometry::new(&[n, h, w, c], k, stride, pad).unwrap();
            let x: Vec<f32> = (0..n * h * w * c).map(|i| ((i * 7919) % 13) as f32 - 6.0).collect();
            let cols = g.im2col(&x);
            prop_assert_eq!(cols.len(), n * g.out_h() * g.out_w() * g.patch());
            let probe: Vec<f32> = (0..cols.len()).map(|i| ((i * 104729) % 11) as f32 - 5.0).collect();
            let back = g.col2im(&probe);
            let lhs: f32 = cols.iter().zip(&probe).map(|(a, b)| a * b).sum();
            let rhs: f32 = x.iter().zip(&back).map(|(a, b)| a * b).sum();
            prop_assert!((lhs - rhs).abs() <= 1e-4 * lhs.abs().max(1.0), "{lhs} vs {rhs}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// For stride 1, `im2col'(dY) W_flip^T` (the transposed geometry)
        /// equals `col2im(dY W)`, the input gradient the adjoint gives.
        #[test]
        fn the_transposed_geometry_gives_the_input_gradient(
            n in 1usize..3, h in 1usize..8, w in 1usize..8, cin in 1usize..4, cout in 1usize..4, k in 1usize..4, pad in 0usize..3, seed in any::<u64>(),
        ) {
            crate::testing::reseed(seed);
            prop_assume!(h + 2 * pad >= k && w + 2 * pad >= k && pad < k);
            let g = Geometry::new(&[n, h, w, cin], k, 1, pad).unwrap();
            let gt = g.input_gradient(cout).unwrap();
            let rows = n * g.out_h() * g.out_w();
            let (p, kk) = (g.patch(), k * k);
            // Weight in patch order (cout, (ky, kx, ci)) and its flip ((ci, (ky', kx', co))).
            let wp: Vec<f32> = (0..cout * p).map(|i| ((i * 31) % 17) as f32 / 8.0 - 1.0).collect();
            let mut flip = vec![0f32; cin * kk * cout];
            for co in 0..cout {
                for t in 0..kk {
                    for ci in 0..cin {
                        flip[ci * kk * cout + (kk - 1 - t) * cout + co] = wp[co * p + t * cin + ci];
                    }
                }
            }
            let dy: Vec<f32> = (0..rows * cout).map(|i| ((i * 13) % 7) as f32 - 3.0).collect();
            let mut dcols = vec![0f32; rows * p];
            for r in 0..rows {
                for j in 0..p {
                    dcols[r * p + j] = (0..cout).map(|co| dy[r * cout + co] * wp[co * p + j]).sum();
                }
            }
            let want = g.col2im(&dcols);
            let cols = gt.im2col(&dy);
            let (xr, pt) = (n * h * w, gt.patch());
            prop_assert_eq!(n * gt.out_h() * gt.out_w(), xr);
            for r in 0..xr {
                for ci in 0..cin {
                    let got: f32 = (0..pt).map(|j| cols[r * pt + j] * flip[ci * pt + j]).sum();
                    let w = want[r * cin + ci];
                    prop_assert!((got - w).abs() <= 1e-4 * w.abs().max(1.0), "at {r}, {ci}: {got} vs {w}");
                }
            }
        }
    }

    #[test]
    fn im2col_lays_out_patches_channels_fastest() {
        // One 2x2 image with 2 channels, kernel 2, no padding: one patch.
        let x = [1f32, 10., 2., 20., 3., 30., 4., 40.];
        let cols = Geometry::new(&[1, 2, 2, 2], 2, 1, 0).unwrap().im2col(&x);
        assert_eq!(cols, x.to_vec());
    }

    #[test]
    fn impossible_geometry_is_an_error() {
        assert!(Geometry::new(&[1, 2, 2, 1], 3, 1, 0)
            .unwrap_err()
            .to_string()
            .contains("do not fit"));
        assert!(Geometry::new(&[2, 2, 1], 3, 1, 1).unwrap_err().to_string().contains("rank 4"));
    }
}
