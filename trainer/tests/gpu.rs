//! Training on a CUDA GPU (`--features cuda`, `device = "cuda"`): the same
//! loss and gradients as on the CPU, AdamW on the device, and a short run
//! whose checkpoints export and verify as a CPU run's and resume. Without the
//! feature these tests do not exist. With it they are ignored unless asked for
//! (`cargo test -p icrl-trainer --features cuda --test gpu -- --ignored`, on a
//! machine with a GPU), and asked for without a GPU they fail: a GPU test
//! never passes by skipping.
#![cfg(feature = "cuda")]

use std::sync::Arc;

use candle_core::Device;
use icrl_env::{Corpus, PoolSize, SequenceBuilder, Split, TaskSampler};
use icrl_trainer::device::DeviceChoice;
use icrl_trainer::learner::Learner;
use icrl_trainer::optim::AdamW;
use icrl_trainer::params::Params;
use icrl_trainer::train::{train, TrainOptions};
use icrl_trainer::TrainConfig;
use rand::SeedableRng;

fn cfg(device: DeviceChoice) -> TrainConfig {
    let ov: Vec<String> =
        ["data.batch_size=4", "eval.tasks=2", "eval.loss_sequences=2", "optim.warmup_steps=2"]
            .iter()
            .map(|s| s.to_string())
            .collect();
    TrainConfig { device, ..TrainConfig::default().with_overrides(&ov).unwrap() }
}

/// The GPU; a test asked for without one fails, naming why.
fn gpu() -> Device {
    Device::new_cuda(0).unwrap_or_else(|e| panic!("this test needs a CUDA GPU: {e}"))
}

fn batch(cfg: &TrainConfig) -> icrl_env::Batch {
    let env = cfg.env().clone();
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).unwrap());
    let s = TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, env.augment.clone()).unwrap();
    SequenceBuilder::new(s, env, Default::default())
        .unwrap()
        .build(4, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3))
        .unwrap()
}

#[test]
#[ignore = "needs a CUDA GPU: run with --ignored where one is present"]
fn the_gpu_computes_the_cpu_loss_and_step() {
    gpu();
    let (on_cpu, on_gpu) = (cfg(DeviceChoice::Cpu), cfg(DeviceChoice::Cuda(0)));
    let b = batch(&on_cpu);
    let (pc, pg) = (Params::new(5), Params::new(5));
    let (lc, lg) = (Learner::build(&on_cpu, &pc).unwrap(), Learner::build(&on_gpu, &pg).unwrap());
    assert!(lg.device().is_cuda());
    let (loss_c, loss_g) = (lc.loss(&b, false).unwrap(), lg.loss(&b, false).unwrap());
    let (vc, vg) = (loss_c.to_scalar::<f32>().unwrap(), loss_g.to_scalar::<f32>().unwrap());
    assert!((vc - vg).abs() <= 1e-4 * vc.abs().max(1e-3), "loss: CPU {vc}, GPU {vg}");
    // The same gradients, within 1e-4 of each parameter's largest.
    let (gc, gg) = (loss_c.backward().unwrap(), loss_g.backward().unwrap());
    let (named_c, named_g) = (pc.named(), pg.named());
    for ((name, vc), (_, vg)) in named_c.iter().zip(&named_g) {
        let a = gc.get(vc.as_tensor()).unwrap_or_else(|| panic!("{name}: no CPU gradient"));
        let b = gg
            .get(vg.as_tensor())
            .unwrap_or_else(|| panic!("{name}: no GPU gradient"))
            .to_device(&Device::Cpu)
            .unwrap();
        let scale = a.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap().max(1e-6);
        let d = (a - &b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(d <= 1e-4 * scale, "{name}: gradients differ by {d} (largest {scale})");
    }
    // AdamW on the device: moments stay there, the step moves the weights,
    // the checkpoint state comes back to the host.
    let before = pg.to_device(&Device::Cpu).unwrap().tensors();
    let mut opt = AdamW::new(named_g, on_gpu.optim.clone()).unwrap();
    opt.step(&gg, 1e-3, 1.0).unwrap();
    let after = pg.to_device(&Device::Cpu).unwrap().tensors();
    assert!(before.iter().any(|(n, t)| (t - &after[n])
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
        > 0.0));
    assert!(opt.state().unwrap().values().all(|t| t.device().is_cpu()));
}

#[test]
#[ignore = "needs a CUDA GPU: run with --ignored where one is present"]
fn a_gpu_run_exports_verified_checkpoints_and_resumes() {
    gpu();
    let dir = tempfile::tempdir().unwrap();
    let c = TrainConfig { steps: 4, ..cfg(DeviceChoice::Cuda(0)) };
    let c = c.with_overrides(&["eval.every=2".into()]).unwrap();
    let first =
        train(&c, dir.path(), &TrainOptions { stop_after: Some(2), ..Default::default() }).unwrap();
    assert!(
        first.onnx.exists(),
        "the step-2 checkpoint is exported (and verified in tract and candle-onnx)"
    );
    let done = train(&c, dir.path(), &TrainOptions { resume: true, ..Default::default() }).unwrap();
    assert_eq!(done.last.step, 4);
    assert!(done.last.test_one_shot.is_finite());
}
