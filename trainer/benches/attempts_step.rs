//! The attempts context's training step against an expert-trial step of the
//! same shape: the tiny preset with 4 episodes a sequence (3 attempts and the
//! trial, block_size 208), batch 32, fused ops, as `icrl-train` runs it,
//! each step building its batch: `expert` trains on the builder's expert
//! episodes; `attempts` first plays all 4 episodes of all 32 sequences closed
//! loop with the model (`icrl_trainer::on_policy::play_attempts`), then
//! trains on the image tokens the play encoded (`objective_on`); `teacher`
//! is the attempts context of the shipped attempts models (`attempt_teacher =
//! "trilateration"`), where attempts 2 and 3 are the probing teacher's and
//! are read in one pass, the model playing attempt 1 and the trial. The
//! modes take turns a step at a time (one warm-up round, then `ROUNDS`,
//! default 12; `WIDTH=128` for the shipped attempts models' width). Prints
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
    // WIDTH=128: the width of the shipped attempts models.
    let width = std::env::var("WIDTH").unwrap_or_else(|_| "64".into());
    let ov: Vec<String> = [
        "data.sequence.episodes=4".to_string(),
        "model.block_size=208".into(),
        format!("model.n_embd={width}"),
    ]
    .to_vec();
    let base = TrainConfig::read(&path).expect("preset").with_overrides(&ov).expect("overrides");
    println!(
        "CPU: {}; trainer kernels: {}; {} threads",
        cpu_model(),
        Isa::active().name(),
        candle_core::utils::get_num_threads()
    );
    let modes: Vec<Mode> = ["expert", "attempts", "teacher"]
        .into_iter()
        .map(|name| {
            let mut cfg = base.clone();
            if name != "expert" {
                cfg.data.sequence.context = icrl_env::Context::Attempts;
            }
            if name == "teacher" {
                cfg.data.sequence.attempt_teacher = icrl_env::AttemptTeacher::Trilateration;
            }
            Mode::new(name, cfg)
        })
        .collect();
    // The modes take turns, a step each, so that a change in the host's load
    // during the run falls on all three alike.
    let rounds = std::env::var("ROUNDS").ok().and_then(|r| r.parse().ok()).unwrap_or(12);
    let mut modes = modes;
    let mut times: Vec<(Vec<Duration>, Vec<Duration>)> =
        vec![(Vec::new(), Vec::new()); modes.len()];
    for round in 0..rounds + 1 {
        for (m, t) in modes.iter_mut().zip(times.iter_mut()) {
            let (total, play) = m.step();
            if round > 0 {
                t.0.push(total);
                t.1.push(play);
            }
        }
    }
    let mut medians = Vec::new();
    for (m, (total, play)) in modes.iter().zip(times) {
        let (t, p) = (median(total), median(play));
        println!(
            "tiny, width {}, 4 episodes, batch {}: {:<8} step {:.0} ms (playing {:.0} ms)",
            m.cfg.model.n_embd,
            m.cfg.data.batch_size,
            m.name,
            t * 1e3,
            p * 1e3
        );
        println!("RESULT {} {:.1}", m.name, t * 1e3);
        medians.push(t);
    }
    println!(
        "attempts step / expert step: {:.2}x; with the teacher's probes: {:.2}x (median of {rounds} each, interleaved)",
        medians[1] / medians[0],
        medians[2] / medians[0]
    );
}

/// One recipe's model, optimiser and batch stream.
struct Mode {
    name: &'static str,
    cfg: TrainConfig,
    model: icrl_trainer::model::IcrlModel,
    opt: AdamW,
    builder: SequenceBuilder,
    rng: rand_chacha::ChaCha8Rng,
}

impl Mode {
    fn new(name: &'static str, cfg: TrainConfig) -> Mode {
        let params = Params::new(0);
        let model = build_model(&cfg, &params).expect("model");
        let opt = AdamW::new(params.named(), cfg.optim.clone()).expect("optimizer");
        let env = cfg.env().clone();
        let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).expect("corpus"));
        let sampler = TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, env.augment.clone())
            .expect("sampler");
        let builder =
            SequenceBuilder::new(sampler, env, cfg.data.sequence.clone()).expect("builder");
        let rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        Mode { name, cfg, model, opt, builder, rng }
    }

    /// One training step, batch built (and played) included: its time and
    /// the time spent playing.
    fn step(&mut self) -> (Duration, Duration) {
        let attempts = self.name != "expert";
        let dev = self.model.device().clone();
        let t0 = Instant::now();
        let mut batch = self.builder.build(self.cfg.data.batch_size, &mut self.rng).expect("batch");
        let t1 = Instant::now();
        let tokens = attempts.then(|| {
            icrl_trainer::on_policy::play_attempts(&self.model, &self.builder, &mut batch)
                .expect("attempts")
        });
        let t2 = Instant::now();
        let (img, steps, tgt, mask) = batch_tensors(&batch, &dev).expect("tensors");
        // As icrl-train: the loss reads the image tokens the play encoded.
        let loss = match &tokens {
            Some(t) => self.model.objective_on(t, &steps, &tgt, &mask, true),
            None => self.model.objective(&img, &steps, None, &tgt, &mask, true),
        }
        .expect("loss");
        let g = loss.backward().expect("backward");
        self.opt.step(&g, 1e-4, 1.0).expect("step");
        (t0.elapsed(), t2 - t1)
    }
}

fn main() {
    icrl_trainer::process::configure();
    icrl_trainer::parallel::on_workers(run);
}
