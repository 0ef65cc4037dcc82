//! Choosing the backend (for the `[field] backend` key and `--backend auto|cpu|gpu`, used by the training loop's
//! step, `crate::stepper`): `auto` takes a hardware GPU when the
//! process's device ([`super::gpu`]) is one and falls back to the CPU backend, saying why, when there is no
//! adapter or only a software one (lavapipe, `DeviceType::Cpu`); `gpu` takes whatever adapter there is, the
//! software device included (tests, CI), and fails with the reason when there is none; `cpu` is the CPU.

use super::{Gpu, GpuError, gpu};

/// The backend asked for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendChoice {
    /// A hardware GPU when present, else the CPU (logged).
    #[default]
    Auto,
    /// The CPU reference kernels.
    Cpu,
    /// The GPU backend on any adapter, a software one included.
    Gpu,
}

impl std::str::FromStr for BackendChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(Self::Auto),
            "cpu" => Ok(Self::Cpu),
            "gpu" => Ok(Self::Gpu),
            _ => Err(format!("unknown backend `{s}`: expected auto, cpu or gpu")),
        }
    }
}

impl std::fmt::Display for BackendChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Auto => "auto",
            Self::Cpu => "cpu",
            Self::Gpu => "gpu",
        })
    }
}

/// The backend a choice resolved to.
pub enum Chosen {
    /// The CPU backend, and why (asked for, or why `auto` did not take a GPU).
    Cpu(String),
    /// The process's GPU device.
    Gpu(&'static Gpu),
}

impl Chosen {
    /// A line for logs and reports naming the backend (and the adapter, or why the CPU).
    pub fn describe(&self) -> String {
        match self {
            Chosen::Cpu(why) => format!("cpu ({why})"),
            Chosen::Gpu(g) => format!("gpu: {} ({:?}, {:?})", g.info.name, g.info.device_type, g.info.backend),
        }
    }
}

/// Whether an adapter is a software device (lavapipe, SwiftShader, WARP: `DeviceType::Cpu`).
pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    info.device_type == wgpu::DeviceType::Cpu
}

/// Resolves `choice` (see the module's documentation); what `auto` decided goes to the log.
pub fn choose(choice: BackendChoice) -> Result<Chosen, GpuError> {
    match choice {
        BackendChoice::Cpu => Ok(Chosen::Cpu("asked for".into())),
        BackendChoice::Gpu => gpu().map(Chosen::Gpu),
        BackendChoice::Auto => {
            let chosen = match gpu() {
                Ok(g) if !is_software(&g.info) => Chosen::Gpu(g),
                Ok(g) => Chosen::Cpu(format!(
                    "auto: the only GPU adapter, {}, is a software device; using the CPU backend (--backend gpu \
                     uses it anyway)",
                    g.info.name
                )),
                Err(e) => Chosen::Cpu(format!("auto: {e}; using the CPU backend")),
            };
            match &chosen {
                Chosen::Gpu(_) => tracing::info!("backend auto: {}", chosen.describe()),
                Chosen::Cpu(why) => tracing::warn!("{why}"),
            }
            Ok(chosen)
        }
    }
}

/// Rank of an adapter for the process's device: hardware before virtual before software.
pub(super) fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}
