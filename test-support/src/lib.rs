//! What the workspace's tests and benchmarks share, and no library needs: a
//! dev-dependency of the crates whose tests read inputs that may be missing
//! (the Omniglot data, Slurm, a browser), test artifacts that `cargo test`
//! does not build (the C libraries, the wasm module), or report the host.

pub mod freshness;
pub mod host;
pub mod test_input;
