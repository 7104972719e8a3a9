//! Regression test on rendered MEMS dies (`presets::MemsDie`, see `examples/die_frames.rs` and
//! docs/accuracy.md): every free marker is found with its corners, gold on silicon and dark on
//! a gold pad (nested in the pad's outline: `microfid_detect::nested`), and nothing is read
//! anywhere else — not on the lookalike grids and chessboards, not on the structures.

use microfid_codec::Polarity;
use microfid_detect::{Detector, DetectorConfig};
use microfid_synth::presets::{MemsDie, Situation};

/// Smallest dark marker (on a gold pad) the test requires to be found, pixels.
const DARK_MIN_SIDE_PX: f64 = 20.0;

/// Renders frame `seed` of `width × height` with markers of `side_px` and checks it; returns
/// the number of free markers it found of each printing (bright, dark).
fn check_frame(width: u32, height: u32, seed: u64, side_px: [f64; 2]) -> [usize; 2] {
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
    let mut free = [0; 2];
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
        // Dark markers on pads are searched from 18 px (`nested::NESTED_MIN_CELL_PX`).
        let dark = die.polarity == Polarity::Dark;
        if die.situation == Situation::Free && !(dark && die.side_px < DARK_MIN_SIDE_PX) {
            free[usize::from(dark)] += 1;
            let d = near.first().map(|&i| &found[i]).unwrap_or_else(|| {
                panic!(
                    "seed {seed}: free {:?} marker {} of {:.1} px not found",
                    die.polarity, truth.id, die.side_px
                )
            });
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
    free
}

#[test]
fn free_markers_are_found_and_nothing_else_is_read() {
    // The example's first frames: markers of 16–80 px.
    let sides = MemsDie::default().side_px;
    let frames = [
        check_frame(1024, 768, 50_000, sides),
        check_frame(1280, 960, 50_001, sides),
        // Small markers and lookalikes (9–20 px), down to the default `min_side_px`.
        check_frame(1024, 768, 50_002, [9.0, 20.0]),
        // A dark 5 × 5 grid of 30 px on a pad (cells of 4.9 px as a 6 × 6 candidate) that
        // read as a marker before the coarser-grid check covered cells of 3–5 px.
        check_frame(1280, 960, 50_027, sides),
    ];
    let [bright, dark] = frames.iter().fold([0, 0], |[b, d], f| [b + f[0], d + f[1]]);
    assert!(
        bright >= 3 && dark >= 3,
        "only {bright} gold and {dark} dark free markers in the frames"
    );
}

/// The touching dark markers found on frame `k` of the die example (1024 × 768 for even `k`),
/// each checked for its corners.
fn touching_dark_found(k: u64) -> Vec<u16> {
    let spec = MemsDie::numbered(k);
    let frame = spec.render().expect("the die renders");
    let found = Detector::new(DetectorConfig::default())
        .expect("default config")
        .detect(&frame.image.to_gray8());
    let mut ids = Vec::new();
    for (truth, die) in frame.truth.markers.iter().zip(&frame.die.markers) {
        if die.situation != Situation::Touching || die.polarity != Polarity::Dark {
            continue;
        }
        let corners = truth.corner_points();
        for d in found.iter().filter(|d| d.id == truth.id) {
            for (c, t) in d.corners.iter().zip(&corners) {
                assert!(
                    (c - t).norm() < 0.1,
                    "frame {k}: marker {} corner {c} vs {t}",
                    truth.id
                );
            }
            ids.push(d.id);
        }
    }
    ids
}

#[test]
fn dark_markers_with_a_trench_across_their_pad_are_read_from_the_pads_outline() {
    // The trench joins the marker to the silicon round the pad, so its outline is a pocket of
    // the pad's (`outline::OutlineQuads::pockets`). Frame 0: a 73.6 px marker; frame 186: a
    // 76.6 px one whose first run of sides took a free side for the open one (read with a
    // corner 7.5 px off before `misplaced_open_side`).
    assert_eq!(touching_dark_found(0), [1724]);
    assert_eq!(touching_dark_found(186), [703]);
}
