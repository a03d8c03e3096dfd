//! The step loop and the step token's bounds on tasks drawn from the corpus
//! (a pool of the synthetic glyphs): the world itself stands below the corpus
//! and the task pools, so these tests live here rather than beside it.

use std::sync::Arc;

use icrl_env::world::geometry::distance;
use icrl_env::world::token_bounds::step_token_bounds;
use icrl_env::{
    Action, AugmentConfig, Corpus, EnvConfig, Error, Observation, PoolSize, Split, StrokeEnv,
    TaskSampler, OBS_DIM,
};
use rand::{Rng, SeedableRng};

fn env() -> StrokeEnv {
    let corpus = Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
    let s =
        TaskSampler::new(corpus, Split::Train, PoolSize::Finite(4), 0, AugmentConfig::default())
            .unwrap();
    StrokeEnv::new(s.pool().unwrap()[1].clone(), EnvConfig::default()).unwrap()
}

#[test]
fn the_expert_earns_zero_and_episodes_end_at_h() {
    let mut e = env();
    let (start, _) = e.reset(3);
    assert_eq!(start.obs, Observation::default());
    assert_eq!(start.goal.pixels.len(), 32 * 32);
    let expert = e.expert_actions().to_vec();
    for (t, a) in expert.iter().enumerate() {
        let s = e.step(a).unwrap();
        assert!(s.reward.abs() < 1e-6);
        assert_eq!(s.terminated, t == 49);
        assert!(distance(s.info.pen, e.task().target.points[t]) < 1e-5);
    }
    assert!(matches!(e.step(&expert[0]), Err(Error::EpisodeOver)));
    // The written ink is the goal's pen-down segments.
    assert_eq!(e.ink().len(), e.task().target.segments().count());
}

#[test]
fn same_seed_same_trajectory() {
    let run = |seed| {
        let mut e = env();
        let (s, _) = e.reset(seed);
        let mut obs = vec![s.obs];
        for t in 0..50 {
            let a = Action { x: 0.3 + t as f32 * 0.01, y: 0.5, lift: (t % 7 == 0) as u8 as f32 };
            obs.push(e.step(&a).unwrap().obs);
        }
        (s.goal, obs)
    };
    assert_eq!(run(11), run(11));
    assert_ne!(run(11).0, run(12).0);
}

#[test]
fn bad_actions_and_configs_are_errors() {
    let mut e = env();
    assert!(matches!(e.step(&Action::default()), Err(Error::EpisodeOver)));
    e.reset(0);
    assert!(matches!(
        e.step(&Action { x: f32::NAN, y: 0.0, lift: 0.0 }),
        Err(Error::InvalidAction { .. })
    ));
    // Finite, but its distance overflows: refused, and the episode stays at step 0.
    assert!(matches!(
        e.step(&Action { x: 1e30, y: 1e30, lift: 0.0 }),
        Err(Error::InvalidAction { .. })
    ));
    assert!(e.step(&Action::default()).unwrap().reward.is_finite());
    let task = e.task().clone();
    assert!(
        StrokeEnv::new(task.clone(), EnvConfig { image_size: 0, ..Default::default() }).is_err()
    );
    assert!(
        StrokeEnv::new(task.clone(), EnvConfig { image_size: 106, ..Default::default() }).is_err()
    );
    assert!(StrokeEnv::new(task, EnvConfig { horizon: 40, ..Default::default() }).is_err());
}

const LOW: [f32; 3] = [-1.0, -1.0, 0.0];
const HIGH: [f32; 3] = [2.0, 2.0, 1.0];

#[test]
fn every_token_of_random_box_actions_lies_within_the_bounds() {
    let augment = AugmentConfig::default();
    let (low, high) = step_token_bounds(&augment, LOW, HIGH).unwrap();
    assert!(low.iter().chain(&high).all(|v| v.is_finite()));
    let corpus = Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
    let sampler = TaskSampler::new(corpus, Split::Test, PoolSize::All, 0, augment.clone()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for episode in 0..200 {
        let task = sampler.fresh_task(&mut rng).unwrap();
        let mut env = StrokeEnv::new(task, EnvConfig::default()).unwrap();
        env.reset(episode);
        // Corners of the box as well as its inside: the worst cases.
        for t in 0..50 {
            let pick = |rng: &mut rand_chacha::ChaCha8Rng, k: usize| {
                if t % 3 == 0 {
                    if rng.gen_bool(0.5) {
                        LOW[k]
                    } else {
                        HIGH[k]
                    }
                } else {
                    rng.gen_range(LOW[k]..=HIGH[k])
                }
            };
            let a = Action { x: pick(&mut rng, 0), y: pick(&mut rng, 1), lift: pick(&mut rng, 2) };
            let f = env.step(&a).unwrap().obs.to_features();
            for k in 0..OBS_DIM {
                assert!(
                    (low[k]..=high[k]).contains(&f[k]),
                    "feature {k} = {} outside [{}, {}] (episode {episode}, step {t})",
                    f[k],
                    low[k],
                    high[k]
                );
            }
        }
        // The expert's own actions lie in the box the bound assumes.
        for e in env.expert_actions() {
            assert!(
                (LOW[0]..=HIGH[0]).contains(&e.x) && (LOW[1]..=HIGH[1]).contains(&e.y),
                "{e:?}"
            );
        }
    }
}

#[test]
fn without_augmentation_the_pen_stays_where_the_actions_are() {
    let (low, high) = step_token_bounds(&AugmentConfig::none(), LOW, HIGH).unwrap();
    // Identity dynamics: the pen's reach is the action's radius about the centre.
    let radius = (1.5f32).hypot(1.5);
    assert!((high[3] - (0.5 + radius)).abs() < 1e-6, "{high:?}");
    assert!((low[4] - (0.5 - radius)).abs() < 1e-6, "{low:?}");
}

#[test]
fn a_bad_box_is_an_error() {
    let a = AugmentConfig::default();
    assert!(step_token_bounds(&a, [0.0, 0.0, 0.0], [f32::INFINITY, 1.0, 1.0]).is_err());
    assert!(step_token_bounds(&a, [1.0, 0.0, 0.0], [0.0, 1.0, 1.0]).is_err());
}
