//! The runtime runs tract's AVX2 + FMA kernels unless told otherwise
//! (`icrl_runtime::tract_kernels`). Its own process: tract looks at the CPU once.

#[test]
fn loading_a_policy_leaves_tract_on_its_fma_kernels() {
    if std::env::var_os("TRACT_CPU_ISA").is_some()
        || std::env::var_os(icrl_runtime::tract_kernels::KERNELS_VAR).is_some()
    {
        eprintln!(
            "skipped: TRACT_CPU_ISA or {} is set, so the default is not what runs",
            icrl_runtime::tract_kernels::KERNELS_VAR
        );
        return;
    }
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models/tiny-synthetic/model.onnx");
    let policy = icrl_runtime::IcrlPolicy::load(&model).unwrap();
    let used = icrl_runtime::tract_kernels::in_use();
    assert!(!used.contains("avx512"), "tract dispatches on {used}");
    if cfg!(target_arch = "x86_64") && std::arch::is_x86_feature_detected!("fma") {
        assert!(used.contains("fma"), "{used}");
    }
    // And the policy still runs.
    let mut s = policy.session();
    let env = icrl_env::EnvConfig::default();
    let corpus =
        std::sync::Arc::new(icrl_env::Corpus::synthetic(Default::default(), env.horizon).unwrap());
    let sampler = icrl_env::TaskSampler::new(
        corpus,
        icrl_env::Split::Test,
        icrl_env::PoolSize::All,
        0,
        env.augment.clone(),
    )
    .unwrap();
    let t = sampler
        .fresh_task(&mut <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1))
        .unwrap();
    let rec = icrl_env::rollout(
        &[t.clone(), t],
        &[icrl_env::Actor::Demonstrator, icrl_env::Actor::Policy],
        &mut s,
        &env,
        1,
    )
    .unwrap();
    assert!(rec[1].distance() < 0.1, "one-shot distance {}", rec[1].distance());
}
