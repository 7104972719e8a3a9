//! `microfid calibrate` (not implemented yet).

use std::process::ExitCode;

/// Options of `microfid calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `microfid calibrate`.
pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`microfid calibrate` is not implemented yet")
}
