//! Closed-loop rollouts and their scores: the one-shot and zero-shot
//! evaluation, the attempts curve, closeness to the references, comparisons,
//! and the order-free score.

pub mod attempts;
pub mod closeness;
pub mod compare;
pub mod eval;
pub mod order_free;
pub mod rollout;
