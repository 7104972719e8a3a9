//! `microfid monitor` (not implemented yet).

use std::process::ExitCode;

/// Options of `microfid monitor`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `microfid monitor`.
pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`microfid monitor` is not implemented yet")
}
