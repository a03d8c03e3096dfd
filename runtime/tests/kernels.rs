//! The runtime runs tract's AVX2 + FMA kernels unless told otherwise
//! (`icrl_runtime::tract_kernels`). Its own process: tract looks at the CPU once.
//!
//! Every assertion is on tract's feature list and on what the chosen f32
//! kernel needs, never on a rung's nickname (tract calls the AVX-VNNI rung of
//! a Zen 5 "avx512" with no AVX-512 feature in it). The same test holds each
//! request: the default, `ICRL_TRACT_KERNELS=host`, and a `TRACT_CPU_ISA`
//! cap (tools/test.sh runs it again under both on a host that has AVX-512).

use icrl_runtime::tract_kernels::{TractKernels, KERNELS_VAR};

/// Whether this CPU has the feature, as the standard library detects it.
fn host_has(feature: &str) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        match feature {
            "fma" => std::arch::is_x86_feature_detected!("fma"),
            "avx2" => std::arch::is_x86_feature_detected!("avx2"),
            "avx512f" => std::arch::is_x86_feature_detected!("avx512f"),
            _ => false,
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = feature;
        false
    }
}

#[test]
fn loading_a_policy_puts_tract_on_the_kernels_asked_for() {
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models/tiny-synthetic/model.onnx");
    let policy = icrl_runtime::IcrlPolicy::load(&model).unwrap();
    let used = icrl_runtime::tract_kernels::in_use();
    eprintln!("tract kernels: {used}");
    let cap = std::env::var("TRACT_CPU_ISA").ok();
    let x86 = cfg!(target_arch = "x86_64");
    match (TractKernels::requested().unwrap(), cap.as_deref()) {
        // tract's own variable wins over ours: the set is the host's as edited by it.
        (_, Some(spec)) => {
            for token in spec.split(',').map(str::trim) {
                if let Some(removed) = token.strip_prefix('-') {
                    assert!(!used.features.contains(&removed), "{removed} was removed: {used}");
                    assert!(!used.f32_kernel_needs.contains(&removed), "{used}");
                }
            }
        }
        (TractKernels::Fma, None) => {
            assert!(!used.sees_avx512(), "the default leaves out AVX-512: {used}");
            assert!(!used.f32_kernel_is_avx512(), "{used}");
            if x86 && host_has("fma") && host_has("avx2") {
                assert!(used.f32_kernel_needs.contains(&"fma"), "the FMA kernels: {used}");
            }
        }
        (TractKernels::Host, None) => {
            if x86 {
                assert_eq!(
                    used.features.contains(&"avx512f"),
                    host_has("avx512f"),
                    "{KERNELS_VAR}=host keeps the host's features: {used}"
                );
            }
        }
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
