//! Training-step speed: median time of one full step (data -> forward ->
//! backward -> AdamW) for the tiny and small presets at batch 32, with
//! sequences per second and achieved GFLOP/s (analytic FLOPs: 3 x forward).
//! Each preset runs twice in the same process, with candle's composite ops
//! (the baseline) and with the fused ops and one-op blocks of the trainer
//! (what `icrl-train` runs), each as its own block of steps; the ratio of the
//! medians is printed.
//! It also measures candle's GEMM rate (1024^3) and prints each step against
//! its FLOP floor at that rate. `bench/step_vs_torch.sh` runs this and the
//! PyTorch reference (bench/torch_step.py) side by side.
//! `ICRL_DEVICE=cuda` (a trainer built with `--features cuda`) runs it on a
//! GPU: there the composite ops are what `icrl-train` runs (the fused
//! kernels are CPU code), so one mode is timed, reported as the fused one,
//! and the GEMM rate is the GPU's.
//! Run: cargo bench --profile dev -p icrl-trainer --bench train_step [-- tiny|small|paper] [--fused-only]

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
use icrl_test_support::host::cpu_model;
use icrl_trainer::device::DeviceChoice;
use icrl_trainer::kernels::isa::Isa;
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
        enc += 2.0 * 9.0 * ch * co * side * side
            + nb as f64 * 2.0 * (2.0 * 9.0 * co * co * side * side);
        ch = co;
    }
    enc += 2.0 * ch * side * side * c;
    dec + k * enc
}

/// The GEMM rate of this machine through candle: median of 5 products of
/// 1024 x 1024 matrices, in GFLOP/s. The FLOP floor of a step is its FLOPs at
/// this rate.
fn gemm_rate(dev: &Device) -> f64 {
    let a = candle_core::Tensor::randn(0f32, 1.0, (1024, 1024), dev).expect("matrix");
    let mut times: Vec<f64> = (0..6)
        .map(|_| {
            let t = Instant::now();
            let c = a.matmul(&a).expect("matmul");
            let _ = c.sum_all().and_then(|s| s.to_scalar::<f32>());
            t.elapsed().as_secs_f64()
        })
        .skip(1)
        .collect();
    times.sort_by(f64::total_cmp);
    2.0 * 1024f64.powi(3) / times[times.len() / 2] / 1e9
}

/// The device `ICRL_DEVICE` names (the CPU when unset).
fn device_choice() -> DeviceChoice {
    match std::env::var("ICRL_DEVICE") {
        Ok(text) => text.parse().unwrap_or_else(|e| panic!("ICRL_DEVICE: {e}")),
        Err(_) => DeviceChoice::Cpu,
    }
}

fn bench(preset: &str, rate: f64, fused_only: bool) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(format!("{preset}.toml"));
    let mut cfg = TrainConfig::read(&path).expect("preset");
    cfg.device = device_choice();
    let params = Params::new(0);
    let model = build_model(&cfg, &params).expect("model");
    let mut opt = AdamW::new(params.named(), cfg.optim.clone()).expect("optimizer");
    let env = cfg.env().clone();
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).expect("corpus"));
    let sampler = TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, env.augment.clone())
        .expect("sampler");
    let builder = SequenceBuilder::new(sampler, env, cfg.data.sequence.clone()).expect("builder");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let bs = cfg.data.batch_size;
    let batch = builder.build(bs, &mut rng).expect("batch");
    let dev = model.device().clone();
    let mut step = || {
        let (img, steps, tgt, mask) = batch_tensors(&batch, &dev).expect("tensors");
        let t0 = Instant::now();
        let loss =
            model.objective(&img, &steps, None, &tgt, &mask, true).expect("forward and loss");
        let _ = loss.to_scalar::<f32>();
        let t1 = Instant::now();
        let g = loss.backward().expect("backward");
        let t2 = Instant::now();
        opt.step(&g, 1e-4, 1.0).expect("step");
        dev.synchronize().expect("device synchronised");
        let t3 = Instant::now();
        (t1 - t0, t2 - t1, t3 - t2, t3 - t0)
    };
    let flops = 3.0 * forward_flops(&cfg) * bs as f64;
    // Each mode runs as its own block (a warm-up step, then 7 timed): steps
    // interleaved with the composite ones, whose large allocations leave the
    // allocator handing fresh (page-faulting) memory to the next step, made
    // the fused step look about 25% slower than it runs in a training.
    let mut by_mode: [Vec<_>; 2] = [Vec::new(), Vec::new()];
    // On a GPU both modes would run the same composite ops: time one.
    let modes: &[bool] = if dev.is_cpu() && !fused_only { &[false, true] } else { &[true] };
    for &fused in modes {
        let m = fused as usize;
        icrl_trainer::ops::set_fused(fused);
        for round in 0..8 {
            let t = step();
            if round > 0 {
                by_mode[m].push(t); // round 0 warms up
            }
        }
    }
    let mut medians = [f64::NAN; 2];
    for (m, times) in by_mode.iter_mut().enumerate().filter(|(_, t)| !t.is_empty()) {
        times.sort_by_key(|t| t.3);
        let (f, b, o, total) = times[times.len() / 2];
        let secs = total.as_secs_f64();
        medians[m] = secs;
        println!(
            "{preset:<6} {:<9} batch {bs}: step {:.0} ms (forward {:.0}, backward {:.0}, optimizer {:.0}), {:.1} sequences/s, {:.2} GFLOP/s ({} parameters, {:.2} GFLOP per step)",
            if !dev.is_cpu() { "gpu" } else if m == 0 { "composite" } else { "fused" },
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
    let floor = flops / (rate * 1e9);
    if dev.is_cpu() && !fused_only {
        let ratio = medians[0] / medians[1];
        println!(
            "{preset:<6} fused ops: {ratio:.2}x faster than composite (median of 7 steps each)"
        );
        println!(
            "{preset:<6} FLOP floor at {rate:.1} GFLOP/s: {:.1} ms; fused step = {:.2}x the floor, composite = {:.2}x",
            floor * 1e3,
            medians[1] / floor,
            medians[0] / floor
        );
        println!("RESULT {preset} candle-composite {:.1}", medians[0] * 1e3);
    } else if dev.is_cpu() {
        println!(
            "{preset:<6} FLOP floor at {rate:.1} GFLOP/s: {:.1} ms; fused step = {:.2}x the floor",
            floor * 1e3,
            medians[1] / floor
        );
    } else {
        println!(
            "{preset:<6} on {}: FLOP floor at {rate:.1} GFLOP/s: {:.1} ms; step = {:.2}x the floor",
            cfg.device,
            floor * 1e3,
            medians[1] / floor
        );
    }
    println!("RESULT {preset} candle-fused {:.1}", medians[1] * 1e3);
    println!("RESULT {preset} floor {:.1}", floor * 1e3);
}

fn main() {
    icrl_trainer::process::configure();
    icrl_trainer::parallel::on_workers(run);
}

/// The benches, on a rayon worker as `icrl-train` runs them.
fn run() {
    let which: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    // --fused-only: skip the composite mode (shorter rounds for repeated runs on a noisy host).
    let fused_only = std::env::args().any(|a| a == "--fused-only");
    println!(
        "training step, median of 7 per mode, {} threads",
        candle_core::utils::get_num_threads()
    );
    let (active, detected) = (Isa::active(), Isa::detected());
    let cap =
        std::env::var(icrl_trainer::kernels::isa::MAX_ISA_VAR).unwrap_or_else(|_| "unset".into());
    println!("CPU: {}; trainer kernels: {} (the CPU has {}, ICRL_MAX_ISA={cap}); candle's composite ops: its own dispatch", cpu_model(), active.name(), detected.name());
    println!("products: {}", icrl_trainer::kernels::dense::products_at(active));
    println!("RESULT isa trainer {}", active.name());
    let device = device_choice();
    let dev = device.open().unwrap_or_else(|e| panic!("{e}"));
    println!("RESULT device {device}");
    let rate = gemm_rate(&dev);
    println!("GEMM rate (candle on {device}, 1024^3, median of 5): {rate:.1} GFLOP/s");
    // The paper preset only when named (too large for a CPU's default run).
    for p in ["tiny", "small", "paper"] {
        if (which.is_empty() && p != "paper") || which.iter().any(|w| w == p) {
            bench(p, rate, fused_only);
        }
    }
}
