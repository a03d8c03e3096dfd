//! The host player's decode alone: 32 sequences read a full context of 208
//! tokens one token at a time (the attempts context's closed loops play
//! every step this way), at the tiny preset's width 64 and at the width 128
//! of the shipped attempts models. Prints the median time per context and
//! per token, and the arithmetic rate it reaches (the products and the
//! attention's multiply-adds, counted as 2 FLOP each).
//! Run: cargo bench --profile dev -p icrl-trainer --bench player_decode

#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::{Duration, Instant};

use icrl_test_support::host::cpu_model;
use icrl_trainer::kernels::isa::Isa;
use icrl_trainer::params::Params;
use icrl_trainer::player::Player;
use icrl_trainer::train::build_model;
use icrl_trainer::TrainConfig;

const BATCH: usize = 32;
const TOKENS: usize = 208;

fn flops(c: usize, layers: usize) -> f64 {
    // Per token and sequence: the four products of a block, then attention
    // (scores and the weighted values) over the tokens up to it.
    let products = 2.0 * (c * 3 * c + c * c + c * 4 * c + 4 * c * c) as f64;
    let attention: f64 = (1..=TOKENS).map(|t| 4.0 * (t * c) as f64).sum::<f64>() / TOKENS as f64;
    (products + attention) * layers as f64 * (BATCH * TOKENS) as f64
}

fn run() {
    println!(
        "CPU: {}; trainer kernels: {}; {} threads",
        cpu_model(),
        Isa::active().name(),
        rayon::current_num_threads()
    );
    for width in [64, 128] {
        let mut cfg = TrainConfig::default();
        cfg.model.n_embd = width;
        cfg.model.block_size = TOKENS;
        let model = build_model(&cfg, &Params::new(0)).expect("model");
        let x: Vec<f32> = (0..BATCH * width).map(|i| (i % 97) as f32 / 97.0 - 0.5).collect();
        let mut times: Vec<Duration> = Vec::new();
        for round in 0..6 {
            let mut player = Player::new(&model, BATCH, TOKENS).expect("player");
            let t0 = Instant::now();
            for _ in 0..TOKENS {
                std::hint::black_box(player.step(&x).expect("step"));
            }
            if round > 0 {
                times.push(t0.elapsed());
            }
        }
        times.sort();
        let t = times[times.len() / 2].as_secs_f64();
        let f = flops(width, cfg.model.n_layer);
        println!(
            "width {width}, {BATCH} x {TOKENS} tokens: {:.1} ms ({:.0} us a token), {:.1} GFLOP/s",
            t * 1e3,
            t * 1e6 / TOKENS as f64,
            f / t / 1e9
        );
        println!("RESULT width-{width} {:.2}", t * 1e3);
    }
}

fn main() {
    icrl_trainer::process::configure();
    icrl_trainer::parallel::on_workers(run);
}
