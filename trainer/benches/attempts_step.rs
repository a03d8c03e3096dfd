//! The attempts context's training step against an expert-trial step of the
//! same shape: the tiny preset with 4 episodes a sequence (3 attempts and the
//! trial, block_size 208), batch 32, fused ops, as `icrl-train` runs it. Each
//! mode is a block of steps (one warm-up, then 7 timed), each step building
//! its batch: `expert` trains on the builder's expert episodes; `attempts`
//! first plays all 4 episodes of all 32 sequences closed loop with the model
//! (`icrl_trainer::on_policy::play_attempts`), then trains; `teacher` is the
//! attempts context of the shipped attempts models (`attempt_teacher =
//! "trilateration"`), where attempts 2 and 3 are the probing teacher's and
//! are read in one pass, the model playing attempt 1 and the trial. Prints
//! the medians, the time spent playing, and each ratio to the expert step.
//! Run: cargo bench --profile dev -p icrl-trainer --bench attempts_step

#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use icrl_env::{Corpus, PoolSize, SequenceBuilder, Split, TaskSampler};
use icrl_test_support::host::cpu_model;
use icrl_trainer::kernels::isa::Isa;
use icrl_trainer::optim::AdamW;
use icrl_trainer::params::Params;
use icrl_trainer::train::{batch_tensors, build_model};
use icrl_trainer::TrainConfig;
use rand::SeedableRng;

fn median(mut v: Vec<Duration>) -> f64 {
    v.sort();
    v[v.len() / 2].as_secs_f64()
}

fn run() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml");
    let ov: Vec<String> = ["data.sequence.episodes=4", "model.block_size=208"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let base = TrainConfig::read(&path).expect("preset").with_overrides(&ov).expect("overrides");
    println!(
        "CPU: {}; trainer kernels: {}; {} threads",
        cpu_model(),
        Isa::active().name(),
        candle_core::utils::get_num_threads()
    );
    let mut medians = Vec::new();
    for name in ["expert", "attempts", "teacher"] {
        let attempts = name != "expert";
        let mut cfg = base.clone();
        if attempts {
            cfg.data.sequence.context = icrl_env::Context::Attempts;
        }
        if name == "teacher" {
            cfg.data.sequence.attempt_teacher = icrl_env::AttemptTeacher::Trilateration;
        }
        let params = Params::new(0);
        let model = build_model(&cfg, &params).expect("model");
        let mut opt = AdamW::new(params.named(), cfg.optim.clone()).expect("optimizer");
        let env = cfg.env().clone();
        let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).expect("corpus"));
        let sampler = TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, env.augment.clone())
            .expect("sampler");
        let builder =
            SequenceBuilder::new(sampler, env, cfg.data.sequence.clone()).expect("builder");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let dev = model.device().clone();
        let (mut total, mut play) = (Vec::new(), Vec::new());
        for round in 0..8 {
            let t0 = Instant::now();
            let mut batch = builder.build(cfg.data.batch_size, &mut rng).expect("batch");
            let t1 = Instant::now();
            if attempts {
                icrl_trainer::on_policy::play_attempts(&model, &builder, &mut batch)
                    .expect("attempts");
            }
            let t2 = Instant::now();
            let (img, steps, tgt, mask) = batch_tensors(&batch, &dev).expect("tensors");
            let loss = model.objective(&img, &steps, None, &tgt, &mask, true).expect("loss");
            let g = loss.backward().expect("backward");
            opt.step(&g, 1e-4, 1.0).expect("step");
            if round > 0 {
                total.push(t0.elapsed());
                play.push(t2 - t1);
            }
        }
        let (t, p) = (median(total), median(play));
        println!(
            "tiny, 4 episodes, batch {}: {name:<8} step {:.0} ms (playing {:.0} ms)",
            cfg.data.batch_size,
            t * 1e3,
            p * 1e3
        );
        println!("RESULT {name} {:.1}", t * 1e3);
        medians.push(t);
    }
    println!(
        "attempts step / expert step: {:.2}x; with the teacher's probes: {:.2}x (median of 7 each)",
        medians[1] / medians[0],
        medians[2] / medians[0]
    );
}

fn main() {
    icrl_trainer::process::configure();
    icrl_trainer::parallel::on_workers(run);
}
