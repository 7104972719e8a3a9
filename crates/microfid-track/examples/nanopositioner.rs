//! Accuracy of the displacement sensor and jitter of static markers, on rendered sequences of
//! the paper's nanopositioner (`microfid_synth::presets::Nanopositioner`, 0.74 µm/px,
//! 1600 × 1200 px, B–C 244.29 µm, A moving 17.731 µm) measured against the renderer's ground
//! truth. The numbers in `docs/tracking.md` come from this program:
//!
//! ```text
//! cargo run --release -p microfid-track --example nanopositioner -- displacement [FRAMES] [NOISE] [BLUR] [TILT_DEG] [similarity|affine] [triangle|static]
//! cargo run --release -p microfid-track --example nanopositioner -- jitter [FRAMES] [NOISE] [BLUR]
//! cargo run --release -p microfid-track --example nanopositioner -- sweep [FRAMES]
//! cargo run --release -p microfid-track --example nanopositioner -- count [FRAMES] [MARKERS]
//! ```
//!
//! `--pattern-fit` anywhere on the line detects with `DetectorConfig::pattern_fit` (corners
//! refit to every edge of the decoded pattern; about 30 ms of CPU per marker).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use image::GrayImage;
use microfid_detect::{Detection, Detector, DetectorConfig};
use microfid_synth::presets::{MultiMarker, Nanopositioner, Waveform, frame_seed};
use microfid_track::{
    DisplacementConfig, DisplacementSensor, PlaneModel, Summary, Tracker, TrackerConfig,
    analyze_jitter,
};
use nalgebra::Point2;
use rayon::prelude::*;

type Error = Box<dyn std::error::Error + Send + Sync>;

fn arg<T: std::str::FromStr>(args: &[String], i: usize, default: T) -> T {
    args.get(i).and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// Whether `--pattern-fit` was given.
static PATTERN_FIT: AtomicBool = AtomicBool::new(false);

/// The detector's configuration: the default, with the pattern fit if asked for.
fn detector_config() -> DetectorConfig {
    DetectorConfig {
        pattern_fit: PATTERN_FIT.load(Ordering::Relaxed),
        ..DetectorConfig::default()
    }
}

/// Renders the frames of a preset in parallel.
fn render(p: &Nanopositioner, frames: usize) -> Result<Vec<GrayImage>, Error> {
    (0..frames)
        .into_par_iter()
        .map(|i| Ok(p.frame(i)?.render_image()?.to_gray8()))
        .collect()
}

/// Tracks frames in order with one windowed tracker.
fn track(images: &[GrayImage]) -> Result<Vec<Vec<Detection>>, Error> {
    let detector = Detector::new(detector_config())?;
    let mut tracker = Tracker::new(detector, TrackerConfig::default())?;
    let start = Instant::now();
    let mut full = 0;
    let out: Vec<Vec<Detection>> = images
        .iter()
        .map(|im| {
            let t = tracker.process(im);
            full += usize::from(t.full_search);
            t.detections
        })
        .collect();
    let dt = start.elapsed().as_secs_f64();
    eprintln!(
        "tracked {} frames in {:.2} s ({:.1} fps, {full} whole-frame searches)",
        images.len(),
        dt,
        images.len() as f64 / dt
    );
    Ok(out)
}

fn displacement(args: &[String]) -> Result<(), Error> {
    let frames = arg(args, 2, 40usize);
    let waveform = match args.get(7).map(String::as_str) {
        Some("static") => Waveform::Static,
        _ => Waveform::Triangle,
    };
    let p = Nanopositioner {
        noise: arg(args, 3, 3.0),
        blur: arg(args, 4, 1.0),
        tilt_deg: arg(args, 5, 0.0),
        waveform,
        ..Nanopositioner::default()
    };
    let model = match args.get(6).map(String::as_str) {
        Some("affine") => PlaneModel::Affine,
        _ => PlaneModel::Similarity,
    };
    let [a, b, c] = p.ids;
    let images = render(&p, frames)?;
    let dets = track(&images)?;
    let mut cfg = DisplacementConfig::new(b, c, a, p.reference_distance_um);
    cfg.model = model;
    let mut sensor = DisplacementSensor::new(cfg)?;
    let (mut meas, mut truth, mut errs, mut scales) = (vec![], vec![], vec![], vec![]);
    for (i, d) in dets.iter().enumerate() {
        let s = sensor.measure(i, d)?;
        if let Some(v) = s.displacement {
            let t = p.displacement(i) - p.displacement(0);
            meas.push(v);
            truth.push(t);
            errs.push(v - t);
        }
        scales.extend(s.scale);
    }
    let m = Summary::of(&meas);
    let t = Summary::of(&truth);
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
    let max = errs.iter().fold(0.0f64, |a, e| a.max(e.abs()));
    let (mr, tr) = (m.range.unwrap_or(0.0), t.range.unwrap_or(1.0));
    println!(
        "nanopositioner: {} frames measured of {frames}, noise σ {} blur σ {} tilt {}°, {model:?}, {:?}",
        meas.len(),
        p.noise,
        p.blur,
        p.tilt_deg,
        p.waveform
    );
    println!(
        "  motion (range): measured {mr:.4} µm, true {tr:.4} µm, error {:.4} µm = {:.4} % of the motion",
        mr - tr,
        100.0 * (mr - tr).abs() / tr
    );
    println!(
        "  per-frame error: RMS {:.2} nm, max {:.2} nm ({:.4} % / {:.4} % of the motion)",
        rms * 1e3,
        max * 1e3,
        100.0 * rms / tr,
        100.0 * max / tr
    );
    // The gain error: the least-squares slope of measured against true displacement, minus 1
    // (robust to the noise that inflates a max − min range).
    let (mt, mm) = (
        truth.iter().sum::<f64>() / truth.len().max(1) as f64,
        meas.iter().sum::<f64>() / meas.len().max(1) as f64,
    );
    let sxy: f64 = truth
        .iter()
        .zip(&meas)
        .map(|(t, v)| (t - mt) * (v - mm))
        .sum();
    let sxx: f64 = truth.iter().map(|t| (t - mt) * (t - mt)).sum();
    if sxx > 0.0 {
        let slope = sxy / sxx;
        println!(
            "  gain (slope measured/true): {slope:.6} → motion error {:.4} % ({:.2} nm over {tr:.3} µm)",
            100.0 * (slope - 1.0),
            (slope - 1.0) * tr * 1e3
        );
    }
    let es = Summary::of(&errs);
    println!(
        "  error std over frames (the sensor's jitter): {:.2} nm; measured displacement std {:.2} nm",
        es.std.unwrap_or(f64::NAN) * 1e3,
        m.std.unwrap_or(f64::NAN) * 1e3
    );
    let sc = Summary::of(&scales);
    println!(
        "  scale: mean {:.6} µm/px (true {:.6} at the plane), std {:.2e}",
        scales.iter().sum::<f64>() / scales.len().max(1) as f64,
        p.um_per_px,
        sc.std.unwrap_or(0.0)
    );
    Ok(())
}

/// Centres per frame from detections.
fn centres(dets: &[Vec<Detection>]) -> Vec<BTreeMap<u16, Point2<f64>>> {
    dets.iter()
        .map(|f| f.iter().map(|d| (d.id, d.center)).collect())
        .collect()
}

fn jitter_once(frames: usize, noise: f64, blur: f64) -> Result<(), Error> {
    let p = Nanopositioner {
        waveform: Waveform::Static,
        noise,
        blur,
        ..Nanopositioner::default()
    };
    let images = render(&p, frames)?;
    let dets = track(&images)?;
    let r = analyze_jitter(&centres(&dets), 1.0);
    let k = p.um_per_px * 1e3; // nm per px
    print!("noise σ {noise:>4} blur σ {blur:>4}: per marker");
    for m in &r.markers {
        print!(
            " {}: {:.1} nm ({}/{frames})",
            m.id,
            m.spread.sigma * k,
            m.spread.samples
        );
    }
    print!(" | averaged over");
    for c in &r.by_count {
        print!(" {}: {:.1} nm", c.count, c.sigma * k);
    }
    println!();
    Ok(())
}

fn count(args: &[String]) -> Result<(), Error> {
    let frames = arg(args, 2, 60usize);
    let n = arg(args, 3, 6usize);
    let mm = MultiMarker {
        count: n,
        side_px: [60.0, 70.0],
        width: 1600,
        height: 1200,
        noise: 3.0,
        blur: 1.0,
        seed: 3,
        ..MultiMarker::default()
    };
    let base = mm.scene()?;
    let images: Vec<GrayImage> = (0..frames)
        .into_par_iter()
        .map(|i| {
            let mut s = base.clone();
            s.sensor.seed = frame_seed(mm.seed, i);
            Ok(s.render_image()?.to_gray8())
        })
        .collect::<Result<_, Error>>()?;
    let dets = track(&images)?;
    let r = analyze_jitter(&centres(&dets), 1.0);
    println!(
        "{n} static markers 60-70 px, noise σ 3, blur σ 1, {frames} frames (px; ×740 for nm at 0.74 µm/px):"
    );
    for c in &r.by_count {
        println!(
            "  {} marker(s): σ {:.4} px ({:.1} nm at 0.74 µm/px), subsets {}, range {:.4}-{:.4}",
            c.count,
            c.sigma,
            c.sigma * 740.0,
            c.subsets,
            c.sigma_min,
            c.sigma_max
        );
    }
    println!("  Allan deviation of the all-marker average (τ in frames):");
    for a in &r.allan_all {
        println!("    τ = {:>4}: {:.4} px", a.tau, a.deviation);
    }
    Ok(())
}

fn main() -> Result<(), Error> {
    let mut args: Vec<String> = std::env::args().collect();
    let before = args.len();
    args.retain(|a| a != "--pattern-fit");
    PATTERN_FIT.store(args.len() != before, Ordering::Relaxed);
    match args.get(1).map(String::as_str) {
        Some("jitter") => jitter_once(arg(&args, 2, 40), arg(&args, 3, 3.0), arg(&args, 4, 1.0)),
        Some("sweep") => {
            let frames = arg(&args, 2, 30);
            for (noise, blur) in [
                (0.0, 1.0),
                (1.0, 1.0),
                (3.0, 1.0),
                (6.0, 1.0),
                (10.0, 1.0),
                (3.0, 0.5),
                (3.0, 2.0),
            ] {
                jitter_once(frames, noise, blur)?;
            }
            Ok(())
        }
        Some("count") => count(&args),
        _ => displacement(&args),
    }
}
