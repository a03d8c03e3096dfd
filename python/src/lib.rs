//! The native part of the Python package `icrl` (module `icrl._icrl`). The
//! Python files in `python/icrl/` build the Gymnasium environment and the
//! numpy-facing API on these classes; everything they compute is computed here,
//! by the project's Rust crates.

mod data_core;
mod demo_core;
mod env_core;
mod errors;
mod numpy_bytes;
mod policy_core;
mod protocol;
mod vec_env_core;

use pyo3::prelude::*;

/// The native module.
#[pymodule]
fn _icrl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    icrl_runtime::guard::silence_caught_panics();
    m.add_class::<env_core::EnvCore>()?;
    m.add_class::<vec_env_core::VecEnvCore>()?;
    m.add_class::<data_core::DataCore>()?;
    m.add_class::<policy_core::PolicyCore>()?;
    m.add_function(wrap_pyfunction!(demo_core::make_demo_json, m)?)?;
    m.add("OBS_LAYOUT", icrl_env::OBS_LAYOUT.to_vec())?;
    m.add("VERSION", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
