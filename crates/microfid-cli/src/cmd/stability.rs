//! `microfid stability`: the jitter test of the paper's section 4.3 on a static sequence.
//!
//! For every marker the standard deviation of its centre over time; the standard deviation of
//! the centre averaged over 1, 2, …, N markers (the paper's Fig. 9); and the overlapping Allan
//! deviation against averaging time. Pixels always; physical units when a scale is known
//! (`--scale-um-per-px`, or the mean B–C distance on the image against `--reference-distance`).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use microfid_track::jitter::{MOVING_SIGMA_PX, MOVING_SIGMA_RATIO};
use microfid_track::{Scale, StabilityRecord};
use nalgebra::Point2;

use super::displacement::{FrameArgs, size_warnings};
use microfid_units::{Length, Unit};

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
            distance_um: d.in_unit(Unit::Micrometre),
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
        let mut out = crate::stdout::buffered();
        write!(out, "{record}")?;
        out.flush()?;
    }
    if let Some(p) = &args.plot {
        crate::images::warn_without_font();
        microfid_viz::stability_plots(p, &record).context("--plot")?;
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
