//! Embeds a policy in a program of your own, with the lean library
//! (`icrl-runtime` with `default-features = false`: no CLI, no plots).
//!
//! 1. The model is loaded from bytes (an app would `include_bytes!` it or read
//!    it from its own assets); the seal is checked before tract sees a byte.
//! 2. The policy reads one demonstration of a held-out synthetic glyph.
//! 3. Your loop writes the glyph: each step it hands the policy the 7 floats
//!    of the observation (previous action, previous pen position, previous
//!    reward, time) and reads back the action `(x, y, lift)`. Here the
//!    environment's `StrokeEnv` stands in for your simulator; any simulator
//!    that produces the same observations works.
//!
//! Prints the one-shot distance next to the zero-shot one (about 0.02 against
//! 0.3 for the shipped tiny model) in well under a second.
//! Run: `cargo run -p icrl-runtime --no-default-features --example embed`

use std::sync::Arc;

use icrl_env::{
    Corpus, EnvConfig, Observation, Policy, PoolSize, Split, StrokeEnv, TaskSampler, OBS_DIM,
};
use icrl_runtime::{IcrlPolicy, SealRule};
use rand::SeedableRng;

/// One episode written by `policy` in your own loop; returns the mean
/// distance of its actions to the expert's.
fn write_episode(policy: &mut dyn Policy, sim: &mut StrokeEnv) -> Result<f64, icrl_env::Error> {
    let (start, _) = sim.reset(0);
    policy.begin_episode(&start.goal)?;
    let mut features: [f32; OBS_DIM] = start.obs.to_features();
    let mut distance = 0.0;
    for _ in 0..sim.config().horizon {
        // Your simulator's observation, as floats in `OBS_LAYOUT` order.
        let action = policy.act(&Observation::from_features(features))?;
        let step = sim.step(&action)?;
        distance -= step.reward as f64;
        features = step.obs.to_features();
    }
    // The END token closes the episode in the policy's context.
    policy.end_episode(&Observation::from_features(features))?;
    Ok(distance / sim.config().horizon as f64)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/tiny-synthetic/model.onnx");
    let bytes = std::fs::read(path)?;
    let policy = IcrlPolicy::from_bytes_with(&bytes, "tiny-synthetic", SealRule::Required)?;
    let env = EnvConfig {
        horizon: policy.info().horizon,
        image_size: policy.info().image_size,
        ..EnvConfig::default()
    };
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon)?);
    let sampler = TaskSampler::new(corpus, Split::Test, PoolSize::All, 0, env.augment.clone())?;
    let task = sampler.fresh_task(&mut rand_chacha::ChaCha8Rng::seed_from_u64(7))?;

    // Zero-shot: no context at all.
    let mut session = policy.session();
    let zero = write_episode(&mut session, &mut StrokeEnv::new(task.clone(), env.clone())?)?;

    // One-shot: a demonstration first (the expert's tokens, read in one pass),
    // then the trial on the same task.
    let mut session = policy.session();
    let mut sim = StrokeEnv::new(task.clone(), env.clone())?;
    let (start, _) = sim.reset(1);
    let mut seen = Vec::with_capacity(env.horizon);
    let mut obs = start.obs;
    for expert in sim.expert_actions().to_vec() {
        seen.push(obs);
        obs = sim.step(&expert)?.obs;
    }
    session.observe_episode(&start.goal, &seen, &obs)?;
    let one = write_episode(&mut session, &mut StrokeEnv::new(task, env)?)?;

    println!("zero-shot distance {zero:.3}");
    println!("one-shot distance  {one:.3} after {} context tokens", session.context_len());
    Ok(())
}
