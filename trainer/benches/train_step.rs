//! Training-step speed: median time of one full step (data -> forward ->
//! backward -> AdamW) for the tiny and small presets at batch 32, with
//! sequences per second and achieved GFLOP/s (analytic FLOPs: 3 x forward).
//! Each preset runs twice in the same process, with candle's composite layer
//! norm / softmax / linear (the baseline) and with the fused ops of
//! `icrl_trainer::fused`, interleaved step by step so that machine noise hits
//! both alike; the ratio of the medians is printed.
//! Run: cargo bench --profile dev -p icrl-trainer --bench train_step [-- tiny|small]

/// mimalloc keeps freed pages for reuse: with the system allocator every
/// large tensor of a step is a fresh mmap whose pages fault in again, which
/// cost about a third of the decoder's time (docs/PERFORMANCE.md).
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use candle_core::Device;
use icrl_env::{Corpus, PoolSize, SequenceBuilder, Split, TaskSampler};
use icrl_trainer::model::IcrlModel;
use icrl_trainer::optim::AdamW;
use icrl_trainer::params::Params;
use icrl_trainer::train::{batch_tensors, build_model};
use icrl_trainer::TrainConfig;
use rand::SeedableRng;

/// Forward FLOPs of one sequence (multiply-adds x 2).
fn forward_flops(cfg: &TrainConfig) -> f64 {
    let (c, l) = (cfg.model.n_embd as f64, cfg.model.n_layer as f64);
    let k = cfg.data.sequence.episodes as f64;
    let h = cfg.env().horizon as f64;
    let t = k * (h + 2.0);
    // decoder: qkv (3C^2), proj (C^2), mlp (8C^2) per token and layer; attention 2 T C per token (QK^T and AV, causal ~ half)
    let dec = t * l * (2.0 * 12.0 * c * c + 2.0 * t * c) + t * 2.0 * (7.0 * c + 3.0 * c);
    // encoder convolutions and projection per image
    let e = &cfg.encoder;
    let mut side = cfg.env().image_size as f64;
    let cin = if e.coord_channels { 3.0 } else { 1.0 };
    let mut enc = 2.0 * 9.0 * cin * e.stem_channels as f64 * side * side;
    let mut ch = e.stem_channels as f64;
    for (&co, &nb) in e.stage_channels.iter().zip(&e.blocks_per_stage) {
        side = (side / 2.0).ceil();
        let co = co as f64;
        enc += 2.0 * 9.0 * ch * co * side * side + nb as f64 * 2.0 * (2.0 * 9.0 * co * co * side * side);
        ch = co;
    }
    enc += 2.0 * ch * side * side * c;
    dec + k * enc
}

fn bench(preset: &str) -> f64 {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(format!("{preset}.toml"));
    let cfg = TrainConfig::read(&path).expect("preset");
    let params = Params::new(0);
    let model = build_model(&cfg, &params).expect("model");
    let mut opt = AdamW::new(params.named(), cfg.optim.clone()).expect("optimizer");
    let env = cfg.env().clone();
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).expect("corpus"));
    let sampler = TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, env.augment.clone()).expect("sampler");
    let builder = SequenceBuilder::new(sampler, env, cfg.data.sequence.clone()).expect("builder");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let bs = cfg.data.batch_size;
    let batch = builder.build(bs, &mut rng).expect("batch");
    let dev = Device::Cpu;
    let mut step = || {
        let (img, steps, tgt, mask) = batch_tensors(&batch, &dev).expect("tensors");
        let t0 = Instant::now();
        let pred = model.forward_sequences(&img, &steps, true).expect("forward");
        let loss = IcrlModel::mse(&pred, &tgt, &mask).expect("loss");
        let _ = loss.to_scalar::<f32>();
        let t1 = Instant::now();
        let g = loss.backward().expect("backward");
        let t2 = Instant::now();
        opt.step(&g, 1e-4, 1.0).expect("step");
        let t3 = Instant::now();
        (t1 - t0, t2 - t1, t3 - t2, t3 - t0)
    };
    let flops = 3.0 * forward_flops(&cfg) * bs as f64;
    let mut by_mode: [Vec<_>; 2] = [Vec::new(), Vec::new()];
    for round in 0..8 {
        for (m, fused) in [false, true].into_iter().enumerate() {
            icrl_trainer::ops::set_fused(fused);
            let t = step();
            if round > 0 {
                by_mode[m].push(t); // round 0 warms up
            }
        }
    }
    let mut medians = [0f64; 2];
    for (m, times) in by_mode.iter_mut().enumerate() {
        times.sort_by_key(|t| t.3);
        let (f, b, o, total) = times[times.len() / 2];
        let secs = total.as_secs_f64();
        medians[m] = secs;
        println!(
            "{preset:<6} {:<9} batch {bs}: step {:.0} ms (forward {:.0}, backward {:.0}, optimizer {:.0}), {:.1} sequences/s, {:.2} GFLOP/s ({} parameters, {:.2} GFLOP per step)",
            if m == 0 { "composite" } else { "fused" },
            secs * 1e3,
        f.as_secs_f64() * 1e3,
        b.as_secs_f64() * 1e3,
        o.as_secs_f64() * 1e3,
        bs as f64 / secs,
        flops / secs / 1e9,
            params.count(),
            flops / 1e9
        );
    }
    let ratio = medians[0] / medians[1];
    println!("{preset:<6} fused ops: {ratio:.2}x faster than composite (median of 7 interleaved steps each)");
    ratio
}

fn main() {
    let which: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    println!("training step, median of 7 per mode, {} threads", candle_core::utils::get_num_threads());
    for p in ["tiny", "small"] {
        if which.is_empty() || which.iter().any(|w| w == p) {
            let _ = bench(p);
        }
    }
}
