//! `microfid marker` (not implemented yet).

use std::process::ExitCode;

/// Options of `microfid marker`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `microfid marker`.
pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`microfid marker` is not implemented yet")
}
