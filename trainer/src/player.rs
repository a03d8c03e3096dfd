//! A batched, cached one-token decoder on host buffers, for the closed loops
//! the trainer plays itself (the attempts context plays every episode of
//! every sequence before each step).
//!
//! Through candle a one-token decode is some forty small ops, each
//! allocating, and the key-value cache is concatenated anew at every token
//! (O(context) copying per token). Here the weights are read once per played
//! batch, the cache is one preallocated buffer per layer written in place,
//! and each token costs the products of its rows (the trainer's GEMM
//! kernels, on weights transposed once), a layer norm, the GELU of the
//! fused ops and attention over the cache
//! ([`icrl_kernels::decode_attention`]). The arithmetic is the model's own (same weights, same GELU
//! and layer norm), so actions agree with [`IcrlModel::decode`] to float
//! rounding, tested below.
//!
//! # Shapes
//! Tokens are fed a row per sequence: `(B, C)` embeddings (without positions)
//! in, `(B, ACTION_DIM)` actions out; the cache holds `(B, heads, head_dim,
//! capacity)` keys and `(B, heads, capacity, head_dim)` values per layer.

use candle_core::{Result, Tensor};
use rayon::prelude::*;

use crate::kernels::decode_attention::{attend_cached, HeadCache};
use crate::kernels::dense::{rows_times, View};
use crate::kernels::fused::layer_norm_rows;
use crate::kernels::vector_math::gelu_into;
use crate::model::IcrlModel;
use crate::ops::{LayerNorm, Linear};

/// A linear layer's weight, transposed to `(in, out)` row-major once per
/// played batch (the product then reads it with unit stride, without the
/// transpose it would otherwise take at every token), and its bias.
pub(crate) struct HostLinear {
    pub wt: Vec<f32>,
    pub b: Vec<f32>,
    pub cin: usize,
    pub cout: usize,
}

impl HostLinear {
    /// From candle's `(out, in)` weight.
    fn from_weight(w: &[f32], b: Vec<f32>, cin: usize, cout: usize) -> HostLinear {
        let mut wt = vec![0f32; cin * cout];
        for (o, row) in w.chunks_exact(cin).enumerate() {
            for (i, v) in row.iter().enumerate() {
                wt[i * cout + o] = *v;
            }
        }
        HostLinear { wt, b, cin, cout }
    }

    /// `x (rows, in) -> (rows, out)`.
    fn apply(&self, x: &[f32], rows: usize) -> Vec<f32> {
        rows_times(rows, self.cout, self.cin, x, &self.wt, View::rows(0, self.cout), Some(&self.b))
    }
}

/// A layer norm's scale, shift and epsilon.
pub(crate) struct HostNorm {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub eps: f32,
}

impl HostNorm {
    /// The fused op's layer norm of each row (its sums in vectors).
    fn apply(&self, x: &[f32]) -> Vec<f32> {
        layer_norm_rows(x, &self.w, &self.b, self.eps)
    }
}

/// One decoder block's weights.
pub(crate) struct HostBlock {
    pub ln_1: HostNorm,
    pub c_attn: HostLinear,
    pub attn_proj: HostLinear,
    pub ln_2: HostNorm,
    pub c_fc: HostLinear,
    pub mlp_proj: HostLinear,
}

/// The decoder's weights on the host, copied from [`IcrlModel::decoder_layers`].
pub(crate) struct HostDecoder {
    pub wte: HostLinear,
    pub wpe: Vec<f32>,
    pub blocks: Vec<HostBlock>,
    pub ln_f: HostNorm,
    pub head: HostLinear,
    pub n_head: usize,
    pub n_embd: usize,
}

impl HostDecoder {
    /// The model's current decoder weights, copied to the host.
    fn copy_of(model: &IcrlModel) -> Result<HostDecoder> {
        let lin = |l: &Linear| -> Result<HostLinear> {
            let (w, b) = l.parts();
            let (cout, cin) = w.dims2()?;
            let b = match b {
                Some(b) => host(b)?,
                None => vec![0.0; cout],
            };
            Ok(HostLinear::from_weight(&host(w)?, b, cin, cout))
        };
        let norm = |n: &LayerNorm| -> Result<HostNorm> {
            let (w, b, eps) = n.parts();
            Ok(HostNorm { w: host(w)?, b: host(b)?, eps: eps as f32 })
        };
        let d = model.decoder_layers();
        let blocks = d
            .blocks
            .iter()
            .map(|blk| {
                Ok(HostBlock {
                    ln_1: norm(blk.ln_1)?,
                    c_attn: lin(blk.c_attn)?,
                    attn_proj: lin(blk.attn_proj)?,
                    ln_2: norm(blk.ln_2)?,
                    c_fc: lin(blk.c_fc)?,
                    mlp_proj: lin(blk.mlp_proj)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(HostDecoder {
            wte: lin(d.wte)?,
            wpe: host(d.wpe)?,
            blocks,
            ln_f: norm(d.ln_f)?,
            head: lin(d.head)?,
            n_head: d.n_head,
            n_embd: d.n_embd,
        })
    }
}

/// Plays `B` sequences a token at a time with a preallocated cache.
pub struct Player {
    dec: HostDecoder,
    batch: usize,
    capacity: usize,
    /// Tokens in the cache (the same for every sequence).
    len: usize,
    /// Per layer: keys `(B, heads, head_dim, capacity)` and values `(B,
    /// heads, capacity, head_dim)` (each head's keys transposed, for
    /// [`attend_cached`]).
    keys: Vec<Vec<f32>>,
    values: Vec<Vec<f32>>,
    /// Sequences per block of [`Player::forward`]: the batch split over the
    /// worker threads, at least [`MIN_BLOCK`] a block.
    block: usize,
}

/// Fewest sequences a block of the player runs: fewer rows leave the
/// products' tiles mostly empty.
const MIN_BLOCK: usize = 8;

impl Player {
    /// A player for `batch` sequences of up to `capacity` tokens, with the
    /// model's current weights. Only the linear action head is supported (the
    /// binned head's expectation is not implemented here).
    pub fn new(model: &IcrlModel, batch: usize, capacity: usize) -> Result<Player> {
        if model.config().action_bins != 0 {
            candle_core::bail!("the host player decodes the linear action head only");
        }
        if capacity > model.config().block_size {
            candle_core::bail!(
                "a player of {capacity} tokens exceeds block_size {}",
                model.config().block_size
            );
        }
        let dec = HostDecoder::copy_of(model)?;
        let size = batch * capacity * dec.n_embd;
        let layers = dec.blocks.len();
        Ok(Player {
            dec,
            batch,
            capacity,
            len: 0,
            keys: vec![vec![0f32; size]; layers],
            values: vec![vec![0f32; size]; layers],
            block: batch.div_ceil(rayon::current_num_threads().max(1)).max(MIN_BLOCK),
        })
    }

    /// Tokens read so far.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no token was read yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The step-token embeddings of `features` (`(B, OBS_DIM)` rows).
    pub fn embed_steps(&self, features: &[f32]) -> Vec<f32> {
        self.embed_rows(features, self.batch)
    }

    /// The step-token embeddings of `rows` rows of `features`.
    pub fn embed_rows(&self, features: &[f32], rows: usize) -> Vec<f32> {
        self.dec.wte.apply(features, rows)
    }

    /// Reads one token per sequence (`x`: `(B, C)` embeddings without
    /// positions) and returns the actions it predicts, `(B, ACTION_DIM)`.
    pub fn step(&mut self, x: &[f32]) -> Result<Vec<f32>> {
        let h = self.forward(x, 1, false)?;
        Ok(self.dec.head.apply(&self.dec.ln_f.apply(&h), self.batch))
    }

    /// Reads `t` tokens per sequence in one pass (`x`: `(B, t, C)`
    /// embeddings without positions, causal among themselves), predicting
    /// nothing: for tokens that do not depend on the model's actions (an
    /// episode its teacher plays; an image or END token, whose prediction
    /// no one reads), whose products then run as one batch of `B t` rows
    /// instead of `t` batches of `B`. As nothing reads their hidden states
    /// after the last block, its pass stops at its keys and values: in a
    /// two-layer model nearly half of the work.
    pub fn prefill(&mut self, x: &[f32], t: usize) -> Result<()> {
        self.forward(x, t, true).map(|_| ())
    }

    /// The blocks over `t` new tokens per sequence: the hidden states
    /// `(B t, C)` after the last block, the cache grown by `t`. The
    /// sequences are independent, so they run in blocks, one per worker
    /// thread, each through every layer ([`forward_block`]); with
    /// `cache_only` the last block only writes its keys and values, and the
    /// states returned are not the last block's.
    fn forward(&mut self, x: &[f32], t: usize, cache_only: bool) -> Result<Vec<f32>> {
        let (b, c, pos) = (self.batch, self.dec.n_embd, self.len);
        if t == 0 || x.len() != b * t * c {
            candle_core::bail!("player: {} values for {b} x {t} tokens of width {c}", x.len());
        }
        if pos + t > self.capacity {
            candle_core::bail!("player: context of {} tokens exceeds its capacity", pos + t);
        }
        let per = self.block.min(b).max(1);
        let cache = c * self.capacity; // one sequence's cache values per layer
        let mut blocks: Vec<(Vec<&mut [f32]>, Vec<&mut [f32]>)> =
            (0..b.div_ceil(per)).map(|_| (Vec::new(), Vec::new())).collect();
        for (keys, values) in self.keys.iter_mut().zip(self.values.iter_mut()) {
            for (i, (k, v)) in
                keys.chunks_mut(per * cache).zip(values.chunks_mut(per * cache)).enumerate()
            {
                blocks[i].0.push(k);
                blocks[i].1.push(v);
            }
        }
        let mut h = vec![0f32; b * t * c];
        let dec = &self.dec;
        let cap = self.capacity;
        h.par_chunks_mut(per * t * c).zip(x.par_chunks(per * t * c)).zip(blocks).for_each(
            |((h, x), (mut keys, mut values))| {
                forward_block(dec, x, t, pos, cap, &mut keys, &mut values, cache_only, h)
            },
        );
        self.len += t;
        Ok(h)
    }
}

/// [`Player::forward`] for one block of sequences: `x` their `(S t, C)`
/// embeddings, `keys` and `values` their caches per layer (`(S, heads, hd,
/// cap)` each), `pos` the tokens already cached; writes the hidden states
/// after the last block into `h` (with `cache_only`, the last block writes
/// its keys and values and stops: `h` holds the states before it).
#[allow(clippy::too_many_arguments)]
fn forward_block(
    dec: &HostDecoder,
    x: &[f32],
    t: usize,
    pos: usize,
    cap: usize,
    keys: &mut [&mut [f32]],
    values: &mut [&mut [f32]],
    cache_only: bool,
    h: &mut [f32],
) {
    let c = dec.n_embd;
    let rows = x.len() / c;
    let (heads, hd) = (dec.n_head, c / dec.n_head);
    for ((r, row), out) in x.chunks_exact(c).enumerate().zip(h.chunks_exact_mut(c)) {
        let p = &dec.wpe[(pos + r % t) * c..][..c];
        out.iter_mut().zip(row.iter().zip(p)).for_each(|(o, (a, p))| *o = a + p);
    }
    let scale = 1.0 / (hd as f32).sqrt();
    let mut scores = vec![0f32; cap];
    let layers = dec.blocks.len();
    for (l, blk) in dec.blocks.iter().enumerate() {
        let (keys, values) = (&mut *keys[l], &mut *values[l]);
        if cache_only && l + 1 == layers {
            // Only the keys and values: the product with the last 2C columns.
            let lin = &blk.c_attn;
            let kv = rows_times(
                rows,
                2 * c,
                c,
                &blk.ln_1.apply(h),
                &lin.wt,
                View { offset: c, rs: 3 * c, cs: 1 },
                Some(&lin.b[c..]),
            ); // (S t, 2C)
            write_cache(&kv, 2 * c, 0, t, pos, cap, heads, hd, keys, values);
            return;
        }
        let qkv = blk.c_attn.apply(&blk.ln_1.apply(h), rows); // (S t, 3C)
        write_cache(&qkv, 3 * c, c, t, pos, cap, heads, hd, keys, values);
        // Attention of each new token over the cache up to itself.
        let mut y = vec![0f32; rows * c];
        for (r, ys) in y.chunks_exact_mut(c).enumerate() {
            let (s, i) = (r / t, r % t);
            for (hh, out) in ys.chunks_exact_mut(hd).enumerate() {
                let q = &qkv[r * 3 * c + hh * hd..][..hd];
                let base = (s * heads + hh) * hd * cap;
                let cache = HeadCache {
                    keys: &keys[base..base + hd * cap],
                    values: &values[base..base + hd * cap],
                    capacity: cap,
                    len: pos + i + 1,
                };
                attend_cached(q, cache, scale, &mut scores, out);
            }
        }
        let a = blk.attn_proj.apply(&y, rows);
        h.iter_mut().zip(&a).for_each(|(x, d)| *x += d);
        let mut m = blk.c_fc.apply(&blk.ln_2.apply(h), rows);
        let pre = m.clone();
        gelu_into(&pre, None, &mut m);
        let m = blk.mlp_proj.apply(&m, rows);
        h.iter_mut().zip(&m).for_each(|(x, d)| *x += d);
    }
}

/// Writes the keys and values of `rows` (`(S t, width)`, the keys at column
/// `at` and the values after them) into the caches: each head's keys `(hd,
/// capacity)` (feature `d` of token `j` at `d cap + j`) and values
/// `(capacity, hd)` ([`HeadCache`]'s layout).
#[allow(clippy::too_many_arguments)]
fn write_cache(
    rows: &[f32],
    width: usize,
    at: usize,
    t: usize,
    pos: usize,
    cap: usize,
    heads: usize,
    hd: usize,
    keys: &mut [f32],
    values: &mut [f32],
) {
    let c = heads * hd;
    for (r, row) in rows.chunks_exact(width).enumerate() {
        let (s, i) = (r / t, r % t);
        for hh in 0..heads {
            let head = (s * heads + hh) * hd * cap;
            let from = at + hh * hd;
            for d in 0..hd {
                keys[head + d * cap + pos + i] = row[from + d];
            }
            values[head + (pos + i) * hd..][..hd].copy_from_slice(&row[from + c..][..hd]);
        }
    }
}

/// The host copy of a candle tensor's values.
pub(crate) fn host(t: &Tensor) -> Result<Vec<f32>> {
    t.flatten_all()?.to_vec1::<f32>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Params;
    use crate::TrainConfig;
    use candle_core::Device;

    /// The largest difference of two action lists; infinite where either
    /// holds a non-finite value.
    fn max_gap(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(
                |(p, q)| if p.is_finite() && q.is_finite() { (p - q).abs() } else { f32::INFINITY },
            )
            .fold(0f32, |m, d| if d > m { d } else { m })
    }

    #[test]
    fn the_player_decodes_as_the_model_does() {
        let cfg = TrainConfig::default();
        let params = Params::new(3);
        let model = crate::train::build_model(&cfg, &params).unwrap();
        // Perturb every parameter (zero-initialised branches would hide bugs).
        for (i, (_, v)) in params.named().into_iter().enumerate() {
            let n = v.as_tensor().elem_count();
            let noise: Vec<f32> = (0..n)
                .map(|j| (((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5) * 0.1)
                .collect();
            let noise = Tensor::from_vec(noise, v.shape(), &Device::Cpu).unwrap();
            v.set(&(v.as_tensor() + noise).unwrap()).unwrap();
        }
        let (b, c, t) = (3, cfg.model.n_embd, 9);
        let x: Vec<f32> = (0..b * t * c).map(|i| (i * 37 % 101) as f32 / 101.0 - 0.5).collect();
        let xt = Tensor::from_vec(x.clone(), (b, t, c), &Device::Cpu).unwrap();
        // Candle: the first 4 tokens as a prefix, then one at a time.
        let (_, mut cache) = model.decode(&xt.narrow(1, 0, 4).unwrap(), None, false).unwrap();
        let mut player = Player::new(&model, b, 20).unwrap();
        for k in 0..t {
            let row: Vec<f32> =
                (0..b).flat_map(|s| x[(s * t + k) * c..(s * t + k + 1) * c].to_vec()).collect();
            let ours = player.step(&row).unwrap();
            if k >= 4 {
                let (out, present) =
                    model.decode(&xt.narrow(1, k, 1).unwrap(), Some(&cache), false).unwrap();
                cache = present;
                let theirs = host(&out).unwrap();
                let gap = max_gap(&ours, &theirs);
                assert!(gap < 1e-4, "token {k}: player and candle differ by {gap}");
            }
        }
        assert_eq!(player.len(), t);
        // Read in one pass, the first tokens leave the cache as read one by
        // one: the next token's actions agree.
        let mut stepped = Player::new(&model, b, 20).unwrap();
        let mut prefilled = Player::new(&model, b, 20).unwrap();
        let first: Vec<f32> =
            (0..b).flat_map(|s| x[s * t * c..(s * t + t - 1) * c].to_vec()).collect();
        for k in 0..t - 1 {
            let row: Vec<f32> =
                (0..b).flat_map(|s| x[(s * t + k) * c..(s * t + k + 1) * c].to_vec()).collect();
            stepped.step(&row).unwrap();
        }
        prefilled.prefill(&first, t - 1).unwrap();
        assert_eq!(prefilled.len(), t - 1);
        let last: Vec<f32> =
            (0..b).flat_map(|s| x[(s * t + t - 1) * c..(s * t + t) * c].to_vec()).collect();
        let (a, z) = (stepped.step(&last).unwrap(), prefilled.step(&last).unwrap());
        let gap = max_gap(&a, &z);
        assert!(gap < 1e-5, "prefilled and stepped caches differ: actions by {gap}");
        assert!(prefilled.prefill(&vec![0.0; b * 12 * c], 12).is_err(), "past its capacity");
        // Blocks of sequences run apart (one per worker thread): the same
        // actions as the whole batch at once.
        let (wide, tw) = (10, 5);
        let xw: Vec<f32> = (0..wide * tw * c).map(|i| (i * 53 % 89) as f32 / 89.0 - 0.5).collect();
        let mut whole = Player::new(&model, wide, 12).unwrap();
        whole.block = wide;
        let mut split = Player::new(&model, wide, 12).unwrap();
        split.block = 3;
        let firsts: Vec<f32> =
            (0..wide).flat_map(|s| xw[s * tw * c..(s * tw + tw - 1) * c].to_vec()).collect();
        whole.prefill(&firsts, tw - 1).unwrap();
        split.prefill(&firsts, tw - 1).unwrap();
        let lasts: Vec<f32> =
            (0..wide).flat_map(|s| xw[(s * tw + tw - 1) * c..(s * tw + tw) * c].to_vec()).collect();
        let (a, z) = (whole.step(&lasts).unwrap(), split.step(&lasts).unwrap());
        assert_eq!(a.len(), wide * 3);
        // (To rounding: the products' kernels differ with the rows of a block.)
        let gap = max_gap(&a, &z);
        assert!(gap < 1e-5, "blocks of 3 and the whole batch differ: actions by {gap}");
        // Step embeddings are the model's.
        let f: Vec<f32> = (0..b * 7).map(|i| i as f32 / 10.0).collect();
        let theirs = host(
            &model
                .embed_steps(&Tensor::from_vec(f.clone(), (b, 7), &Device::Cpu).unwrap())
                .unwrap(),
        )
        .unwrap();
        let ours = player.embed_steps(&f);
        assert!(ours.iter().zip(&theirs).all(|(a, b)| (a - b).abs() < 1e-5));
        // Past its capacity, or fed a wrong width, it refuses.
        let mut small = Player::new(&model, b, 1).unwrap();
        small.step(&vec![0.0; b * c]).unwrap();
        assert!(small.step(&vec![0.0; b * c]).is_err());
        assert!(Player::new(&model, b, 1).unwrap().step(&[0.0; 3]).is_err());
    }
}
