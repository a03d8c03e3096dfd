//! Where training runs: the CPU (the default, with the fused kernels of
//! [`crate::kernels`]) or a CUDA GPU through candle's CUDA backend, when the
//! trainer is built with the `cuda` feature. On a GPU the composite candle
//! ops run instead of the fused CPU kernels ([`crate::ops::fused_on`]): both
//! compute the same function.

use std::fmt;

use candle_core::Device;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The `device` of a training config: `"cpu"` (default), `"cuda"` (GPU 0) or
/// `"cuda:N"`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum DeviceChoice {
    /// The host CPU.
    #[default]
    Cpu,
    /// The CUDA GPU of this ordinal.
    Cuda(usize),
}

impl DeviceChoice {
    /// Whether this build of the trainer can run on CUDA GPUs.
    pub const CUDA_BUILT: bool = cfg!(feature = "cuda");

    /// Checks that this build can use the device (without opening it).
    pub fn check_built(self) -> Result<()> {
        match self {
            DeviceChoice::Cuda(_) if !Self::CUDA_BUILT => Err(Error::Config(format!(
                "device = \"{self}\" needs a trainer built with the `cuda` feature (cargo build --release --features cuda, on a machine with the CUDA toolkit); this build runs on the CPU only"
            ))),
            _ => Ok(()),
        }
    }

    /// Opens the device (a CUDA context for a GPU).
    pub fn open(self) -> Result<Device> {
        self.check_built()?;
        match self {
            DeviceChoice::Cpu => Ok(Device::Cpu),
            DeviceChoice::Cuda(ordinal) => Device::new_cuda(ordinal)
                .map_err(|e| Error::Config(format!("cannot open device \"{self}\": {e}"))),
        }
    }
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceChoice::Cpu => write!(f, "cpu"),
            DeviceChoice::Cuda(0) => write!(f, "cuda"),
            DeviceChoice::Cuda(n) => write!(f, "cuda:{n}"),
        }
    }
}

impl std::str::FromStr for DeviceChoice {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let bad =
            || format!("device must be \"cpu\", \"cuda\" or \"cuda:N\" (a GPU ordinal), got {s:?}");
        match s.trim() {
            "cpu" => Ok(DeviceChoice::Cpu),
            "cuda" | "gpu" => Ok(DeviceChoice::Cuda(0)),
            other => match other.strip_prefix("cuda:") {
                Some(n) => n.parse().map(DeviceChoice::Cuda).map_err(|_| bad()),
                None => Err(bad()),
            },
        }
    }
}

impl TryFrom<String> for DeviceChoice {
    type Error = String;

    fn try_from(s: String) -> std::result::Result<Self, String> {
        s.parse()
    }
}

impl From<DeviceChoice> for String {
    fn from(d: DeviceChoice) -> String {
        d.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints_each_form() {
        for (text, want) in [
            ("cpu", DeviceChoice::Cpu),
            ("cuda", DeviceChoice::Cuda(0)),
            ("cuda:3", DeviceChoice::Cuda(3)),
            ("gpu", DeviceChoice::Cuda(0)),
        ] {
            let d: DeviceChoice = text.parse().unwrap();
            assert_eq!(d, want, "{text}");
            assert_eq!(d.to_string().parse::<DeviceChoice>().unwrap(), d);
        }
        for bad in ["", "tpu", "cuda:", "cuda:x", "cuda:-1", "CPU0"] {
            let e = bad.parse::<DeviceChoice>().unwrap_err();
            assert!(e.contains("cpu") && e.contains("cuda:N"), "{bad}: {e}");
        }
    }

    #[test]
    fn the_cpu_always_opens_and_cuda_needs_the_feature() {
        assert!(DeviceChoice::Cpu.open().unwrap().is_cpu());
        let cuda = DeviceChoice::Cuda(0).check_built();
        if DeviceChoice::CUDA_BUILT {
            assert!(cuda.is_ok());
        } else {
            let e = cuda.unwrap_err().to_string();
            assert!(e.contains("`cuda` feature") && e.contains("CPU only"), "{e}");
        }
    }
}
