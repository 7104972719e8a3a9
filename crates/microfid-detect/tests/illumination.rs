//! Corners that hold under a microscope's uneven illumination and textured surfaces: the same
//! marker rendered flat and with a gradient (or texture) must give the same corners, and
//! random gradients in random directions must not pull the corners off the truth.

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use microfid_codec::Polarity as CodecPolarity;
use microfid_detect::{Detection, Detector, DetectorConfig};
use microfid_synth::MarkerTruth;
use microfid_synth::presets::{Microscope, SingleMarker};
use proptest::prelude::*;

/// Largest RMS movement of the four corners (px) that an illumination gradient or a texture
/// may cause …
const MAX_SHIFT_PX: f64 = 0.02;
/// … and the largest movement of any one corner.
const MAX_CORNER_SHIFT_PX: f64 = 0.025;

/// A 100 px marker, blur σ 1, a little noise, turned so no edge is axis-aligned.
fn marker(microscope: Microscope, polarity: CodecPolarity, rotation_deg: f64) -> SingleMarker {
    SingleMarker {
        id: 1234,
        side_px: 100.0,
        rotation_deg,
        offset_px: [0.37, -0.21],
        blur: 1.0,
        noise: 1.0,
        seed: 7,
        polarity,
        microscope,
        ..SingleMarker::default()
    }
}

/// The one detection and the truth of a rendered marker.
fn detect(spec: &SingleMarker) -> (Detection, MarkerTruth) {
    let rendered = spec.scene().unwrap().render().unwrap();
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    let found = detector.detect(&rendered.image.to_gray8());
    assert_eq!(found.len(), 1, "{spec:?}: {found:?}");
    assert_eq!(found[0].id, spec.id);
    (found[0].clone(), rendered.truth.markers[0].clone())
}

/// RMS distance between corresponding corners.
fn rms_shift(a: &[nalgebra::Point2<f64>; 4], b: &[nalgebra::Point2<f64>; 4]) -> f64 {
    (a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm_squared())
        .sum::<f64>()
        / 4.0)
        .sqrt()
}

/// Largest distance between corresponding corners.
fn max_shift(a: &[nalgebra::Point2<f64>; 4], b: &[nalgebra::Point2<f64>; 4]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max)
}

/// A gradient that changes the gain by ±10 % across a `side_px` marker in the frame of `spec`.
fn gradient_across_marker(spec: &SingleMarker, direction_deg: f64) -> Microscope {
    let (w, h) = spec.frame_size();
    // The gain changes by `gradient · Δx / W` along x: ±10 % across the marker is 0.2 over
    // `side_px`; along a direction, the frame's extent in that direction is between W and H.
    let extent = f64::from(w.max(h));
    Microscope {
        gradient: 0.2 * extent / spec.side_px,
        gradient_deg: direction_deg,
        ..Microscope::flat()
    }
}

#[test]
fn an_illumination_gradient_of_ten_percent_does_not_move_the_corners() {
    for polarity in [CodecPolarity::Bright, CodecPolarity::Dark] {
        for direction in [0.0, 35.0, 90.0, 160.0] {
            let flat = marker(Microscope::flat(), polarity, 17.0);
            let lit = SingleMarker {
                microscope: gradient_across_marker(&flat, direction),
                ..flat.clone()
            };
            let (a, truth) = detect(&flat);
            let (b, _) = detect(&lit);
            let (rms, max) = (
                rms_shift(&a.corners, &b.corners),
                max_shift(&a.corners, &b.corners),
            );
            eprintln!(
                "{polarity:?}, gradient at {direction}°: corners moved {rms:.4} px RMS, {max:.4} px at most"
            );
            assert!(
                rms < MAX_SHIFT_PX && max < MAX_CORNER_SHIFT_PX,
                "{polarity:?}, gradient at {direction}°: corners moved {rms:.4} px RMS, {max:.4} px at most"
            );
            let err = max_shift(&b.corners, &truth.corner_points());
            assert!(
                err < 0.03,
                "{polarity:?} {direction}°: corner error {err:.4} px"
            );
        }
    }
}

#[test]
fn four_percent_texture_does_not_move_the_corners() {
    for polarity in [CodecPolarity::Bright, CodecPolarity::Dark] {
        let flat = marker(Microscope::flat(), polarity, 23.0);
        let textured = SingleMarker {
            microscope: Microscope {
                ground_texture: 0.04,
                ground_texture_px: 60.0,
                metal_texture: 0.04,
                metal_texture_px: 30.0,
                ..Microscope::flat()
            },
            ..flat.clone()
        };
        let (a, _) = detect(&flat);
        let (b, truth) = detect(&textured);
        let (rms, max) = (
            rms_shift(&a.corners, &b.corners),
            max_shift(&a.corners, &b.corners),
        );
        eprintln!(
            "{polarity:?}: texture moved the corners by {rms:.4} px RMS, {max:.4} px at most"
        );
        assert!(
            rms < MAX_SHIFT_PX && max < MAX_CORNER_SHIFT_PX,
            "{polarity:?}: texture moved the corners by {rms:.4} px RMS, {max:.4} px at most"
        );
        let err = max_shift(&b.corners, &truth.corner_points());
        assert!(err < 0.03, "{polarity:?}: corner error {err:.4} px");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    /// Any gradient of up to ±10 % across the marker, in any direction, on a marker turned
    /// any way, with vignetting: the corners stay within 0.03 px of the truth.
    #[test]
    fn random_gradients_keep_corners_on_the_truth(
        strength in 0.0..1.0f64,
        direction in 0.0..360.0f64,
        rotation in 0.0..360.0f64,
        dark in any::<bool>(),
    ) {
        let polarity = if dark { CodecPolarity::Dark } else { CodecPolarity::Bright };
        let base = marker(Microscope::flat(), polarity, rotation);
        let full = gradient_across_marker(&base, direction);
        let spec = SingleMarker {
            microscope: Microscope {
                gradient: strength * full.gradient,
                vignetting: 0.12,
                ..full
            },
            ..base
        };
        let (det, truth) = detect(&spec);
        let err = max_shift(&det.corners, &truth.corner_points());
        prop_assert!(err < 0.03, "corner error {:.4} px", err);
    }
}
