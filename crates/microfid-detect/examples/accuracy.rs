//! Detection rate and corner accuracy on rendered markers, against the renderer's ground truth.
//!
//! ```sh
//! cargo run --release -p microfid-detect --example accuracy            # full tables
//! cargo run --release -p microfid-detect --example accuracy -- --quick # a fast look
//! cargo run --release -p microfid-detect --example accuracy -- --only nominal,tilt # some sections
//! cargo run --release -p microfid-detect --example accuracy -- --markers 200
//! cargo run --release -p microfid-detect --example accuracy -- --crowded-seed 17000
//! cargo run --release -p microfid-detect --example accuracy -- --only realistic --sizes 65,100
//! cargo run --release -p microfid-detect --example accuracy -- --seed-offset 1000 # hold-out
//! cargo run --release -p microfid-detect --example accuracy -- --pattern-fit      # gridfit on
//! cargo run --release -p microfid-detect --example accuracy -- --exact-mean       # ThresholdMean::Exact
//! cargo run --release -p microfid-detect --example accuracy -- --only small,clutter --min-side 8
//! ```
//!
//! Prints the markdown tables of `docs/accuracy.md`. Every condition draws random IDs,
//! in-plane rotations (0–360°), subpixel positions and (unless stated) tilts of 0–60°, with a
//! fixed seed, so the numbers are reproducible. The first section (`realistic`) renders
//! through a bright-field microscope (`Microscope::bright_field`: illumination gradient,
//! vignetting, textured silicon and gold, a defocus gradient) with each marker anywhere in its
//! frame; the sections after it are flat, ideal images.

use microfid_codec::Polarity as CodecPolarity;
use microfid_detect::{Detection, Detector, DetectorConfig, ThresholdMean};
use microfid_synth::MarkerTruth;
use microfid_synth::presets::{Clutter, ClutterKind, MultiMarker};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

mod common;
use common::{Condition, TouchingKind};

/// The detector configuration of every condition (`--pattern-fit` turns on
/// `DetectorConfig::pattern_fit`), set once in `main`.
static CONFIG: std::sync::OnceLock<DetectorConfig> = std::sync::OnceLock::new();

/// The configured detector of one worker thread.
fn new_detector() -> Detector {
    Detector::new(CONFIG.get().cloned().unwrap_or_default()).expect("the config is valid")
}

/// Added to the seed of every single-marker condition (`--seed-offset N`), for hold-out runs.
static SEED_OFFSET: std::sync::OnceLock<u64> = std::sync::OnceLock::new();

/// What one condition measured.
#[derive(Debug, Default)]
struct Stats {
    markers: usize,
    found: usize,
    wrong_id: usize,
    corner_sq: Vec<f64>,
    center_sq: Vec<f64>,
}

impl Stats {
    fn merge(mut self, other: Stats) -> Stats {
        self.markers += other.markers;
        self.found += other.found;
        self.wrong_id += other.wrong_id;
        self.corner_sq.extend(other.corner_sq);
        self.center_sq.extend(other.center_sq);
        self
    }

    fn rms(v: &[f64]) -> f64 {
        if v.is_empty() {
            f64::NAN
        } else {
            (v.iter().sum::<f64>() / v.len() as f64).sqrt()
        }
    }

    fn p99(v: &[f64]) -> f64 {
        if v.is_empty() {
            return f64::NAN;
        }
        let mut e: Vec<f64> = v.iter().map(|s| s.sqrt()).collect();
        e.sort_by(f64::total_cmp);
        e[((e.len() as f64 * 0.99).ceil() as usize).clamp(1, e.len()) - 1]
    }

    fn row(&self, label: &str) -> String {
        format!(
            "| {label} | {} | {:.2} % | {} | {:.4} | {:.4} | {:.4} |",
            self.markers,
            100.0 * self.found as f64 / self.markers.max(1) as f64,
            self.wrong_id,
            Self::rms(&self.corner_sq),
            Self::p99(&self.corner_sq),
            Self::rms(&self.center_sq),
        )
    }
}

/// A found marker with a corner farther than this (pixels) from the truth is reported on
/// stderr.
const OFF_CORNER_PX: f64 = 0.5;

/// Matches detections to the truth (same ID, nearest centre within half a side).
fn score(found: &[Detection], truths: &[&MarkerTruth], stats: &mut Stats) {
    for t in truths {
        stats.markers += 1;
        let tc = t.center_point();
        let side = (t.corner_points()[1] - t.corner_points()[0])
            .norm()
            .max(1.0);
        let near: Vec<&Detection> = found
            .iter()
            .filter(|d| (d.center - tc).norm() < 0.5 * side)
            .collect();
        if let Some(d) = near.iter().find(|d| d.id == t.id) {
            stats.found += 1;
            let tp = t.corner_points();
            for (c, t) in d.corners.iter().zip(&tp) {
                stats.corner_sq.push((c - t).norm_squared());
            }
            let worst = d
                .corners
                .iter()
                .zip(&tp)
                .map(|(c, t)| (c - t).norm())
                .fold(0.0, f64::max);
            if worst > OFF_CORNER_PX {
                // On stderr, like the wrong IDs: a corner this far off is a wrong candidate.
                eprintln!(
                    "corner off by {worst:.2} px on the ID-{} marker at ({:.1}, {:.1}), side {:.1} px",
                    t.id,
                    tc.x,
                    tc.y,
                    d.side_px()
                );
            }
            stats.center_sq.push((d.center - tc).norm_squared());
        }
        for d in near.iter().filter(|d| d.id != t.id) {
            stats.wrong_id += 1;
            // On stderr, so the tables stay clean: what the next investigation needs.
            eprintln!(
                "wrong ID {} (confidence {:.4}, side {:.1} px) on a true ID-{} marker at ({:.1}, {:.1})",
                d.id,
                d.confidence,
                d.side_px(),
                t.id,
                tc.x,
                tc.y
            );
        }
    }
}

fn run_condition(c: Condition, n: usize, seed: u64) -> Stats {
    let seed = seed + SEED_OFFSET.get().copied().unwrap_or(0);
    (0..n)
        .into_par_iter()
        .map_init(new_detector, |detector, k| {
            let spec = c.marker(seed, k);
            let mut stats = Stats::default();
            let Ok(rendered) = spec.scene().and_then(|s| s.render()) else {
                return stats;
            };
            let found = detector.detect(&rendered.image.to_gray8());
            let truths: Vec<&MarkerTruth> = rendered.truth.markers.iter().collect();
            score(&found, &truths, &mut stats);
            stats
        })
        .reduce(Stats::default, Stats::merge)
}

fn header(title: &str) {
    println!("\n### {title}\n");
    println!(
        "| condition | markers | detected | wrong IDs | corner RMS (px) | corner p99 (px) | centre RMS (px) |"
    );
    println!("|---|---|---|---|---|---|---|");
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--quick");
    // `--markers N`: markers per single-marker condition (default 400, 60 with --quick).
    let n = args
        .iter()
        .position(|a| a == "--markers")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(if quick { 60 } else { 400 });
    // `--crowded-seed S`: seed base of the crowded frames (default 7000), for hold-out runs.
    let crowded_seed: u64 = args
        .iter()
        .position(|a| a == "--crowded-seed")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(7_000);
    // `--only a,b`: run only these sections (realistic, small, touching, nominal, size, blur,
    // noise, tilt, hardest, crowded, clutter); default all.
    let only: Option<Vec<String>> = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1))
        .map(|v| v.split(',').map(str::to_string).collect());
    // `--sizes a,b`: only these marker sides (pixels) in the realistic section's size tables.
    let sizes: Option<Vec<f64>> = args
        .iter()
        .position(|a| a == "--sizes")
        .and_then(|i| args.get(i + 1))
        .map(|v| v.split(',').filter_map(|s| s.parse().ok()).collect());
    let want_size = |side: f64| sizes.as_ref().is_none_or(|s| s.contains(&side));
    let offset = args
        .iter()
        .position(|a| a == "--seed-offset")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let _ = SEED_OFFSET.set(offset);
    // `--min-side PX`: the detector's `min_side_px` (default the detector's).
    let min_side_px = args
        .iter()
        .position(|a| a == "--min-side")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(DetectorConfig::default().min_side_px);
    let config = DetectorConfig {
        min_side_px,
        pattern_fit: args.iter().any(|a| a == "--pattern-fit"),
        threshold_mean: if args.iter().any(|a| a == "--exact-mean") {
            ThresholdMean::Exact
        } else {
            ThresholdMean::Binned
        },
        ..DetectorConfig::default()
    };
    let _ = CONFIG.set(config);
    let want = |section: &str| only.as_ref().is_none_or(|o| o.iter().any(|s| s == section));
    let polarity_name = |p: CodecPolarity| {
        if p == CodecPolarity::Bright {
            "bright"
        } else {
            "dark"
        }
    };

    if want("realistic") {
        header(
            "Realistic: bright-field microscope, blur σ 1.2 (±15 % across the frame), noise σ 3, tilt 0–60°",
        );
        for side in [12.0, 14.0, 20.0, 32.0, 48.0, 65.0, 100.0, 200.0, 400.0] {
            if !want_size(side) {
                continue;
            }
            for p in [CodecPolarity::Bright, CodecPolarity::Dark] {
                let c = Condition {
                    side_px: side,
                    polarity: p,
                    ..Condition::realistic()
                };
                let label = format!("{side} px, {} border", polarity_name(p));
                println!("{}", run_condition(c, n, 11).row(&label));
            }
        }
        header("Realistic, face-on (tilt 0°), blur σ 1.2, noise σ 3");
        for side in [12.0, 14.0, 20.0, 32.0, 48.0, 65.0, 100.0, 200.0, 400.0] {
            if !want_size(side) {
                continue;
            }
            let c = Condition {
                side_px: side,
                tilt_max: 0.0,
                ..Condition::realistic()
            };
            println!("{}", run_condition(c, n, 12).row(&format!("{side} px")));
        }
        header("Realistic, 65 px, by tilt");
        for tilt in [0.0, 30.0, 45.0, 60.0]
            .into_iter()
            .filter(|_| want_size(65.0))
        {
            let c = Condition {
                tilt_max: tilt + 0.01,
                ..Condition::realistic()
            };
            println!("{}", run_condition(c, n, 13).row(&format!("{tilt}°")));
        }
    }

    if want("small") {
        header(
            "Small markers, face-on: bright-field microscope, blur σ 0.8 (±15 % across the frame), noise σ 2",
        );
        for side in [10.0, 12.0, 14.0] {
            for p in [CodecPolarity::Bright, CodecPolarity::Dark] {
                let c = Condition {
                    side_px: side,
                    polarity: p,
                    tilt_max: 0.0,
                    blur: 0.8,
                    noise: 2.0,
                    ..Condition::realistic()
                };
                let label = format!("{side} px, {} border", polarity_name(p));
                println!("{}", run_condition(c, n, 15).row(&label));
            }
        }
    }

    if want("touching") {
        header(
            "Touching a structure: bright-field microscope, blur σ 1.2, noise σ 3, tilt 0–45°, a trace or pad of the border's colour flush against one edge",
        );
        for (kind, name) in [(TouchingKind::Trace, "trace"), (TouchingKind::Pad, "pad")] {
            for side in [32.0, 65.0] {
                for p in [CodecPolarity::Bright, CodecPolarity::Dark] {
                    let c = Condition {
                        side_px: side,
                        polarity: p,
                        tilt_max: 45.0,
                        touching: Some(kind),
                        ..Condition::realistic()
                    };
                    let label = format!("{name}, {side} px, {} border", polarity_name(p));
                    println!("{}", run_condition(c, n, 14).row(&label));
                }
            }
        }
    }

    if want("nominal") {
        header("Nominal: 60 px, tilt 0–60°, blur σ 1 px, noise σ 4");
        for p in [CodecPolarity::Bright, CodecPolarity::Dark] {
            let c = Condition {
                polarity: p,
                ..Condition::nominal()
            };
            println!(
                "{}",
                run_condition(c, n, 1).row(&format!("{} border", polarity_name(p)))
            );
        }
    }

    if want("size") {
        header("Marker size (tilt 0–60°, blur 1, noise 4)");
        for side in [14.0, 20.0, 30.0, 60.0, 120.0] {
            let c = Condition {
                side_px: side,
                ..Condition::nominal()
            };
            println!("{}", run_condition(c, n, 2).row(&format!("{side} px")));
        }
        header("Marker size on the image: shortest side (tilt 0–60°, blur 1, noise 4)");
        for side in [14.0, 20.0] {
            let c = Condition {
                side_px: side,
                side_on_image: true,
                ..Condition::nominal()
            };
            println!(
                "{}",
                run_condition(c, n, 8).row(&format!("{side} px on the image"))
            );
        }
    }

    if want("blur") {
        header("Blur (60 px, tilt 0–60°, noise 4)");
        for blur in [0.5, 1.0, 1.5, 2.0] {
            let c = Condition {
                blur,
                ..Condition::nominal()
            };
            println!("{}", run_condition(c, n, 3).row(&format!("σ {blur} px")));
        }
    }

    if want("noise") {
        header("Noise (60 px, tilt 0–60°, blur 1)");
        for noise in [0.0, 2.0, 4.0, 8.0] {
            let c = Condition {
                noise,
                ..Condition::nominal()
            };
            println!("{}", run_condition(c, n, 4).row(&format!("σ {noise}")));
        }
    }

    if want("tilt") {
        header("Tilt (60 px, blur 1, noise 4)");
        for tilt in [0.0, 30.0, 45.0, 60.0] {
            // Exactly this tilt: a range of width zero is not allowed, so draw from [t, t + 0.01).
            let c = Condition {
                tilt_max: tilt + 0.01,
                ..Condition::nominal()
            };
            println!("{}", run_condition(c, n, 5).row(&format!("{tilt}°")));
        }
    }

    if want("hardest") {
        header("Hardest detection condition: 14 px, tilt 0–60°, blur 1.5, noise 8, contrast 40");
        for on_image in [false, true] {
            for p in [CodecPolarity::Bright, CodecPolarity::Dark] {
                let c = Condition {
                    side_px: 14.0,
                    blur: 1.5,
                    noise: 8.0,
                    low_contrast: true,
                    polarity: p,
                    side_on_image: on_image,
                    ..Condition::nominal()
                };
                let label = if on_image {
                    format!(
                        "{} border, 14 px shortest side on the image",
                        polarity_name(p)
                    )
                } else {
                    format!("{} border, 14 px face-on", polarity_name(p))
                };
                println!("{}", run_condition(c, 2 * n, 6).row(&label));
            }
        }
    }

    if want("crowded") {
        // Wrong IDs over many markers: crowded frames of small, random markers.
        let frames = if quick { 40 } else { 840 };
        let id_stats = (0..frames)
            .into_par_iter()
            .map_init(new_detector, |detector, k| {
                let mut rng = StdRng::seed_from_u64(crowded_seed + k as u64);
                let spec = MultiMarker {
                    count: 12,
                    ids: Some((0..12).map(|_| rng.random_range(0..=2047)).collect()),
                    side_px: [16.0, 60.0],
                    width: 800,
                    height: 600,
                    tilt_deg: rng.random_range(0.0..60.0),
                    polarity: if k % 2 == 0 {
                        CodecPolarity::Bright
                    } else {
                        CodecPolarity::Dark
                    },
                    blur: rng.random_range(0.5..1.5),
                    noise: rng.random_range(0.0..8.0),
                    textured: true,
                    seed: rng.random(),
                };
                let mut stats = Stats::default();
                let Ok(rendered) = spec.scene().and_then(|s| s.render()) else {
                    return stats;
                };
                let found = detector.detect(&rendered.image.to_gray8());
                let truths: Vec<&MarkerTruth> = rendered.truth.markers.iter().collect();
                let before = stats.wrong_id;
                score(&found, &truths, &mut stats);
                if stats.wrong_id > before {
                    eprintln!(
                        "  ^ crowded frame k = {k} (seed {})",
                        crowded_seed + k as u64
                    );
                }
                // Detections near no marker at all are wrong IDs too.
                stats.wrong_id += found
                    .iter()
                    .filter(|d| {
                        truths
                            .iter()
                            .all(|t| (t.center_point() - d.center).norm() > 0.5 * d.side_px())
                    })
                    .count();
                stats
            })
            .reduce(Stats::default, Stats::merge);
        header(
            "Crowded frames: 12 markers of 16–60 px, tilt 0–60°, blur 0.5–1.5, noise 0–8, textured, 800 × 600",
        );
        println!("{}", id_stats.row(&format!("{frames} frames")));
    }

    if want("clutter") {
        // False positives on marker-free clutter.
        let clutter_frames = if quick { 60 } else { 1000 };
        let fp: usize = (0..clutter_frames)
            .into_par_iter()
            .map_init(
                new_detector,
                |detector, k| {
                    let kind = [
                        ClutterKind::Rectangles,
                        ClutterKind::Grid,
                        ClutterKind::Noise,
                        ClutterKind::Mixed,
                    ][k % 4];
                    let spec = Clutter {
                        kind,
                        seed: 90_000 + k as u64,
                        noise: 4.0,
                        ..Clutter::default()
                    };
                    let found = spec
                        .scene()
                        .and_then(|s| s.render())
                        .map(|r| detector.detect(&r.image.to_gray8()))
                        .unwrap_or_default();
                    for d in &found {
                        // On stderr, so the tables stay clean.
                        eprintln!(
                            "false positive: clutter frame {k} ({kind:?}), ID {} (confidence {:.4}, side {:.1} px) at ({:.1}, {:.1})",
                            d.id,
                            d.confidence,
                            d.side_px(),
                            d.center.x,
                            d.center.y
                        );
                    }
                    found.len()
                },
            )
            .sum();
        println!("\n### False positives on marker-free frames\n");
        println!(
            "{fp} detections in {clutter_frames} clutter frames (rectangles, grids, texture, mixed; 640 × 480, noise 4): {:.2} per 1000 frames",
            1000.0 * fp as f64 / clutter_frames as f64
        );
    }
}
