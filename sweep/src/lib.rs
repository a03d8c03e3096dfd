//! # icrl-sweep
//!
//! Grids of training runs, written once as a sweep file (`sweeps/*.toml`,
//! [`spec`]), expanded into numbered points with readable ids ([`plan`]), run
//! on this machine `J` at a time ([`local`]) or as a scheduler's array
//! ([`slurm`]; any launcher that hands out an index), resumed after a crash
//! from each point's last checkpoint ([`point`]), guarded by a lock per point
//! ([`lock`]), recorded as small committed summaries ([`summary`]) and
//! aggregated into tables with Student-t intervals across seeds ([`report`],
//! [`stats`]) and figures ([`figures`]), written by [`results`].
//!
//! Training is the trainer's (`icrl_trainer::train::train`), evaluation the
//! runtime's (tract, on the point's final ONNX file): this crate only
//! arranges them.
#![warn(missing_docs)]

pub mod error;
pub mod figures;
pub mod local;
pub mod lock;
pub mod plan;
pub mod point;
pub mod report;
pub mod results;
pub mod slurm;
pub mod spec;
pub mod stats;
pub mod summary;

pub use error::{Error, Result};
pub use plan::{Plan, Point};
pub use spec::SweepFile;
