//! Attention of one new token over a cache, for closed-loop decoding one
//! token at a time (the trainer's host player).
//!
//! A decode step asks, per sequence and head, for `hd` products with each of
//! up to a few hundred cached keys, a softmax over them and a weighted sum of
//! the values: a few thousand multiply-adds, too few for a packed product
//! (the packing would cost more than the arithmetic). Here the cache of one
//! head is kept transposed, `(hd, capacity)` for the keys and the values
//! alike, so that both halves run along the cached tokens with unit stride:
//! the scores as `hd` scaled additions of a key row into them, the output
//! as `hd` dot products of the weights with a value row. Both loops are
//! compiled for AVX-512 and AVX2 + FMA (chosen by [`Isa::active`]) and the
//! exponentials are [`vector_math`](crate::vector_math)'s.

use crate::isa::Isa;
use crate::vector_math::{dot_lanes, exp_shifted_on, max_lanes};

/// One head's cache in the transposed layout: `keys` and `values` hold
/// `hd` rows of `capacity` values each (row `d` is feature `d` of every
/// cached token), of which the first `len` columns are read.
#[derive(Debug, Clone, Copy)]
pub struct HeadCache<'a> {
    /// Keys, `(hd, capacity)`.
    pub keys: &'a [f32],
    /// Values, `(hd, capacity)`.
    pub values: &'a [f32],
    /// The row length of both.
    pub capacity: usize,
    /// Cached tokens to attend over (the new token's own included).
    pub len: usize,
}

/// `out = softmax(scale q . K^T) V` over the first `cache.len` tokens, with
/// `scores` as scratch (at least `cache.len` long). `q` and `out` are `hd`
/// long.
///
/// # Panics
/// If the slices are shorter than the shapes say, or `len` is 0.
pub fn attend_cached(
    q: &[f32],
    cache: HeadCache<'_>,
    scale: f32,
    scores: &mut [f32],
    out: &mut [f32],
) {
    let (hd, cap, n) = (q.len(), cache.capacity, cache.len);
    assert!(
        n > 0
            && n <= cap
            && out.len() == hd
            && scores.len() >= n
            && cache.keys.len() >= hd * cap
            && cache.values.len() >= hd * cap,
        "attend_cached: a cache of {} and {} values, {} scores and {} outputs for {hd} x {n} of {cap}",
        cache.keys.len(),
        cache.values.len(),
        scores.len(),
        out.len()
    );
    let call = Call { isa: Isa::active(), q, cache, scale, scores, out };
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
        unsafe fn wide(call: Call<'_, '_>) {
            body(call)
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn narrow(call: Call<'_, '_>) {
            body(call)
        }
        // SAFETY: `Isa::active` only names levels the CPU has.
        match call.isa {
            Isa::Avx512 => return unsafe { wide(call) },
            Isa::Avx2 => return unsafe { narrow(call) },
            Isa::Portable => {}
        }
    }
    body(call)
}

/// The arguments of one [`attend_cached`] call, as its bodies for each
/// instruction set take them.
struct Call<'c, 'o> {
    isa: Isa,
    q: &'o [f32],
    cache: HeadCache<'c>,
    scale: f32,
    scores: &'o mut [f32],
    out: &'o mut [f32],
}

#[inline(always)]
fn body(call: Call<'_, '_>) {
    let Call { isa, q, cache: c, scale, scores, out } = call;
    let (cap, n) = (c.capacity, c.len);
    let sc = &mut scores[..n];
    sc.fill(0.0);
    for (d, &qd) in q.iter().enumerate() {
        let qd = qd * scale;
        for (s, &k) in sc.iter_mut().zip(&c.keys[d * cap..d * cap + n]) {
            *s += qd * k;
        }
    }
    let top = max_lanes(sc);
    let sum = exp_shifted_on(isa, sc, top);
    let inv = 1.0 / sum;
    for (d, o) in out.iter_mut().enumerate() {
        *o = dot_lanes(sc, &c.values[d * cap..d * cap + n]) * inv;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The textbook attention of one query over row-major keys and values.
    fn reference(q: &[f32], k: &[Vec<f32>], v: &[Vec<f32>], scale: f32) -> Vec<f32> {
        let s: Vec<f64> = k
            .iter()
            .map(|kr| {
                kr.iter().zip(q).map(|(a, b)| (*a as f64) * (*b as f64)).sum::<f64>() * scale as f64
            })
            .collect();
        let top = s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = s.iter().map(|x| (x - top).exp()).collect();
        let z: f64 = e.iter().sum();
        (0..q.len())
            .map(|d| (e.iter().zip(v).map(|(p, vr)| p * vr[d] as f64).sum::<f64>() / z) as f32)
            .collect()
    }

    #[test]
    fn cached_attention_is_the_softmax_of_the_scores_times_the_values() {
        for (hd, cap, n) in [(16, 40, 1), (16, 40, 17), (32, 208, 208), (8, 33, 30), (5, 7, 3)] {
            let val =
                |i: usize, salt: usize| ((i * 7919 + salt * 104_729) % 1000) as f32 / 500.0 - 1.0;
            let q: Vec<f32> = (0..hd).map(|i| val(i, 1)).collect();
            let k: Vec<Vec<f32>> =
                (0..n).map(|j| (0..hd).map(|d| val(j * hd + d, 2)).collect()).collect();
            let v: Vec<Vec<f32>> =
                (0..n).map(|j| (0..hd).map(|d| val(j * hd + d, 3)).collect()).collect();
            let (mut kt, mut vt) = (vec![f32::NAN; hd * cap], vec![f32::NAN; hd * cap]);
            for j in 0..n {
                for d in 0..hd {
                    kt[d * cap + j] = k[j][d];
                    vt[d * cap + j] = v[j][d];
                }
            }
            let scale = 1.0 / (hd as f32).sqrt();
            let mut scores = vec![0.0; cap];
            let mut out = vec![0.0; hd];
            let cache = HeadCache { keys: &kt, values: &vt, capacity: cap, len: n };
            attend_cached(&q, cache, scale, &mut scores, &mut out);
            let want = reference(&q, &k, &v, scale);
            for (a, b) in out.iter().zip(&want) {
                // The columns past `len` hold NaN: reading one would show.
                assert!(a.is_finite() && (a - b).abs() < 1e-5, "hd {hd}, n {n}: {a} against {b}");
            }
        }
    }

    #[test]
    #[should_panic(expected = "attend_cached")]
    fn a_cache_shorter_than_its_shape_is_refused() {
        let mut out = vec![0.0; 4];
        let cache = HeadCache { keys: &[0.0; 8], values: &[0.0; 8], capacity: 4, len: 2 };
        attend_cached(&[0.0; 4], cache, 1.0, &mut [0.0; 4], &mut out);
    }
}
