//! `microfid displacement`: the paper's self-calibrated linear displacement sensor
//! (section 4) over a recorded sequence of frames.
//!
//! This module also holds the helpers the three tracking commands share (`displacement`,
//! `stability`, `monitor`): frame-list expansion, timestamps, the detector factory, the
//! progress bar and the plots.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use microfid_detect::{Detector, DetectorConfig, PolarityMode};
use microfid_io::{FrameInput, FrameOutcome, OfflineOptions, TimeBase, Timestamps, track_files};
use microfid_track::{
    Axis, DisplacementConfig, DisplacementSensor, PlaneModel, Summary, TrackerConfig,
};
use serde_json::json;

use crate::units::{Length, LengthUnit};

/// Options of `microfid displacement`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The two fixed reference markers B,C (IDs).
    #[arg(long, value_name = "B,C", value_parser = parse_pair)]
    pub reference: (u16, u16),
    /// True centre-to-centre distance of B and C (e.g. `244.29um`; a bare number is in µm).
    #[arg(long, value_name = "LENGTH")]
    pub reference_distance: Length,
    /// The marker on the moving part (ID, 0..=2047).
    #[arg(long, value_name = "A", value_parser = parse_id)]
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
    #[arg(long, default_value = "auto", value_parser = parse_polarity)]
    pub polarity: PolarityMode,
    /// Search every frame whole instead of near each marker's last position.
    #[arg(long)]
    pub no_window: bool,
    /// Process frames on one thread only.
    #[arg(long)]
    pub single_thread: bool,
}

/// A marker ID on the command line: 0 to 2047 (11 bits).
pub(crate) fn parse_id(s: &str) -> Result<u16, String> {
    let max = microfid_codec::MAX_ID;
    match s.trim().parse::<u16>() {
        Ok(id) if id <= max => Ok(id),
        _ => Err(format!("`{s}` is not a marker ID (0 to {max})")),
    }
}

fn parse_pair(s: &str) -> Result<(u16, u16), String> {
    let (b, c) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}`: expected B,C"))?;
    let (b, c) = (parse_id(b)?, parse_id(c)?);
    if b == c {
        return Err(format!("`{s}`: B and C must be two different markers"));
    }
    Ok((b, c))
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

pub(crate) fn parse_polarity(s: &str) -> Result<PolarityMode, String> {
    match s {
        "auto" => Ok(PolarityMode::Auto),
        "bright" => Ok(PolarityMode::Bright),
        "dark" => Ok(PolarityMode::Dark),
        _ => Err(format!("`{s}`: expected auto, bright or dark")),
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
        let bar = if std::io::stderr().is_terminal() {
            let bar = indicatif::ProgressBar::new(inputs.len() as u64);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} frames ({per_sec}, eta {eta})",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            Some(bar)
        } else {
            None
        };
        let progress = |k: usize| {
            if let Some(b) = &bar {
                b.set_position(k as u64);
            }
        };
        let options = OfflineOptions {
            tracker: self.tracker_config(),
            parallel: !self.single_thread,
            ..OfflineOptions::default()
        };
        let out = track_files(inputs, || Detector::new(config.clone()), options, &progress)?;
        if let Some(b) = bar {
            b.finish_and_clear();
        }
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
    let (b, c) = args.reference;
    let unit = args
        .reference_distance
        .unit
        .unwrap_or(LengthUnit::Micrometre);
    let distance = args.reference_distance.in_unit(unit);
    let um_per_unit = unit.metres() / LengthUnit::Micrometre.metres();
    let mut config = DisplacementConfig::new(b, c, args.moving, distance);
    config.axis = args.axis;
    config.model = args.model;
    config.marker_size = args.marker_size.map(|s| s.in_unit(unit));
    let mut sensor = DisplacementSensor::new(config)?;
    let inputs = args.frames.inputs()?;
    let outcomes = args.frames.track(&inputs)?;
    let warnings = size_warnings(&outcomes);

    let mut csv = match &args.csv {
        Some(p) => {
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(p)
                    .with_context(|| format!("cannot create {}", p.display()))?,
            );
            writeln!(
                f,
                "index,frame,time_s,displacement_{},scale_um_per_px,missing",
                unit.symbol()
            )?;
            Some(f)
        }
        None => None,
    };
    let mut out = crate::stdout::buffered();
    if !args.json {
        writeln!(
            out,
            "{:>6}  {:>10}  {:>14}  {:>10}  {:<12} frame",
            "index",
            "time_s",
            format!("displ_{}", unit.symbol()),
            "um/px",
            "markers"
        )?;
    }
    let mut failed = false;
    let mut values = Vec::new();
    let mut series = Vec::new();
    for (o, warning) in outcomes.iter().zip(warnings) {
        let tracked = match &o.result {
            Ok(t) => t,
            Err(e) => {
                failed = true;
                eprintln!("microfid: error: {}: {e}", o.name);
                if args.json {
                    let line = json!({"frame": o.name, "index": o.index, "error": e.to_string()});
                    writeln!(out, "{line}")?;
                } else {
                    writeln!(
                        out,
                        "{:>6}  {:>10}  {:>14}  {:>10}  {:<12} {} (error: {e})",
                        o.index, "", "-", "-", "-", o.name
                    )?;
                }
                if let Some(f) = &mut csv {
                    writeln!(f, "{},{},,,,", o.index, csv_field(&o.name))?;
                }
                continue;
            }
        };
        let seen: Vec<u16> = tracked.detections.iter().map(|d| d.id).collect();
        let (sample, error) = match sensor.measure(o.index, &tracked.detections) {
            Ok(s) => (Some(s), None),
            Err(e) => {
                eprintln!("microfid: error: {}: {e}", o.name);
                failed = true;
                (None, Some(e.to_string()))
            }
        };
        let displacement = sample.as_ref().and_then(|s| s.displacement);
        let scale = sample
            .as_ref()
            .and_then(|s| s.scale)
            .map(|s| s * um_per_unit);
        let missing = sample
            .as_ref()
            .map(|s| s.missing.clone())
            .unwrap_or_default();
        if let Some(d) = displacement {
            values.push(d);
            series.push((o.time.unwrap_or(o.index as f64), d));
        }
        if args.json {
            let mut line = json!({
                "frame": o.name,
                "index": o.index,
                "displacement": displacement,
                "unit": unit.symbol(),
                "scale_um_per_px": scale,
                "markers_seen": seen,
                "time": o.time,
            });
            if !missing.is_empty() {
                line["missing"] = json!(missing);
            }
            if let Some(s) = &sample {
                line["position"] = json!(s.position);
                line["fit_residual_px"] = json!(s.fit_residual_px);
            }
            if let Some(e) = &error {
                line["error"] = json!(e);
            }
            if let Some(w) = &warning {
                line["warning"] = json!(w);
            }
            if !tracked.events.is_empty() {
                line["events"] = json!(tracked.events);
            }
            writeln!(out, "{line}")?;
        } else {
            let d = displacement.map_or_else(|| "-".to_owned(), |d| format!("{d:.4}"));
            let s = scale.map_or_else(|| "-".to_owned(), |s| format!("{s:.5}"));
            let t = o.time.map_or_else(String::new, |t| format!("{t:.3}"));
            let ids: Vec<String> = seen.iter().map(u16::to_string).collect();
            let mut note = String::new();
            if !missing.is_empty() {
                note = format!(" (missing {missing:?})");
            }
            if let Some(e) = &error {
                note.push_str(&format!(" (error: {e})"));
            }
            if let Some(w) = &warning {
                note.push_str(&format!(" (warning: {w})"));
            }
            for e in &tracked.events {
                if !matches!(e.kind, microfid_track::EventKind::Acquired) || o.index > 0 {
                    note.push_str(&format!(" ({} {})", e.id, event_name(&e.kind)));
                }
            }
            writeln!(
                out,
                "{:>6}  {t:>10}  {d:>14}  {s:>10}  {:<12} {}{note}",
                o.index,
                ids.join(","),
                o.name
            )?;
        }
        if let Some(f) = &mut csv {
            let ms: Vec<String> = missing.iter().map(u16::to_string).collect();
            writeln!(
                f,
                "{},{},{},{},{},{}",
                o.index,
                csv_field(&o.name),
                o.time.map_or_else(String::new, |t| t.to_string()),
                displacement.map_or_else(String::new, |d| d.to_string()),
                scale.map_or_else(String::new, |s| s.to_string()),
                ms.join(" ")
            )?;
        }
    }
    if values.is_empty() {
        // Exit 1 below: a run that measured nothing is not a success.
        eprintln!(
            "microfid: error: no frame gave a displacement (markers {b}, {c} and {} never all seen)",
            args.moving
        );
        failed = true;
    }
    let summary = Summary::of(&values);
    if args.json {
        writeln!(out, "{}", json!({"summary": summary}))?;
    } else {
        let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.4}"));
        writeln!(
            out,
            "summary: {} frames, min {}, max {}, range {}, std {} {}",
            summary.frames,
            f(summary.min),
            f(summary.max),
            f(summary.range),
            f(summary.std),
            unit.symbol()
        )?;
    }
    out.flush()?;
    if let Some(mut f) = csv {
        f.flush()?;
    }
    if let Some(p) = &args.plot {
        let xlabel = if outcomes.iter().any(|o| o.time.is_some()) {
            "time (s)"
        } else {
            "frame"
        };
        line_plot(
            p,
            "Displacement of A relative to B",
            xlabel,
            &format!("displacement ({})", unit.symbol()),
            &[("A", series)],
            false,
        )?;
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// A track event in words, for the human-readable output.
pub(crate) fn event_name(kind: &microfid_track::EventKind) -> String {
    match kind {
        microfid_track::EventKind::Acquired => "acquired".to_owned(),
        microfid_track::EventKind::Dropped => "dropped".to_owned(),
        microfid_track::EventKind::Reacquired { missed_frames } => {
            format!("reacquired after {missed_frames} frame(s)")
        }
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// Registers a TrueType font for plot text: `$MICROFID_FONT`, else a common system font.
/// Returns false when none is found (plots are then drawn without text).
fn font_available() -> bool {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FONT.get_or_init(|| {
        let candidates = std::env::var("MICROFID_FONT").ok().into_iter().chain(
            [
                "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/TTF/DejaVuSans.ttf",
                "/usr/share/fonts/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
                "/System/Library/Fonts/Helvetica.ttc",
                "C:\\Windows\\Fonts\\arial.ttf",
            ]
            .map(str::to_owned),
        );
        for c in candidates {
            if let Ok(bytes) = std::fs::read(&c) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(
                    "sans-serif",
                    plotters::style::FontStyle::Normal,
                    bytes,
                )
                .is_ok()
                {
                    return true;
                }
            }
        }
        false
    })
}

/// Draws named series of (x, y) points as lines with markers into a PNG (log-log when
/// `log` is set; non-positive values are then left out).
pub(crate) fn line_plot(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    log: bool,
) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let text = font_available();
    if !text {
        eprintln!("microfid: warning: no font found (set MICROFID_FONT): plot drawn without text");
    }
    let keep =
        |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && (!log || (x > 0.0 && y > 0.0));
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|(_, s)| s.iter().copied().filter(keep))
        .collect();
    if all.is_empty() {
        bail!("nothing to plot in {}", path.display());
    }
    let (mut x0, mut x1, mut y0, mut y1) = all.iter().fold(
        (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
        |(a, b, c, d), &(x, y)| (a.min(x), b.max(x), c.min(y), d.max(y)),
    );
    if log {
        (x0, x1, y0, y1) = (x0 / 1.5, x1 * 1.5, y0 / 1.5, y1 * 1.5);
    } else {
        let (dx, dy) = ((x1 - x0).max(1e-9) * 0.03, (y1 - y0).max(1e-9) * 0.08);
        (x0, x1, y0, y1) = (x0 - dx, x1 + dx, y0 - dy, y1 + dy);
    }
    // The usual failure (no such folder, no permission) as a plain I/O error, before the
    // plotting library reports it in its own (Debug) words.
    std::fs::File::create(path).with_context(|| format!("cannot write plot {}", path.display()))?;
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("plot {}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let colours = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart;
            {
                let mut mesh = chart.configure_mesh();
                if text {
                    mesh.x_desc(xlabel).y_desc(ylabel);
                } else {
                    mesh.x_labels(0).y_labels(0);
                }
                mesh.draw().map_err(|e| err(&e))?;
            }
            for (k, (name, s)) in series.iter().enumerate() {
                let colour = colours[k % colours.len()];
                let pts: Vec<(f64, f64)> = s.iter().copied().filter(keep).collect();
                let drawn = chart
                    .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                    .map_err(|e| err(&e))?;
                if text {
                    drawn.label(*name).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
                }
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .map_err(|e| err(&e))?;
            }
            if text && series.len() > 1 {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()
                    .map_err(|e| err(&e))?;
            }
        }};
    }
    let mut builder = ChartBuilder::on(&root);
    builder
        .margin(20)
        .x_label_area_size(if text { 45 } else { 10 })
        .y_label_area_size(if text { 70 } else { 10 });
    if text {
        builder.caption(title, ("sans-serif", 24));
    }
    if log {
        draw!(
            builder
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(|e| err(&e))?
        );
    } else {
        draw!(
            builder
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| err(&e))?
        );
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
