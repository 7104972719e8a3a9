//! Where the detector's time goes: per-stage wall time on the detection bench's frames.
//!
//! ```sh
//! cargo run --release -p microfid-benches --example stage_times             # 30 runs a frame
//! cargo run --release -p microfid-benches --example stage_times -- 100      # more runs
//! cargo run --release -p microfid-benches --example stage_times -- 30 --no-smoothing
//! ```
//!
//! Runs the default detector single-threaded (`parallel = false`; with `--no-smoothing`,
//! `Smoothing::None` instead of the automatic smoothing) on every frame of `benches/detect.rs`
//! (the same pixels, the small-marker frame last) and prints, per frame, the median over the runs of the
//! [`FrameStats`] stage times — threshold (smoothing and the local mean), contours (both
//! masks, made row by row into the tracers with the default binned mean, their tracing,
//! simplification and quad checks), decode (the border check, corner
//! refinement and decoding of every candidate) — the candidate counts, whether the frame
//! was smoothed, and its estimated noise σ (`microfid_threshold::noise_sigma`, grey levels). These are wall
//! times of one run each, so a busy machine inflates them; the criterion bench's CPU-time
//! medians are the numbers to quote for the whole detection.

use std::error::Error;
use std::time::Duration;

use image::GrayImage;
use microfid_benches::{DETECT_FRAMES, detect_frame, small_marker_frame};
use microfid_detect::{Detector, DetectorConfig, FrameStats, Smoothing};
use microfid_threshold::noise_sigma;

/// Median of a set of durations, in milliseconds.
fn median_ms(mut v: Vec<Duration>) -> f64 {
    v.sort();
    v.get(v.len() / 2)
        .map_or(f64::NAN, |d| d.as_secs_f64() * 1e3)
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let no_smoothing = args.iter().any(|a| a == "--no-smoothing");
    let runs: usize = match args.iter().find(|a| !a.starts_with("--")) {
        Some(a) => a.parse().map_err(|e| format!("runs {a:?}: {e}"))?,
        None => 30,
    };
    if runs == 0 {
        return Err("runs must be at least 1".into());
    }
    let mut detector = Detector::new(DetectorConfig {
        parallel: false,
        smoothing: if no_smoothing {
            Smoothing::None
        } else {
            Smoothing::default()
        },
        ..DetectorConfig::default()
    })?;
    println!(
        "{:>13} | {:>9} {:>9} {:>9} {:>9} | {:>8} {:>5} {:>7} {:>7} {:>6} {:>5} {:>8} {:>7}",
        "frame",
        "threshold",
        "contours",
        "decode",
        "total",
        "contours",
        "quads",
        "refined",
        "decoded",
        "nested",
        "found",
        "smoothed",
        "noise σ"
    );
    let mut frames: Vec<(String, GrayImage)> = Vec::new();
    for (name, width, height, count) in DETECT_FRAMES {
        frames.push((name.to_string(), detect_frame(width, height, count)?.0));
    }
    frames.push(("small 800x600".to_string(), small_marker_frame()?));
    for (name, img) in &frames {
        let mut stats: Vec<FrameStats> = Vec::with_capacity(runs);
        let mut found = 0;
        for _ in 0..runs {
            found = detector.detect(img).len();
            stats.push(detector.stats());
        }
        let pick = |f: fn(&FrameStats) -> Duration| median_ms(stats.iter().map(f).collect());
        let last = stats.last().copied().unwrap_or_default();
        println!(
            "{name:>13} | {:>6.2} ms {:>6.2} ms {:>6.2} ms {:>6.2} ms | {:>8} {:>5} {:>7} {:>7} {:>6} {:>5} {:>8} {:>7.2}",
            pick(|s| s.threshold_time),
            pick(|s| s.contour_time),
            pick(|s| s.decode_time),
            pick(|s| s.threshold_time + s.contour_time + s.decode_time),
            last.contours,
            last.quads,
            last.refined,
            last.decoded,
            last.nested_searches,
            found,
            last.smoothed,
            noise_sigma(img).unwrap_or(f64::NAN),
        );
    }
    Ok(())
}
