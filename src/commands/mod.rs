//! The `mpsph` subcommands, one file each; `main.rs` only dispatches.

pub mod compare;
pub mod consistency;
pub mod kernels;
pub mod poisson;
pub mod resolve;
pub mod run;
pub mod stress;
pub mod study;
pub mod variants;

use std::path::PathBuf;

/// Refuses, before anything is written, to replace a file that an earlier
/// run left in the output folder, unless `force` (`--force`).
pub(crate) fn keep_earlier(paths: &[PathBuf], force: bool) -> anyhow::Result<()> {
    match paths.iter().find(|p| p.exists()) {
        Some(p) if !force => anyhow::bail!(
            "{} exists, from an earlier run; give --force to replace it, or another --out",
            p.display()
        ),
        _ => Ok(()),
    }
}
