//! Closed-loop inference speed of the shipped default model in tract: time per
//! closed-loop step and per whole two-episode one-shot rollout (demonstration
//! prefill + 50 policy steps), with the KV cache and without it (full recompute
//! every step), through the runtime's own decoder and through tract's plan
//! (`IcrlPolicy::decoder_in_use`), and the encoder alone. Medians of 15
//! rollouts. Also writes the token stream of one
//! rollout to `target/rollout_tokens.json` for `bench/ort_rollout.py`.
//! Run: cargo bench --profile dev -p icrl-runtime --bench rollout

use std::path::Path;
use std::time::Instant;

use icrl_env::{rollout, Actor, Corpus, EnvConfig, PoolSize, Split, TaskSampler};
use icrl_runtime::IcrlPolicy;
use rand::SeedableRng;

fn main() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic/model.onnx");
    let policy = IcrlPolicy::load(&model).expect("shipped model");
    let env = EnvConfig::default();
    let corpus =
        std::sync::Arc::new(Corpus::synthetic(Default::default(), env.horizon).expect("corpus"));
    let sampler = TaskSampler::new(corpus, Split::Test, PoolSize::All, 0, env.augment.clone())
        .expect("sampler");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let tasks: Vec<Vec<icrl_env::Task>> = (0..15)
        .map(|_| {
            let t = sampler.fresh_task(&mut rng).expect("task");
            vec![t.clone(), t]
        })
        .collect();
    let h = env.horizon as f64;
    let asked =
        std::env::var(icrl_runtime::tract_kernels::KERNELS_VAR).unwrap_or_else(|_| "unset".into());
    println!(
        "CPU: {}; tract kernels: {} ({}={asked}; TRACT_CPU_ISA edits it)",
        icrl_test_support::host::cpu_model(),
        icrl_runtime::tract_kernels::in_use(),
        icrl_runtime::tract_kernels::KERNELS_VAR
    );
    println!(
        "{} ({} layers x {}), one two-episode rollout = prefill 52 tokens + 51 single-token steps",
        model.display(),
        policy.info().n_layer,
        policy.info().n_embd
    );
    println!("decoder: {}", policy.decoder_in_use());
    #[derive(Clone, Copy, PartialEq)]
    enum Mode {
        Cached,
        CachedTract,
        Full,
    }
    let report = |name: &str, mode: Mode| -> f64 {
        let mut times: Vec<f64> = tasks
            .iter()
            .enumerate()
            .map(|(i, seq)| {
                let mut s = match mode {
                    Mode::Cached => policy.session(),
                    Mode::CachedTract => policy.session_on_tract(),
                    Mode::Full => policy.session_without_cache(),
                };
                let t0 = Instant::now();
                rollout(seq, &[Actor::Demonstrator, Actor::Policy], &mut s, &env, i as u64)
                    .expect("rollout");
                t0.elapsed().as_secs_f64()
            })
            .collect();
        times.sort_by(f64::total_cmp);
        let med = times[times.len() / 2];
        println!(
            "{name:<22} rollout median {:>8.2} ms   ({:.3} ms per closed-loop step)",
            med * 1e3,
            med * 1e3 / h
        );
        med
    };
    let cached = report("with KV cache", Mode::Cached);
    let tract = report("the same, tract decoding", Mode::CachedTract);
    let full = report("full recompute", Mode::Full);
    println!(
        "cache speed-up: {:.1}x; tract's decoding / the runtime's: {:.2}x",
        full / cached,
        tract / cached
    );
    // (The encoder's cost does not depend on the pixels.)
    let goal = icrl_env::GoalImage::blank(policy.info().image_size);
    let mut enc: Vec<f64> = (0..31)
        .map(|_| {
            let t0 = Instant::now();
            policy.encode(&goal).expect("encode");
            t0.elapsed().as_secs_f64()
        })
        .collect();
    enc.sort_by(f64::total_cmp);
    println!(
        "the encoder alone (tract), one goal image: median {:.3} ms (two a rollout)",
        enc[15] * 1e3
    );
}
