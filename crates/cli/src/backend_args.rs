//! `--backend auto|cpu|gpu`: where the radiance field trains and renders, a shorthand for
//! `--set field.backend=...` (so it goes through the one resolver, and `config show` names its source). The 3DGS
//! rasteriser has no GPU path yet; the commands say so in the log when a GPU was asked for.

use anyhow::{Context, Result};
use clap::Args;
use nevstereo_field::config::BackendChoice;
use nevstereo_pipeline::backbone::Trained;

/// `--backend`.
#[derive(Args, Debug, Clone, Default)]
pub struct BackendArgs {
    /// Where the field trains and renders: `auto` (a hardware GPU adapter when there is one, named in the log;
    /// else the CPU, saying why), `cpu`, or `gpu` (any adapter, Mesa's software Vulkan device included; an
    /// error without one). A shorthand for `--set field.backend=...`. The field's renders and Mv-CG's
    /// photometric Jacobians run there too; the 3DGS rasteriser runs on the CPU whatever the backend.
    #[arg(long, value_name = "auto|cpu|gpu")]
    pub backend: Option<BackendChoice>,
}

impl BackendArgs {
    /// The `--set` this flag stands for.
    pub fn sets(&self) -> Vec<String> {
        self.backend.iter().map(|b| format!("field.backend=\"{b}\"")).collect()
    }
}

/// Makes a loaded backbone render on `choice` (`what`: the command, for messages): a field through
/// [`nevstereo_field::TrainedField::use_backend`] (which logs where it renders); the 3DGS rasteriser stays on the
/// CPU, said when a GPU was asked for.
pub fn render_on(what: &str, trained: &mut Trained, choice: BackendChoice) -> Result<()> {
    match trained {
        Trained::Field(f) => {
            f.use_backend(choice).with_context(|| format!("{what}: choosing where the field renders"))?;
        }
        Trained::Gaussians(_) if choice != BackendChoice::Cpu => {
            tracing::warn!("{what}: backend {choice}: the 3DGS rasteriser has no GPU path yet; it renders on the CPU")
        }
        Trained::Gaussians(_) => {}
    }
    Ok(())
}
