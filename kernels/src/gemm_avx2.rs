//! A cache-blocked, packed f32 matrix product with an AVX2 + FMA
//! micro-kernel: what the trainer's products run at the AVX2 level.
//!
//! The `gemm` crate's AVX2 kernels ran the decoder's products (3,328 rows of
//! 128 or 512 features, k of 128 or 512) at 24-37 GFLOP/s on two threads
//! where MKL capped at AVX2 ran the same shapes at 43-54 (docs/PERFORMANCE.md).
//! This is the classic layout of BLIS's Haswell kernel: `C (m, n) += A (m, k)
//! B (k, n)` in blocks of `KC` along k; each block of `B` is packed into
//! panels of 16 columns, each block of `MC` rows of `A` into panels of 6 rows,
//! so that the 6 x 16 micro-kernel reads both with unit stride; its 12
//! accumulators stay in registers over the whole `KC` loop. Any strides are
//! accepted (the packing reads them); a destination with unit column stride
//! is stored directly, others (and the edges) through a small tile.
//!
//! Single-threaded: the callers (`kernels::dense`) split rows over threads.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;
use std::cell::RefCell;

/// Rows of the micro-kernel's tile.
const MR: usize = 6;
/// Columns of the micro-kernel's tile (two 8-lane vectors).
const NR: usize = 16;
/// Depth of one packed block (its panels of `B` stay in L1 per micro-panel).
const KC: usize = 256;
/// Rows of `A` packed at once (`MC x KC` floats stay in L2).
const MC: usize = 96;
/// Columns of `B` packed at once (`KC x NC` floats, in L2/L3).
const NC: usize = 1024;

/// A matrix operand: its first element and its row and column strides, in elements.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Strided {
    pub ptr: *const f32,
    pub rs: usize,
    pub cs: usize,
}

/// Whether this kernel is the better choice for an `m x n` destination
/// with strides `drs`, `dcs`: both sides of the (row-major-normalised)
/// destination at least 64. With a narrow side the packing of the other
/// operand (one pass over it, against 16 or 6 columns of products per
/// element packed) outweighs the micro-kernel's gain; the encoder's
/// convolutions (16-64 output channels over tens of thousands of pixels)
/// stay with the `gemm` crate's kernels.
pub(crate) fn suits(m: usize, n: usize, drs: usize, dcs: usize) -> bool {
    let (m, n) = if dcs > drs { (n, m) } else { (m, n) };
    m >= 64 && n >= 64
}

/// The environment variable that picks the AVX2 level's products:
/// `packed` (the default: this kernel where [`suits`] says so) or `crate`
/// (the `gemm` crate's AVX2 kernels for every shape), so that the two can
/// be compared in one binary on the host at hand.
pub const AVX2_GEMM_VAR: &str = "ICRL_AVX2_GEMM";

/// Whether `ICRL_AVX2_GEMM` leaves this kernel on (anything but `crate`;
/// a value other than `packed` or `crate` is reported on standard error
/// and ignored). Read once.
pub fn enabled() -> bool {
    static ENABLED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ENABLED.get_or_init(|| match std::env::var(AVX2_GEMM_VAR).ok().as_deref().map(str::trim) {
        None | Some("packed") => true,
        Some("crate") => false,
        Some(other) => {
            eprintln!("{AVX2_GEMM_VAR}={other:?} is not one of packed, crate: ignored");
            true
        }
    })
}

thread_local! {
    /// This thread's packing buffers for `A` and `B`, reused across calls.
    static PACKS: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// `dst = (accumulate ? dst : 0) + scale * lhs @ rhs` with `lhs (m, k)`,
/// `rhs (k, n)` and `dst (m, n)` at the given strides, on this thread.
///
/// # Safety
/// The CPU must have AVX2 and FMA. Every element of the three `m x k`,
/// `k x n` and `m x n` views must be in bounds; `dst` must be valid for
/// writes (and reads when `accumulate`) and must not alias the inputs.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    drs: usize,
    dcs: usize,
    lhs: Strided,
    rhs: Strided,
    scale: f32,
    accumulate: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    // The kernel stores rows of 16: a column-major destination is computed
    // as `C^T = B^T A^T`, which makes its column stride the smaller one.
    let (m, n, drs, dcs, lhs, rhs) = if dcs > drs {
        (
            n,
            m,
            dcs,
            drs,
            Strided { ptr: rhs.ptr, rs: rhs.cs, cs: rhs.rs },
            Strided { ptr: lhs.ptr, rs: lhs.cs, cs: lhs.rs },
        )
    } else {
        (m, n, drs, dcs, lhs, rhs)
    };
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                for j in 0..n {
                    // SAFETY: in bounds of the destination view (caller's contract).
                    unsafe { *dst.add(i * drs + j * dcs) = 0.0 };
                }
            }
        }
        return;
    }
    PACKS.with(|packs| {
        let mut packs = packs.borrow_mut();
        let (pa, pb) = &mut *packs;
        pa.resize(MC.div_ceil(MR) * MR * KC + PACK_SLACK, 0.0);
        pb.resize(NC.div_ceil(NR) * NR * KC, 0.0);
        for j0 in (0..n).step_by(NC) {
            let nc = NC.min(n - j0);
            for p0 in (0..k).step_by(KC) {
                let kc = KC.min(k - p0);
                // Later blocks along k add to what the first one wrote.
                let acc = accumulate || p0 > 0;
                // SAFETY: the view [p0, p0 + kc) x [j0, j0 + nc) is inside `rhs`.
                unsafe {
                    pack_b(pb, rhs.ptr.add(p0 * rhs.rs + j0 * rhs.cs), rhs.rs, rhs.cs, kc, nc)
                };
                for i0 in (0..m).step_by(MC) {
                    let mc = MC.min(m - i0);
                    // SAFETY: as above, for `lhs`.
                    unsafe {
                        pack_a(pa, lhs.ptr.add(i0 * lhs.rs + p0 * lhs.cs), lhs.rs, lhs.cs, mc, kc)
                    };
                    for jr in (0..nc).step_by(NR) {
                        let cols = NR.min(nc - jr);
                        let bp = pb[jr * kc..].as_ptr();
                        for ir in (0..mc).step_by(MR) {
                            let rows = MR.min(mc - ir);
                            let ap = pa[ir * kc..].as_ptr();
                            // SAFETY: the tile (i0 + ir, j0 + jr) of rows x cols is inside
                            // the destination view; the panels hold kc x MR and kc x NR floats.
                            unsafe {
                                let c = dst.add((i0 + ir) * drs + (j0 + jr) * dcs);
                                kernel(kc, ap, bp, c, drs, dcs, rows, cols, scale, acc);
                            }
                        }
                    }
                }
            }
        }
    });
}

/// Packs `kc x nc` of `B` (first element at `b`) into panels of `NR`
/// columns, each `kc` rows of `NR` values, the last panel padded with zeros.
///
/// # Safety
/// Every element of the `kc x nc` view must be readable.
#[cfg(target_arch = "x86_64")]
unsafe fn pack_b(out: &mut [f32], b: *const f32, rs: usize, cs: usize, kc: usize, nc: usize) {
    for (panel, j0) in (0..nc).step_by(NR).enumerate() {
        let cols = NR.min(nc - j0);
        let dst = &mut out[panel * NR * kc..(panel + 1) * NR * kc];
        for p in 0..kc {
            let row = &mut dst[p * NR..(p + 1) * NR];
            // SAFETY: (p, j0 + j) for j < cols is inside the view.
            unsafe {
                let src = b.add(p * rs + j0 * cs);
                if cs == 1 && cols == NR {
                    // A fixed-size copy: two vector moves, not a call to memcpy.
                    row.copy_from_slice(&*(src as *const [f32; NR]));
                } else if cs == 1 {
                    std::ptr::copy_nonoverlapping(src, row.as_mut_ptr(), cols);
                } else {
                    for (j, v) in row[..cols].iter_mut().enumerate() {
                        *v = *src.add(j * cs);
                    }
                }
            }
            row[cols..].fill(0.0);
        }
    }
}

/// Packs `mc x kc` of `A` (first element at `a`) into panels of `MR` rows,
/// each `kc` columns of `MR` values, the last panel padded with zeros.
///
/// # Safety
/// Every element of the `mc x kc` view must be readable.
#[cfg(target_arch = "x86_64")]
unsafe fn pack_a(out: &mut [f32], a: *const f32, rs: usize, cs: usize, mc: usize, kc: usize) {
    for (panel, i0) in (0..mc).step_by(MR).enumerate() {
        let rows = MR.min(mc - i0);
        let dst = &mut out[panel * MR * kc..(panel + 1) * MR * kc];
        if rows < MR {
            dst.fill(0.0);
        }
        if rs == 1 {
            // Column-major A (a transposed view, as in the weight gradients):
            // each step's MR values are contiguous.
            for (p, out) in dst.chunks_exact_mut(MR).enumerate() {
                // SAFETY: (i0 + i, p) for i < rows is inside the view.
                unsafe {
                    let src = a.add(i0 + p * cs);
                    if rows == MR {
                        out.copy_from_slice(&*(src as *const [f32; MR]));
                    } else {
                        out[..rows].copy_from_slice(std::slice::from_raw_parts(src, rows));
                    }
                }
            }
            continue;
        }
        if rows == MR && cs == 1 {
            // Six rows read side by side, eight steps at a time transposed in
            // registers; the rest of the steps one by one.
            // SAFETY: (i0 + i, p) for i < MR, p < kc is inside the view; the
            // vector stores stay inside `out` (see `transpose_6x8`).
            unsafe {
                let src: [*const f32; MR] = std::array::from_fn(|i| a.add((i0 + i) * rs));
                let whole = kc / 8 * 8;
                for p in (0..whole).step_by(8) {
                    transpose_6x8(&src, p, out[panel * MR * kc + p * MR..].as_mut_ptr());
                }
                for p in whole..kc {
                    for (i, s) in src.iter().enumerate() {
                        out[panel * MR * kc + p * MR + i] = *s.add(p);
                    }
                }
            }
            continue;
        }
        for i in 0..rows {
            // SAFETY: (i0 + i, p) for p < kc is inside the view.
            unsafe {
                let src = a.add((i0 + i) * rs);
                for p in 0..kc {
                    *dst.get_unchecked_mut(p * MR + i) = *src.add(p * cs);
                }
            }
        }
    }
}

/// Writes steps `p..p + 8` of six rows (`src[i] + p`, unit stride) as eight
/// groups of six values at `out`, in order: each step's vector store of
/// eight lanes puts two stray values where the next step's six go, and the
/// last one two past the 48: the buffer keeps `PACK_SLACK` values beyond
/// its panels for them.
///
/// # Safety
/// AVX2; eight values readable at each `src[i] + p`, 50 writable at `out`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn transpose_6x8(src: &[*const f32; MR], p: usize, out: *mut f32) {
    // SAFETY: as the function's contract.
    unsafe {
        let r: [__m256; MR] = std::array::from_fn(|i| _mm256_loadu_ps(src[i].add(p)));
        let z = _mm256_setzero_ps();
        // The classic 8 x 8 transpose, rows 6 and 7 zero.
        let t0 = _mm256_unpacklo_ps(r[0], r[1]);
        let t1 = _mm256_unpackhi_ps(r[0], r[1]);
        let t2 = _mm256_unpacklo_ps(r[2], r[3]);
        let t3 = _mm256_unpackhi_ps(r[2], r[3]);
        let t4 = _mm256_unpacklo_ps(r[4], r[5]);
        let t5 = _mm256_unpackhi_ps(r[4], r[5]);
        let t6 = _mm256_unpacklo_ps(z, z);
        let t7 = t6;
        let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
        let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
        // Column q of the block (step p + q): low half from u, high half from the u of rows 4-7.
        let cols = [
            _mm256_permute2f128_ps::<0x20>(u0, u4),
            _mm256_permute2f128_ps::<0x20>(u1, u5),
            _mm256_permute2f128_ps::<0x20>(u2, u6),
            _mm256_permute2f128_ps::<0x20>(u3, u7),
            _mm256_permute2f128_ps::<0x31>(u0, u4),
            _mm256_permute2f128_ps::<0x31>(u1, u5),
            _mm256_permute2f128_ps::<0x31>(u2, u6),
            _mm256_permute2f128_ps::<0x31>(u3, u7),
        ];
        for (q, c) in cols.iter().enumerate() {
            _mm256_storeu_ps(out.add(q * MR), *c);
        }
    }
}

/// Values the packing buffer of `A` keeps past its panels (the last
/// vector store of [`transpose_6x8`]).
const PACK_SLACK: usize = 8;

/// One `rows x cols` tile (at most `MR x NR`) of `C` from a packed panel of
/// `A` (`kc x MR`) and of `B` (`kc x NR`): `C = (acc ? C : 0) + scale * A B`.
///
/// # Safety
/// AVX2 and FMA; the panels hold `kc` steps; the tile is inside `C`'s view.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn kernel(
    kc: usize,
    a: *const f32,
    b: *const f32,
    c: *mut f32,
    rs: usize,
    cs: usize,
    rows: usize,
    cols: usize,
    scale: f32,
    acc: bool,
) {
    if cs == 1 {
        // The tile's rows of C are written at the end: fetch them while the
        // FMAs run (a destination of thousands of rows is not in cache, and
        // with k = 128 the stores' misses would otherwise cost as much as a
        // fifth of the tile's time).
        for i in 0..rows {
            // SAFETY: prefetching is a hint; the addresses (the row's first and
            // last element of the tile) are inside C's view.
            unsafe {
                _mm_prefetch::<_MM_HINT_T0>(c.add(i * rs).cast());
                _mm_prefetch::<_MM_HINT_T0>(c.add(i * rs + cols - 1).cast());
            }
        }
    }
    let mut sum = [[_mm256_setzero_ps(); 2]; MR];
    /// One step along k: a row of the B panel against a column of the A panel.
    #[inline(always)]
    unsafe fn step(sum: &mut [[__m256; 2]; MR], a: *const f32, b: *const f32) {
        // SAFETY: the caller's panels hold this step's MR and NR floats.
        unsafe {
            let (b0, b1) = (_mm256_loadu_ps(b), _mm256_loadu_ps(b.add(8)));
            for (i, s) in sum.iter_mut().enumerate() {
                let ai = _mm256_broadcast_ss(&*a.add(i));
                s[0] = _mm256_fmadd_ps(ai, b0, s[0]);
                s[1] = _mm256_fmadd_ps(ai, b1, s[1]);
            }
        }
    }
    // Four steps per iteration: the loop's own instructions would otherwise
    // take issue slots from the twelve FMAs.
    for q in 0..kc / 4 {
        for u in 0..4 {
            // SAFETY: `kc` steps of MR and NR floats are in the panels.
            unsafe { step(&mut sum, a.add((4 * q + u) * MR), b.add((4 * q + u) * NR)) };
        }
    }
    for p in kc / 4 * 4..kc {
        // SAFETY: as above.
        unsafe { step(&mut sum, a.add(p * MR), b.add(p * NR)) };
    }
    let sc = _mm256_set1_ps(scale);
    if rows == MR && cols == NR && cs == 1 {
        for (i, s) in sum.iter().enumerate() {
            // SAFETY: a full tile with unit column stride: 16 values per row.
            unsafe {
                let row = c.add(i * rs);
                let (mut v0, mut v1) = (_mm256_mul_ps(s[0], sc), _mm256_mul_ps(s[1], sc));
                if acc {
                    v0 = _mm256_add_ps(v0, _mm256_loadu_ps(row));
                    v1 = _mm256_add_ps(v1, _mm256_loadu_ps(row.add(8)));
                }
                _mm256_storeu_ps(row, v0);
                _mm256_storeu_ps(row.add(8), v1);
            }
        }
        return;
    }
    let mut tile = [0f32; MR * NR];
    for (i, s) in sum.iter().enumerate() {
        // SAFETY: the tile buffer holds MR rows of NR.
        unsafe {
            _mm256_storeu_ps(tile.as_mut_ptr().add(i * NR), _mm256_mul_ps(s[0], sc));
            _mm256_storeu_ps(tile.as_mut_ptr().add(i * NR + 8), _mm256_mul_ps(s[1], sc));
        }
    }
    for i in 0..rows {
        for j in 0..cols {
            // SAFETY: (i, j) is inside the tile's part of C.
            unsafe {
                let o = c.add(i * rs + j * cs);
                *o = if acc { *o + tile[i * NR + j] } else { tile[i * NR + j] };
            }
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// `scale * lhs @ rhs (+ dst)` by the textbook loop, in f64.
    #[allow(clippy::too_many_arguments)]
    fn reference(
        m: usize,
        n: usize,
        k: usize,
        dst: &mut [f32],
        d: (usize, usize),
        a: &[f32],
        l: (usize, usize),
        b: &[f32],
        r: (usize, usize),
        scale: f32,
        acc: bool,
    ) {
        for i in 0..m {
            for j in 0..n {
                let s: f64 =
                    (0..k).map(|p| a[i * l.0 + p * l.1] as f64 * b[p * r.0 + j * r.1] as f64).sum();
                let o = &mut dst[i * d.0 + j * d.1];
                *o = if acc { *o + scale * s as f32 } else { scale * s as f32 };
            }
        }
    }

    fn values(len: usize, seed: u64) -> Vec<f32> {
        let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (0..len)
            .map(|_| {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((x >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// Row-major `(rows, cols)` strides, or column-major when `t`.
    fn strides(rows: usize, cols: usize, t: bool) -> (usize, usize) {
        if t {
            (1, rows)
        } else {
            (cols, 1)
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]

        /// Every shape (edges of the tile and of the blocks included), both
        /// orientations of each operand, accumulation and scale, within 1e-4
        /// of the textbook product.
        #[test]
        fn matches_the_textbook_product(
            m in 1usize..140, n in 1usize..60, k in 0usize..300,
            tl in any::<bool>(), tr in any::<bool>(), td in any::<bool>(), acc in any::<bool>(),
            scale in prop::sample::select(vec![1.0f32, -0.5, 2.0]), seed in any::<u64>(),
        ) {
            if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
                return Ok(());
            }
            let (l, r, d) = (strides(m, k, tl), strides(k, n, tr), strides(m, n, td));
            let (a, b) = (values(m * k, seed), values(k * n, seed ^ 1));
            let start = values(m * n, seed ^ 2);
            let (mut got, mut want) = (start.clone(), start);
            reference(m, n, k, &mut want, d, &a, l, &b, r, scale, acc);
            // SAFETY: the views cover exactly the buffers; AVX2 and FMA were checked.
            unsafe {
                gemm(m, n, k, got.as_mut_ptr(), d.0, d.1, Strided { ptr: a.as_ptr(), rs: l.0, cs: l.1 }, Strided { ptr: b.as_ptr(), rs: r.0, cs: r.1 }, scale, acc);
            }
            let scale_of = want.iter().map(|v| v.abs()).fold(1.0f32, f32::max);
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                prop_assert!((g - w).abs() <= 1e-4 * scale_of * (k as f32).sqrt().max(1.0), "element {i}: {g} against {w}");
            }
        }
    }

    #[test]
    fn blocks_larger_than_one_panel_are_summed() {
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            return;
        }
        // k over two KC blocks, m over two MC blocks, n over two NC blocks.
        let (m, n, k) = (MC + 7, NC + 5, KC + 3);
        let (a, b) = (values(m * k, 3), values(k * n, 4));
        let (mut got, mut want) = (vec![0f32; m * n], vec![0f32; m * n]);
        reference(m, n, k, &mut want, (n, 1), &a, (k, 1), &b, (n, 1), 1.0, false);
        // SAFETY: as in the property test.
        unsafe {
            gemm(
                m,
                n,
                k,
                got.as_mut_ptr(),
                n,
                1,
                Strided { ptr: a.as_ptr(), rs: k, cs: 1 },
                Strided { ptr: b.as_ptr(), rs: n, cs: 1 },
                1.0,
                false,
            )
        };
        let worst = icrl_env::evaluation::nan_safe::max_abs_diff(&got, &want);
        assert!(worst < 1e-3, "largest difference {worst}");
    }
}
