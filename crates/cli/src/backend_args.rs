//! `--backend auto|cpu|gpu`: where the radiance field trains, a shorthand for `--set field.backend=...` (so it
//! goes through the one resolver, and `config show` names its source). Only the field's training has a GPU
//! path so far; the commands whose work is rendering say so in the log when a GPU was asked for.

use clap::Args;
use nevstereo_field::config::BackendChoice;

/// `--backend`.
#[derive(Args, Debug, Clone, Default)]
pub struct BackendArgs {
    /// Where the field trains: `auto` (a hardware GPU adapter when there is one, named in the log; else the
    /// CPU, saying why), `cpu`, or `gpu` (any adapter, Mesa's software Vulkan device included; an error
    /// without one). A shorthand for `--set field.backend=...`. Rendering (pairs, held-out views, renders,
    /// Mv-CG's photometric term) runs on the CPU whatever the backend.
    #[arg(long, value_name = "auto|cpu|gpu")]
    pub backend: Option<BackendChoice>,
}

impl BackendArgs {
    /// The `--set` this flag stands for.
    pub fn sets(&self) -> Vec<String> {
        self.backend.iter().map(|b| format!("field.backend=\"{b}\"")).collect()
    }
}

/// The log line of a command whose work has no GPU path yet (`what`: e.g. "render"), when the resolved
/// `[field] backend` is not `cpu`: it runs on the CPU, and says so.
pub fn cpu_only(what: &str, choice: BackendChoice) {
    if choice != BackendChoice::Cpu {
        tracing::warn!(
            "{what}: backend {choice}: rendering has no GPU path yet; {what} renders on the CPU (the GPU backend \
             covers field training only)"
        );
    }
}
