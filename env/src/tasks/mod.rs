//! Tasks drawn from the corpus: pools of N tasks (or N = all) from a split,
//! paired `same` or `cross`, and the Gymnasium-style environment that moves to
//! a new task between episodes.

pub mod task_env;
pub mod task_sampler;
