//! # icrl-tests
//!
//! The workspace's own tests (under `tests/`) and [`fuzz`], the seeded
//! mutation fuzzer over every input the project reads, run briefly by the
//! ordinary test run and at length by the `icrl-fuzz` binary.
#![warn(missing_docs)]

pub mod fuzz;
pub mod fuzz_case;
pub mod fuzz_files;
pub mod graph_mutants;
