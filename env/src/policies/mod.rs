//! The policy interface and the reference policies and oracles: copy, mean and
//! expert, the finite posterior (F-PS), the MAML agent's host side, the order
//! oracle and the reward oracles.

pub mod finite_posterior;
pub mod maml_agent;
pub mod order_oracle;
pub mod policy;
pub mod reward_oracles;
