//! `microfid displacement` (not implemented yet).

use std::process::ExitCode;

/// Options of `microfid displacement`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `microfid displacement`.
pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`microfid displacement` is not implemented yet")
}
