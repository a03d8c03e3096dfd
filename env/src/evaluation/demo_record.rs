//! A demo file recorded from the expert: its demonstration is a closed-loop
//! rollout (with the expert's stroke noise), so it lives beside the rollouts
//! rather than with the file format (`data::demo_file`).

use crate::data::demo_file::{DemoEpisode, DemoFile, Query, Target, DEMO_FORMAT, DEMO_VERSION};
use crate::error::Result;
use crate::evaluation::rollout::{episode_seed, rollout, Actor};
use crate::policies::policy::ExpertPolicy;
use crate::world::stroke_env::{EnvConfig, StrokeEnv};
use crate::world::task::Task;

impl DemoFile {
    /// Makes a demo file from two episode tasks: the expert demonstrates `tasks[0]`
    /// (with stroke noise), and `tasks[1]` is the query.
    pub fn from_tasks(
        tasks: &[Task; 2],
        cfg: &EnvConfig,
        seed: u64,
        description: String,
    ) -> Result<DemoFile> {
        let rec =
            rollout(&tasks[..1], &[Actor::Demonstrator], &mut ExpertPolicy::default(), cfg, seed)?
                .remove(0);
        // The query's image: what episode 2 of the same rollout would show.
        let mut env = StrokeEnv::new(tasks[1].clone(), cfg.clone())?;
        let (start, _) = env.reset(episode_seed(seed, 1));
        Ok(DemoFile {
            format: DEMO_FORMAT.into(),
            version: DEMO_VERSION,
            horizon: cfg.horizon,
            image_size: cfg.image_size,
            description,
            demonstration: DemoEpisode {
                goal_image: rec.goal.pixels,
                actions: rec.actions.iter().map(|a| a.to_array()).collect(),
                pens: rec.pens,
                rewards: rec.rewards,
            },
            query: Query {
                goal_image: start.goal.pixels,
                dynamics: tasks[1].dynamics,
                target: Some(Target {
                    points: tasks[1].target.points.clone(),
                    lifts: tasks[1].target.lifts.clone(),
                }),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::corpus::{Corpus, Split};
    use crate::tasks::task_sampler::{PoolSize, TaskSampler};
    use std::sync::Arc;

    fn demo() -> DemoFile {
        let corpus = Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
        let s = TaskSampler::new(corpus, Split::Test, PoolSize::Finite(1), 3, Default::default())
            .unwrap();
        let t = s.pool().unwrap()[0].clone();
        DemoFile::from_tasks(&[t.clone(), t], &EnvConfig::default(), 0, "test".into()).unwrap()
    }

    #[test]
    fn round_trips_through_json() {
        let d = demo();
        let back = DemoFile::parse(&d.to_json(), "mem").unwrap();
        assert_eq!(back, d);
        let task = back.query_task().unwrap().unwrap();
        assert_eq!(task.horizon(), 50);
    }

    #[test]
    fn bad_files_get_errors_that_name_the_problem() {
        let good = demo().to_json();
        let edit = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
            f(&mut v);
            DemoFile::parse(&v.to_string(), "d.json").unwrap_err().to_string()
        };
        let e = DemoFile::parse(&good[..good.len() / 2], "d.json").unwrap_err().to_string();
        assert!(e.contains("d.json") && e.contains("not valid JSON"), "{e}");
        assert!(edit(&|v| v["version"] = 2.into()).contains("unsupported version 2"));
        assert!(edit(&|v| v["format"] = "other".into()).contains("format"));
        assert!(edit(&|v| v["horizon"] = 40.into()).contains("expected horizon 40"));
        assert!(edit(&|v| v["image_size"] = 16.into()).contains("pixels"));
        assert!(edit(&|v| v["demonstration"]["actions"][3][0] = 1e30.into()).contains("actions[3]"));
        assert!(edit(&|v| v["query"]["target"]["points"] = serde_json::json!([])).contains("empty"));
        assert!(edit(&|v| v["extra"] = 1.into()).contains("unknown field"));
        assert!(edit(&|v| v["query"]["goal_image"][0] = 2.0.into()).contains("outside [0, 1]"));
    }
}
