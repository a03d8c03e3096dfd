//! The environment itself: drawings and their resampling, tasks and their
//! hidden dynamics, the goal image, the step loop and its observations, the
//! step token's bounds and the seed streams.

pub mod drawing;
pub mod geometry;
pub mod render;
pub mod seed;
pub mod stroke_env;
pub mod task;
pub mod token_bounds;
