//! Which vector instructions the trainer's own kernels use, chosen once at
//! run time: AVX-512 (F, BW, DQ, VL) where the CPU has it, else
//! AVX2 with FMA, else portable code (the `gemm` crate's products and scalar
//! loops; the only path on other architectures). One binary serves every
//! x86-64 host.
//!
//! `ICRL_MAX_ISA=avx2` (or `portable`) caps the choice, so that an AVX-512
//! host can measure what an AVX2-only host runs. The cap can only lower the
//! level: asking for `avx512` on a CPU without it gives the best level the
//! CPU has.

use std::sync::OnceLock;

/// The environment variable that caps [`Isa::active`].
pub const MAX_ISA_VAR: &str = "ICRL_MAX_ISA";

/// A level of vector instructions, ordered from least to most capable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// No explicit vector code of the trainer's own: the `gemm` crate and
    /// scalar loops the compiler may vectorise for the build's baseline.
    Portable,
    /// 256-bit vectors: AVX2 and FMA.
    Avx2,
    /// 512-bit vectors: AVX-512 F, BW, DQ and VL.
    Avx512,
}

impl Isa {
    /// The name `ICRL_MAX_ISA` takes and benches print.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }

    /// Parses a level's [`Isa::name`] (case-insensitive).
    pub fn parse(s: &str) -> Option<Isa> {
        [Isa::Portable, Isa::Avx2, Isa::Avx512]
            .into_iter()
            .find(|i| i.name().eq_ignore_ascii_case(s.trim()))
    }

    /// The best level this CPU supports (detected once).
    pub fn detected() -> Isa {
        static DETECTED: OnceLock<Isa> = OnceLock::new();
        *DETECTED.get_or_init(Self::detect)
    }

    fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512bw")
                && is_x86_feature_detected!("avx512dq")
                && is_x86_feature_detected!("avx512vl")
                && is_x86_feature_detected!("fma")
            {
                return Isa::Avx512;
            }
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// The level every kernel uses in this process: [`Isa::detected`],
    /// capped by `ICRL_MAX_ISA` when it is set. Read once; an unknown value
    /// is reported on standard error and ignored.
    pub fn active() -> Isa {
        static ACTIVE: OnceLock<Isa> = OnceLock::new();
        *ACTIVE.get_or_init(|| {
            let cap = std::env::var(MAX_ISA_VAR).ok().and_then(|v| {
                let parsed = Isa::parse(&v);
                if parsed.is_none() {
                    eprintln!("{MAX_ISA_VAR}={v:?} is not one of portable, avx2, avx512: ignored");
                }
                parsed
            });
            Isa::detected().min(cap.unwrap_or(Isa::Avx512))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse_by_name_and_order_by_capability() {
        for isa in [Isa::Portable, Isa::Avx2, Isa::Avx512] {
            assert_eq!(Isa::parse(isa.name()), Some(isa));
        }
        assert_eq!(Isa::parse(" AVX2 "), Some(Isa::Avx2));
        assert_eq!(Isa::parse("sse"), None);
        assert!(Isa::Portable < Isa::Avx2 && Isa::Avx2 < Isa::Avx512);
        assert!(Isa::active() <= Isa::detected());
    }
}
