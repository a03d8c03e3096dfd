//! Attention of one new token over a cache, for closed-loop decoding one
//! token at a time (the trainer's host player).
//!
//! A decode step asks, per sequence and head, for `hd` products with each of
//! up to a few hundred cached keys, a softmax over them and a weighted sum of
//! the values: a few thousand multiply-adds, too few for a packed product
//! (the packing would cost more than the arithmetic). Here the keys of one
//! head are kept transposed, `(hd, capacity)`, and the values token-major,
//! `(capacity, hd)`. The scores are then a tile of 64 cached tokens at a
//! time held in registers while the `hd` key rows are added into them, and
//! the output a sum of value rows weighted by the scores, `hd` values in
//! registers: no loop stores a partial sum at each feature, and no `hd`
//! horizontal reductions end the weighted sum. Both are compiled for
//! AVX-512 and AVX2 + FMA (chosen by [`Isa::active`]) and the exponentials
//! are [`vector_math`](crate::vector_math)'s.

use crate::isa::Isa;
use crate::vector_math::{exp_shifted_on, max_lanes};

/// One head's cache: `keys` holds `hd` rows of `capacity` values (row `d` is
/// feature `d` of every cached token), `values` `capacity` rows of `hd` (row
/// `j` is token `j`'s value); the first `len` tokens are read.
#[derive(Debug, Clone, Copy)]
pub struct HeadCache<'a> {
    /// Keys, `(hd, capacity)`.
    pub keys: &'a [f32],
    /// Values, `(capacity, hd)`.
    pub values: &'a [f32],
    /// The tokens either holds room for.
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
            body::<true>(call)
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn narrow(call: Call<'_, '_>) {
            body::<true>(call)
        }
        // SAFETY: `Isa::active` only names levels the CPU has.
        match call.isa {
            Isa::Avx512 => return unsafe { wide(call) },
            Isa::Avx2 => return unsafe { narrow(call) },
            Isa::Portable => {}
        }
    }
    body::<false>(call)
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

/// Cached tokens whose scores one tile holds in registers: 4 AVX-512
/// vectors, 8 AVX2 ones; the tokens past the last whole tile go in tiles of
/// [`SUB_TILE`], then one at a time.
const TILE: usize = 64;
/// One AVX-512 vector, two AVX2 ones.
const SUB_TILE: usize = 16;

/// `a + b c`, fused where the body is compiled with FMA (a portable body
/// would call the library's software `fmaf` instead).
#[inline(always)]
fn mul_add<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        b.mul_add(c, a)
    } else {
        a + b * c
    }
}

#[inline(always)]
fn body<const FMA: bool>(call: Call<'_, '_>) {
    let Call { isa, q, cache: c, scale, scores, out } = call;
    let (cap, n, hd) = (c.capacity, c.len, q.len());
    let sc = &mut scores[..n];
    // The scores: each token's sum over the features in feature order.
    let mut j0 = 0;
    while j0 + TILE <= n {
        score_tile::<FMA, TILE>(q, scale, c.keys, cap, j0, &mut sc[j0..j0 + TILE]);
        j0 += TILE;
    }
    while j0 + SUB_TILE <= n {
        score_tile::<FMA, SUB_TILE>(q, scale, c.keys, cap, j0, &mut sc[j0..j0 + SUB_TILE]);
        j0 += SUB_TILE;
    }
    if j0 < n && j0 + SUB_TILE <= cap {
        // The last few tokens as a whole sub-tile: the columns past `len`
        // are in the rows too (read, never kept).
        let mut tile = [0f32; SUB_TILE];
        score_tile::<FMA, SUB_TILE>(q, scale, c.keys, cap, j0, &mut tile);
        sc[j0..].copy_from_slice(&tile[..n - j0]);
    } else if j0 < n {
        let rest = &mut sc[j0..];
        rest.fill(0.0);
        for (d, &qd) in q.iter().enumerate() {
            let qd = qd * scale;
            for (s, &k) in rest.iter_mut().zip(&c.keys[d * cap + j0..d * cap + n]) {
                *s = mul_add::<FMA>(*s, qd, k);
            }
        }
    }
    let top = max_lanes(sc);
    let sum = exp_shifted_on(isa, sc, top);
    let inv = 1.0 / sum;
    let values = &c.values[..n * hd];
    match hd {
        8 => weighted_rows::<FMA, 8>(sc, values, inv, out),
        16 => weighted_rows::<FMA, 16>(sc, values, inv, out),
        32 => weighted_rows::<FMA, 32>(sc, values, inv, out),
        64 => weighted_rows::<FMA, 64>(sc, values, inv, out),
        _ => {
            out.fill(0.0);
            for (&w, v) in sc.iter().zip(values.chunks_exact(hd)) {
                out.iter_mut().zip(v).for_each(|(o, &x)| *o = mul_add::<FMA>(*o, w, x));
            }
            out.iter_mut().for_each(|o| *o *= inv);
        }
    }
}

/// The scores of the `W` tokens from `j0`, held in registers while every
/// feature's key row is added in.
#[inline(always)]
fn score_tile<const FMA: bool, const W: usize>(
    q: &[f32],
    scale: f32,
    keys: &[f32],
    cap: usize,
    j0: usize,
    out: &mut [f32],
) {
    let mut acc = [0f32; W];
    for (d, &qd) in q.iter().enumerate() {
        let qd = qd * scale;
        let k: &[f32; W] = keys[d * cap + j0..][..W].try_into().expect("a tile");
        for (a, &kv) in acc.iter_mut().zip(k) {
            *a = mul_add::<FMA>(*a, qd, kv);
        }
    }
    out.copy_from_slice(&acc);
}

/// `out = inv * sum_j w_j values[j]` for rows of `HD` values, in four
/// partial sums (tokens `j mod 4`) held in registers, so that the additions
/// of consecutive tokens do not wait on each other.
#[inline(always)]
fn weighted_rows<const FMA: bool, const HD: usize>(
    w: &[f32],
    values: &[f32],
    inv: f32,
    out: &mut [f32],
) {
    let row = |v: &[f32]| -> [f32; HD] { v[..HD].try_into().expect("a row") };
    let ([mut a0, mut a1], [mut a2, mut a3]) = ([[0f32; HD]; 2], [[0f32; HD]; 2]);
    let whole = w.len() / 4 * 4;
    for (ws, vs) in w[..whole].chunks_exact(4).zip(values.chunks_exact(4 * HD)) {
        add_row::<FMA, HD>(&mut a0, ws[0], &row(vs));
        add_row::<FMA, HD>(&mut a1, ws[1], &row(&vs[HD..]));
        add_row::<FMA, HD>(&mut a2, ws[2], &row(&vs[2 * HD..]));
        add_row::<FMA, HD>(&mut a3, ws[3], &row(&vs[3 * HD..]));
    }
    for (&wj, v) in w[whole..].iter().zip(values[whole * HD..].chunks_exact(HD)) {
        add_row::<FMA, HD>(&mut a0, wj, &row(v));
    }
    for (i, o) in out.iter_mut().enumerate() {
        *o = ((a0[i] + a1[i]) + (a2[i] + a3[i])) * inv;
    }
}

/// `acc += w v`.
#[inline(always)]
fn add_row<const FMA: bool, const HD: usize>(acc: &mut [f32; HD], w: f32, v: &[f32; HD]) {
    for (a, &x) in acc.iter_mut().zip(v) {
        *a = mul_add::<FMA>(*a, w, x);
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
        for (hd, cap, n) in [
            (16, 40, 1),
            (16, 40, 17),
            (32, 208, 208),
            (32, 208, 64),
            (32, 208, 130),
            (64, 70, 65),
            (8, 33, 30),
            (5, 7, 3),
            (5, 140, 129),
        ] {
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
                    vt[j * hd + d] = v[j][d];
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
