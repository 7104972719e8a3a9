//! `microfid stability`: the jitter test of the paper's section 4.3 on a static sequence.
//!
//! For every marker the standard deviation of its centre over time; the standard deviation of
//! the centre averaged over 1, 2, …, N markers (the paper's Fig. 9); and the overlapping Allan
//! deviation against averaging time. Pixels always; physical units when a scale is known
//! (`--scale-um-per-px`, or the mean B–C distance on the image against `--reference-distance`).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use microfid_track::jitter::{MOVING_SIGMA_PX, MOVING_SIGMA_RATIO};
use microfid_track::{Scale, StabilityRecord};
use nalgebra::Point2;

use super::displacement::{FrameArgs, size_warnings};
use crate::plot::line_plot;
use crate::units::{Length, LengthUnit};

/// Options of `microfid stability`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub frames: FrameArgs,
    /// Known scale on the sample, µm per pixel.
    #[arg(long, value_name = "S", conflicts_with = "reference")]
    pub scale_um_per_px: Option<f64>,
    /// Two markers B,C at a known distance that give the scale.
    #[arg(long, value_name = "B,C", requires = "reference_distance", value_parser = crate::parse::id_pair)]
    pub reference: Option<(u16, u16)>,
    /// True centre-to-centre distance of the `--reference` markers (bare number: µm).
    #[arg(long, value_name = "LENGTH")]
    pub reference_distance: Option<Length>,
    /// Print one JSON object on stdout instead of the human-readable report.
    #[arg(long)]
    pub json: bool,
    /// Plot σ against the number of averaged markers and the Allan deviation (PNG); the
    /// Allan plot goes to `FILE-allan.png`.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
}

/// Runs `microfid stability`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let scale = match (
        args.scale_um_per_px,
        args.reference,
        args.reference_distance,
    ) {
        (Some(s), _, _) => Scale::Known(s),
        (None, Some((b, c)), Some(d)) => Scale::Reference {
            b,
            c,
            distance_um: d.in_unit(LengthUnit::Micrometre),
        },
        _ => Scale::Unknown,
    };
    // A bad known scale fails before any frame is tracked (the library's check).
    if let Scale::Known(_) = scale {
        scale.um_per_px(&[]).context("--scale-um-per-px")?;
    }
    let inputs = args.frames.inputs()?;
    let outcomes = args.frames.track(&inputs)?;
    size_warnings(&outcomes);
    let mut failed = false;
    let mut frames: Vec<BTreeMap<u16, Point2<f64>>> = Vec::new();
    let mut times = Vec::new();
    for o in &outcomes {
        match &o.result {
            Ok(t) => {
                frames.push(t.detections.iter().map(|d| (d.id, d.center)).collect());
                times.push(o.time);
            }
            Err(e) => {
                failed = true;
                eprintln!("microfid: error: {}: {e}", o.name);
            }
        }
    }
    if frames.iter().all(BTreeMap::is_empty) {
        // Exit 1 below: a run that saw no marker measured nothing.
        eprintln!("microfid: error: no marker seen in any frame");
        failed = true;
    }
    let record = StabilityRecord::analyze(&frames, &times, scale)?;
    warn_moving(&record);
    if args.json {
        outln!("{}", serde_json::to_string(&record)?);
    } else {
        print_human(&record)?;
    }
    if let Some(p) = &args.plot {
        plot(p, &record)?;
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Warns (stderr) that markers moved: `stability` measures static markers.
fn warn_moving(record: &StabilityRecord) {
    if record.moving_ids.is_empty() {
        return;
    }
    let ids: Vec<String> = record.moving_ids.iter().map(u16::to_string).collect();
    eprintln!(
        "microfid: warning: marker(s) {} moved during the sequence (σ over {} px, or {}× the \
         median σ): their σ and every average including them measure the motion, not the \
         jitter; `stability` is for static markers",
        ids.join(", "),
        MOVING_SIGMA_PX,
        MOVING_SIGMA_RATIO
    );
}

/// The human report, from the same record as the JSON.
fn print_human(r: &StabilityRecord) -> anyhow::Result<()> {
    let mut out = crate::stdout::buffered();
    let f = |px: f64| match r.scale_um_per_px {
        Some(s) => format!("{px:.4} px = {:.1} nm", s * px * 1e3),
        None => format!("{px:.4} px"),
    };
    let tau_unit = r.tau_unit;
    writeln!(out, "{} frames, τ0 = {} {tau_unit}", r.frames, r.tau0)?;
    if let Some(s) = r.scale_um_per_px {
        writeln!(out, "scale {s:.5} µm/px")?;
    }
    writeln!(
        out,
        "per marker (σ = per-axis RMS standard deviation of the centre):"
    )?;
    for m in &r.markers {
        writeln!(
            out,
            "  id {:>4}: σ {} (σx {:.4}, σy {:.4} px), {} frames",
            m.id,
            f(m.sigma_px),
            m.sigma_x_px,
            m.sigma_y_px,
            m.samples
        )?;
    }
    writeln!(out, "position averaged over k markers:")?;
    for c in &r.by_count {
        writeln!(
            out,
            "  k = {}: σ {} ({} subsets, {:.4}–{:.4} px)",
            c.count,
            f(c.sigma_px),
            c.subsets,
            c.sigma_min_px,
            c.sigma_max_px
        )?;
    }
    writeln!(out, "Allan deviation of the all-marker average:")?;
    for a in &r.allan {
        writeln!(out, "  τ = {:>10.4} {tau_unit}: {}", a.tau, f(a.px))?;
    }
    out.flush()?;
    Ok(())
}

/// σ against the number of averaged markers (`FILE.png`) and the Allan deviations of the
/// average and of the first five markers (`FILE-allan.png`), in µm with a scale.
fn plot(path: &Path, r: &StabilityRecord) -> anyhow::Result<()> {
    let (k, unit) = match r.scale_um_per_px {
        Some(s) => (s, "µm"),
        None => (1.0, "px"),
    };
    let counts: Vec<(f64, f64)> = r
        .by_count
        .iter()
        .map(|c| (c.count as f64, c.sigma_px * k))
        .collect();
    line_plot(
        path,
        "Jitter against the number of averaged markers",
        "markers averaged",
        &format!("σ ({unit})"),
        &[("σ", counts)],
        false,
    )?;
    let mut series: Vec<(String, Vec<(f64, f64)>)> = vec![(
        "average of all".to_owned(),
        r.allan.iter().map(|a| (a.tau, a.px * k)).collect(),
    )];
    for m in r.markers.iter().take(5) {
        let pts = m.allan_x.iter().zip(&m.allan_y).map(|(x, y)| {
            let rms = ((x.px.powi(2) + y.px.powi(2)) / 2.0).sqrt();
            (x.tau, k * rms)
        });
        series.push((format!("marker {}", m.id), pts.collect()));
    }
    let named: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(n, s)| (n.as_str(), s.clone()))
        .collect();
    let stem = path
        .file_stem()
        .map_or_else(|| "stability".into(), |s| s.to_string_lossy().into_owned());
    line_plot(
        &path.with_file_name(format!("{stem}-allan.png")),
        "Overlapping Allan deviation",
        &format!("τ ({})", r.tau_unit),
        &format!("σ_A ({unit})"),
        &named,
        true,
    )
}
