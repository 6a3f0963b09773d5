//! Where a local model runs and in which dtype its weights are held: the one parser of `cpu` /
//! `cuda` and `f32` / `bf16` / `f16`, shared by `local:` critic specs, the native trainer's
//! settings and the command line's `--device` / `--dtype`.

use std::fmt;
use std::str::FromStr;

use candle_core::{DType, Device};
use serde::{Deserialize, Serialize};

use super::LocalError;

/// Fix the CPU thread count candle uses, once, before any other thread starts.
///
/// Why: candle 0.11 asks for its thread count on every matrix product
/// (`candle_core::utils::get_num_threads`), and unless `RAYON_NUM_THREADS` is set that means
/// `num_cpus::get_physical`, which reads and parses `/proc/cpuinfo` each time — a kernel
/// formatting pass per product, whose cost grows with the machine's core count. Decoding one
/// sequence runs thousands of small products a second; on the 2-core machine the reads were 10 %
/// of a `local:` critic's CPU samples at `run --jobs 1` and about half its wall time (~105 µs a
/// read, half of it waiting). This reads candle's own choice once and
/// records it in `RAYON_NUM_THREADS`, which candle then reads instead, so candle runs on the same
/// number of threads as before. rayon's global pool (synthesis, the flywheel, the attention
/// kernel's tiles), which reads the same variable, is built here first at its own default size
/// (one thread a logical CPU), so it does not shrink to candle's physical-core count on SMT machines.
///
/// Does nothing when `RAYON_NUM_THREADS` is already set (the user's choice stands for both). Must
/// run before any other thread exists, because it sets an environment variable: the binary calls
/// it first thing in `main`.
pub fn settle_cpu_threads() {
    const VAR: &str = "RAYON_NUM_THREADS";
    if std::env::var_os(VAR).is_some() {
        return;
    }
    let candle_threads = candle_core::utils::get_num_threads();
    let logical = std::thread::available_parallelism().map_or(candle_threads, |n| n.get());
    // Built before the variable is set, at rayon's own default; a pool someone else already built
    // stands (the error says only that).
    let _ = rayon::ThreadPoolBuilder::new().num_threads(logical).build_global();
    std::env::set_var(VAR, candle_threads.to_string());
}

/// The device a model runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceKind {
    /// The CPU (the default).
    #[default]
    Cpu,
    /// The first CUDA device (a `--features cuda` build).
    Cuda,
}

impl DeviceKind {
    /// Open the device.
    pub fn open(self) -> Result<Device, LocalError> {
        match self {
            DeviceKind::Cpu => Ok(Device::Cpu),
            DeviceKind::Cuda => Device::new_cuda(0).map_err(|e| LocalError::Io(format!("no CUDA device ({e}); build with --features cuda"))),
        }
    }

    /// The weight dtype used when none is named: f32 on the CPU, bf16 on a GPU.
    pub fn default_dtype(self) -> WeightDtype {
        match self {
            DeviceKind::Cpu => WeightDtype::F32,
            DeviceKind::Cuda => WeightDtype::Bf16,
        }
    }
}

impl FromStr for DeviceKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cpu" => Ok(DeviceKind::Cpu),
            "cuda" => Ok(DeviceKind::Cuda),
            other => Err(format!("{other:?} is not cpu or cuda")),
        }
    }
}

impl fmt::Display for DeviceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DeviceKind::Cpu => "cpu",
            DeviceKind::Cuda => "cuda",
        })
    }
}

/// The dtype frozen weights are held in (adapters and optimizer state are always f32).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WeightDtype {
    /// 32-bit floats (the default on the CPU).
    #[default]
    F32,
    /// bfloat16.
    Bf16,
    /// IEEE half precision.
    F16,
}

impl WeightDtype {
    /// candle's dtype.
    pub fn dtype(self) -> DType {
        match self {
            WeightDtype::F32 => DType::F32,
            WeightDtype::Bf16 => DType::BF16,
            WeightDtype::F16 => DType::F16,
        }
    }
}

impl FromStr for WeightDtype {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f32" => Ok(WeightDtype::F32),
            "bf16" => Ok(WeightDtype::Bf16),
            "f16" => Ok(WeightDtype::F16),
            other => Err(format!("{other:?} is not f32, bf16 or f16")),
        }
    }
}

impl fmt::Display for WeightDtype {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            WeightDtype::F32 => "f32",
            WeightDtype::Bf16 => "bf16",
            WeightDtype::F16 => "f16",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_json_keeps_the_flag_spelling() {
        for d in [WeightDtype::F32, WeightDtype::Bf16, WeightDtype::F16] {
            assert_eq!(d.to_string().parse::<WeightDtype>(), Ok(d));
            assert_eq!(serde_json::to_string(&d).ok(), Some(format!("\"{d}\"")));
        }
        for d in [DeviceKind::Cpu, DeviceKind::Cuda] {
            assert_eq!(d.to_string().parse::<DeviceKind>(), Ok(d));
            assert_eq!(serde_json::to_string(&d).ok(), Some(format!("\"{d}\"")));
        }
        assert!("fp16".parse::<WeightDtype>().is_err());
        assert!("gpu".parse::<DeviceKind>().is_err());
    }
}
