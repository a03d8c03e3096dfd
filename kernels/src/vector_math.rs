//! The exact GELU, its derivative and the softmax's exponentials, sixteen
//! values at a time with AVX-512 or eight with AVX2 and FMA, whichever
//! [`Isa::active`] names.
//!
//! Per value the GELU needs an `exp` and a rational approximation of `erfc`
//! (Abramowitz and Stegun 7.1.26, as the scalar version in
//! [`crate::fused`]); with libm's `expf` a call per element keeps the loop
//! scalar, and the GELU and its backward were a ninth of the small preset's
//! decoder time. Here `exp` is computed in registers: `x = n ln 2 + r` (Cody-
//! Waite in two parts), `e^r` by its degree-6 Taylor polynomial (relative
//! error below 3e-7 for `|r| <= ln 2 / 2`), `2^n` in the exponent bits, and 0
//! below -87. Other CPUs run the scalar code.

use std::mem::MaybeUninit;

use crate::isa::Isa;

/// Lanes of the reductions below: sums kept in sixteen independent partial
/// sums, which the compiler turns into vector adds (a single running `f32`
/// sum is a chain of dependent adds that cannot be reordered).
const LANES: usize = 16;

/// `sum_i f(a_i, b_i)` over two equally long slices, in [`LANES`] partial sums.
#[inline(always)]
fn reduce_pairs(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(&x, &y)| f(x, y)).sum();
    for (x, y) in ca.zip(cb) {
        for i in 0..LANES {
            acc[i] += f(x[i], y[i]);
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Defines a reduction compiled three times (portable, AVX2, AVX-512: the
/// same lane-split loop, which the compiler vectorises for each), dispatched
/// on [`Isa::active`].
macro_rules! reduction {
    ($(#[$doc:meta])* $name:ident($($arg:ident: $ty:ty),*) = $a:expr, $b:expr, $f:expr) => {
        $(#[$doc])*
        pub(crate) fn $name($($arg: $ty),*) -> f32 {
            #[inline(always)]
            fn body($($arg: $ty),*) -> f32 {
                reduce_pairs($a, $b, $f)
            }
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
                unsafe fn wide($($arg: $ty),*) -> f32 {
                    body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn narrow($($arg: $ty),*) -> f32 {
                    body($($arg),*)
                }
                // SAFETY: `Isa::active` only names levels the CPU has.
                match Isa::active() {
                    Isa::Avx512 => return unsafe { wide($($arg),*) },
                    Isa::Avx2 => return unsafe { narrow($($arg),*) },
                    Isa::Portable => {}
                }
            }
            body($($arg),*)
        }
    };
}

reduction!(
    /// The sum of `a`.
    sum(a: &[f32]) = a, a, |x, _| x
);
reduction!(
    /// The dot product of two equally long slices.
    dot(a: &[f32], b: &[f32]) = a, b, |x, y| x * y
);
reduction!(
    /// `sum_i (a_i - m)^2`.
    sum_sq_dev(a: &[f32], m: f32) = a, a, |x, _| (x - m) * (x - m)
);

/// The largest value of `a` (`-inf` when empty; NaN values are skipped),
/// in [`LANES`] partial maxima: inlined, so vectorised for the caller's
/// instruction set.
#[inline(always)]
pub(crate) fn max_lanes(a: &[f32]) -> f32 {
    let larger = |m: f32, v: f32| if v > m { v } else { m };
    let mut acc = [f32::NEG_INFINITY; LANES];
    let chunks = a.chunks_exact(LANES);
    let tail = chunks.remainder().iter().copied().fold(f32::NEG_INFINITY, larger);
    for x in chunks {
        for i in 0..LANES {
            acc[i] = larger(acc[i], x[i]);
        }
    }
    acc.iter().copied().fold(tail, larger)
}

/// The dot product of two equally long slices, inlined (see [`max_lanes`]).
#[inline(always)]
pub fn dot_lanes(a: &[f32], b: &[f32]) -> f32 {
    reduce_pairs(a, b, |x, y| x * y)
}

/// `(Phi(x), phi(x))` for one value: the scalar reference (libm `exp`).
#[inline]
pub(crate) fn normal_cdf_pdf(x: f32) -> (f32, f32) {
    let z = x.abs() * std::f32::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + P * z);
    let e = (-z * z).exp();
    let poly = t * (A[0] + t * (A[1] + t * (A[2] + t * (A[3] + t * A[4]))));
    let half_erfc = 0.5 * poly * e;
    let cdf = if x >= 0.0 { 1.0 - half_erfc } else { half_erfc };
    (cdf, e * INV_SQRT_2PI)
}

const P: f32 = 0.327_591_1;
const A: [f32; 5] = [0.254_829_6, -0.284_496_74, 1.421_413_7, -1.453_152_1, 1.061_405_4];
const INV_SQRT_2PI: f32 = 0.398_942_3;

/// `out[i] = x[i] Phi(x[i])` (the GELU), or with `g`, `out[i] = g[i] (Phi(x[i])
/// + x[i] phi(x[i]))` (its gradient). The slices must be equally long.
pub fn gelu_into(x: &[f32], g: Option<&[f32]>, out: &mut [f32]) {
    gelu_into_on(Isa::active(), x, g, out)
}

/// [`gelu_into`] with `isa`'s loop (a level the CPU has, or `Portable`).
fn gelu_into_on(isa: Isa, x: &[f32], g: Option<&[f32]>, out: &mut [f32]) {
    assert!(isa <= Isa::detected(), "{isa:?} is not available on this CPU");
    assert!(
        out.len() == x.len() && g.is_none_or(|g| g.len() == x.len()),
        "gelu: slices of different lengths"
    );
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has `isa` (asserted above), and the lengths were checked.
    unsafe {
        match isa {
            Isa::Avx512 => return avx512::gelu_into(x, g, out),
            Isa::Avx2 => return avx2::gelu_into(x, g, out),
            Isa::Portable => {}
        }
    }
    scalar(x, g, out, 0);
}

/// `y[i] = x[i] Phi(x[i])` (the GELU) and `slope[i] = Phi(x[i]) + x[i]
/// phi(x[i])` (its derivative) in one pass: a forward pass that keeps the
/// slope turns the backward's GELU into one multiplication. The slices must
/// be equally long; every value of `y` and `slope` is written (they need not
/// be initialised).
pub(crate) fn gelu_and_slope_into(
    x: &[f32],
    y: &mut [MaybeUninit<f32>],
    slope: &mut [MaybeUninit<f32>],
) {
    gelu_and_slope_into_on(Isa::active(), x, y, slope)
}

/// [`gelu_and_slope_into`] with `isa`'s loop.
fn gelu_and_slope_into_on(
    isa: Isa,
    x: &[f32],
    y: &mut [MaybeUninit<f32>],
    slope: &mut [MaybeUninit<f32>],
) {
    assert!(isa <= Isa::detected(), "{isa:?} is not available on this CPU");
    assert!(y.len() == x.len() && slope.len() == x.len(), "gelu: slices of different lengths");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has `isa` (asserted above), and the lengths were checked.
    unsafe {
        match isa {
            Isa::Avx512 => return avx512::gelu_and_slope_into(x, y, slope),
            Isa::Avx2 => return avx2::gelu_and_slope_into(x, y, slope),
            Isa::Portable => {}
        }
    }
    scalar_with_slope(x, y, slope, 0);
}

/// Replaces every `v` of `row` by `e^(v - m)` and returns their sum; `m`
/// must be at least every value (the row's maximum), so each exponent is at
/// most 0. `isa` is a level the CPU has (or `Portable`).
pub(crate) fn exp_shifted_on(isa: Isa, row: &mut [f32], m: f32) -> f32 {
    assert!(isa <= Isa::detected(), "{isa:?} is not available on this CPU");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has `isa` (asserted above).
    unsafe {
        match isa {
            Isa::Avx512 => return avx512::exp_shifted(row, m),
            Isa::Avx2 => return avx2::exp_shifted(row, m),
            Isa::Portable => {}
        }
    }
    exp_shifted_scalar(row, m, 0)
}

fn exp_shifted_scalar(row: &mut [f32], m: f32, from: usize) -> f32 {
    let mut sum = 0f32;
    for v in &mut row[from..] {
        *v = (*v - m).exp();
        sum += *v;
    }
    sum
}

/// The scalar loop from element `from` on.
fn scalar(x: &[f32], g: Option<&[f32]>, out: &mut [f32], from: usize) {
    for i in from..x.len() {
        let (cdf, pdf) = normal_cdf_pdf(x[i]);
        out[i] = match g {
            None => x[i] * cdf,
            Some(g) => g[i] * (cdf + x[i] * pdf),
        };
    }
}

/// [`gelu_and_slope_into`]'s scalar loop from element `from` on.
fn scalar_with_slope(
    x: &[f32],
    y: &mut [MaybeUninit<f32>],
    slope: &mut [MaybeUninit<f32>],
    from: usize,
) {
    for i in from..x.len() {
        let (cdf, pdf) = normal_cdf_pdf(x[i]);
        y[i].write(x[i] * cdf);
        slope[i].write(cdf + x[i] * pdf);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;

    use super::{A, INV_SQRT_2PI, P};

    /// `e^a` for `a <= 0` (0 below -87).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn exp_nonpositive(a: __m256) -> __m256 {
        let floor = _mm256_set1_ps(-87.0);
        let under = _mm256_cmp_ps(a, floor, _CMP_LT_OQ);
        let a = _mm256_max_ps(a, floor);
        let n = _mm256_round_ps(
            _mm256_mul_ps(a, _mm256_set1_ps(std::f32::consts::LOG2_E)),
            _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC,
        );
        let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(0.693_145_75), a);
        let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(1.428_606_8e-6), r);
        let mut p = _mm256_set1_ps(1.0 / 720.0);
        for c in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
            p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(c));
        }
        let scale = _mm256_castsi256_ps(_mm256_slli_epi32(
            _mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)),
            23,
        ));
        _mm256_andnot_ps(under, _mm256_mul_ps(p, scale))
    }

    /// See [`super::exp_shifted_on`].
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn exp_shifted(row: &mut [f32], m: f32) -> f32 {
        let n8 = row.len() / 8 * 8;
        let (mv, mut acc) = (_mm256_set1_ps(m), _mm256_setzero_ps());
        for i in (0..n8).step_by(8) {
            // SAFETY: i + 8 <= n8 <= row.len().
            let p = row.as_mut_ptr().add(i);
            let e = exp_nonpositive(_mm256_sub_ps(_mm256_loadu_ps(p), mv));
            _mm256_storeu_ps(p, e);
            acc = _mm256_add_ps(acc, e);
        }
        let mut lanes = [0f32; 8];
        _mm256_storeu_ps(lanes.as_mut_ptr(), acc);
        lanes.iter().sum::<f32>() + super::exp_shifted_scalar(row, m, n8)
    }

    /// `(Phi(x), phi(x))` of eight values (see [`super::normal_cdf_pdf`]).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn cdf_pdf(xv: __m256) -> (__m256, __m256) {
        let sign = _mm256_set1_ps(-0.0);
        let z = _mm256_mul_ps(
            _mm256_andnot_ps(sign, xv),
            _mm256_set1_ps(std::f32::consts::FRAC_1_SQRT_2),
        );
        let t = _mm256_div_ps(
            _mm256_set1_ps(1.0),
            _mm256_fmadd_ps(_mm256_set1_ps(P), z, _mm256_set1_ps(1.0)),
        );
        let e = exp_nonpositive(_mm256_xor_ps(_mm256_mul_ps(z, z), sign));
        let mut poly = _mm256_set1_ps(A[4]);
        for c in [A[3], A[2], A[1], A[0]] {
            poly = _mm256_fmadd_ps(poly, t, _mm256_set1_ps(c));
        }
        let half_erfc =
            _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(0.5), _mm256_mul_ps(poly, t)), e);
        let positive = _mm256_cmp_ps(xv, _mm256_setzero_ps(), _CMP_GE_OQ);
        let cdf =
            _mm256_blendv_ps(half_erfc, _mm256_sub_ps(_mm256_set1_ps(1.0), half_erfc), positive);
        (cdf, _mm256_mul_ps(e, _mm256_set1_ps(INV_SQRT_2PI)))
    }

    /// See [`super::gelu_into`].
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA; `out` and `g` (when given) must be as long as `x`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gelu_into(x: &[f32], g: Option<&[f32]>, out: &mut [f32]) {
        let n8 = x.len() / 8 * 8;
        for i in (0..n8).step_by(8) {
            // SAFETY (loads and stores): i + 8 <= n8 <= every slice's length.
            let xv = _mm256_loadu_ps(x.as_ptr().add(i));
            let (cdf, pdf) = cdf_pdf(xv);
            let y = match g {
                None => _mm256_mul_ps(xv, cdf),
                Some(g) => {
                    _mm256_mul_ps(_mm256_loadu_ps(g.as_ptr().add(i)), _mm256_fmadd_ps(xv, pdf, cdf))
                }
            };
            _mm256_storeu_ps(out.as_mut_ptr().add(i), y);
        }
        super::scalar(x, g, out, n8);
    }

    /// See [`super::gelu_and_slope_into`].
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA; `y` and `slope` must be as long as `x`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gelu_and_slope_into(
        x: &[f32],
        y: &mut [MaybeUninit<f32>],
        slope: &mut [MaybeUninit<f32>],
    ) {
        let n8 = x.len() / 8 * 8;
        for i in (0..n8).step_by(8) {
            // SAFETY (loads and stores): i + 8 <= n8 <= every slice's length.
            let xv = _mm256_loadu_ps(x.as_ptr().add(i));
            let (cdf, pdf) = cdf_pdf(xv);
            _mm256_storeu_ps(y.as_mut_ptr().add(i).cast(), _mm256_mul_ps(xv, cdf));
            _mm256_storeu_ps(slope.as_mut_ptr().add(i).cast(), _mm256_fmadd_ps(xv, pdf, cdf));
        }
        super::scalar_with_slope(x, y, slope, n8);
    }
}

/// The AVX-512 versions of [`avx2`]'s loops: sixteen values at a time, the
/// same polynomials, masks in place of blends.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;

    use super::{A, INV_SQRT_2PI, P};

    /// `e^a` for `a <= 0` (0 below -87).
    #[inline]
    #[target_feature(enable = "avx512f,avx512dq")]
    fn exp_nonpositive(a: __m512) -> __m512 {
        let floor = _mm512_set1_ps(-87.0);
        let under = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(a, floor);
        let a = _mm512_max_ps(a, floor);
        let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
            _mm512_mul_ps(a, _mm512_set1_ps(std::f32::consts::LOG2_E)),
        );
        let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693_145_75), a);
        let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(1.428_606_8e-6), r);
        let mut p = _mm512_set1_ps(1.0 / 720.0);
        for c in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
            p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(c));
        }
        let scale = _mm512_castsi512_ps(_mm512_slli_epi32::<23>(_mm512_add_epi32(
            _mm512_cvtps_epi32(n),
            _mm512_set1_epi32(127),
        )));
        _mm512_maskz_mul_ps(!under, p, scale)
    }

    /// See [`super::exp_shifted_on`].
    ///
    /// # Safety
    /// The CPU must have AVX-512 F and DQ.
    #[target_feature(enable = "avx512f,avx512dq")]
    pub(super) unsafe fn exp_shifted(row: &mut [f32], m: f32) -> f32 {
        let n16 = row.len() / 16 * 16;
        let (mv, mut acc) = (_mm512_set1_ps(m), _mm512_setzero_ps());
        for i in (0..n16).step_by(16) {
            // SAFETY: i + 16 <= n16 <= row.len().
            unsafe {
                let p = row.as_mut_ptr().add(i);
                let e = exp_nonpositive(_mm512_sub_ps(_mm512_loadu_ps(p), mv));
                _mm512_storeu_ps(p, e);
                acc = _mm512_add_ps(acc, e);
            }
        }
        _mm512_reduce_add_ps(acc) + super::exp_shifted_scalar(row, m, n16)
    }

    /// `(Phi(x), phi(x))` of sixteen values (see [`super::normal_cdf_pdf`]).
    #[inline]
    #[target_feature(enable = "avx512f,avx512dq")]
    fn cdf_pdf(xv: __m512) -> (__m512, __m512) {
        let z = _mm512_mul_ps(_mm512_abs_ps(xv), _mm512_set1_ps(std::f32::consts::FRAC_1_SQRT_2));
        let t = _mm512_div_ps(
            _mm512_set1_ps(1.0),
            _mm512_fmadd_ps(_mm512_set1_ps(P), z, _mm512_set1_ps(1.0)),
        );
        let e = exp_nonpositive(_mm512_sub_ps(_mm512_setzero_ps(), _mm512_mul_ps(z, z)));
        let mut poly = _mm512_set1_ps(A[4]);
        for c in [A[3], A[2], A[1], A[0]] {
            poly = _mm512_fmadd_ps(poly, t, _mm512_set1_ps(c));
        }
        let half_erfc =
            _mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(0.5), _mm512_mul_ps(poly, t)), e);
        let positive = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(xv, _mm512_setzero_ps());
        let cdf = _mm512_mask_blend_ps(
            positive,
            half_erfc,
            _mm512_sub_ps(_mm512_set1_ps(1.0), half_erfc),
        );
        (cdf, _mm512_mul_ps(e, _mm512_set1_ps(INV_SQRT_2PI)))
    }

    /// See [`super::gelu_into`].
    ///
    /// # Safety
    /// The CPU must have AVX-512 F and DQ; `out` and `g` (when given) must be as long as `x`.
    #[target_feature(enable = "avx512f,avx512dq")]
    pub(super) unsafe fn gelu_into(x: &[f32], g: Option<&[f32]>, out: &mut [f32]) {
        let n16 = x.len() / 16 * 16;
        for i in (0..n16).step_by(16) {
            // SAFETY (loads and stores): i + 16 <= n16 <= every slice's length.
            unsafe {
                let xv = _mm512_loadu_ps(x.as_ptr().add(i));
                let (cdf, pdf) = cdf_pdf(xv);
                let y = match g {
                    None => _mm512_mul_ps(xv, cdf),
                    Some(g) => _mm512_mul_ps(
                        _mm512_loadu_ps(g.as_ptr().add(i)),
                        _mm512_fmadd_ps(xv, pdf, cdf),
                    ),
                };
                _mm512_storeu_ps(out.as_mut_ptr().add(i), y);
            }
        }
        super::scalar(x, g, out, n16);
    }

    /// See [`super::gelu_and_slope_into`].
    ///
    /// # Safety
    /// The CPU must have AVX-512 F and DQ; `y` and `slope` must be as long as `x`.
    #[target_feature(enable = "avx512f,avx512dq")]
    pub(super) unsafe fn gelu_and_slope_into(
        x: &[f32],
        y: &mut [MaybeUninit<f32>],
        slope: &mut [MaybeUninit<f32>],
    ) {
        let n16 = x.len() / 16 * 16;
        for i in (0..n16).step_by(16) {
            // SAFETY (loads and stores): i + 16 <= n16 <= every slice's length.
            unsafe {
                let xv = _mm512_loadu_ps(x.as_ptr().add(i));
                let (cdf, pdf) = cdf_pdf(xv);
                _mm512_storeu_ps(y.as_mut_ptr().add(i).cast(), _mm512_mul_ps(xv, cdf));
                _mm512_storeu_ps(slope.as_mut_ptr().add(i).cast(), _mm512_fmadd_ps(xv, pdf, cdf));
            }
        }
        super::scalar_with_slope(x, y, slope, n16);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_reductions_match_f64_sums() {
        for n in [0usize, 1, 7, 8, 9, 63, 128, 515] {
            let a: Vec<f32> = (0..n).map(|i| ((i * 37) % 19) as f32 / 7.0 - 1.3).collect();
            let b: Vec<f32> = (0..n).map(|i| ((i * 11) % 23) as f32 / 5.0 - 2.0).collect();
            let m = 0.25f32;
            let want = (
                a.iter().map(|&x| x as f64).sum::<f64>(),
                a.iter().zip(&b).map(|(&x, &y)| x as f64 * y as f64).sum::<f64>(),
                a.iter().map(|&x| (x as f64 - m as f64).powi(2)).sum::<f64>(),
            );
            for (got, want) in
                [(sum(&a), want.0), (dot(&a, &b), want.1), (sum_sq_dev(&a, m), want.2)]
            {
                assert!(
                    (got as f64 - want).abs() <= 1e-5 * want.abs().max(1.0),
                    "n = {n}: {got} vs {want}"
                );
            }
        }
    }

    /// The lane maxima, and the shifted exponentials at every level the CPU
    /// has, every tail length; `-inf` (the softmax's masked keys) gives 0.
    #[test]
    fn maxima_and_shifted_exponentials_match_at_every_level() {
        for isa in
            [Isa::Portable, Isa::Avx2, Isa::Avx512].into_iter().filter(|&i| i <= Isa::detected())
        {
            assert_eq!(max_lanes(&[]), f32::NEG_INFINITY);
            for n in [1usize, 7, 15, 16, 17, 33, 104] {
                let mut a: Vec<f32> = (0..n).map(|i| ((i * 37) % 19) as f32 / 7.0 - 1.3).collect();
                let m = a.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                assert_eq!(max_lanes(&a), m, "n = {n}");
                a.extend([f32::NEG_INFINITY; 3]);
                let want: Vec<f32> = a.iter().map(|&v| (v - m).exp()).collect();
                let sum = exp_shifted_on(isa, &mut a, m);
                assert!(
                    (sum - want.iter().sum::<f32>()).abs() <= 1e-5 * n as f32,
                    "{isa:?}, n = {n}: sum {sum}"
                );
                assert!(
                    a.iter().zip(&want).all(|(x, y)| (x - y).abs() <= 1e-6),
                    "{isa:?}, n = {n}"
                );
                assert!(a[n..].iter().all(|&v| v == 0.0), "{isa:?}: -inf must give 0");
            }
        }
    }

    #[test]
    fn the_vector_gelu_and_gradient_match_the_scalar_ones() {
        // Every length class (tails of 0..7), values across the range, infinities and NaN.
        let mut x: Vec<f32> = (0..2003).map(|i| -12.0 + 24.0 * i as f32 / 2002.0).collect();
        x.extend([0.0, -0.0, 1e-30, -1e-30, 40.0, -40.0, f32::INFINITY, f32::NEG_INFINITY]);
        let g: Vec<f32> = (0..x.len()).map(|i| ((i * 37) % 11) as f32 - 5.0).collect();
        let close = |fast: &[f32], slow: &[f32]| {
            for (i, (a, b)) in fast.iter().zip(slow).enumerate() {
                let tol = 1e-6 * b.abs().max(1.0);
                assert!(
                    a == b || (a - b).abs() <= tol || (a.is_nan() && b.is_nan()),
                    "x = {}: {a} vs {b}",
                    x[i]
                );
            }
        };
        let ones = vec![1f32; x.len()];
        let init = |v: Vec<MaybeUninit<f32>>| {
            v.into_iter().map(|u| unsafe { u.assume_init() }).collect::<Vec<f32>>()
        };
        for isa in
            [Isa::Portable, Isa::Avx2, Isa::Avx512].into_iter().filter(|&i| i <= Isa::detected())
        {
            let mut slopes = Vec::new();
            for grad in [None, Some(g.as_slice()), Some(ones.as_slice())] {
                let (mut fast, mut slow) = (vec![0f32; x.len()], vec![0f32; x.len()]);
                gelu_into_on(isa, &x, grad, &mut fast);
                scalar(&x, grad, &mut slow, 0);
                close(&fast, &slow);
                slopes.push(slow);
            }
            // Values and slopes in one pass: the same as the two passes above.
            let (mut y, mut slope) =
                (vec![MaybeUninit::new(0f32); x.len()], vec![MaybeUninit::new(0f32); x.len()]);
            gelu_and_slope_into_on(isa, &x, &mut y, &mut slope);
            close(&init(y), &slopes[0]);
            close(&init(slope), &slopes[2]);
            // The softmax's exponentials.
            let mut row: Vec<f32> = (0..203).map(|i| -100.0 + i as f32 * 0.5).collect();
            let m = 1.0;
            let want: Vec<f64> = row.iter().map(|&v| ((v - m) as f64).exp()).collect();
            let sum = exp_shifted_on(isa, &mut row, m);
            for (a, b) in row.iter().zip(&want) {
                assert!(
                    ((*a as f64) - b).abs() <= 1e-6 * b.max(1e-30) || (*b < 1e-37 && *a == 0.0),
                    "{isa:?}: {a} vs {b}"
                );
            }
            assert!(((sum as f64) - want.iter().sum::<f64>()).abs() < 1e-5);
            let mut masked = [f32::NEG_INFINITY, 0.0];
            assert_eq!(exp_shifted_on(isa, &mut masked, 0.0), 1.0);
            let mut nan = [0f32; 17];
            gelu_into_on(isa, &[f32::NAN; 17], None, &mut nan);
            assert!(nan.iter().all(|v| v.is_nan()), "{isa:?}");
        }
        let (mut y, mut slope) =
            (vec![MaybeUninit::new(0f32); x.len()], vec![MaybeUninit::new(0f32); x.len()]);
        scalar_with_slope(&x, &mut y, &mut slope, 0);
        let mut slow = vec![0f32; x.len()];
        scalar(&x, None, &mut slow, 0);
        close(&init(y), &slow);
    }
}
