//! Closed-loop rollouts and their scores: the one-shot and zero-shot
//! evaluation, the attempts curve, closeness to the references, comparisons,
//! the order-free score, and demo files recorded from the expert.

pub mod attempts;
pub mod closeness;
pub mod demo_record;
pub mod nan_safe;
pub mod one_shot;
pub mod order_free;
pub mod rollout;
