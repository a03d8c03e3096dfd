//! The MAML baseline (DESIGN section 4, the paper's Figure 8): [`mlp`] (the
//! network as a function of its weights, with its hand-written gradient),
//! [`model`] (parameters and the meta-objective), [`candle_maml`] (closed-loop
//! evaluation in candle) and [`export`] (the policy and its adaptation step as
//! ONNX).

pub mod candle_maml;
pub mod export;
pub mod mlp;
pub mod model;

pub use model::{MamlModel, MetaBatch};
