//! Where the detector's time goes: per-stage wall time on the detection bench's frames.
//!
//! ```sh
//! cargo run --release -p microfid-benches --example stage_times             # 30 runs a frame
//! cargo run --release -p microfid-benches --example stage_times -- 100      # more runs
//! ```
//!
//! Runs the default detector single-threaded (`parallel = false`) on every frame of
//! `benches/detect.rs` (the same pixels) and prints, per frame, the median over the runs of the
//! [`FrameStats`] stage times — threshold (smoothing, local mean, both masks), contours
//! (tracing, simplification, quad checks of both masks), decode (the border check, corner
//! refinement and decoding of every candidate) — and the candidate counts. These are wall
//! times of one run each, so a busy machine inflates them; the criterion bench's CPU-time
//! medians are the numbers to quote for the whole detection.

use std::error::Error;
use std::time::Duration;

use microfid_benches::{DETECT_FRAMES, detect_frame};
use microfid_detect::{Detector, DetectorConfig, FrameStats};

/// Median of a set of durations, in milliseconds.
fn median_ms(mut v: Vec<Duration>) -> f64 {
    v.sort();
    v.get(v.len() / 2)
        .map_or(f64::NAN, |d| d.as_secs_f64() * 1e3)
}

fn main() -> Result<(), Box<dyn Error>> {
    let runs: usize = match std::env::args().nth(1) {
        Some(a) => a.parse().map_err(|e| format!("runs {a:?}: {e}"))?,
        None => 30,
    };
    if runs == 0 {
        return Err("runs must be at least 1".into());
    }
    let mut detector = Detector::new(DetectorConfig {
        parallel: false,
        ..DetectorConfig::default()
    })?;
    println!(
        "{:>13} | {:>9} {:>9} {:>9} {:>9} | {:>8} {:>5} {:>7} {:>7} {:>5}",
        "frame",
        "threshold",
        "contours",
        "decode",
        "total",
        "contours",
        "quads",
        "refined",
        "decoded",
        "found"
    );
    for (name, width, height, count) in DETECT_FRAMES {
        let (img, _) = detect_frame(width, height, count)?;
        let mut stats: Vec<FrameStats> = Vec::with_capacity(runs);
        let mut found = 0;
        for _ in 0..runs {
            found = detector.detect(&img).len();
            stats.push(detector.stats());
        }
        let pick = |f: fn(&FrameStats) -> Duration| median_ms(stats.iter().map(f).collect());
        let last = stats.last().copied().unwrap_or_default();
        println!(
            "{name:>13} | {:>6.2} ms {:>6.2} ms {:>6.2} ms {:>6.2} ms | {:>8} {:>5} {:>7} {:>7} {:>5}",
            pick(|s| s.threshold_time),
            pick(|s| s.contour_time),
            pick(|s| s.decode_time),
            pick(|s| s.threshold_time + s.contour_time + s.decode_time),
            last.contours,
            last.quads,
            last.refined,
            last.decoded,
            found,
        );
    }
    Ok(())
}
