//! The reference policies scored closed loop: the order oracle's searches
//! against its blind median and the mean policy, the MAML agent's adaptation,
//! and trilateration's exact fourth attempt. They run the evaluation, which
//! stands above the policies, so they live here rather than beside each policy.

use std::sync::Arc;

use icrl_env::evaluation::rollout::{rollout, Actor};
use icrl_env::policies::maml_history::HISTORY_DIM;
use icrl_env::{
    evaluate, sample_eval_tasks, Action, Corpus, DemoEpisode, EnvConfig, GoalImage, InkPosterior,
    MamlAgent, MamlBackend, Observation, OrderOracle, Pairing, Policy, PoolSize, Result, Split,
    TaskSampler, Trilateration,
};

#[test]
fn searching_by_reward_beats_the_blind_median_which_beats_the_candidates_mean_and_the_mean_policy()
{
    let corpus = std::sync::Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
    let cfg = EnvConfig::default();
    let s = TaskSampler::new(corpus, Split::Test, PoolSize::All, 3, cfg.augment.clone()).unwrap();
    let tasks = sample_eval_tasks(&s, Pairing::Transfer, 40, 5).unwrap();
    let blind = evaluate(&mut OrderOracle::blind(1), &tasks, &cfg, 5).unwrap().one_shot.unwrap();
    let search = evaluate(&mut OrderOracle::search(1), &tasks, &cfg, 5).unwrap().one_shot.unwrap();
    let squared = evaluate(&mut OrderOracle::mean(1), &tasks, &cfg, 5).unwrap().one_shot.unwrap();
    let mean = evaluate(
        &mut icrl_env::MeanPolicy::from_tasks(tasks.iter().map(|t| &t[1])),
        &tasks,
        &cfg,
        5,
    )
    .unwrap()
    .one_shot
    .unwrap();
    assert!(blind.mean > 0.0 && blind.mean < mean.mean, "blind {blind} mean {mean}");
    assert!(search.mean < blind.mean, "search {search} blind {blind}");
    // Under `same` the demonstration gives the expert's order back.
    let same = sample_eval_tasks(&s, Pairing::Same, 40, 5).unwrap();
    let demo = evaluate(&mut OrderOracle::demo_order(1), &same, &cfg, 5).unwrap();
    assert!(demo.one_shot.unwrap().mean < 0.2 * blind.mean, "{demo:?}");
    assert!(
        (demo.zero_shot.unwrap().mean
            - evaluate(&mut OrderOracle::blind(1), &same, &cfg, 5)
                .unwrap()
                .zero_shot
                .unwrap()
                .mean)
            .abs()
            < 1e-9
    );
    // The deterministic search does about as well as posterior sampling.
    let canonical =
        evaluate(&mut OrderOracle::canonical(1), &tasks, &cfg, 5).unwrap().one_shot.unwrap();
    assert!(canonical.mean < 0.25 * blind.mean, "canonical {canonical} blind {blind}");
    assert_eq!(
        canonical,
        evaluate(&mut OrderOracle::canonical(9), &tasks, &cfg, 5).unwrap().one_shot.unwrap(),
        "deterministic"
    );
    // The median minimises the mean distance, the mean does not.
    assert!(
        blind.mean < squared.mean && squared.mean < mean.mean,
        "blind {blind} squared {squared} mean {mean}"
    );
}

/// A "network" that memorises the demonstrated actions by step index.
#[derive(Default)]
struct Lookup {
    table: Vec<[f32; 3]>,
    adapted: usize,
}

impl MamlBackend for Lookup {
    fn name(&self) -> String {
        "lookup".into()
    }
    fn encode(&mut self, goal: &GoalImage) -> Result<Vec<f32>> {
        Ok(vec![goal.pixels.iter().sum()])
    }
    fn reset_weights(&mut self) -> Result<()> {
        self.table.clear();
        Ok(())
    }
    fn adapt(&mut self, demos: &[DemoEpisode]) -> Result<()> {
        self.adapted += 1;
        let d = &demos[0];
        self.table = d.actions.chunks_exact(3).map(|a| [a[0], a[1], a[2]]).collect();
        Ok(())
    }
    fn act(&mut self, _e: &[f32], history: &[f32; HISTORY_DIM]) -> Result<Action> {
        let t = (history[HISTORY_DIM - 1] * 50.0).round() as usize;
        Ok(self.table.get(t).map(|a| Action::from_array(*a)).unwrap_or(Action {
            x: 0.5,
            y: 0.5,
            lift: 1.0,
        }))
    }
}

#[test]
fn the_agent_adapts_once_per_demonstrated_task_and_copies_well() {
    let corpus = Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
    let cfg = EnvConfig::default();
    let s = TaskSampler::new(corpus, Split::Test, PoolSize::All, 3, cfg.augment.clone()).unwrap();
    let tasks = sample_eval_tasks(&s, Pairing::Same, 6, 3).unwrap();
    let mut agent = MamlAgent::new(Lookup::default());
    let r = evaluate(&mut agent, &tasks, &cfg, 3).unwrap();
    assert_eq!(agent.backend.adapted, 6);
    // Replaying the demonstration (as copy does) is far better than acting unadapted.
    let (zero, one) = (r.zero_shot.unwrap().mean, r.one_shot.unwrap().mean);
    assert!(one < 0.02 && zero > 0.1, "zero-shot {zero}, one-shot {one}");
}

#[test]
fn trilateration_writes_exactly_from_its_fourth_attempt_on_a_real_task() {
    let corpus = std::sync::Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
    let cfg = EnvConfig::default();
    let s =
        TaskSampler::new(corpus, Split::Test, PoolSize::Finite(1), 3, cfg.augment.clone()).unwrap();
    let task = s.pool().unwrap()[0].clone();
    let d = |p: &mut dyn Policy| -> Vec<f64> {
        rollout(
            &[task.clone(), task.clone(), task.clone(), task.clone()],
            &[Actor::Policy; 4],
            p,
            &cfg,
            5,
        )
        .unwrap()
        .iter()
        .map(|r| r.distance())
        .collect()
    };
    let tri = d(&mut Trilateration::default());
    assert!(tri[0] > 0.05 && tri[1] > 0.05, "probes are far: {tri:?}");
    // f32 rewards: exact to about 1e-6 relative.
    assert!(tri[3] < 1e-4, "the fourth attempt solves every step: {tri:?}");
    assert!(tri[2] < tri[1], "the third is exact half the time: {tri:?}");
    let ink = d(&mut InkPosterior::default());
    // One circle leaves the few points where it crosses the ink; their
    // mean is still far off. Two or three leave about one.
    assert!(ink[1] < ink[0] && ink[2] < 0.5 * ink[1] && ink[3] < 0.01, "{ink:?}");
    // A policy that was not told the task cannot act.
    let mut blind = InkPosterior::default();
    blind.reset().unwrap();
    assert!(blind.act(&Observation::from_features([0.0; 7])).is_err());
}
