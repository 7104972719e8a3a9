//! Regression test on rendered MEMS dies (`presets::MemsDie`, see `examples/die_frames.rs` and
//! docs/accuracy.md): every free gold marker is found with its corners, and nothing is read
//! anywhere else — not on the lookalike grids and chessboards, not on the structures.

use microfid_codec::Polarity;
use microfid_detect::{Detector, DetectorConfig};
use microfid_synth::presets::{MemsDie, Situation};

/// Renders frame `seed` of `width × height` with markers of `side_px` and checks it; returns
/// the number of free gold markers it found.
fn check_frame(width: u32, height: u32, seed: u64, side_px: [f64; 2]) -> usize {
    let spec = MemsDie {
        width,
        height,
        seed,
        side_px,
        ..MemsDie::default()
    };
    let frame = spec.render().expect("the die renders");
    let mut detector = Detector::new(DetectorConfig::default()).expect("default config");
    let found = detector.detect(&frame.image.to_gray8());
    let mut explained = vec![false; found.len()];
    let mut free_bright = 0;
    for (truth, die) in frame.truth.markers.iter().zip(&frame.die.markers) {
        let corners = truth.corner_points();
        let center = truth.center_point();
        let side = (corners[1] - corners[0]).norm();
        let near: Vec<usize> = (0..found.len())
            .filter(|&i| (found[i].center - center).norm() < 0.5 * side)
            .collect();
        for &i in &near {
            assert_eq!(
                found[i].id, truth.id,
                "seed {seed}: a wrong ID on the {:?} marker {}",
                die.situation, truth.id
            );
            explained[i] = true;
        }
        if die.situation == Situation::Free && die.polarity == Polarity::Bright {
            free_bright += 1;
            let d = near
                .first()
                .map(|&i| &found[i])
                .unwrap_or_else(|| panic!("seed {seed}: free marker {} not found", truth.id));
            for (c, t) in d.corners.iter().zip(&corners) {
                assert!(
                    (c - t).norm() < 0.3,
                    "seed {seed}: marker {} corner {c} vs {t}",
                    truth.id
                );
            }
        }
    }
    if let Some((d, _)) = found.iter().zip(&explained).find(|(_, e)| !**e) {
        panic!(
            "seed {seed}: ID {} read on no marker at ({:.1}, {:.1}), side {:.1} px",
            d.id,
            d.center.x,
            d.center.y,
            d.side_px()
        );
    }
    free_bright
}

#[test]
fn free_markers_are_found_and_nothing_else_is_read() {
    // The example's first frames: markers of 16–80 px.
    let sides = MemsDie::default().side_px;
    let mut free = check_frame(1024, 768, 50_000, sides);
    free += check_frame(1280, 960, 50_001, sides);
    // Small markers and lookalikes (9–20 px), down to the default `min_side_px`.
    free += check_frame(1024, 768, 50_002, [9.0, 20.0]);
    assert!(
        free >= 3,
        "only {free} free gold markers in the three frames"
    );
}
