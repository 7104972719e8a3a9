//! Detection on rendered MEMS dies (`microfid_synth::presets::MemsDie`): markers that stand
//! free, touch a structure or are partly hidden by an occluder, among pads, traces, springs,
//! comb drives, perforated plates, dust, scratches and lookalike grids, through a bright-field
//! microscope. Prints the markdown table of `docs/accuracy.md`'s die section.
//!
//! ```sh
//! cargo run --release -p microfid-detect --example die_frames                  # 40 frames
//! cargo run --release -p microfid-detect --example die_frames -- --frames 100 --min-side 12
//! cargo run --release -p microfid-detect --example die_frames -- --sides 8,20  # small markers
//! cargo run --release -p microfid-detect --example die_frames -- --save /tmp/die.png  # first frame
//! cargo run --release -p microfid-detect --example die_frames -- --misses  # list the missed
//! cargo run --release -p microfid-detect --example die_frames -- --first 7 --frames 1
//! ```
//!
//! Frames alternate 1024 × 768 and 1280 × 960, seeds 50 000 + k, the preset's defaults
//! otherwise (12 markers of 16–80 px, half of each printing; die tilt ≤ 8°, blur σ 0.8,
//! noise σ 2). A marker counts as found when a detection of its ID lies within half a side of
//! its centre. Every other detection is a false positive: a wrong ID on a marker, a reading of
//! a lookalike grid or chessboard, or one on nothing; all of them are printed on stderr, as is
//! every found marker with a fitted corner more than 0.5 px off and every marker read as
//! hidden that no occluder hides.

use microfid_codec::Polarity;
use microfid_detect::{Detection, Detector, DetectorConfig};
use microfid_synth::presets::{DieMarker, MemsDie, Situation};
use rayon::prelude::*;

/// Counts and corner errors of one class of markers: the squared errors of the corners that
/// were fitted, and of those extrapolated on a side an occluder hides (`Detection::hidden`).
#[derive(Debug, Default, Clone)]
struct Row {
    markers: usize,
    found: usize,
    corner_sq: Vec<f64>,
    extrapolated_sq: Vec<f64>,
}

/// Root mean of squared errors, four decimals ("–" for none).
fn rms(sq: &[f64]) -> String {
    if sq.is_empty() {
        "–".to_string()
    } else {
        format!("{:.4}", (sq.iter().sum::<f64>() / sq.len() as f64).sqrt())
    }
}

impl Row {
    fn add(&mut self, other: &Row) {
        self.markers += other.markers;
        self.found += other.found;
        self.corner_sq.extend(&other.corner_sq);
        self.extrapolated_sq.extend(&other.extrapolated_sq);
    }

    fn line(&self, label: &str) -> String {
        let extrapolated = if self.extrapolated_sq.is_empty() {
            "–".to_string()
        } else {
            format!(
                "{} ({} corners)",
                rms(&self.extrapolated_sq),
                self.extrapolated_sq.len()
            )
        };
        format!(
            "| {label} | {} | {:.2} % | {} | {extrapolated} |",
            self.markers,
            100.0 * self.found as f64 / self.markers.max(1) as f64,
            rms(&self.corner_sq),
        )
    }
}

/// The classes of the table: situation (hidden split at 25 %) × printing.
const CLASSES: [&str; 4] = ["free", "touching", "hidden < 25 %", "hidden ≥ 25 %"];

/// What one frame measured: rows per class and printing, false positives of each kind.
#[derive(Debug, Default, Clone)]
struct Tally {
    rows: [[Row; 2]; 4],
    wrong_id: usize,
    on_lookalike: usize,
    on_nothing: usize,
}

impl Tally {
    fn merge(mut self, other: Tally) -> Tally {
        for (a, b) in self.rows.iter_mut().zip(&other.rows) {
            for (x, y) in a.iter_mut().zip(b) {
                x.add(y);
            }
        }
        self.wrong_id += other.wrong_id;
        self.on_lookalike += other.on_lookalike;
        self.on_nothing += other.on_nothing;
        self
    }
}

fn arg<T: std::str::FromStr>(args: &[String], name: &str) -> Option<T> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
}

/// A found marker with a fitted corner farther than this from the truth is printed on
/// stderr, pixels.
const FAR_CORNER_PX: f64 = 0.5;
/// The preset's marker sides on the image, pixels (`--sides A,B`; default the preset's).
static SIDES: std::sync::OnceLock<[f64; 2]> = std::sync::OnceLock::new();
/// Whether every missed marker is printed on stderr (`--misses`).
static MISSES: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

fn frame_spec(k: usize) -> MemsDie {
    let numbered = MemsDie::numbered(k as u64);
    MemsDie {
        side_px: SIDES.get().copied().unwrap_or(numbered.side_px),
        ..numbered
    }
}

/// `"the Touching Dark ID-7 marker of 40.0 px at (x, y)"`: marker `die` centred on `centre`.
fn described(die: &DieMarker, centre: nalgebra::Point2<f64>) -> String {
    format!(
        "the {:?} {:?} ID-{} marker of {:.1} px at ({:.1}, {:.1})",
        die.situation, die.polarity, die.id, die.side_px, centre.x, centre.y
    )
}

/// How a detection was read, when not from a whole outline: `", touching side k"` or
/// `", side k hidden (n cells)"`.
fn how_read(d: &Detection) -> String {
    match (d.touching, d.hidden) {
        (_, Some(h)) => format!(", side {} hidden ({} cells)", h.side, h.cells),
        (Some(t), None) => format!(", touching side {}", t.side),
        (None, None) => String::new(),
    }
}

fn measure(k: usize, detector: &mut Detector) -> Tally {
    let mut tally = Tally::default();
    let Ok(frame) = frame_spec(k).render() else {
        eprintln!("frame {k}: the preset did not render");
        return tally;
    };
    let found: Vec<Detection> = detector.detect(&frame.image.to_gray8());
    let mut used = vec![false; found.len()];
    for (truth, die) in frame.truth.markers.iter().zip(&frame.die.markers) {
        let class = match die.situation {
            Situation::Free => 0,
            Situation::Touching => 1,
            Situation::Occluded if die.hidden < 0.25 => 2,
            Situation::Occluded => 3,
        };
        let printing = usize::from(die.polarity == Polarity::Dark);
        let row = &mut tally.rows[class][printing];
        row.markers += 1;
        let found_before = row.found;
        let tc = truth.center_point();
        let corners = truth.corner_points();
        let side = (corners[1] - corners[0]).norm().max(1.0);
        for (i, d) in found.iter().enumerate() {
            if (d.center - tc).norm() >= 0.5 * side {
                continue;
            }
            used[i] = true;
            if d.id == truth.id {
                row.found += 1;
                // The two corners on a side an occluder hides are extrapolated.
                let hidden_side = d.hidden.map(|h| usize::from(h.side));
                let mut worst: f64 = 0.0;
                for (i, (c, t)) in d.corners.iter().zip(&corners).enumerate() {
                    let extrapolated = hidden_side.is_some_and(|s| i == s || i == (s + 1) % 4);
                    let sq = (c - t).norm_squared();
                    if extrapolated {
                        row.extrapolated_sq.push(sq);
                    } else {
                        row.corner_sq.push(sq);
                        worst = worst.max(sq.sqrt());
                    }
                }
                if d.hidden.is_some() && die.situation != Situation::Occluded {
                    eprintln!(
                        "frame {k}: {} read as hidden{}",
                        described(die, tc),
                        how_read(d)
                    );
                }
                if worst > FAR_CORNER_PX {
                    eprintln!(
                        "frame {k}: {} found{} with a fitted corner {worst:.2} px off (hidden {:.2})",
                        described(die, tc),
                        how_read(d),
                        die.hidden
                    );
                }
            } else {
                tally.wrong_id += 1;
                eprintln!(
                    "frame {k}: wrong ID {} (confidence {:.3}{}) on the {:?} ID-{} marker at ({:.1}, {:.1})",
                    d.id,
                    d.confidence,
                    how_read(d),
                    die.situation,
                    truth.id,
                    tc.x,
                    tc.y
                );
            }
        }
        if row.found == found_before && MISSES.load(std::sync::atomic::Ordering::Relaxed) {
            eprintln!(
                "frame {k}: missed {} (touched edge {:?}, hidden {:.2})",
                described(die, tc),
                die.touching,
                die.hidden
            );
        }
    }
    for (d, _) in found.iter().zip(&used).filter(|(_, u)| !**u) {
        let lookalike = frame.die.lookalikes.iter().find(|l| {
            let c = nalgebra::Point2::new(l.center[0], l.center[1]);
            let side = ((l.corners[1][0] - l.corners[0][0])
                .hypot(l.corners[1][1] - l.corners[0][1]))
            .max(1.0);
            (d.center - c).norm() < 0.75 * side
        });
        match lookalike {
            Some(l) => {
                tally.on_lookalike += 1;
                eprintln!(
                    "frame {k}: ID {} (confidence {:.3}, side {:.1} px{}) read on a {:?} lookalike at ({:.1}, {:.1})",
                    d.id,
                    d.confidence,
                    d.side_px(),
                    how_read(d),
                    l.kind,
                    d.center.x,
                    d.center.y
                );
            }
            None => {
                tally.on_nothing += 1;
                eprintln!(
                    "frame {k}: ID {} (confidence {:.3}, side {:.1} px{}) on nothing at ({:.1}, {:.1})",
                    d.id,
                    d.confidence,
                    d.side_px(),
                    how_read(d),
                    d.center.x,
                    d.center.y
                );
            }
        }
    }
    tally
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize = arg(&args, "--frames").unwrap_or(40);
    let config = DetectorConfig {
        min_side_px: arg(&args, "--min-side").unwrap_or(DetectorConfig::default().min_side_px),
        ..DetectorConfig::default()
    };
    if let Some(sides) = arg::<String>(&args, "--sides") {
        let v: Vec<f64> = sides.split(',').filter_map(|s| s.parse().ok()).collect();
        if let [a, b] = v[..] {
            let _ = SIDES.set([a, b]);
        }
    }
    MISSES.store(
        args.iter().any(|a| a == "--misses"),
        std::sync::atomic::Ordering::Relaxed,
    );
    let first: usize = arg(&args, "--first").unwrap_or(0);
    if let Some(path) = arg::<String>(&args, "--save") {
        frame_spec(first).render()?.image.to_gray8().save(&path)?;
        eprintln!("frame {first} saved to {path}");
    }
    let tally = (first..first + frames)
        .into_par_iter()
        .map_init(
            || Detector::new(config.clone()).expect("the config is valid"),
            |detector, k| measure(k, detector),
        )
        .reduce(Tally::default, Tally::merge);
    let [lo, hi] = frame_spec(0).side_px;
    println!(
        "\n### MEMS die frames: {frames} frames (1024 × 768 and 1280 × 960), markers of {lo}–{hi} px, die tilt ≤ 8°, blur σ 0.8, noise σ 2, bright-field\n"
    );
    println!("| markers | count | detected | corner RMS (px) | extrapolated corner RMS (px) |");
    println!("|---|---|---|---|---|");
    for (class, rows) in CLASSES.iter().zip(&tally.rows) {
        for (printing, row) in ["bright", "dark"].iter().zip(rows) {
            println!("{}", row.line(&format!("{class}, {printing} border")));
        }
    }
    let markers: usize = tally.rows.iter().flatten().map(|r| r.markers).sum();
    println!(
        "\nFalse positives over {frames} frames ({markers} markers): {} wrong IDs on markers, {} readings of lookalikes, {} detections on nothing.",
        tally.wrong_id, tally.on_lookalike, tally.on_nothing
    );
    Ok(())
}
