//! `microfid stability` (not implemented yet).

use std::process::ExitCode;

/// Options of `microfid stability`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `microfid stability`.
pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`microfid stability` is not implemented yet")
}
