//! `microfid detect` (not implemented yet).

use std::process::ExitCode;

/// Options of `microfid detect`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `microfid detect`.
pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`microfid detect` is not implemented yet")
}
