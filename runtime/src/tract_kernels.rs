//! Which of tract's kernel families the runtime runs on x86-64.
//!
//! tract picks its matrix kernels from the CPU's features once per process.
//! For the exported policies (64-wide products, one token per step) its AVX2 +
//! FMA kernels were as fast as or faster than its AVX-512 ones on both AVX-512
//! hosts measured (an Intel Xeon, Skylake-SP, and an AMD EPYC, Zen 4:
//! docs/PERFORMANCE.md), so the runtime asks for them by default: before it
//! first parses a model it installs a process-wide tract setting that removes the
//! AVX-512 features from what tract dispatches on. `ICRL_TRACT_KERNELS=host`
//! keeps tract's own choice; tract's `TRACT_CPU_ISA`, where set, takes
//! precedence over both; a program that has configured tract's
//! `TRACT_CPU_ISA` itself keeps its own setting. Elsewhere than on x86-64
//! nothing is changed.

use std::sync::Once;

use crate::error::{Error, Result};

/// The variable that picks the kernel family.
pub const KERNELS_VAR: &str = "ICRL_TRACT_KERNELS";

/// tract's feature edit that leaves its AVX2 + FMA kernels on an AVX-512 CPU.
pub const FMA_ONLY: &str = "-avx512f,-avx512vnni,-avx512fp16";

/// Which kernels the runtime asks tract for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TractKernels {
    /// AVX2 + FMA on x86-64, AVX-512 left out (the default).
    Fma,
    /// Whatever tract picks for the CPU.
    Host,
}

impl TractKernels {
    /// Parses the value of [`KERNELS_VAR`]: `fma` or `host`.
    pub fn parse(value: &str) -> Result<TractKernels> {
        match value.trim().to_ascii_lowercase().as_str() {
            "fma" | "" => Ok(TractKernels::Fma),
            "host" => Ok(TractKernels::Host),
            other => Err(Error::BadInput(format!(
                "{KERNELS_VAR}={other:?}: expected \"fma\" (the default) or \"host\""
            ))),
        }
    }

    /// The family [`KERNELS_VAR`] asks for (`fma` when unset).
    pub fn requested() -> Result<TractKernels> {
        std::env::var(KERNELS_VAR).map_or(Ok(TractKernels::Fma), |v| Self::parse(&v))
    }
}

/// Installs the requested family once per process, before tract first looks
/// at the CPU (model parsing calls it). A bad [`KERNELS_VAR`] is an error
/// each time.
pub(crate) fn apply() -> Result<()> {
    static APPLIED: Once = Once::new();
    let kernels = TractKernels::requested()?;
    APPLIED.call_once(|| {
        if kernels == TractKernels::Fma && cfg!(target_arch = "x86_64") {
            // Refused only when the embedding program set TRACT_CPU_ISA
            // globally itself: its setting then stands.
            let _ = tract_onnx::tract_core::knobs::set_config_global("TRACT_CPU_ISA", FMA_ONLY);
        }
    });
    Ok(())
}

/// What tract dispatches on in this process, e.g. `fma (x86_64,avx,avx2,fma,f16c)`.
pub fn in_use() -> String {
    let isa = tract_onnx::prelude::tract_linalg::isa::native();
    format!("{} ({isa:?})", isa.nickname())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_variable_takes_fma_or_host_and_names_itself_otherwise() {
        assert_eq!(TractKernels::parse("fma").unwrap(), TractKernels::Fma);
        assert_eq!(TractKernels::parse(" HOST ").unwrap(), TractKernels::Host);
        assert_eq!(TractKernels::parse("").unwrap(), TractKernels::Fma);
        let err = TractKernels::parse("avx512").unwrap_err().to_string();
        assert!(err.contains(KERNELS_VAR) && err.contains("avx512"), "{err}");
    }
}
