//! Embeds a policy in a tiny program: loads the shipped model, shows it one
//! expert demonstration of a held-out synthetic glyph, lets it write the glyph
//! closed loop, and prints its per-step distance next to the zero-shot one.
//! Should print a one-shot distance well below the zero-shot distance (about
//! 0.15 vs 0.3 for the shipped tiny model) in well under a second.
//! Run: cargo run -p icrl-runtime --example embed

use std::sync::Arc;

use icrl_env::{rollout, Actor, Corpus, EnvConfig, PoolSize, Split, TaskSampler};
use icrl_runtime::IcrlPolicy;
use rand::SeedableRng;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/tiny-synthetic/model.onnx");
    let policy = IcrlPolicy::load(path)?;
    let env = EnvConfig {
        horizon: policy.info().horizon,
        image_size: policy.info().image_size,
        ..EnvConfig::default()
    };
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon)?);
    let sampler = TaskSampler::new(corpus, Split::Test, PoolSize::All, 0, env.augment.clone())?;
    let task = sampler.fresh_task(&mut rand_chacha::ChaCha8Rng::seed_from_u64(7))?;
    let tasks = [task.clone(), task];

    let mut session = policy.session();
    let zero = rollout(&tasks[..1], &[Actor::Policy], &mut session, &env, 0)?;
    let one = rollout(&tasks, &[Actor::Demonstrator, Actor::Policy], &mut session, &env, 0)?;
    println!("zero-shot distance {:.3}", zero[0].distance());
    println!("demonstration      {:.3} (the expert's stroke noise)", one[0].distance());
    println!(
        "one-shot distance  {:.3} after {} context tokens",
        one[1].distance(),
        session.context_len()
    );
    Ok(())
}
