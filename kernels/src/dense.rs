//! Dense layers as one custom op with a hand-written backward:
//! `y = x W^T + b` on 2-D rows, and the strided GEMM it and the fused
//! attention share.
//!
//! Through candle, a linear layer is a matmul against a transposed view plus
//! a bias node, and its backward is two more matmuls whose weight gradient
//! `dW = dY^T X` reduces over every row: the `gemm` crate splits work over
//! output tiles only, so with a small `(out, in)` output (64 x 64 on the tiny
//! preset, 16 x 27 for the stem convolution) that product runs on one thread
//! over thousands of rows. Here each thread reduces its own block of rows
//! into a partial `dW` (and a partial bias gradient), the partials are summed
//! once, and the input gradient and the forward run as row blocks in
//! parallel. Every gradient is written once, with no zero-then-add.

use std::mem::MaybeUninit;

use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use crate::buffers::f32_slice;
#[cfg(target_arch = "x86_64")]
use crate::gemm_avx2::{self, Strided};
use crate::isa::Isa;

/// A row-major view of a matrix inside a flat buffer: element `(r, c)` is at
/// `offset + r * rs + c * cs`.
#[derive(Debug, Clone, Copy)]
pub struct View {
    pub offset: usize,
    pub rs: usize,
    pub cs: usize,
}

impl View {
    /// Rows of `rs` values starting at `offset`.
    pub fn rows(offset: usize, rs: usize) -> Self {
        Self { offset, rs, cs: 1 }
    }

    /// The transpose of the same storage.
    pub fn t(self) -> Self {
        Self { offset: self.offset, rs: self.cs, cs: self.rs }
    }

    /// One past the largest index an `r x c` matrix reads.
    fn end(&self, r: usize, c: usize) -> usize {
        if r == 0 || c == 0 {
            return self.offset;
        }
        self.offset + (r - 1) * self.rs + (c - 1) * self.cs + 1
    }
}

/// `dst = (accumulate ? dst : 0) + scale * lhs @ rhs` with `lhs (m, k)`,
/// `rhs (k, n)`, `dst (m, n)`, on one thread (the caller parallelises).
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    d: View,
    lhs: &[f32],
    l: View,
    rhs: &[f32],
    r: View,
    scale: f32,
    accumulate: bool,
) {
    assert!(d.end(m, n) <= dst.len(), "gemm: the destination view runs past its buffer");
    // SAFETY: the destination is a live, initialised, exclusively borrowed slice
    // whose view was just checked.
    unsafe { gemm_raw(m, n, k, dst.as_mut_ptr(), d, lhs, l, rhs, r, scale, accumulate) }
}

/// As [`gemm`] without accumulation, into memory that need not be
/// initialised: the product writes every element of the `m x n` view (the
/// `gemm` crate does not read the destination when it does not accumulate).
#[allow(clippy::too_many_arguments)]
fn gemm_into(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [MaybeUninit<f32>],
    d: View,
    lhs: &[f32],
    l: View,
    rhs: &[f32],
    r: View,
) {
    assert!(d.end(m, n) <= dst.len(), "gemm: the destination view runs past its buffer");
    // SAFETY: as in `gemm`; the destination is only written (accumulate = false).
    unsafe { gemm_raw(m, n, k, dst.as_mut_ptr().cast(), d, lhs, l, rhs, r, 1.0, false) }
}

/// # Safety
/// `dst` must be valid for writes (and, when `accumulate`, reads) of every
/// element of the `m x n` view `d`, and must not alias `lhs` or `rhs`.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_raw(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    d: View,
    lhs: &[f32],
    l: View,
    rhs: &[f32],
    r: View,
    scale: f32,
    accumulate: bool,
) {
    assert!(
        l.end(m, k) <= lhs.len() && r.end(k, n) <= rhs.len(),
        "gemm: an input view runs past its buffer"
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            (0..m)
                .for_each(|i| (0..n).for_each(|j| *dst.add(d.offset + i * d.rs + j * d.cs) = 0.0));
        }
        return;
    }
    // SAFETY: the asserts keep every index the product touches inside its
    // buffer (non-negative strides over m x n, m x k and k x n elements), and
    // the caller vouches for `dst`.
    unsafe {
        gemm_on(
            Isa::active(),
            m,
            n,
            k,
            dst.add(d.offset),
            d,
            lhs.as_ptr().add(l.offset),
            l,
            rhs.as_ptr().add(r.offset),
            r,
            scale,
            accumulate,
        )
    }
}

/// The product on this thread at `isa`: the `gemm` crate's own dispatch
/// (AVX-512 where the CPU has it, the crate's `x86-v4` feature) at
/// [`Isa::Avx512`]; at [`Isa::Avx2`] the packed kernel of
/// [`gemm_avx2`](crate::gemm_avx2) where it suits the shape (both sides of the destination
/// at least 64: the decoder's products; `ICRL_AVX2_GEMM=crate` turns it
/// off), else the crate's AVX2 + FMA
/// kernels; the crate's scalar kernels at [`Isa::Portable`]. The crate's
/// kernels below AVX-512 are named directly through `gemm-common`'s generic
/// driver, so that `ICRL_MAX_ISA` caps the products too. `dst`, `lhs` and
/// `rhs` point at each view's first element.
///
/// # Safety
/// As [`gemm_raw`], with `k > 0`, and the CPU must have `isa`.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_on(
    isa: Isa,
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    d: View,
    lhs: *const f32,
    l: View,
    rhs: *const f32,
    r: View,
    scale: f32,
    accumulate: bool,
) {
    let (dcs, drs, lcs, lrs, rcs, rrs) =
        (d.cs as isize, d.rs as isize, l.cs as isize, l.rs as isize, r.cs as isize, r.rs as isize);
    #[cfg(target_arch = "x86_64")]
    {
        // As `gemm::gemm` does before its dispatch: the kernels prefer a
        // column-major destination, so a row-major one is computed as
        // `C^T = B^T A^T` (the strides are non-negative here).
        let (m, n, dcs, drs, lhs, lcs, lrs, rhs, rcs, rrs) = if dcs < drs {
            (n, m, drs, dcs, rhs, rrs, rcs, lhs, lrs, lcs)
        } else {
            (m, n, dcs, drs, lhs, lcs, lrs, rhs, rcs, rrs)
        };
        /// gemm-f32's kernels for one `gemm-common` SIMD type (as `gemm_def!` instantiates them).
        macro_rules! with_kernels {
            ($simd:ty, $kernels:path, $lanes:expr) => {{
                use $kernels::{H_M, H_N, H_UKR, MR_DIV_N, NR, UKR};
                let simd = <$simd as gemm_common::simd::MixedSimd<f32, f32, f32, f32>>::try_new().expect("the CPU has this ISA");
                // SAFETY: as this function's contract; `Parallelism::None` runs on this thread only.
                unsafe {
                    gemm_common::gemm::gemm_basic_generic::<_, f32, { $lanes }, { MR_DIV_N * $lanes }, NR, MR_DIV_N, H_M, H_N>(
                        simd, m, n, k, dst, dcs, drs, accumulate, lhs, lcs, lrs, rhs, rcs, rrs, 1.0, scale, false, false, false,
                        |a, b, c| a * b + c, &UKR, &H_UKR, false, ::gemm::Parallelism::None,
                    )
                }
                return;
            }};
        }
        match isa {
            Isa::Avx512 => {}
            Isa::Avx2
                if gemm_avx2::enabled() && gemm_avx2::suits(m, n, drs as usize, dcs as usize) =>
            {
                let (lhs, rhs) = (
                    Strided { ptr: lhs, rs: lrs as usize, cs: lcs as usize },
                    Strided { ptr: rhs, rs: rrs as usize, cs: rcs as usize },
                );
                // SAFETY: as this function's contract (the CPU has AVX2 and FMA at this level).
                unsafe {
                    gemm_avx2::gemm(
                        m,
                        n,
                        k,
                        dst,
                        drs as usize,
                        dcs as usize,
                        lhs,
                        rhs,
                        scale,
                        accumulate,
                    )
                };
                return;
            }
            Isa::Avx2 => with_kernels!(gemm_common::simd::V3, gemm_f32::microkernel::fma::f32, 8),
            Isa::Portable => {
                with_kernels!(gemm_common::simd::Scalar, gemm_f32::microkernel::scalar::f32, 1)
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = isa;
    // SAFETY: as this function's contract; `Parallelism::None` runs on this thread only.
    unsafe {
        ::gemm::gemm(
            m,
            n,
            k,
            dst,
            dcs,
            drs,
            accumulate,
            lhs,
            lcs,
            lrs,
            rhs,
            rcs,
            rrs,
            1.0,
            scale,
            false,
            false,
            false,
            ::gemm::Parallelism::None,
        )
    }
}

/// Which kernels run the products at `isa`, in words (what the benches
/// print beside the level).
pub fn products_at(isa: Isa) -> &'static str {
    match isa {
        Isa::Avx512 => "the gemm crate's AVX-512 kernels",
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 if gemm_avx2::enabled() => "packed 6 x 16 AVX2 kernel where both sides >= 64, else the gemm crate's (ICRL_AVX2_GEMM=packed)",
        Isa::Avx2 => "the gemm crate's AVX2 kernels (ICRL_AVX2_GEMM=crate)",
        Isa::Portable => "the gemm crate's scalar kernels",
    }
}

/// Rows per parallel block: one block per thread, but no block under this.
const MIN_ROWS_PER_BLOCK: usize = 256;

/// Row blocks `(start, len)` covering `rows`, one per thread at most.
fn row_blocks(rows: usize) -> Vec<(usize, usize)> {
    let blocks = rayon::current_num_threads().min(rows.div_ceil(MIN_ROWS_PER_BLOCK)).max(1);
    let per = rows.div_ceil(blocks).max(1);
    (0..rows).step_by(per).map(|s| (s, per.min(rows - s))).collect()
}

/// `dst (rows, n) = lhs (rows, k) @ rhs (k, n) (+ init on every row)`,
/// row-major `lhs` and `dst`, `rhs` any view; blocks of rows in parallel.
/// The result is written once: no zero-fill first.
pub fn rows_times(
    rows: usize,
    n: usize,
    k: usize,
    lhs: &[f32],
    rhs: &[f32],
    r: View,
    init: Option<&[f32]>,
) -> Vec<f32> {
    assert!(
        lhs.len() >= rows * k && init.is_none_or(|b| b.len() == n),
        "rows_times: inputs do not match {rows}x{k} -> {rows}x{n}"
    );
    let mut dst: Vec<f32> = Vec::with_capacity(rows * n);
    if rows * n == 0 {
        return dst;
    }
    let per = row_blocks(rows).first().map_or(1, |b| b.1);
    dst.spare_capacity_mut()[..rows * n]
        .par_chunks_mut(per * n)
        .zip(lhs.par_chunks(per * k))
        .for_each(|(d, l)| {
            let m = d.len() / n;
            match init {
                Some(b) => {
                    let d = fill_rows(d, b);
                    gemm(m, n, k, d, View::rows(0, n), l, View::rows(0, k), rhs, r, 1.0, true);
                }
                None => gemm_into(m, n, k, d, View::rows(0, n), l, View::rows(0, k), rhs, r),
            }
        });
    // SAFETY: the chunks cover the first rows * n slots, and each was written
    // in full above (by the product, or by the bias rows and then the product).
    unsafe { dst.set_len(rows * n) };
    dst
}

/// Writes `row` into every row of `d` and returns it as initialised values.
fn fill_rows<'a>(d: &'a mut [MaybeUninit<f32>], row: &[f32]) -> &'a mut [f32] {
    for chunk in d.chunks_mut(row.len()) {
        chunk.iter_mut().zip(row).for_each(|(o, v)| {
            o.write(*v);
        });
    }
    // SAFETY: every element was written just above (the chunks cover `d`, whose
    // length is a multiple of the row's, as the caller's row blocks are).
    unsafe { &mut *(d as *mut [MaybeUninit<f32>] as *mut [f32]) }
}

/// The product, with (`CustomOp3`) or without (`CustomOp2`) the bias.
struct Dense;
struct DenseGradients;

fn dims2(l: &Layout, what: &str) -> Result<(usize, usize)> {
    match l.dims() {
        [r, c] => Ok((*r, *c)),
        d => candle_core::bail!("{what}: expected a matrix, got shape {d:?}"),
    }
}

fn dense_fwd(
    s1: &CpuStorage,
    l1: &Layout,
    s2: &CpuStorage,
    l2: &Layout,
    b: Option<&[f32]>,
) -> Result<(CpuStorage, Shape)> {
    let what = "dense";
    let (x, w) = (f32_slice(s1, l1, what)?, f32_slice(s2, l2, what)?);
    let ((rows, cin), (cout, win)) = (dims2(l1, what)?, dims2(l2, what)?);
    if win != cin || b.is_some_and(|b| b.len() != cout) {
        candle_core::bail!(
            "{what}: input {rows}x{cin}, weight {cout}x{win}, bias {:?}: shapes do not chain",
            b.map(<[f32]>::len)
        );
    }
    let y = rows_times(rows, cout, cin, x, w, View::rows(0, cin).t(), b);
    Ok((CpuStorage::F32(y), Shape::from((rows, cout))))
}

/// `dX` and `[dW | db]` of `y = x W^T (+ b)`.
fn dense_bwd(x: &Tensor, w: &Tensor, g: &Tensor) -> Result<(Tensor, Tensor, Tensor)> {
    let g = g.contiguous()?;
    let (cout, cin) = w.dims2()?;
    let dx = g.apply_op2_no_bwd(w, &InputGradient)?;
    let dwb = g.apply_op2_no_bwd(x, &DenseGradients)?;
    Ok((dx, dwb.narrow(0, 0, cout * cin)?.reshape((cout, cin))?, dwb.narrow(0, cout * cin, cout)?))
}

impl CustomOp3 for Dense {
    fn name(&self) -> &'static str {
        "dense"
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
        dense_fwd(s1, l1, s2, l2, Some(f32_slice(s3, l3, "dense")?))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _y: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (dx, dw, db) = dense_bwd(x, w, g)?;
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

impl CustomOp2 for Dense {
    fn name(&self) -> &'static str {
        "dense-no-bias"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        dense_fwd(s1, l1, s2, l2, None)
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _y: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (dx, dw, _) = dense_bwd(x, w, g)?;
        Ok((Some(dx), Some(dw)))
    }
}

struct InputGradient;

impl CustomOp2 for InputGradient {
    fn name(&self) -> &'static str {
        "dense-input-gradient"
    }

    /// `dY (rows, out), W (out, in) -> dX = dY W (rows, in)`.
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (g, w) = (f32_slice(s1, l1, self.name())?, f32_slice(s2, l2, self.name())?);
        let ((rows, cout), (wout, cin)) = (dims2(l1, self.name())?, dims2(l2, self.name())?);
        if wout != cout {
            candle_core::bail!(
                "{}: gradient {rows}x{cout} against weight {wout}x{cin}",
                self.name()
            );
        }
        Ok((
            CpuStorage::F32(rows_times(rows, cin, cout, g, w, View::rows(0, cin), None)),
            Shape::from((rows, cin)),
        ))
    }
}

impl CustomOp2 for DenseGradients {
    fn name(&self) -> &'static str {
        "dense-weight-gradient"
    }

    /// `dY (rows, out), X (rows, in) -> [dY^T X (out x in, row-major) | colsum(dY) (out)]`, flat.
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (g, x) = (f32_slice(s1, l1, self.name())?, f32_slice(s2, l2, self.name())?);
        let ((rows, cout), (xrows, cin)) = (dims2(l1, self.name())?, dims2(l2, self.name())?);
        if xrows != rows {
            candle_core::bail!("{}: gradient has {rows} rows, input {xrows}", self.name());
        }
        let mut out = vec![0f32; cout * (cin + 1)];
        let (dw, db) = out.split_at_mut(cout * cin);
        weight_and_bias_gradients_into(g, x, rows, cout, cin, dw, db);
        Ok((CpuStorage::F32(out), Shape::from(cout * (cin + 1))))
    }
}

/// `dW = dY^T X` `(out, in)`, row-major, into `dw` and `db = colsum(dY)`
/// `(out)` into `db`, for `dY (rows, out)`, `X (rows, in)`: each thread
/// reduces one block of rows into a partial, and the partials are summed once.
///
/// A partial is computed in whichever orientation makes the larger of `out`
/// and `in` the product's unit-stride side (the `gemm` crate's kernels run a
/// 128 x 512 destination 1.3x faster that way round than the other), and the
/// sum is written transposed when it was computed as `dW^T`.
pub(crate) fn weight_and_bias_gradients_into(
    g: &[f32],
    x: &[f32],
    rows: usize,
    cout: usize,
    cin: usize,
    dw: &mut [f32],
    db: &mut [f32],
) {
    assert!(
        g.len() >= rows * cout && x.len() >= rows * cin,
        "weight gradients: inputs shorter than {rows} rows"
    );
    assert!(
        dw.len() == cout * cin && db.len() == cout,
        "weight gradients: outputs are not {cout}x{cin} and {cout}"
    );
    let transposed = cout > cin;
    // A partial's `(out, in)` view: row-major, or the rows of `dW^T`.
    let pv = if transposed { View { offset: 0, rs: 1, cs: cout } } else { View::rows(0, cin) };
    let mut partials: Vec<(Vec<f32>, Vec<f32>)> = row_blocks(rows)
        .into_par_iter()
        .map(|(r0, m)| {
            let mut p = Vec::with_capacity(cout * cin);
            let dy = View { offset: r0 * cout, rs: 1, cs: cout }; // dY^T block: (out, m)
            gemm_into(
                cout,
                cin,
                m,
                &mut p.spare_capacity_mut()[..cout * cin],
                pv,
                g,
                dy,
                x,
                View::rows(r0 * cin, cin),
            );
            // SAFETY: the product wrote every element of the `cout x cin` view, which covers the buffer.
            unsafe { p.set_len(cout * cin) };
            // The bias gradient as a contiguous running row sum (vectorised).
            let mut b = vec![0f32; cout];
            for row in g[r0 * cout..(r0 + m) * cout].chunks(cout) {
                b.iter_mut().zip(row).for_each(|(s, v)| *s += v);
            }
            (p, b)
        })
        .collect();
    let (mut sum, mut bias) =
        partials.pop().unwrap_or_else(|| (vec![0f32; cout * cin], vec![0f32; cout]));
    // A thread's partials are small (out x in): summed here on this thread.
    let add = |acc: &mut [f32], v: &[f32]| acc.iter_mut().zip(v).for_each(|(a, b)| *a += b);
    for (p, b) in &partials {
        add(&mut sum, p);
        add(&mut bias, b);
    }
    db.copy_from_slice(&bias);
    if transposed {
        // `sum` holds dW^T (in, out): write it back transposed, in tiles that stay in cache.
        const TILE: usize = 32;
        for i0 in (0..cin).step_by(TILE) {
            for o0 in (0..cout).step_by(TILE) {
                for i in i0..(i0 + TILE).min(cin) {
                    for o in o0..(o0 + TILE).min(cout) {
                        dw[o * cin + i] = sum[i * cout + o];
                    }
                }
            }
        }
    } else {
        dw.copy_from_slice(&sum);
    }
}

/// `x W^T + b` on rows: `x (rows, in)`, `W (out, in)`, `b (out)` or none -> `(rows, out)`.
pub fn dense(x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
    let (x, w) = (x.contiguous()?, w.contiguous()?);
    match b {
        Some(b) => x.apply_op3(&w, &b.contiguous()?, Dense),
        None => x.apply_op2(&w, Dense),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{check, var};
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Forward and the three gradients match candle's matmul plus bias,
        /// from one row to several blocks of rows.
        #[test]
        fn dense_matches_matmul_and_bias(rows in 1usize..1200, cin in 1usize..40, cout in 1usize..40, seed in any::<u64>()) {
            crate::testing::reseed(seed);
            let (x, w, b) = (var(&[rows, cin], 1.0), var(&[cout, cin], 0.5), var(&[cout], 1.0));
            check(&[x.clone(), w.clone(), b], |t| dense(&t[0], &t[1], Some(&t[2])).unwrap(), |t| t[0].matmul(&t[1].t().unwrap()).unwrap().broadcast_add(&t[2]).unwrap());
            check(&[x, w], |t| dense(&t[0], &t[1], None).unwrap(), |t| t[0].matmul(&t[1].t().unwrap()).unwrap());
        }
    }

    /// A product at `isa` against the textbook one, any orientation of the
    /// three views.
    #[allow(clippy::too_many_arguments)]
    fn product_at(
        isa: Isa,
        m: usize,
        n: usize,
        k: usize,
        td: bool,
        tl: bool,
        tr: bool,
        acc: bool,
        seed: u64,
    ) {
        let view = |rows: usize, cols: usize, t: bool| {
            if t {
                View { offset: 0, rs: 1, cs: rows }
            } else {
                View::rows(0, cols)
            }
        };
        let (d, l, r) = (view(m, n, td), view(m, k, tl), view(k, n, tr));
        crate::testing::reseed(seed);
        let values = |len: usize| crate::testing::randn(0.0, 1.0, len).to_vec1::<f32>().unwrap();
        let (a, b, start) = (values(m * k), values(k * n), values(m * n));
        let mut want = start.clone();
        for i in 0..m {
            for j in 0..n {
                let s: f64 = (0..k)
                    .map(|p| f64::from(a[i * l.rs + p * l.cs]) * f64::from(b[p * r.rs + j * r.cs]))
                    .sum();
                let o = &mut want[i * d.rs + j * d.cs];
                *o = if acc { *o + 0.5 * s as f32 } else { 0.5 * s as f32 };
            }
        }
        let mut got = start;
        // SAFETY: the views cover their buffers exactly; the caller checked the ISA.
        unsafe {
            gemm_on(isa, m, n, k, got.as_mut_ptr(), d, a.as_ptr(), l, b.as_ptr(), r, 0.5, acc)
        };
        let worst = got
            .iter()
            .zip(&want)
            .map(|(g, w)| (g - w).abs() / w.abs().max(1.0))
            .fold(0f32, |m, d| if d.is_nan() || d > m { d } else { m });
        assert!(worst < 1e-4, "{isa:?} {m}x{n}x{k} (views transposed: {td} {tl} {tr}, accumulate {acc}): off by {worst}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Every level the CPU has computes the same product, on shapes
        /// that take the packed AVX2 kernel (both sides >= 64) and shapes
        /// that do not.
        #[test]
        fn every_level_computes_the_same_product(
            m in 1usize..150, n in 1usize..150, k in 1usize..300,
            td in any::<bool>(), tl in any::<bool>(), tr in any::<bool>(), acc in any::<bool>(), seed in any::<u64>(),
        ) {
            for isa in [Isa::Portable, Isa::Avx2, Isa::Avx512].into_iter().filter(|i| *i <= Isa::detected()) {
                product_at(isa, m, n, k, td, tl, tr, acc, seed);
            }
        }
    }

    #[test]
    fn the_decoder_shapes_take_the_packed_kernel_correctly() {
        // The shapes of the tiny decoder's forward on one row block, and a weight gradient.
        for (m, n, k, td) in [
            (208, 192, 64, false),
            (208, 64, 256, false),
            (256, 64, 208, true),
            (64, 64, 1000, false),
        ] {
            #[cfg(target_arch = "x86_64")]
            assert!(crate::gemm_avx2::suits(m, n, if td { 1 } else { n }, if td { m } else { 1 }));
            for isa in [Isa::Avx2, Isa::Avx512].into_iter().filter(|i| *i <= Isa::detected()) {
                product_at(isa, m, n, k, td, false, true, false, 7);
            }
        }
    }

    #[test]
    fn blocks_cover_every_row_once() {
        for rows in [1, 255, 256, 257, 1000, 4096] {
            let b = row_blocks(rows);
            assert_eq!(b.iter().map(|x| x.1).sum::<usize>(), rows);
            assert!(b.windows(2).all(|w| w[0].0 + w[0].1 == w[1].0));
        }
    }

    #[test]
    fn shapes_that_do_not_chain_are_errors() {
        let x = var(&[4, 3], 1.0).as_tensor().clone();
        let w = var(&[2, 5], 1.0).as_tensor().clone();
        let b = var(&[2], 1.0).as_tensor().clone();
        assert!(dense(&x, &w, Some(&b)).unwrap_err().to_string().contains("do not chain"));
    }
}
