//! `microfid displacement`: the paper's self-calibrated linear displacement sensor
//! (section 4) over a recorded sequence of frames.
//!
//! This module also holds the helpers the three tracking commands share (`displacement`,
//! `stability`, `monitor`): frame-list expansion, timestamps, the detector factory, the
//! progress bar and the plots.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use microfid_detect::{Detector, DetectorConfig, PolarityMode};
use microfid_io::{FrameInput, FrameOutcome, OfflineOptions, TimeBase, Timestamps, track_files};
use microfid_track::{
    Axis, DisplacementConfig, DisplacementLine, DisplacementSensor, FrameResult, OutputUnit,
    PlaneModel, Summary, TrackerConfig,
};

use microfid_units::{Length, Unit};

/// Options of `microfid displacement`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The two fixed reference markers B,C (IDs).
    #[arg(long, value_name = "B,C", value_parser = crate::parse::id_pair)]
    pub reference: (u16, u16),
    /// True centre-to-centre distance of B and C (e.g. `244.29um`; a bare number is in µm).
    #[arg(long, value_name = "LENGTH")]
    pub reference_distance: Length,
    /// The marker on the moving part (ID, 0..=2047).
    #[arg(long, value_name = "A", value_parser = crate::parse::id)]
    pub moving: u16,
    /// Measurement axis: `bc` (B→C, default), `x`, `y` (image axes as they lay in the first
    /// frame) or an angle in degrees counter-clockwise on screen from the image's +x axis.
    #[arg(long, default_value = "bc", value_parser = parse_axis)]
    pub axis: Axis,
    /// Outer side of the markers (shapes the reference template; optional).
    #[arg(long, value_name = "LENGTH")]
    pub marker_size: Option<Length>,
    /// Transform fitted from the reference template to the image in every frame.
    #[arg(long, default_value = "similarity", value_parser = parse_model)]
    pub model: PlaneModel,
    #[command(flatten)]
    pub frames: FrameArgs,
    /// Write JSON Lines to stdout instead of the human-readable table.
    #[arg(long)]
    pub json: bool,
    /// Also write a CSV file (index, frame, time, displacement, scale, missing).
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Plot the displacement against time (PNG), like the paper's Fig. 8.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
}

/// Frame selection, timing and detection options shared by the tracking commands.
#[derive(Debug, clap::Args)]
pub struct FrameArgs {
    /// Frames in order (shell globs such as `frames/*.png` are expanded if the shell did not).
    #[arg(value_name = "FRAME")]
    pub frames: Vec<String>,
    /// Frame rate: frame i is at i / FPS seconds (overrides file modification times).
    #[arg(long, value_name = "F")]
    pub fps: Option<f64>,
    /// Sidecar of frame times (CSV `frame,time` or JSON); highest precedence.
    #[arg(long, value_name = "FILE")]
    pub timestamps: Option<PathBuf>,
    /// Which marker printings to look for.
    #[arg(long, default_value = "auto", value_parser = crate::parse::polarity_mode())]
    pub polarity: PolarityMode,
    /// Search every frame whole instead of near each marker's last position.
    #[arg(long)]
    pub no_window: bool,
    /// Process frames on one thread only.
    #[arg(long)]
    pub single_thread: bool,
}

fn parse_axis(s: &str) -> Result<Axis, String> {
    s.parse::<Axis>().map_err(|e| e.to_string())
}

fn parse_model(s: &str) -> Result<PlaneModel, String> {
    match s {
        "similarity" => Ok(PlaneModel::Similarity),
        "affine" => Ok(PlaneModel::Affine),
        _ => Err(format!("`{s}`: expected similarity or affine")),
    }
}

impl FrameArgs {
    /// The time base chosen by the options (sidecar > fps > modification time).
    pub(crate) fn time_base(&self, use_mtime: bool) -> anyhow::Result<TimeBase> {
        let sidecar = match &self.timestamps {
            Some(p) => Some(Timestamps::from_sidecar(p)?),
            None => None,
        };
        let tb = TimeBase {
            sidecar,
            fps: self.fps,
            use_mtime,
        };
        tb.validate()?;
        Ok(tb)
    }

    /// The frames of a recorded sequence with their times.
    pub(crate) fn inputs(&self) -> anyhow::Result<Vec<FrameInput>> {
        let names = crate::images::expand_frames(&self.frames)?;
        if names.is_empty() {
            bail!("no frames given");
        }
        if names.iter().any(|n| n == "-") {
            bail!("`-` (frames on stdin) is only supported by `microfid monitor`");
        }
        let mut inputs: Vec<FrameInput> = names.into_iter().map(FrameInput::new).collect();
        let time_base = self.time_base(true)?;
        time_base.assign_checked(&mut inputs)?;
        eprintln!("microfid: frame times: {}", time_base.describe());
        Ok(inputs)
    }

    pub(crate) fn detector_config(&self) -> DetectorConfig {
        DetectorConfig {
            polarity: self.polarity,
            ..DetectorConfig::default()
        }
    }

    pub(crate) fn tracker_config(&self) -> TrackerConfig {
        TrackerConfig {
            windowed: !self.no_window,
            ..TrackerConfig::default()
        }
    }

    /// Detects and tracks every frame (all cores unless `--single-thread`), with a progress bar
    /// on stderr when it is a terminal.
    pub(crate) fn track(&self, inputs: &[FrameInput]) -> anyhow::Result<Vec<FrameOutcome>> {
        let config = self.detector_config();
        Detector::new(config.clone()).context("detector configuration")?;
        let bar = crate::images::progress_bar(inputs.len() as u64, "tracking");
        let progress = |k: usize| bar.set_position(k as u64);
        let options = OfflineOptions {
            tracker: self.tracker_config(),
            parallel: !self.single_thread,
            ..OfflineOptions::default()
        };
        let out = track_files(inputs, || Detector::new(config.clone()), options, &progress)?;
        bar.finish_and_clear();
        Ok(out)
    }
}

/// Warns (stderr) about frames whose size differs from the first readable frame's; returns
/// the warning per frame index.
pub(crate) fn size_warnings(outcomes: &[FrameOutcome]) -> Vec<Option<String>> {
    let first = outcomes.iter().find_map(|o| o.size);
    outcomes
        .iter()
        .map(|o| match (o.size, first) {
            (Some(s), Some(f)) if s != f => {
                let w = format!(
                    "frame size {}x{} differs from the first frame's {}x{}",
                    s.0, s.1, f.0, f.1
                );
                eprintln!("microfid: warning: {}: {w}", o.name);
                Some(w)
            }
            _ => None,
        })
        .collect()
}

/// Runs `microfid displacement`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let unit = args.reference_distance.unit.unwrap_or(Unit::Micrometre);
    let (b, c) = args.reference;
    let mut config =
        DisplacementConfig::new(b, c, args.moving, args.reference_distance.in_unit(unit));
    config.axis = args.axis;
    config.model = args.model;
    config.marker_size = args.marker_size.map(|s| s.in_unit(unit));
    let mut sensor = DisplacementSensor::new(config)?;
    let output_unit = OutputUnit {
        symbol: unit.symbol().to_owned(),
        micrometres: unit.metres() / Unit::Micrometre.metres(),
    };
    let inputs = args.frames.inputs()?;
    let outcomes = args.frames.track(&inputs)?;
    let warnings = size_warnings(&outcomes);
    let lines: Vec<DisplacementLine> = outcomes
        .iter()
        .zip(&warnings)
        .map(|(o, w)| {
            let error = o.result.as_ref().err().map(ToString::to_string);
            let frame = FrameResult {
                name: &o.name,
                index: o.index,
                time: o.time,
                tracked: o
                    .result
                    .as_ref()
                    .map_err(|_| error.as_deref().unwrap_or("")),
                warning: w.as_deref(),
            };
            sensor.line(frame, &output_unit)
        })
        .collect();
    let values: Vec<f64> = lines.iter().filter_map(|l| l.displacement).collect();
    let summary = Summary::of(&values);
    let mut failed = false;
    for l in &lines {
        if let Some(e) = &l.error {
            eprintln!("microfid: error: {}: {e}", l.frame);
            failed = true;
        }
    }
    if values.is_empty() {
        // Exit 1: a run that measured nothing is not a success.
        eprintln!(
            "microfid: error: no frame gave a displacement (markers {b}, {c} and {} never all seen)",
            args.moving
        );
        failed = true;
    }
    print_lines(args.json, &lines, &summary, &output_unit.symbol)?;
    if let Some(p) = &args.csv {
        write_csv(p, &lines, &output_unit.symbol)?;
    }
    if let Some(p) = &args.plot {
        crate::images::warn_without_font();
        microfid_viz::displacement_plot(p, &lines, &output_unit.symbol).context("--plot")?;
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Prints every frame's line and the summary: JSON Lines, or the human table.
fn print_lines(
    json: bool,
    lines: &[DisplacementLine],
    summary: &Summary,
    unit: &str,
) -> anyhow::Result<()> {
    let mut out = crate::stdout::buffered();
    if json {
        for l in lines {
            writeln!(out, "{}", serde_json::to_string(l)?)?;
        }
        writeln!(out, "{}", serde_json::json!({ "summary": summary }))?;
        out.flush()?;
        return Ok(());
    }
    writeln!(out, "{}", DisplacementLine::table_header(unit))?;
    for l in lines {
        writeln!(out, "{}", l.table_row())?;
    }
    writeln!(out, "{}", summary.describe(unit))?;
    out.flush()?;
    Ok(())
}

/// Writes the lines as CSV (index, frame, time, displacement, scale, missing).
fn write_csv(path: &Path, lines: &[DisplacementLine], unit: &str) -> anyhow::Result<()> {
    let mut text = DisplacementLine::csv_header(unit) + "\n";
    for l in lines {
        text.push_str(&l.csv_row());
        text.push('\n');
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}
