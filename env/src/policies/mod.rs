//! The policy interface and the reference policies and oracles: copy, mean and
//! expert, the finite posterior (F-PS), the MAML agent's host side and its view
//! of a step, the order
//! oracle and the reward oracles (the image and continuity oracles told only what a
//! model is told).

pub mod continuity_oracle;
pub mod finite_posterior;
pub mod image_oracle;
pub mod maml_agent;
pub mod maml_history;
pub mod order_oracle;
pub mod policy;
pub mod reward_oracles;
