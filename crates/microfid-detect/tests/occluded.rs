//! Markers partly hidden by an out-of-focus jaw or probe tip along one side, on rendered MEMS
//! dies (`presets::MemsDie`, see `examples/die_frames.rs` and docs/accuracy.md): they are read
//! from their visible cells (`microfid_detect::occluded`, `microfid_codec::decode_with_erasures`),
//! flagged `hidden`, with the visible corners where the marker's are and the two corners of the
//! hidden side extrapolated from the other three sides.
#![allow(clippy::unwrap_used)] // Tests may unwrap.

use microfid_detect::{Detection, Detector, DetectorConfig};
use microfid_synth::presets::{DieFrame, MemsDie, Situation};

/// Visible corners of a hidden-side detection lie this close to the truth, pixels (they
/// measure 0.01–0.05 px on these frames).
const VISIBLE_CORNER_PX: f64 = 0.15;
/// Extrapolated corners lie this close, pixels (they measure 0.1–0.8 px on these frames).
const EXTRAPOLATED_CORNER_PX: f64 = 1.5;

/// Frame `k` of the die example (`examples/die_frames.rs`) and what the detector finds on it.
fn die_frame(k: u64) -> (DieFrame, Vec<Detection>) {
    let spec = MemsDie::numbered(k);
    let frame = spec.render().unwrap();
    let found = Detector::new(DetectorConfig::default())
        .unwrap()
        .detect(&frame.image.to_gray8());
    (frame, found)
}

/// Renders frame `k` of the die example and returns, for every occluded marker found there,
/// its ID; checks every detection on an occluded marker on the way.
fn hidden_found(k: u64) -> Vec<u16> {
    let (frame, found) = die_frame(k);
    let mut ids = Vec::new();
    for (truth, die) in frame.truth.markers.iter().zip(&frame.die.markers) {
        if die.situation != Situation::Occluded {
            continue;
        }
        let corners = truth.corner_points();
        let side = (corners[1] - corners[0]).norm();
        let center = truth.center_point();
        for d in found
            .iter()
            .filter(|d| (d.center - center).norm() < 0.5 * side)
        {
            assert_eq!(
                d.id, truth.id,
                "frame {k}: a wrong ID on an occluded marker"
            );
            let hidden = d
                .hidden
                .unwrap_or_else(|| panic!("frame {k}: marker {} not flagged hidden", d.id));
            let s = usize::from(hidden.side);
            for (i, (c, t)) in d.corners.iter().zip(&corners).enumerate() {
                let limit = if i == s || i == (s + 1) % 4 {
                    EXTRAPOLATED_CORNER_PX
                } else {
                    VISIBLE_CORNER_PX
                };
                let e = (c - t).norm();
                assert!(
                    e < limit,
                    "frame {k}: marker {} corner {i} off by {e:.3} px",
                    d.id
                );
            }
            ids.push(d.id);
        }
    }
    ids
}

#[test]
fn markers_partly_hidden_along_a_side_are_read_from_their_visible_cells() {
    // Frame 7 (1280 × 960): markers of 54.5 and 45.6 px with 9 % and 16 % of the square
    // hidden; frame 20 (1024 × 768): one of 77.1 px with 14 % hidden.
    let mut seven = hidden_found(7);
    seven.sort_unstable();
    assert_eq!(seven, [1227, 1916]);
    assert_eq!(hidden_found(20), [21]);
}

#[test]
fn a_small_marker_read_whole_past_a_thin_occluder_is_flagged_hidden() {
    // Frame 62: a 23.6 px marker (cells under the occluded path's 5 px) with 6 % of its square
    // under a jaw still decodes from the squeezed rectangle left of it. Its corners are the
    // rectangle's, squared up on the cut side: 0.7 px (fitted) and 1.6 px (extrapolated) off,
    // so it must say that a side is hidden.
    let (frame, found) = die_frame(62);
    let marker = frame
        .die
        .markers
        .iter()
        .find(|m| m.id == 1508)
        .expect("frame 62 has marker 1508");
    assert_eq!(marker.situation, Situation::Occluded);
    let d = found
        .iter()
        .find(|d| d.id == 1508)
        .expect("marker 1508 found");
    let hidden = d.hidden.expect("marker 1508 flagged hidden");
    assert_eq!(hidden.cells, 0, "read whole: no cell left to the code");
}
