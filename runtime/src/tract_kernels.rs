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
//!
//! The edit removes exactly the AVX-512 features tract's f32 kernels are
//! chosen by. AVX-VNNI stays: tract places it on the same rung of its ladder
//! as AVX-512F (and nicknames that rung "avx512"), but only its int8 kernels
//! need it, and no exported policy multiplies int8, so removing it would
//! change no kernel this runtime runs. That is also why what is in use is
//! reported as tract's feature list and the f32 kernel it picks
//! ([`in_use`]), never as the rung's nickname.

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
        match std::env::var(KERNELS_VAR) {
            Ok(v) => Self::parse(&v),
            Err(std::env::VarError::NotPresent) => Ok(TractKernels::Fma),
            // Not ignored: the user asked for something, just not in UTF-8.
            Err(std::env::VarError::NotUnicode(v)) => Err(Error::BadInput(format!(
                "{KERNELS_VAR}={v:?} is not UTF-8: expected \"fma\" (the default) or \"host\""
            ))),
        }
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

/// What tract dispatches on in this process: the instruction-set features
/// it sees (after any edit) and the f32 matrix kernel it picks for a product
/// of the exported policies' shape (one token against a 64-wide layer).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KernelsInUse {
    /// tract's feature names, e.g. `["x86_64", "avx", "avx2", "fma", "f16c"]`.
    pub features: Vec<&'static str>,
    /// The f32 kernel's name, e.g. `fma_mmm_f32_16x6` (`none` if tract has none).
    pub f32_kernel: String,
    /// The features that kernel needs, e.g. `["avx2", "fma"]`.
    pub f32_kernel_needs: Vec<&'static str>,
}

impl KernelsInUse {
    /// Whether any AVX-512 feature is in the set tract dispatches on.
    pub fn sees_avx512(&self) -> bool {
        self.features.iter().any(|f| f.starts_with("avx512"))
    }

    /// Whether the f32 kernel needs an AVX-512 feature.
    pub fn f32_kernel_is_avx512(&self) -> bool {
        self.f32_kernel_needs.iter().any(|f| f.starts_with("avx512"))
    }
}

impl std::fmt::Display for KernelsInUse {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let needs = if self.f32_kernel_needs.is_empty() {
            "any".into()
        } else {
            self.f32_kernel_needs.join("+")
        };
        write!(f, "f32 {} (needs {needs}) on {}", self.f32_kernel, self.features.join(","))
    }
}

/// What tract dispatches on in this process (see [`KernelsInUse`]).
pub fn in_use() -> KernelsInUse {
    use tract_onnx::prelude::tract_linalg::{self, mmm::Query};
    let isa = tract_linalg::isa::native();
    let query = Query::plain(tract_onnx::prelude::DatumType::F32, Some(192), Some(64), Some(1));
    let kernel = tract_linalg::MmmDispatch::native().pick(&query).map(|(mmm, _, _)| mmm);
    KernelsInUse {
        features: isa.iter().map(|i| i.name()).collect(),
        f32_kernel: kernel.as_ref().map_or_else(|| "none".into(), |k| k.name().to_string()),
        f32_kernel_needs: kernel
            .map_or_else(Vec::new, |k| k.isa().needs.iter().map(|i| i.name()).collect()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_variable_takes_fma_or_host_and_names_itself_otherwise() {
        assert_eq!(TractKernels::parse("fma").unwrap(), TractKernels::Fma);
        assert_eq!(TractKernels::parse(" HOST ").unwrap(), TractKernels::Host);
        assert_eq!(TractKernels::parse("").unwrap(), TractKernels::Fma);
        let err = TractKernels::parse("fastest").unwrap_err().to_string();
        assert!(err.contains(KERNELS_VAR) && err.contains("fastest"), "{err}");
    }
}
