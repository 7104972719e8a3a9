//! `microfid synth` (not implemented yet).

use std::process::ExitCode;

/// Options of `microfid synth`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `microfid synth`.
pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`microfid synth` is not implemented yet")
}
