//! One module per subcommand: each has `Args` (clap) and `run(&Args) -> anyhow::Result<ExitCode>`.

pub mod calibrate;
pub mod detect;
pub mod displacement;
pub mod marker;
pub mod monitor;
pub mod stability;
pub mod synth;
