//! The `microfid` command-line tool: a thin layer over the microfid library crates.
//!
//! Each subcommand lives in its own module under `cmd/` with an `Args` struct (clap) and a
//! `run` function; this file only parses the command line and dispatches. The commands and the
//! JSON they print follow `cli-contract.md`.

/// `println!` that returns a [`stdout::StdoutError`] (with `?`) instead of panicking.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::stdout::line(format_args!($($arg)*))?
    };
}

mod cmd;
mod errors;
mod images;
mod parse;
mod stdout;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Track micro fiducial markers under an optical microscope.
#[derive(Debug, Parser)]
#[command(name = "microfid", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Detect markers in images and print their IDs, corners, centres (and poses).
    Detect(cmd::detect::Args),
    /// Write marker artwork (PNG, SVG or GDSII): one marker or a sheet with LAYOUT.json.
    Marker(cmd::marker::Args),
    /// Render synthetic microscope scenes with exact ground truth.
    Synth(cmd::synth::Args),
    /// Calibrate the camera from chessboard or marker-board views (Zhang + Levenberg-Marquardt).
    Calibrate(cmd::calibrate::Args),
    /// The self-calibrated linear displacement sensor over a frame sequence.
    Displacement(cmd::displacement::Args),
    /// Jitter (stability) analysis of static markers over a frame sequence.
    Stability(cmd::stability::Args),
    /// Stream every marker's pose relative to a reference marker, for control software.
    Monitor(cmd::monitor::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Detect(args) => cmd::detect::run(args),
        Command::Marker(args) => cmd::marker::run(args),
        Command::Synth(args) => cmd::synth::run(args),
        Command::Calibrate(args) => cmd::calibrate::run(args),
        Command::Displacement(args) => cmd::displacement::run(args),
        Command::Stability(args) => cmd::stability::run(args),
        Command::Monitor(args) => cmd::monitor::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("microfid: error: {}", errors::chain(&err));
            ExitCode::from(2)
        }
    }
}
