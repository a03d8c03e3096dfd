//! The environment itself: tasks and their hidden dynamics, the goal image, the
//! step loop and its observations, task pools, the Gymnasium-style task
//! environment, the step token's bounds and the seed streams.

pub mod geometry;
pub mod render;
pub mod seed;
pub mod stroke_env;
pub mod task;
pub mod task_env;
pub mod task_sampler;
pub mod token_bounds;
