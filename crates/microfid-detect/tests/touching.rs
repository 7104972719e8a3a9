//! Markers with a trace or pad of the border's colour flush against one edge (gold touching a
//! gold marker, a trench along a dark one): their outline is not a quadrilateral, and they
//! must still be found, with the right ID and corners, through the bright-field microscope.
//! A pad wider than the marker hides that edge altogether; the inner edge of the border
//! places it.
#![allow(clippy::unwrap_used)] // Tests may unwrap.

use microfid_codec::Polarity;
use microfid_detect::{Detector, DetectorConfig};
use microfid_synth::presets::{SingleMarker, Touching};
use rand::{Rng, SeedableRng, rngs::StdRng};

/// Marker `k`: 40–90 px, tilt 0–30°, blur 1, noise 3, both printings, on a random edge a trace
/// 0.15–0.5 sides wide or (`pad`) a pad 1.2–1.8 sides wide.
fn spec(rng: &mut StdRng, k: usize, pad: bool) -> SingleMarker {
    let (width, slack) = if pad {
        (rng.random_range(1.2..1.8), 0.1)
    } else {
        let w = rng.random_range(0.15..0.5);
        (w, 0.5 - w / 2.0)
    };
    SingleMarker {
        id: rng.random_range(0..=2047),
        side_px: rng.random_range(40.0..90.0),
        rotation_deg: rng.random_range(0.0..360.0),
        tilt_deg: rng.random_range(0.0..30.0),
        offset_px: [rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5)],
        blur: 1.0,
        noise: 3.0,
        seed: k as u64,
        polarity: if k.is_multiple_of(2) {
            Polarity::Bright
        } else {
            Polarity::Dark
        },
        touching: Some(Touching {
            edge: rng.random_range(0..4),
            width,
            length: rng.random_range(0.3..0.9),
            offset: rng.random_range(-slack..=slack),
        }),
        ..SingleMarker::default()
    }
}

/// Per marker: `Some(largest corner error, px)` when its ID was found, and any other ID; with
/// the touching candidates on, checks the touched side of each found marker that reports one,
/// and counts them.
fn run(config: DetectorConfig, pad: bool) -> (Vec<Option<f64>>, Vec<String>, usize) {
    let mut rng = StdRng::seed_from_u64(21);
    let config_touching = config.touching_candidates;
    let mut detector = Detector::new(config).unwrap();
    let (mut errors, mut wrong, mut reported) = (Vec::new(), Vec::new(), 0);
    for k in 0..24 {
        let spec = spec(&mut rng, k, pad);
        let rendered = spec.scene().unwrap().render().unwrap();
        let truth = &rendered.truth.markers[0];
        let found = detector.detect(&rendered.image.to_gray8());
        for d in found.iter().filter(|d| d.id != spec.id) {
            wrong.push(format!("marker #{k} (ID {}) read as ID {}", spec.id, d.id));
        }
        errors.push(found.iter().find(|d| d.id == spec.id).map(|d| {
            // The detection says which side is touched, and how it was fitted.
            let touched = spec.touching.unwrap();
            // (A thin trace can leave a quadrilateral outline: found as a free marker.)
            if let Some(t) = d.touching.filter(|_| config_touching) {
                reported += 1;
                assert_eq!(t.side, touched.edge, "marker #{k}: {t:?}");
                assert!(t.covered > 0.0 && t.covered <= 1.0, "marker #{k}: {t:?}");
                assert_eq!(
                    t.placed_by_inner_edge,
                    t.covered >= 0.5,
                    "marker #{k}: {t:?}"
                );
                if pad {
                    assert!(t.placed_by_inner_edge, "marker #{k}: {t:?}");
                }
            }
            let t = truth.corner_points();
            (0..4)
                .map(|i| (d.corners[i] - t[i]).norm())
                .fold(0.0, f64::max)
        }));
    }
    (errors, wrong, reported)
}

#[test]
fn markers_touching_a_trace_are_found_with_their_corners() {
    let (errors, wrong, reported) = run(DetectorConfig::default(), false);
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    let found: Vec<f64> = errors.iter().flatten().copied().collect();
    // 23 of 24 when this test was written (worst corners 0.017–0.108 px, median 0.041).
    assert!(found.len() >= 21, "found {} of 24: {errors:?}", found.len());
    // Every one reported its side when this test was written.
    assert!(
        reported + 2 >= found.len(),
        "{reported} of {} report the side",
        found.len()
    );
    eprintln!(
        "traces: {reported} of {} reporting the touched side",
        found.len()
    );
    corners_within(&found, 0.1, 0.3);
}

/// Asserts that the median of the found markers' worst-corner errors (px) is under `median`
/// and every one under `worst`.
fn corners_within(found: &[f64], median: f64, worst: f64) {
    let mut sorted = found.to_vec();
    sorted.sort_by(f64::total_cmp);
    eprintln!(
        "found {} of 24, worst-corner errors {sorted:.3?}",
        sorted.len()
    );
    let m = sorted[sorted.len() / 2];
    assert!(
        m < median,
        "median worst-corner error {m:.3} px: {sorted:?}"
    );
    assert!(
        sorted.iter().all(|&e| e < worst),
        "a corner off by more than {worst} px: {sorted:?}"
    );
}

#[test]
fn without_touching_candidates_the_same_markers_are_missed() {
    let (errors, wrong, _) = run(
        DetectorConfig {
            touching_candidates: false,
            ..DetectorConfig::default()
        },
        false,
    );
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    let found = errors.iter().flatten().count();
    eprintln!("without touching candidates: found {found} of 24");
    assert!(
        found <= 2,
        "found {found} of 24 without touching candidates (0 when written)"
    );
}

#[test]
fn markers_against_a_pad_are_placed_by_their_cell_boundaries() {
    let (errors, wrong, reported) = run(DetectorConfig::default(), true);
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    let found: Vec<f64> = errors.iter().flatten().copied().collect();
    // 19 of 24 when this test was written (worst corners 0.027–0.111 px): a side whose
    // cell boundaries are found over less than 2.4 cells is not placed, and the other misses
    // fail the placement's first round or the decoding (docs/accuracy.md). What is reported
    // must be right.
    assert!(found.len() >= 17, "found {} of 24: {errors:?}", found.len());
    assert_eq!(
        reported,
        found.len(),
        "every pad-placed marker reports its side"
    );
    corners_within(&found, 0.15, 0.5);
}
