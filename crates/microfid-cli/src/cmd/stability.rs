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

use anyhow::bail;
use microfid_track::jitter::frame_interval;
use microfid_track::{AllanPoint, analyze_jitter};
use serde_json::json;

use super::displacement::{FrameArgs, line_plot, size_warnings};
use crate::units::Length;

/// Options of `microfid stability`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub frames: FrameArgs,
    /// Known scale on the sample, µm per pixel.
    #[arg(long, value_name = "S", conflicts_with = "reference")]
    pub scale_um_per_px: Option<f64>,
    /// Two markers B,C at a known distance that give the scale.
    #[arg(long, value_name = "B,C", requires = "reference_distance")]
    pub reference: Option<String>,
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
    if args
        .scale_um_per_px
        .is_some_and(|s| !(s.is_finite() && s > 0.0))
    {
        bail!("--scale-um-per-px must be positive");
    }
    let reference = match &args.reference {
        Some(r) => {
            let (b, c) = r
                .split_once(',')
                .ok_or_else(|| anyhow::anyhow!("--reference: expected B,C"))?;
            let id = |t: &str| {
                super::displacement::parse_id(t).map_err(|e| anyhow::anyhow!("--reference: {e}"))
            };
            let (b, c) = (id(b)?, id(c)?);
            if b == c {
                bail!("--reference needs two different IDs");
            }
            Some((b, c))
        }
        None => None,
    };
    let inputs = args.frames.inputs()?;
    let outcomes = args.frames.track(&inputs)?;
    size_warnings(&outcomes);
    let mut failed = false;
    let mut frames: Vec<BTreeMap<u16, _>> = Vec::new();
    let mut times = Vec::new();
    let mut bc_px = Vec::new();
    for o in &outcomes {
        match &o.result {
            Ok(t) => {
                let f: BTreeMap<u16, _> = t.detections.iter().map(|d| (d.id, d.center)).collect();
                if let Some((b, c)) = reference
                    && let (Some(pb), Some(pc)) = (f.get(&b), f.get(&c))
                {
                    bc_px.push((pc - pb).norm());
                }
                frames.push(f);
                times.push(o.time);
            }
            Err(e) => {
                failed = true;
                eprintln!("microfid: error: {}: {e}", o.name);
            }
        }
    }
    let scale = match (args.scale_um_per_px, reference, args.reference_distance) {
        (Some(s), _, _) => Some(s),
        (None, Some((b, c)), Some(d)) => {
            let mean = bc_px.iter().sum::<f64>() / bc_px.len().max(1) as f64;
            if bc_px.is_empty() || mean < 1.0 {
                bail!("reference markers {b} and {c} never seen apart: no scale");
            }
            Some(d.in_unit(crate::units::LengthUnit::Micrometre) / mean)
        }
        _ => None,
    };
    if frames.iter().all(BTreeMap::is_empty) {
        // Exit 1 below: a run that saw no marker measured nothing.
        eprintln!("microfid: error: no marker seen in any frame");
        failed = true;
    }
    let tau0 = frame_interval(&times);
    let report = analyze_jitter(&frames, tau0.unwrap_or(1.0));
    let tau_unit = if tau0.is_some() { "s" } else { "frames" };
    let moving = report.moving_markers();
    if !moving.is_empty() {
        let ids: Vec<String> = moving.iter().map(u16::to_string).collect();
        eprintln!(
            "microfid: warning: marker(s) {} moved during the sequence (σ over {} px, or {}× the \
             median σ): their σ and every average including them measure the motion, not the \
             jitter; `stability` is for static markers",
            ids.join(", "),
            microfid_track::jitter::MOVING_SIGMA_PX,
            microfid_track::jitter::MOVING_SIGMA_RATIO
        );
    }
    let um = |px: f64| scale.map(|s| s * px);
    let allan_json = |a: &[AllanPoint]| -> Vec<serde_json::Value> {
        a.iter()
            .map(|p| json!({"tau": p.tau, "m": p.m, "px": p.deviation, "um": um(p.deviation)}))
            .collect()
    };
    if args.json {
        let markers: Vec<_> = report
            .markers
            .iter()
            .map(|m| {
                let s = &m.spread;
                json!({"id": m.id, "samples": s.samples, "mean_px": s.mean,
                    "sigma_x_px": s.sigma_x, "sigma_y_px": s.sigma_y, "sigma_px": s.sigma,
                    "sigma_um": um(s.sigma), "allan_x": allan_json(&m.allan_x), "allan_y": allan_json(&m.allan_y)})
            })
            .collect();
        let counts: Vec<_> = report
            .by_count
            .iter()
            .map(|c| {
                json!({"count": c.count, "subsets": c.subsets, "sigma_px": c.sigma,
                "sigma_min_px": c.sigma_min, "sigma_max_px": c.sigma_max, "sigma_um": um(c.sigma)})
            })
            .collect();
        let line = json!({"frames": report.frames, "tau0": report.tau0, "tau_unit": tau_unit,
            "scale_um_per_px": scale, "moving_ids": moving, "markers": markers, "by_count": counts,
            "allan": allan_json(&report.allan_all)});
        outln!("{line}");
    } else {
        let mut out = crate::stdout::buffered();
        let f = |px: f64| match um(px) {
            Some(u) => format!("{px:.4} px = {:.1} nm", u * 1e3),
            None => format!("{px:.4} px"),
        };
        writeln!(
            out,
            "{} frames, τ0 = {} {tau_unit}",
            report.frames, report.tau0
        )?;
        if let Some(s) = scale {
            writeln!(out, "scale {s:.5} µm/px")?;
        }
        writeln!(
            out,
            "per marker (σ = per-axis RMS standard deviation of the centre):"
        )?;
        for m in &report.markers {
            let s = &m.spread;
            writeln!(
                out,
                "  id {:>4}: σ {} (σx {:.4}, σy {:.4} px), {} frames",
                m.id,
                f(s.sigma),
                s.sigma_x,
                s.sigma_y,
                s.samples
            )?;
        }
        writeln!(out, "position averaged over k markers:")?;
        for c in &report.by_count {
            writeln!(
                out,
                "  k = {}: σ {} ({} subsets, {:.4}–{:.4} px)",
                c.count,
                f(c.sigma),
                c.subsets,
                c.sigma_min,
                c.sigma_max
            )?;
        }
        writeln!(out, "Allan deviation of the all-marker average:")?;
        for a in &report.allan_all {
            writeln!(out, "  τ = {:>10.4} {tau_unit}: {}", a.tau, f(a.deviation))?;
        }
        out.flush()?;
    }
    if let Some(p) = &args.plot {
        let (k, unit) = match scale {
            Some(s) => (s, "µm"),
            None => (1.0, "px"),
        };
        let counts: Vec<(f64, f64)> = report
            .by_count
            .iter()
            .map(|c| (c.count as f64, c.sigma * k))
            .collect();
        line_plot(
            p,
            "Jitter against the number of averaged markers",
            "markers averaged",
            &format!("σ ({unit})"),
            &[("σ", counts)],
            false,
        )?;
        let mut series: Vec<(String, Vec<(f64, f64)>)> = vec![(
            "average of all".to_owned(),
            report
                .allan_all
                .iter()
                .map(|a| (a.tau, a.deviation * k))
                .collect(),
        )];
        for m in report.markers.iter().take(5) {
            let pts = m.allan_x.iter().zip(&m.allan_y).map(|(x, y)| {
                (
                    x.tau,
                    k * ((x.deviation.powi(2) + y.deviation.powi(2)) / 2.0).sqrt(),
                )
            });
            series.push((format!("marker {}", m.id), pts.collect()));
        }
        let named: Vec<(&str, Vec<(f64, f64)>)> = series
            .iter()
            .map(|(n, s)| (n.as_str(), s.clone()))
            .collect();
        let stem = p
            .file_stem()
            .map_or_else(|| "stability".into(), |s| s.to_string_lossy().into_owned());
        let allan = p.with_file_name(format!("{stem}-allan.png"));
        line_plot(
            &allan,
            "Overlapping Allan deviation",
            &format!("τ ({tau_unit})"),
            &format!("σ_A ({unit})"),
            &named,
            true,
        )?;
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
