//! # icrl-trainer
//!
//! Pretrains the ICRL policy of DESIGN section 4 in candle on sequences from
//! `icrl-env`, evaluates it closed loop, and writes every checkpoint as one
//! self-describing ONNX file that tract and candle-onnx run as candle does.
//!
//! Modules, in the order data flows: [`config`] (presets in `trainer/configs`),
//! [`params`] (seeded parameters), [`ops`] (gradient-safe layer norm and
//! softmax), [`encoder`] and [`model`] (the network), [`optim`] (AdamW and the
//! schedule), [`data`] (background batches), [`candle_policy`] (closed-loop
//! evaluation with a KV cache), [`pretext`] (the optional encoder
//! pretraining), [`train`] (the loop), [`export`] (ONNX) and [`plot`]
//! (curves). [`maml`] holds the MAML baseline, and [`learner`] lets the one
//! training loop train either (`kind` in the config); [`device`] says where
//! it runs (the CPU, or a CUDA GPU with the `cuda` feature).
//!
//! The CPU kernels behind the training step are the crate `icrl-kernels`
//! (re-exported as [`kernels`]), each with a hand-written backward checked
//! against candle's composite version. [`parallel`] runs
//! a training on rayon's workers and [`process`] holds the process-wide
//! settings (candle's pool, the allocator) that training programs apply first.

pub mod batch_stream;
pub mod config;
pub mod device;
pub mod encoder;
pub mod error;
pub mod explore;
pub mod export;
/// The CPU kernels of the training step: the crate `icrl-kernels`.
pub use icrl_kernels as kernels;
pub mod candle_policy;
pub mod checkpoint_digests;
pub mod learner;
pub mod maml;
pub mod metrics;
pub mod model;
pub mod on_policy;
pub mod ops;
pub mod optim;
pub mod parallel;
pub mod params;
pub mod player;
pub mod plot;
pub mod pretext_stage;
pub mod process;
pub(crate) mod progress;
pub mod run_folder;
pub mod train;

pub use config::TrainConfig;
pub use error::{Error, Result};
