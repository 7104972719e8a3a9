//! The per-frame detection budget on its worst case: wall time of single-threaded detection
//! on fields of marker-like squares (`square_field_frame`) next to the small-marker frame,
//! with the default budget and optional others.
//!
//! ```sh
//! cargo run --release -p microfid-benches --example adversarial            # default budget
//! cargo run --release -p microfid-benches --example adversarial -- 512,48 100000,100000
//! ```
//!
//! Each argument is `MAX_REFINED,MAX_PATTERN_FITS`; the median of 5 runs per frame is printed
//! with the markers found and the candidates the budget skipped.

use std::error::Error;
use std::time::Instant;

use microfid_benches::{small_marker_frame, square_field_frame};
use microfid_detect::{Detector, DetectorConfig};

fn main() -> Result<(), Box<dyn Error>> {
    let mut budgets: Vec<(usize, usize)> = Vec::new();
    for a in std::env::args().skip(1) {
        let (r, f) = a
            .split_once(',')
            .ok_or("expected MAX_REFINED,MAX_PATTERN_FITS")?;
        budgets.push((r.parse()?, f.parse()?));
    }
    if budgets.is_empty() {
        budgets.push((
            DetectorConfig::DEFAULT_MAX_REFINED,
            DetectorConfig::DEFAULT_MAX_PATTERN_FITS,
        ));
    }
    let frames = [
        ("squares 800x600", square_field_frame(800, 600, 7)),
        ("squares 1600x1200", square_field_frame(1600, 1200, 7)),
        ("small 800x600/12", small_marker_frame()?),
    ];
    for (refined, fits) in budgets {
        let mut detector = Detector::new(DetectorConfig {
            parallel: false,
            max_refined_per_frame: refined,
            max_pattern_fits_per_frame: fits,
            ..DetectorConfig::default()
        })?;
        for (name, img) in &frames {
            let mut times = Vec::new();
            let mut found = 0;
            for _ in 0..5 {
                let t = Instant::now();
                found = detector.detect(img).len();
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
            times.sort_by(f64::total_cmp);
            let s = detector.stats();
            println!(
                "budget {refined:>6},{fits:<6} {name:<18} {:>9.2} ms  markers {found:>3}  quads {:>5}  refined {:>5}  skipped {:>5}  (threshold {:.1}, contours {:.1}, decode {:.1} ms, last run)",
                times[2],
                s.quads,
                s.refined,
                s.budget_skipped,
                s.threshold_time.as_secs_f64() * 1e3,
                s.contour_time.as_secs_f64() * 1e3,
                s.decode_time.as_secs_f64() * 1e3
            );
        }
    }
    Ok(())
}
