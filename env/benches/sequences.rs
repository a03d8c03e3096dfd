//! Sequence-builder throughput on one core at S = 32 (target: at least 2,000
//! sequences per second). Prints the median of 7 runs of 20 batches of 32.
//! Run: cargo bench -p icrl-env --bench sequences
//! (set OMNIGLOT_DIR to include the Omniglot source).

use std::sync::Arc;
use std::time::Instant;

use icrl_env::{
    Corpus, DataConfig, EnvConfig, PoolSize, SequenceBuilder, SequenceConfig, SourceKind, Split,
    TaskSampler,
};
use rand::SeedableRng;

fn measure(name: &str, corpus: Arc<Corpus>, n: PoolSize) {
    let env = EnvConfig::default();
    let sampler =
        TaskSampler::new(corpus, Split::Train, n, 0, env.augment.clone()).expect("sampler");
    let builder = SequenceBuilder::new(sampler, env, SequenceConfig::default()).expect("builder");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut batch = builder.build(32, &mut rng).expect("warm-up batch");
    let mut rates: Vec<f64> = (0..7)
        .map(|_| {
            let t0 = Instant::now();
            for _ in 0..20 {
                builder.fill(&mut batch, 32, &mut rng).expect("batch");
            }
            (20 * 32) as f64 / t0.elapsed().as_secs_f64()
        })
        .collect();
    rates.sort_by(f64::total_cmp);
    println!(
        "{name:<28} median {:>8.0} sequences/s  (min {:.0}, max {:.0}; {:.1} us per sequence)",
        rates[3],
        rates[0],
        rates[6],
        1e6 / rates[3]
    );
}

fn main() {
    println!("sequence builder, 1 thread, S = 32, H = 50, K = 2, default augmentations");
    let synth = Arc::new(Corpus::synthetic(Default::default(), 50).expect("synthetic corpus"));
    measure("synthetic, N = all", synth.clone(), PoolSize::All);
    measure("synthetic, N = 1024", synth, PoolSize::Finite(1024));
    if std::env::var_os("OMNIGLOT_DIR").is_some() {
        let cfg = DataConfig { source: SourceKind::Omniglot, ..Default::default() };
        let omni = Arc::new(Corpus::from_config(&cfg, 50).expect("Omniglot corpus"));
        measure("omniglot, N = all", omni.clone(), PoolSize::All);
        measure("omniglot, N = 1024", omni, PoolSize::Finite(1024));
    } else {
        println!("(OMNIGLOT_DIR unset: Omniglot source skipped)");
    }
}
