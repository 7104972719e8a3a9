//! Detection on rendered scenes, checked against the renderer's ground truth.

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use microfid_codec::Polarity as CodecPolarity;
use microfid_detect::{Detector, DetectorConfig, Polarity};
use microfid_synth::Scene;
use microfid_synth::presets::SingleMarker;

fn max_corner_error(det: &microfid_detect::Detection, truth: &microfid_synth::MarkerTruth) -> f64 {
    let t = truth.corner_points();
    (0..4)
        .map(|i| (det.corners[i] - t[i]).norm())
        .fold(0.0, f64::max)
}

#[test]
fn finds_single_markers_of_every_rotation_and_both_polarities() {
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    for (k, rotation) in [0.0, 90.0, 180.0, 270.0, 33.0].into_iter().enumerate() {
        for polarity in [CodecPolarity::Bright, CodecPolarity::Dark] {
            let id = [2u16, 20, 1000, 2047, 0][k];
            let scene = SingleMarker {
                id,
                side_px: 60.0,
                rotation_deg: rotation,
                blur: 1.0,
                noise: 2.0,
                seed: k as u64,
                polarity,
                microscope: microfid_synth::presets::Microscope::flat(),
                ..SingleMarker::default()
            }
            .scene()
            .unwrap();
            let rendered = scene.render().unwrap();
            let image = rendered.image.to_gray8();
            let found = detector.detect(&image);
            assert_eq!(
                found.len(),
                1,
                "id {id} rot {rotation} {polarity:?}: {found:?} {:?}",
                detector.stats()
            );
            let det = &found[0];
            let truth = rendered.truth.marker(id).unwrap();
            assert_eq!(det.id, id);
            assert_eq!(
                det.rotation, truth.rotation,
                "id {id} rot {rotation} {polarity:?}"
            );
            let expected = match polarity {
                CodecPolarity::Bright => Polarity::Bright,
                CodecPolarity::Dark => Polarity::Dark,
            };
            assert_eq!(det.polarity, expected);
            let err = max_corner_error(det, truth);
            assert!(err < 0.1, "id {id} rot {rotation}: corner error {err}");
            assert!((det.center - truth.center_point()).norm() < 0.1);
        }
    }
}

#[test]
fn finds_tilted_small_markers() {
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    for (side, tilt) in [(16.0, 0.0), (20.0, 45.0), (40.0, 60.0)] {
        let scene = Scene::single_marker(77, side, tilt, 10.0, 0.8, 2.0, 1).unwrap();
        let rendered = scene.render().unwrap();
        let found = detector.detect(&rendered.image.to_gray8());
        assert_eq!(
            found.len(),
            1,
            "side {side} tilt {tilt}: {:?}",
            detector.stats()
        );
        assert_eq!(found[0].id, 77);
        let err = max_corner_error(&found[0], rendered.truth.marker(77).unwrap());
        assert!(err < 0.25, "side {side} tilt {tilt}: corner error {err}");
    }
}

/// Regression bound for small, blurred, low-contrast markers, read by the codeword matcher:
/// shortest side 14 px on the image, tilt 0–50°, blur σ 1.5, noise σ 4, contrast 40, both
/// polarities, 24 fixed markers. Measured 23 of 24 when written (the `decode_bound` example
/// has the large runs: 89 % of such markers at tilts to 60°); fails if the reading regresses
/// or if any ID is wrong.
#[test]
fn detects_small_blurred_low_contrast_markers() {
    let specs = (0..24u32).map(|k| {
        let tilt_deg = f64::from(k % 6) * 10.0;
        SingleMarker {
            id: ((k * 577 + 3) % 2048) as u16,
            side_px: 14.0 / tilt_deg.to_radians().cos(),
            tilt_deg,
            rotation_deg: f64::from(k) * 41.0,
            offset_px: [f64::from(k % 5) * 0.29, f64::from(k % 3) * -0.37],
            blur: 1.5,
            noise: 4.0,
            seed: 500 + u64::from(k),
            polarity: alternating_polarity(k),
            levels: microfid_synth::Levels::low_contrast(),
            microscope: microfid_synth::presets::Microscope::flat(),
            ..SingleMarker::default()
        }
    });
    let (found, wrong, total) = count_found(specs);
    println!("14 px on the image, blur 1.5, contrast 40: {found} of {total} found, {wrong} wrong");
    assert_eq!(wrong, 0);
    assert!(
        found >= 19,
        "only {found} of {total} small blurred markers found"
    );
}

/// Bright border for even `k`, dark for odd.
fn alternating_polarity(k: u32) -> CodecPolarity {
    if k.is_multiple_of(2) {
        CodecPolarity::Bright
    } else {
        CodecPolarity::Dark
    }
}

/// Renders every spec, detects it with one default detector and returns (markers found with
/// their true ID, detections with another ID, markers).
fn count_found(specs: impl Iterator<Item = SingleMarker>) -> (usize, usize, usize) {
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    let (mut found, mut wrong, mut total) = (0, 0, 0);
    for spec in specs {
        let rendered = spec.scene().and_then(|s| s.render()).unwrap();
        let detections = detector.detect(&rendered.image.to_gray8());
        total += 1;
        found += usize::from(detections.iter().any(|d| d.id == spec.id));
        wrong += detections.iter().filter(|d| d.id != spec.id).count();
    }
    (found, wrong, total)
}

/// Regression bound for small markers: 14 px, tilt 0–30° (so every side stays ≥ 12 px on the
/// image), blur σ 1, noise σ 4, both polarities, 48 fixed markers. Measured 48 of 48 when
/// written (docs/accuracy.md has the large runs); fails if small-marker detection regresses
/// or if any ID is wrong.
#[test]
fn detects_small_markers_up_to_30_degrees() {
    let specs = (0..48u32).map(|k| SingleMarker {
        id: ((k * 389 + 11) % 2048) as u16,
        side_px: 14.0,
        tilt_deg: f64::from(k % 7) * 5.0,
        rotation_deg: f64::from(k) * 37.0,
        offset_px: [f64::from(k % 5) * 0.23, f64::from(k % 3) * -0.31],
        blur: 1.0,
        noise: 4.0,
        seed: u64::from(k),
        polarity: alternating_polarity(k),
        microscope: microfid_synth::presets::Microscope::flat(),
        ..SingleMarker::default()
    });
    let (found, wrong, total) = count_found(specs);
    println!("14 px, tilt 0-30: {found} of {total} found, {wrong} wrong");
    assert_eq!(wrong, 0);
    assert!(found >= 46, "only {found} of {total} small markers found");
}

/// Regression bound for strongly tilted, blurred small markers at full contrast: shortest
/// side 14 px on the image, tilt 40–60°, blur σ 1.5, noise σ 4, both polarities, 24 fixed
/// markers. There the pattern model's own error (the separable blur under tilt) makes the
/// excess of unambiguous matches exceed the fixed limit, which `MAX_EXCESS_PER_GAP` allows
/// for: 23 of 24 found when written, 18 without that rule.
#[test]
fn detects_strongly_tilted_blurred_small_markers() {
    let specs = (0..24u32).map(|k| {
        let tilt_deg = 40.0 + f64::from(k % 5) * 5.0;
        SingleMarker {
            id: ((k * 811 + 5) % 2048) as u16,
            side_px: 14.0 / tilt_deg.to_radians().cos(),
            tilt_deg,
            rotation_deg: f64::from(k) * 47.0,
            offset_px: [f64::from(k % 4) * 0.31, f64::from(k % 3) * -0.27],
            blur: 1.5,
            noise: 4.0,
            seed: 900 + u64::from(k),
            polarity: alternating_polarity(k),
            microscope: microfid_synth::presets::Microscope::flat(),
            ..SingleMarker::default()
        }
    });
    let (found, wrong, total) = count_found(specs);
    println!("14 px on the image, tilt 40-60, blur 1.5: {found} of {total} found, {wrong} wrong");
    assert_eq!(wrong, 0);
    assert!(
        found >= 22,
        "only {found} of {total} tilted blurred markers found"
    );
}

/// Regression bound for noisy low-contrast markers, which need the automatic smoothing to
/// become quad candidates: shortest side 20 px on the image, tilt 0–60°, blur σ 1.5, noise
/// σ 8, contrast 40, both polarities, 24 fixed markers: 23 of 24 found when written, 21
/// without smoothing. Checks that these frames are smoothed.
#[test]
fn detects_noisy_low_contrast_markers_with_automatic_smoothing() {
    let specs = (0..24u32).map(|k| {
        let tilt_deg = f64::from(k % 7) * 9.0;
        SingleMarker {
            id: ((k * 1013 + 17) % 2048) as u16,
            side_px: 20.0 / tilt_deg.to_radians().cos(),
            tilt_deg,
            rotation_deg: f64::from(k) * 53.0,
            offset_px: [f64::from(k % 5) * -0.21, f64::from(k % 4) * 0.33],
            blur: 1.5,
            noise: 8.0,
            seed: 1300 + u64::from(k),
            polarity: alternating_polarity(k),
            levels: microfid_synth::Levels::low_contrast(),
            microscope: microfid_synth::presets::Microscope::flat(),
            ..SingleMarker::default()
        }
    });
    let (found, wrong, total) = count_found(specs.clone());
    println!(
        "20 px on the image, blur 1.5, noise 8, contrast 40: {found} of {total} found, {wrong} wrong"
    );
    assert_eq!(wrong, 0);
    assert!(
        found >= 22,
        "only {found} of {total} noisy low-contrast markers found"
    );
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    for spec in specs.take(3) {
        let rendered = spec.scene().and_then(|s| s.render()).unwrap();
        detector.detect(&rendered.image.to_gray8());
        assert!(
            detector.stats().smoothed,
            "a noise σ 8 frame was not smoothed"
        );
    }
}

/// Automatic smoothing leaves quiet frames alone.
#[test]
fn automatic_smoothing_skips_quiet_frames() {
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    for noise in [0.0, 1.0, 2.0] {
        let spec = SingleMarker {
            noise,
            microscope: microfid_synth::presets::Microscope::flat(),
            ..SingleMarker::default()
        };
        let rendered = spec.scene().and_then(|s| s.render()).unwrap();
        let found = detector.detect(&rendered.image.to_gray8());
        assert_eq!(found.len(), 1, "noise {noise}");
        assert!(
            !detector.stats().smoothed,
            "a noise σ {noise} frame was smoothed"
        );
    }
}

#[test]
fn the_binned_and_the_exact_threshold_mean_find_the_same_markers() {
    use microfid_detect::ThresholdMean;
    use microfid_synth::presets::{Microscope, MultiMarker};
    for (seed, side_px) in [(3_u64, [14.0, 30.0]), (4, [30.0, 90.0])] {
        let mut scene = MultiMarker {
            count: 10,
            side_px,
            width: 640,
            height: 480,
            tilt_deg: 40.0,
            noise: 3.0,
            seed,
            ..MultiMarker::default()
        }
        .scene()
        .unwrap();
        // Bright-field illumination (gradient, vignetting, defocus gradient) over the
        // preset's silicon and gold textures; the plane shows about 1 px per µm.
        Microscope::bright_field().apply(&mut scene, 1.0, true);
        let image = scene.render().unwrap().image.to_gray8();
        let detect = |threshold_mean, parallel| {
            let config = DetectorConfig {
                threshold_mean,
                parallel,
                ..DetectorConfig::default()
            };
            Detector::new(config).unwrap().detect(&image)
        };
        let exact = detect(ThresholdMean::Exact, false);
        assert!(exact.len() >= 8, "seed {seed}: {} found", exact.len());
        for parallel in [false, true] {
            let binned = detect(ThresholdMean::Binned, parallel);
            let ids = |d: &[microfid_detect::Detection]| d.iter().map(|m| m.id).collect::<Vec<_>>();
            assert_eq!(ids(&binned), ids(&exact), "seed {seed}");
            // The candidates' traced corners differ where the masks do; the refined corners
            // are the same fit's optimum, reached from another start.
            for (b, e) in binned.iter().zip(&exact) {
                for (p, q) in b.corners.iter().zip(&e.corners) {
                    assert!((p - q).norm() < 0.01, "seed {seed} id {}: {p} vs {q}", b.id);
                }
            }
        }
    }
}

#[test]
fn blocks_outside_the_binned_range_fall_back_to_the_exact_mean() {
    // The binned mean takes blocks of 7–255 px; other valid blocks still make a detector.
    for block in [3, 5, 257, 301] {
        let config = DetectorConfig {
            threshold_block_size: block,
            ..DetectorConfig::default()
        };
        assert!(Detector::new(config).is_ok(), "block {block}");
    }
}
