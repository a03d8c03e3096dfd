//! A hand-written decoder for one sequence, one token at a time, for the
//! GPT-2 decoder the trainer exports (docs/onnx-contract.md): its weights are
//! read from the file's initializers by their names, and it is used only
//! where it gives tract's actions on a probe that covers every position of
//! the context ([`crate::icrl`] checks at load; otherwise tract decodes).
//!
//! A closed-loop step of the tiny model is some 0.2 MFLOP, a few
//! microseconds of arithmetic; through tract's plan the same step costs tens
//! of microseconds of dispatch (some hundred nodes, each allocating its
//! output, and the cache concatenated anew at every token). Here every token
//! costs its row's products against weights transposed once at load
//! (`in x out`, so each input's row is a unit-stride update of the output),
//! layer norms, the exact GELU and attention over a cache written in place.
//!
//! # Layout
//! Per layer the cache holds the keys transposed, `(heads, hd, capacity)`
//! (the scores are `hd` scaled additions of a key row), and the values as
//! they come, `(heads, capacity, hd)` (the output is a weighted sum of value
//! rows): both loops run with unit stride.

use tract_onnx::pb::{ModelProto, TensorProto};

use icrl_env::{ACTION_DIM, OBS_DIM};

use crate::info::ModelInfo;

/// The layer norm's epsilon in the exported graph.
const LN_EPS: f32 = 1e-5;

/// A linear layer: the weight as `(in, out)` row-major and the bias.
struct Linear {
    wt: Vec<f32>,
    b: Vec<f32>,
}

impl Linear {
    fn cin(&self) -> usize {
        self.wt.len() / self.b.len()
    }

    /// `y = x W^T + b` for one row.
    #[inline(always)]
    fn apply<const FMA: bool>(&self, x: &[f32], y: &mut [f32]) {
        debug_assert!(x.len() == self.cin() && y.len() == self.b.len());
        matvec_body::<FMA>(x, &self.wt, y);
        y.iter_mut().zip(&self.b).for_each(|(o, b)| *o += b);
    }
}

/// A layer norm's scale and shift.
struct Norm {
    w: Vec<f32>,
    b: Vec<f32>,
}

impl Norm {
    /// In the exported graph's order: `(x - mean) / sqrt(var + eps) * w + b`.
    #[inline(always)]
    fn apply(&self, x: &[f32], y: &mut [f32]) {
        let n = x.len() as f32;
        let mean = lane_sum(x) / n;
        y.iter_mut().zip(x).for_each(|(o, v)| *o = (v - mean) * (v - mean));
        let var = lane_sum(y) / n;
        let sd = (var + LN_EPS).sqrt();
        for ((o, v), (w, b)) in y.iter_mut().zip(x).zip(self.w.iter().zip(&self.b)) {
            *o = (v - mean) / sd * w + b;
        }
    }
}

struct Block {
    ln_1: Norm,
    c_attn: Linear,
    attn_proj: Linear,
    ln_2: Norm,
    c_fc: Linear,
    mlp_proj: Linear,
}

/// The decoder's weights, from an exported file.
pub(crate) struct NativeDecoder {
    wte: Linear,
    /// Position embeddings, `(block_size, C)`.
    wpe: Vec<f32>,
    blocks: Vec<Block>,
    ln_f: Norm,
    head: Linear,
    n_head: usize,
    n_embd: usize,
    block_size: usize,
}

/// One session's keys and values, written in place.
#[derive(Clone)]
pub(crate) struct NativeCache {
    /// Per layer `(heads, hd, capacity)`.
    keys: Vec<Vec<f32>>,
    /// Per layer `(heads, capacity, hd)`.
    values: Vec<Vec<f32>>,
    len: usize,
    /// A token's intermediate rows, kept with the cache so that a call
    /// allocates nothing but its output (a one-token call is about 12 us,
    /// and six allocations a call cost near one of them).
    scratch: Scratch,
}

impl NativeCache {
    /// Tokens cached.
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// Forgets every token (the buffers are kept).
    pub(crate) fn clear(&mut self) {
        self.len = 0;
    }
}

/// One initializer's values and shape, where it is a plain float tensor.
fn float_tensor(t: &TensorProto) -> Result<(Vec<usize>, Vec<f32>), String> {
    const FLOAT: i32 = 1;
    if t.data_type != FLOAT {
        return Err(format!("{} is not float (data type {})", t.name, t.data_type));
    }
    let dims: Vec<usize> =
        t.dims.iter().map(|&d| usize::try_from(d).unwrap_or(usize::MAX)).collect();
    let n = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or("shape overflows")?;
    let values: Vec<f32> = if !t.raw_data.is_empty() {
        t.raw_data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
    } else {
        t.float_data.clone()
    };
    if values.len() != n {
        return Err(format!("{} holds {} values for its shape {dims:?}", t.name, values.len()));
    }
    Ok((dims, values))
}

impl NativeDecoder {
    /// The decoder of `proto`, or why it cannot be read as the exported
    /// GPT-2 decoder (a discrete action head, a missing or mis-shaped weight).
    /// Reading it says nothing yet about what the graph computes: the
    /// caller holds it to tract's outputs before using it.
    pub(crate) fn from_proto(
        proto: &ModelProto,
        info: &ModelInfo,
    ) -> Result<NativeDecoder, String> {
        if info.metadata.get("action_head").is_some_and(|h| h != "linear") {
            return Err("a discrete action head".into());
        }
        let (c, nh, layers) = (info.n_embd, info.n_head, info.n_layer);
        if c == 0 || nh == 0 || c % nh != 0 {
            return Err(format!("width {c} does not split into {nh} heads"));
        }
        let graph = proto.graph.as_ref().ok_or("no graph")?;
        let find = |name: &str, shape: &[usize]| -> Result<Vec<f32>, String> {
            let t = graph
                .initializer
                .iter()
                .find(|t| t.name == name)
                .ok_or_else(|| format!("no initializer {name}"))?;
            let (dims, v) = float_tensor(t)?;
            if dims != shape {
                return Err(format!("{name} is {dims:?}, not {shape:?}"));
            }
            Ok(v)
        };
        let linear = |prefix: &str, cin: usize, cout: usize| -> Result<Linear, String> {
            let w = find(&format!("{prefix}.weight"), &[cout, cin])?;
            let b = find(&format!("{prefix}.bias"), &[cout])?;
            let mut wt = vec![0f32; cin * cout];
            for (o, row) in w.chunks_exact(cin).enumerate() {
                for (i, v) in row.iter().enumerate() {
                    wt[i * cout + o] = *v;
                }
            }
            Ok(Linear { wt, b })
        };
        let norm = |prefix: &str| -> Result<Norm, String> {
            Ok(Norm {
                w: find(&format!("{prefix}.weight"), &[c])?,
                b: find(&format!("{prefix}.bias"), &[c])?,
            })
        };
        let blocks = (0..layers)
            .map(|i| {
                let p = format!("h.{i}");
                Ok(Block {
                    ln_1: norm(&format!("{p}.ln_1"))?,
                    c_attn: linear(&format!("{p}.attn.c_attn"), c, 3 * c)?,
                    attn_proj: linear(&format!("{p}.attn.c_proj"), c, c)?,
                    ln_2: norm(&format!("{p}.ln_2"))?,
                    c_fc: linear(&format!("{p}.mlp.c_fc"), c, 4 * c)?,
                    mlp_proj: linear(&format!("{p}.mlp.c_proj"), 4 * c, c)?,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok(NativeDecoder {
            wte: linear("wte", OBS_DIM, c)?,
            wpe: find("wpe.weight", &[info.block_size, c])?,
            blocks,
            ln_f: norm("ln_f")?,
            head: linear("head", c, ACTION_DIM)?,
            n_head: nh,
            n_embd: c,
            block_size: info.block_size,
        })
    }

    /// An empty cache for a whole context.
    pub(crate) fn cache(&self) -> NativeCache {
        let size = self.block_size * self.n_embd;
        NativeCache {
            keys: vec![vec![0f32; size]; self.blocks.len()],
            values: vec![vec![0f32; size]; self.blocks.len()],
            len: 0,
            scratch: Scratch::new(self.n_embd, self.block_size),
        }
    }

    /// A step token's embedding, `wte(features)`.
    pub(crate) fn embed_step(&self, features: &[f32; OBS_DIM], out: &mut [f32]) {
        self.wte.apply::<false>(features, out);
    }

    /// Reads `emb` (`(T, C)` token embeddings, without positions) after the
    /// cached tokens and returns the action predicted at each, `(T, 3)`.
    ///
    /// # Panics
    /// If the context would exceed the block size or `emb` is not whole rows
    /// (the session checks both first).
    pub(crate) fn run(&self, cache: &mut NativeCache, emb: &[f32]) -> Vec<f32> {
        let c = self.n_embd;
        assert!(emb.len().is_multiple_of(c) && cache.len + emb.len() / c <= self.block_size);
        #[cfg(target_arch = "x86_64")]
        if fma_enabled() {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { self.run_fma(cache, emb) };
        }
        self.run_on::<false>(cache, emb)
    }

    /// [`Self::run`] compiled for AVX2 and FMA: every loop of the token's
    /// pass, not only the products, in 256-bit vectors.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn run_fma(&self, cache: &mut NativeCache, emb: &[f32]) -> Vec<f32> {
        self.run_on::<true>(cache, emb)
    }

    #[inline(always)]
    fn run_on<const FMA: bool>(&self, cache: &mut NativeCache, emb: &[f32]) -> Vec<f32> {
        let c = self.n_embd;
        let mut out = Vec::with_capacity(emb.len() / c * ACTION_DIM);
        let NativeCache { keys, values, len, scratch: s } = cache;
        for row in emb.chunks_exact(c) {
            let pos = *len;
            s.h.iter_mut()
                .zip(row.iter().zip(&self.wpe[pos * c..(pos + 1) * c]))
                .for_each(|(h, (x, p))| *h = x + p);
            for (l, blk) in self.blocks.iter().enumerate() {
                self.block::<FMA>(blk, &mut keys[l], &mut values[l], pos, s);
            }
            *len += 1;
            self.ln_f.apply(&s.h, &mut s.n);
            let mut a = [0f32; ACTION_DIM];
            self.head.apply::<FMA>(&s.n, &mut a);
            out.extend_from_slice(&a);
        }
        out
    }

    /// One block over the token at `pos`, its key and value written to the
    /// cache first.
    #[inline(always)]
    fn block<const FMA: bool>(
        &self,
        blk: &Block,
        keys: &mut [f32],
        values: &mut [f32],
        pos: usize,
        s: &mut Scratch,
    ) {
        let (c, nh, cap) = (self.n_embd, self.n_head, self.block_size);
        let hd = c / nh;
        blk.ln_1.apply(&s.h, &mut s.n);
        blk.c_attn.apply::<FMA>(&s.n, &mut s.qkv);
        for hh in 0..nh {
            for d in 0..hd {
                keys[(hh * hd + d) * cap + pos] = s.qkv[c + hh * hd + d];
            }
            values[(hh * cap + pos) * hd..][..hd].copy_from_slice(&s.qkv[2 * c + hh * hd..][..hd]);
        }
        let scale = 1.0 / (hd as f32).sqrt();
        let len = pos + 1;
        for hh in 0..nh {
            let scores = &mut s.scores[..len];
            scores.fill(0.0);
            for d in 0..hd {
                let q = s.qkv[hh * hd + d];
                let krow = &keys[(hh * hd + d) * cap..][..len];
                scores.iter_mut().zip(krow).for_each(|(sc, k)| *sc += q * k);
            }
            // The graph's order: the product, then the scale, then the softmax.
            scores.iter_mut().for_each(|sc| *sc *= scale);
            let max = lane_max(scores);
            scores.iter_mut().for_each(|sc| *sc = exp(*sc - max));
            let sum = lane_sum(scores);
            let y = &mut s.y[hh * hd..][..hd];
            y.fill(0.0);
            for (j, p) in scores.iter().enumerate() {
                let w = p / sum;
                y.iter_mut()
                    .zip(&values[(hh * cap + j) * hd..][..hd])
                    .for_each(|(o, v)| *o += w * v);
            }
        }
        blk.attn_proj.apply::<FMA>(&s.y, &mut s.n);
        s.h.iter_mut().zip(&s.n).for_each(|(h, a)| *h += a);
        blk.ln_2.apply(&s.h, &mut s.n);
        blk.c_fc.apply::<FMA>(&s.n, &mut s.fc);
        for f in s.fc.iter_mut() {
            // The graph's exact GELU: x (1 + erf(x / sqrt 2)) / 2.
            *f = *f * (erf(*f * std::f32::consts::FRAC_1_SQRT_2) + 1.0) * 0.5;
        }
        blk.mlp_proj.apply::<FMA>(&s.fc, &mut s.n);
        s.h.iter_mut().zip(&s.n).for_each(|(h, m)| *h += m);
    }
}

/// One token's intermediate rows.
#[derive(Clone)]
struct Scratch {
    h: Vec<f32>,
    n: Vec<f32>,
    qkv: Vec<f32>,
    y: Vec<f32>,
    fc: Vec<f32>,
    scores: Vec<f32>,
}

impl Scratch {
    fn new(c: usize, cap: usize) -> Scratch {
        Scratch {
            h: vec![0.0; c],
            n: vec![0.0; c],
            qkv: vec![0.0; 3 * c],
            y: vec![0.0; c],
            fc: vec![0.0; 4 * c],
            scores: vec![0.0; cap],
        }
    }
}

/// Whether [`NativeDecoder::run`] runs its AVX2 + FMA body (one binary for
/// every x86-64 host): the CPU has AVX2 and FMA, and
/// `ICRL_MAX_ISA` (the trainer's kernels' cap, read the same way) is not
/// `portable`.
#[cfg(target_arch = "x86_64")]
fn fma_enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| {
        let capped =
            std::env::var("ICRL_MAX_ISA").is_ok_and(|v| v.trim().eq_ignore_ascii_case("portable"));
        !capped && is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
    })
}

/// The instruction set [`NativeDecoder::run`] runs, in words.
pub(crate) fn products_in_use() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    if fma_enabled() {
        return "avx2+fma";
    }
    "portable"
}

/// `y = x Wt` for `wt` of `(x.len(), y.len())` row-major. Four input rows per pass over `y`, so that the output is loaded and
/// stored a quarter as often as one row at a time would.
#[inline(always)]
fn matvec_body<const FMA: bool>(x: &[f32], wt: &[f32], y: &mut [f32]) {
    let n = y.len();
    y.fill(0.0);
    let madd = |a: f32, b: f32, acc: f32| if FMA { a.mul_add(b, acc) } else { acc + a * b };
    let mut rows = wt.chunks_exact(4 * n);
    let mut xs = x.chunks_exact(4);
    for (xq, rq) in (&mut xs).zip(&mut rows) {
        let (r0, rest) = rq.split_at(n);
        let (r1, rest) = rest.split_at(n);
        let (r2, r3) = rest.split_at(n);
        for ((((o, a), b), c), d) in y.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3) {
            *o = madd(xq[3], *d, madd(xq[2], *c, madd(xq[1], *b, madd(xq[0], *a, *o))));
        }
    }
    for (xi, row) in xs.remainder().iter().zip(rows.remainder().chunks_exact(n)) {
        y.iter_mut().zip(row).for_each(|(o, w)| *o = madd(*xi, *w, *o));
    }
}

/// Lanes of the reductions: eight partial results, one 256-bit vector (the
/// strict left-to-right order of a plain sum would keep them scalar).
const LANES: usize = 8;

/// The sum of `x` in [`LANES`] partial sums.
#[inline(always)]
fn lane_sum(x: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    let mut chunks = x.chunks_exact(LANES);
    for c in &mut chunks {
        acc.iter_mut().zip(c).for_each(|(a, v)| *a += v);
    }
    acc.iter().sum::<f32>() + chunks.remainder().iter().sum::<f32>()
}

/// The largest value of `x` (a NaN is passed over; the softmax is NaN
/// anyway then, through the exponentials).
#[inline(always)]
fn lane_max(x: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; LANES];
    let mut chunks = x.chunks_exact(LANES);
    for c in &mut chunks {
        acc.iter_mut().zip(c).for_each(|(a, v)| *a = if *v > *a { *v } else { *a });
    }
    let rest = chunks.remainder().iter().chain(&acc);
    rest.fold(f32::NEG_INFINITY, |m, v| if *v > m { *v } else { m })
}

/// `e^x` without a library call, so that a loop of them vectorises:
/// `x = n ln 2 + r`, `|r| <= ln 2 / 2`, a degree-5 polynomial for
/// `(e^r - 1 - r) / r^2` (Cephes' `expf` coefficients) and `2^n` from the
/// exponent bits. Within 3 ulp of `f32::exp` where that is normal, tested
/// below.
#[inline(always)]
fn exp(x: f32) -> f32 {
    let x = x.clamp(-88.0, 88.0);
    // Rounded to the nearest integer by adding and taking away 1.5 2^23
    // (exact for |x log2 e| < 2^22): `f32::round` is a library call where
    // the build's baseline lacks SSE4.1, and would keep the loop scalar.
    const SHIFT: f32 = 12_582_912.0;
    let n = (x * std::f32::consts::LOG2_E + SHIFT) - SHIFT;
    // ln 2 in two parts, so that `x - n ln 2` keeps its low bits.
    let r = x - n * 0.693_359_4 + n * 2.121_944_4e-4;
    let p = 1.987_569_1e-4_f32;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 5e-1;
    let e = p * r * r + r + 1.0;
    e * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// `erf(x)` as a rational function of `x` on `[-4, 4]` (beyond, erf is 1
/// to f32 precision): the minimax fit Eigen uses for f32, within 1e-6 of
/// `libm::erff` everywhere, tested below.
#[inline(always)]
fn erf(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let p = -2.726_142_3e-10_f32;
    let p = p * x2 + 2.770_681_4e-8;
    let p = p * x2 - 2.101_024e-6;
    let p = p * x2 - 5.692_506_4e-5;
    let p = p * x2 - 7.349_906_3e-4;
    let p = p * x2 - 2.954_6e-3;
    let p = p * x2 - 1.609_603_3e-2;
    let q = -1.456_607_2e-5_f32;
    let q = q * x2 - 2.133_740_6e-4;
    let q = q * x2 - 1.682_827e-3;
    let q = q * x2 - 7.373_329e-3;
    let q = q * x2 - 1.426_474e-2;
    x * p / q
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_product_matches_a_plain_sum_at_every_row_count() {
        for (k, n) in [(1, 3), (4, 8), (7, 5), (64, 192), (256, 64)] {
            let x: Vec<f32> = (0..k).map(|i| (i * 37 % 11) as f32 / 11.0 - 0.5).collect();
            let wt: Vec<f32> = (0..k * n).map(|i| (i * 53 % 17) as f32 / 17.0 - 0.5).collect();
            let mut y = vec![f32::NAN; n];
            matvec_body::<false>(&x, &wt, &mut y);
            for (o, got) in y.iter().enumerate() {
                let want: f64 = (0..k).map(|i| x[i] as f64 * wt[i * n + o] as f64).sum();
                assert!(
                    (*got as f64 - want).abs() < 1e-5,
                    "{k}x{n} column {o}: {got} against {want}"
                );
            }
        }
    }

    #[test]
    fn exp_and_erf_hold_to_the_library_functions() {
        let mut worst_exp = 0f32;
        for i in 0..=200_000 {
            let x = -90.0 + i as f32 * 90.0 / 200_000.0;
            let (ours, want) = (exp(x), x.exp());
            if want > f32::MIN_POSITIVE {
                worst_exp = worst_exp.max(((ours - want) / want).abs());
            } else {
                assert!(ours <= f32::MIN_POSITIVE * 2.0, "{x}: {ours}");
            }
        }
        assert!(worst_exp < 3.0 * f32::EPSILON, "exp: relative {worst_exp}");
        let mut worst_erf = 0f32;
        for i in 0..=200_000 {
            let x = -6.0 + i as f32 * 12.0 / 200_000.0;
            worst_erf = worst_erf.max((erf(x) - libm::erff(x)).abs());
        }
        assert!(worst_erf < 1e-6, "erf: {worst_erf}");
        assert_eq!(lane_sum(&[1.0; 19]), 19.0);
        assert_eq!(lane_max(&[-3.0, 5.0, 1.0, 2.0, 4.0, 0.0, -1.0, 2.5, 7.0, 1.0]), 7.0);
    }
}
