//! The pattern fit (`microfid_detect::gridfit`, `DetectorConfig::pattern_fit`): corners of
//! decoded markers refit to every edge of their cell pattern. An illumination gradient must
//! not move them, and on steeply tilted markers (where the edge model's right-angled corner
//! model is biased) they must come out on the truth.

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use microfid_codec::Polarity as CodecPolarity;
use microfid_detect::{Detection, Detector, DetectorConfig};
use microfid_synth::MarkerTruth;
use microfid_synth::presets::{Microscope, SingleMarker};

/// The one detection and the truth of a rendered marker, with or without the pattern fit.
fn detect(spec: &SingleMarker, pattern_fit: bool) -> (Detection, MarkerTruth) {
    let rendered = spec.scene().unwrap().render().unwrap();
    let config = DetectorConfig {
        pattern_fit,
        ..DetectorConfig::default()
    };
    let found = Detector::new(config)
        .unwrap()
        .detect(&rendered.image.to_gray8());
    assert_eq!(found.len(), 1, "{spec:?}: {found:?}");
    assert_eq!(found[0].id, spec.id);
    (found[0].clone(), rendered.truth.markers[0].clone())
}

/// Largest distance between corresponding corners.
fn max_shift(a: &[nalgebra::Point2<f64>; 4], b: &[nalgebra::Point2<f64>; 4]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max)
}

/// RMS distance between corresponding corners.
fn rms_shift(a: &[nalgebra::Point2<f64>; 4], b: &[nalgebra::Point2<f64>; 4]) -> f64 {
    let sum: f64 = a.iter().zip(b).map(|(p, q)| (p - q).norm_squared()).sum();
    (sum / 4.0).sqrt()
}

#[test]
fn a_ten_percent_gradient_across_a_tilted_100_px_marker_moves_no_corner_by_0_02_px() {
    for (polarity, direction) in [(CodecPolarity::Bright, 35.0), (CodecPolarity::Dark, 160.0)] {
        let flat = SingleMarker {
            id: 1234,
            side_px: 100.0,
            tilt_deg: 30.0,
            rotation_deg: 17.0,
            offset_px: [0.37, -0.21],
            blur: 1.0,
            noise: 1.0,
            seed: 7,
            polarity,
            microscope: Microscope::flat(),
            ..SingleMarker::default()
        };
        let (w, h) = flat.frame_size();
        // ±10 % across the marker: the gain changes by `gradient · Δ / extent`.
        let graded = SingleMarker {
            microscope: Microscope {
                gradient: 0.2 * f64::from(w.max(h)) / flat.side_px,
                gradient_deg: direction,
                ..Microscope::flat()
            },
            ..flat
        };
        let (a, _) = detect(&flat, true);
        let (b, _) = detect(&graded, true);
        let shift = max_shift(&a.corners, &b.corners);
        assert!(shift < 0.02, "{polarity:?}, {direction}°: {shift:.4} px");
    }
}

#[test]
fn noise_free_markers_tilted_60_degrees_come_out_on_the_truth_with_and_without_the_pattern_fit() {
    for (k, rotation) in [(0u16, 10.0), (1, 52.0)] {
        let spec = SingleMarker {
            id: 321 + 700 * k,
            side_px: 65.0,
            tilt_deg: 60.0,
            rotation_deg: rotation,
            offset_px: [0.3, 0.6],
            blur: 1.2,
            noise: 0.0,
            seed: u64::from(k),
            microscope: Microscope::flat(),
            ..SingleMarker::default()
        };
        let (fit, truth) = detect(&spec, true);
        let (edges, _) = detect(&spec, false);
        let t = truth.corner_points();
        let with_fit = rms_shift(&fit.corners, &t);
        let without = rms_shift(&edges.corners, &t);
        eprintln!("rotation {rotation}°: pattern fit {with_fit:.4} px, edge model {without:.4} px");
        // Measured (`-- --nocapture` prints them): 0.002–0.004 px with the pattern fit, 0.003–0.007 px with the edge model
        // (its corners as exact wedges, its ring within half the foreshortened border; with
        // products of CDFs and one inner reach for all edges it was 0.03–0.05 px).
        assert!(
            with_fit < 0.012,
            "rotation {rotation}°: {with_fit:.4} px (edge model {without:.4} px)"
        );
        assert!(
            without < 0.012,
            "rotation {rotation}°: edge model {without:.4} px"
        );
    }
}
