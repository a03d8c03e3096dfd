//! The runtime's own decoder: it runs every shipped ICRL model, gives tract's
//! actions through whole closed loops (demonstrations read in one pass,
//! attempts played one token at a time), and gives way to tract where the
//! graph computes something else from the same weights.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use icrl_env::{
    rollout, Action, Actor, Corpus, EnvConfig, GoalImage, Observation, Policy, PoolSize, Split,
    Task, TaskSampler,
};
use icrl_runtime::icrl::NATIVE_TOLERANCE;
use icrl_runtime::{IcrlPolicy, SealRule, Session};
use prost::Message;
use rand::SeedableRng;
use tract_onnx::pb::ModelProto;

fn shipped() -> Vec<PathBuf> {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let mut found: Vec<PathBuf> = std::fs::read_dir(&models)
        .unwrap()
        .map(|e| e.unwrap().path().join("model.onnx"))
        .filter(|p| p.exists() && !p.to_string_lossy().contains("maml"))
        .collect();
    found.sort();
    found
}

/// Both sessions read every token; the first one's actions drive the loop,
/// and the largest difference of the second one's is kept (infinite for a
/// non-finite action on either side).
struct Lockstep<'p> {
    ours: Session<'p>,
    theirs: Session<'p>,
    worst: f32,
    actions: usize,
}

impl Lockstep<'_> {
    fn compare(&mut self, a: Action, b: Action) {
        for (p, q) in [(a.x, b.x), (a.y, b.y), (a.lift, b.lift)] {
            let d = if p.is_finite() && q.is_finite() {
                (p - q).abs() / q.abs().max(1.0)
            } else {
                f32::INFINITY
            };
            if d > self.worst || d.is_nan() {
                self.worst = d;
            }
        }
        self.actions += 1;
    }
}

impl Policy for Lockstep<'_> {
    fn name(&self) -> String {
        "lockstep".into()
    }
    fn reset(&mut self) -> icrl_env::Result<()> {
        self.ours.reset()?;
        self.theirs.reset()
    }
    fn observe_task(&mut self, task: &Task) {
        self.ours.observe_task(task);
        self.theirs.observe_task(task);
    }
    fn begin_episode(&mut self, goal: &GoalImage) -> icrl_env::Result<()> {
        self.ours.begin_episode(goal)?;
        self.theirs.begin_episode(goal)
    }
    fn act(&mut self, obs: &Observation) -> icrl_env::Result<Action> {
        let (a, b) = (self.ours.act(obs)?, self.theirs.act(obs)?);
        self.compare(a, b);
        Ok(a)
    }
    fn end_episode(&mut self, last: &Observation) -> icrl_env::Result<()> {
        self.ours.end_episode(last)?;
        self.theirs.end_episode(last)
    }
    fn observe_episode(
        &mut self,
        goal: &GoalImage,
        steps: &[Observation],
        end: &Observation,
    ) -> icrl_env::Result<()> {
        self.ours.observe_episode(goal, steps, end)?;
        self.theirs.observe_episode(goal, steps, end)
    }
}

#[test]
fn every_shipped_icrl_model_decodes_natively_and_as_tract_does_in_closed_loop() {
    let env = EnvConfig::default();
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).unwrap());
    let sampler =
        TaskSampler::new(corpus, Split::Test, PoolSize::All, 0, env.augment.clone()).unwrap();
    let models = shipped();
    assert!(models.len() >= 4, "found {models:?}");
    for model in models {
        let policy = IcrlPolicy::load(&model).unwrap();
        assert!(
            policy.decoder_in_use().starts_with("native"),
            "{}: {}",
            model.display(),
            policy.decoder_in_use()
        );
        let episodes = policy.info().episodes_held();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (k, seed) in [(0usize, 0u64), (1, 1), (2, 2)] {
            let task = sampler.fresh_task(&mut rng).unwrap();
            let tasks = vec![task; episodes];
            // A demonstration then the model's own episodes, or the model's
            // own attempts only (its token by token path throughout).
            let mut actors = vec![Actor::Policy; episodes];
            if k != 2 {
                actors[0] = Actor::Demonstrator;
            }
            let mut both = Lockstep {
                ours: policy.session(),
                theirs: policy.session_on_tract(),
                worst: 0.0,
                actions: 0,
            };
            rollout(&tasks, &actors, &mut both, &env, seed).unwrap();
            println!(
                "{}, {actors:?}: {} actions, the largest {:.1e} from tract's",
                model.display(),
                both.actions,
                both.worst
            );
            assert!(both.actions >= env.horizon, "{} actions", both.actions);
            assert!(
                both.worst <= 10.0 * NATIVE_TOLERANCE,
                "{}: {} actions, the largest {} from tract's",
                model.display(),
                both.actions,
                both.worst
            );
        }
    }
}

fn shipped_graph() -> ModelProto {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic/model.onnx");
    let bytes = std::fs::read(path).unwrap();
    ModelProto::decode(icrl_model_file::integrity::unsealed_body(&bytes).unwrap()).unwrap()
}

#[test]
fn a_graph_that_computes_otherwise_from_the_same_weights_is_decoded_by_tract() {
    // The attention's scale is a constant of the graph, not a weight the
    // runtime's decoder reads: changed, the probe tells the two apart.
    let mut m = shipped_graph();
    let g = m.graph.as_mut().unwrap();
    let scale = g.initializer.iter_mut().find(|t| t.name.starts_with("scale")).unwrap();
    let v = if scale.raw_data.is_empty() {
        scale.float_data[0]
    } else {
        f32::from_le_bytes(scale.raw_data[..4].try_into().unwrap())
    };
    scale.raw_data.clear();
    scale.float_data = vec![v * 1.5];
    let policy =
        IcrlPolicy::from_bytes_with(&m.encode_to_vec(), "rescaled.onnx", SealRule::Optional)
            .unwrap();
    let why = policy.decoder_in_use();
    assert!(why.starts_with("tract (the runtime's own decoder is"), "{why}");
    // It still runs, through tract.
    let demo = icrl_env::DemoFile::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/demo.json"),
    )
    .unwrap();
    let r = icrl_runtime::run_demo(&policy, &demo).unwrap();
    assert!(r.actions.iter().flatten().all(|v| v.is_finite()));
    // A weight of the wrong shape: not read at all.
    let mut m = shipped_graph();
    let g = m.graph.as_mut().unwrap();
    let wpe = g.initializer.iter_mut().find(|t| t.name == "wpe.weight").unwrap();
    wpe.name = "wpe.renamed".into();
    for n in g.node.iter_mut() {
        for i in n.input.iter_mut().filter(|i| *i == "wpe.weight") {
            *i = "wpe.renamed".into();
        }
    }
    let policy =
        IcrlPolicy::from_bytes_with(&m.encode_to_vec(), "renamed.onnx", SealRule::Optional)
            .unwrap();
    let why = policy.decoder_in_use();
    assert!(why.contains("does not read this file: no initializer wpe.weight"), "{why}");
}

#[test]
fn icrl_decoder_picks_tract_and_refuses_an_unknown_value() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic/model.onnx");
    let info = |value: &str| {
        Command::new(env!("CARGO_BIN_EXE_icrl-run"))
            .arg("info")
            .arg(&model)
            .env("ICRL_DECODER", value)
            .output()
            .unwrap()
    };
    let out = info("tract");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("\"decoder\": \"tract (ICRL_DECODER=tract)\""), "{text}");
    let out = info("auto");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("\"decoder\": \"native ("), "{text}");
    let out = info("fast");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("ICRL_DECODER=\"fast\" is not one of auto, tract"), "{err}");
}
