//! Tests of the renderer itself: coverage, pixel convention, codec agreement, noise,
//! determinism, output scaling and the presets' ground truth.

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use microfid_camera::{CameraModel, Distortion, Intrinsics};
use microfid_codec::{Grid, decode_grid};
use microfid_synth::presets::{
    ChessboardViews, Clutter, MultiMarker, Nanopositioner, SingleMarker, Waveform,
};
use microfid_synth::{
    Background, CameraSpec, FloatImage, MarkerObject, Material, Object, Placement, RectObject,
    Sampling, SamplingMode, Scene,
};

const DARK: f64 = 60.0;
const BRIGHT: f64 = 200.0;

/// A 32 × 32 scene, f = 1000 px, principal point (15.5, 15.5); the background plane at depth
/// 1000 so one plane unit is one pixel.
fn flat_scene(width: u32, height: u32) -> Scene {
    let mut scene = Scene::new(CameraSpec::pinhole(width, height, 1000.0));
    scene.background = Background {
        level: Some(DARK),
        pose: Some(Placement::facing([0.0, 0.0, 1000.0])),
        texture: None,
    };
    scene
}

/// A bright rectangle whose left edge is at pixel x = `edge_x` and covers the rest of the
/// image, face-on at depth 1000.
fn half_plane(scene: &mut Scene, edge_x: f64, tilt_deg: f64) {
    let cx = scene.camera.model.intrinsics.cx;
    let (w, h) = (400.0, 400.0);
    scene.objects.push(Object::Rect(RectObject {
        width: w,
        height: h,
        level: BRIGHT,
        material: Material::Plain,
        pose: Placement::Facing {
            center: [edge_x - cx + w / 2.0, 0.0, 1000.0],
            rotation_deg: 0.0,
            tilt_deg,
            tilt_axis_deg: 90.0,
        },
    }));
}

fn px(img: &FloatImage, x: u32, y: u32) -> f64 {
    img.get(x, y).unwrap()
}

#[test]
fn edge_through_pixel_centres_gives_the_mean_level() {
    for mode in [SamplingMode::Analytic, SamplingMode::Supersample] {
        let mut scene = flat_scene(32, 32);
        scene.sampling = Sampling {
            mode,
            n: 8,
            adaptive: true,
        };
        half_plane(&mut scene, 10.0, 0.0);
        let img = scene.render_image().unwrap();
        for y in 0..32 {
            assert!(
                (px(&img, 9, y) - DARK).abs() < 1e-9,
                "{mode:?}: left of the edge"
            );
            assert!(
                (px(&img, 10, y) - 0.5 * (DARK + BRIGHT)).abs() < 1e-9,
                "{mode:?}: on the edge"
            );
            assert!(
                (px(&img, 11, y) - BRIGHT).abs() < 1e-9,
                "{mode:?}: right of the edge"
            );
        }
    }
}

#[test]
fn fractional_coverage_is_exact_analytically_and_within_one_over_n_supersampled() {
    // Edge at x = 10.3: pixel 10 ([9.5, 10.5]) is covered over [10.3, 10.5], i.e. 20 %.
    let expected = DARK + 0.2 * (BRIGHT - DARK);
    let mut scene = flat_scene(32, 32);
    half_plane(&mut scene, 10.3, 0.0);
    let analytic = scene.render_image().unwrap();
    assert!(
        (px(&analytic, 10, 16) - expected).abs() < 1e-9,
        "{}",
        px(&analytic, 10, 16)
    );
    let n = 8;
    scene.sampling = Sampling {
        mode: SamplingMode::Supersample,
        n,
        adaptive: true,
    };
    let sampled = scene.render_image().unwrap();
    let bound = (BRIGHT - DARK) / f64::from(n);
    assert!(
        (px(&sampled, 10, 16) - expected).abs() <= bound,
        "{}",
        px(&sampled, 10, 16)
    );
}

#[test]
fn analytic_agrees_with_dense_supersampling_under_tilt_rotation_and_distortion() {
    let mut scene = flat_scene(40, 40);
    scene.camera.model = CameraModel::new(
        Intrinsics::new(900.0, 910.0, 19.2, 20.7),
        Distortion {
            k1: -0.3,
            k2: 0.1,
            p1: 0.002,
            p2: -0.001,
            k3: 0.0,
        },
    );
    scene.objects.push(Object::Marker(MarkerObject {
        id: 1234,
        side: 30.0,
        polarity: microfid_codec::Polarity::Bright,
        quiet_zone: 0.0,
        pose: Placement::Facing {
            center: [0.3, -0.2, 1000.0],
            rotation_deg: 17.0,
            tilt_deg: 35.0,
            tilt_axis_deg: 20.0,
        },
    }));
    let analytic = scene.render_image().unwrap();
    let n = 32;
    scene.sampling = Sampling {
        mode: SamplingMode::Supersample,
        n,
        adaptive: false,
    };
    let sampled = scene.render_image().unwrap();
    let mut edge_pixels = 0;
    let mut max_diff: f64 = 0.0;
    for (a, s) in analytic.data.iter().zip(&sampled.data) {
        if (a - DARK).abs() > 1e-6 && (a - BRIGHT).abs() > 1e-6 {
            edge_pixels += 1;
        }
        max_diff = max_diff.max((a - s).abs());
    }
    assert!(edge_pixels > 100, "only {edge_pixels} edge pixels");
    // A straight edge crosses at most 2n of the n² subsamples' cells in a pixel; the regular
    // grid's coverage error stays well within 2/n of the contrast.
    assert!(
        max_diff <= 2.0 * (BRIGHT - DARK) / f64::from(n),
        "max difference {max_diff}"
    );
}

#[test]
fn corner_truth_follows_the_pixel_convention_and_edges_cross_half_way_there() {
    // Marker of 72 px (cells of 12 px), face-on, origin (bottom-left on screen) at pixel
    // (20, 100): corners (20,100), (92,100), (92,28), (20,28).
    let mut scene = flat_scene(128, 128);
    let c = scene.camera.model.intrinsics.cx;
    scene.objects.push(Object::Marker(MarkerObject {
        id: 2047,
        side: 72.0,
        polarity: microfid_codec::Polarity::Bright,
        quiet_zone: 1.0,
        pose: Placement::facing([56.0 - c, 64.0 - c, 1000.0]),
    }));
    let truth = scene.ground_truth().unwrap();
    let m = &truth.markers[0];
    let expected = [[20.0, 100.0], [92.0, 100.0], [92.0, 28.0], [20.0, 28.0]];
    for (got, want) in m.corners.iter().zip(expected) {
        assert!(
            (got[0] - want[0]).abs() < 1e-6 && (got[1] - want[1]).abs() < 1e-6,
            "{got:?} vs {want:?}"
        );
    }
    assert!((m.center[0] - 56.0).abs() < 1e-6 && (m.center[1] - 64.0).abs() < 1e-6);
    assert_eq!(m.rotation, 0);
    assert!(m.facing && m.in_image);
    let crossing = |profile: &[f64]| {
        let mid = 0.5 * (DARK + BRIGHT);
        (1..profile.len())
            .find(|&k| profile[k - 1] < mid && profile[k] >= mid)
            .map(|k| k as f64 - 1.0 + (mid - profile[k - 1]) / (profile[k] - profile[k - 1]))
            .unwrap()
    };
    for blur in [0.0, 1.0] {
        scene.optics.blur_sigma = blur;
        let img = scene.render_image().unwrap();
        // Row 94: the middle of the bottom border row (y in [88, 100]); left edge at x = 20.
        let row: Vec<f64> = (0..128).map(|x| px(&img, x, 94)).collect();
        let x = crossing(&row);
        assert!(
            (x - 20.0).abs() < 1e-6,
            "blur {blur}: left edge crosses at {x}"
        );
        // Column 62: the middle of cell i = 3 of the top border row; top edge at y = 28.
        let col: Vec<f64> = (0..128).map(|y| px(&img, 62, y)).collect();
        let y = crossing(&col);
        assert!(
            (y - 28.0).abs() < 1e-6,
            "blur {blur}: top edge crosses at {y}"
        );
    }
}

/// Samples the 6 × 6 cells (marker frame) of a face-on marker at their centres, through the
/// ground-truth corners (affine for a face-on marker), `true` = bright.
fn sample_cells(img: &FloatImage, corners: &[[f64; 2]; 4]) -> Grid {
    let [c0, c1, _, c3] = *corners;
    Grid::from_fn(|i, j| {
        let (a, b) = ((i as f64 + 0.5) / 6.0, (j as f64 + 0.5) / 6.0);
        let x = c0[0] + a * (c1[0] - c0[0]) + b * (c3[0] - c0[0]);
        let y = c0[1] + a * (c1[1] - c0[1]) + b * (c3[1] - c0[1]);
        px(img, x.round() as u32, y.round() as u32) > 0.5 * (DARK + BRIGHT)
    })
}

#[test]
fn codec_decodes_cells_sampled_from_rendered_markers_and_rotation_is_right() {
    for (id, rotation_deg, k) in [
        (20u16, 0.0, 0u8),
        (2, 90.0, 1),
        (1000, 180.0, 2),
        (77, 270.0, 3),
        (5, 40.0, 0),
        (6, 50.0, 1),
    ] {
        let scene = Scene::single_marker(id, 48.0, 0.0, rotation_deg, 0.0, 0.0, 0).unwrap();
        let frame = scene.render().unwrap();
        let m = &frame.truth.markers[0];
        assert_eq!(m.rotation, k, "rotation of {rotation_deg}°");
        let grid = sample_cells(&frame.image, &m.corners);
        assert_eq!(decode_grid(&grid), Ok(id), "ID {id} at {rotation_deg}°");
    }
    // Dark polarity: S cells are dark.
    let scene = SingleMarker {
        id: 300,
        polarity: microfid_codec::Polarity::Dark,
        microscope: microfid_synth::presets::Microscope::flat(),
        ..SingleMarker::default()
    }
    .scene()
    .unwrap();
    let frame = scene.render().unwrap();
    let bright = sample_cells(&frame.image, &frame.truth.markers[0].corners);
    let s = Grid::from_fn(|i, j| !bright.get(i, j));
    assert_eq!(decode_grid(&s), Ok(300));
}

#[test]
fn tilt_moves_corners_as_the_camera_model_says() {
    let scene = Scene::single_marker(9, 60.0, 30.0, 0.0, 0.0, 0.0, 0).unwrap();
    let m = &scene.ground_truth().unwrap().markers[0];
    // Tilted about the image x axis: the top and bottom edges shorten differently, the
    // left/right extents stay symmetric about the centre column.
    let bottom = m.corners[1][0] - m.corners[0][0];
    let top = m.corners[2][0] - m.corners[3][0];
    assert!(
        (bottom - top).abs() > 1.0,
        "perspective should make {bottom} != {top}"
    );
    let cam = scene.camera.model;
    let p = m
        .pose()
        .transform_point(&nalgebra::Point3::new(48.0, 48.0, 0.0));
    let proj = cam.project(&p).unwrap();
    assert!((proj.x - m.corners[2][0]).abs() < 1e-9 && (proj.y - m.corners[2][1]).abs() < 1e-9);
}

#[test]
fn noise_statistics_over_a_flat_patch() {
    let mut scene = flat_scene(96, 96);
    scene.background.level = Some(100.0);
    scene.sensor.read_noise = 5.0;
    scene.sensor.seed = 3;
    let img = scene.render_image().unwrap();
    let n = img.data.len() as f64;
    let mean = img.data.iter().sum::<f64>() / n;
    let sd = (img.data.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!((mean - 100.0).abs() < 0.3, "mean {mean}");
    assert!((sd - 5.0).abs() < 0.2, "read noise sd {sd}");
    scene.sensor.read_noise = 0.0;
    scene.sensor.shot_gain = 0.5;
    let img = scene.render_image().unwrap();
    let mean = img.data.iter().sum::<f64>() / n;
    let sd = (img.data.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!(
        (sd - 50f64.sqrt()).abs() < 0.3,
        "shot noise sd {sd}, expected {}",
        50f64.sqrt()
    );
}

#[test]
fn same_seed_same_image_other_seed_other_noise() {
    let a = Scene::single_marker(20, 40.0, 10.0, 5.0, 1.0, 3.0, 7)
        .unwrap()
        .render()
        .unwrap();
    let b = Scene::single_marker(20, 40.0, 10.0, 5.0, 1.0, 3.0, 7)
        .unwrap()
        .render()
        .unwrap();
    let c = Scene::single_marker(20, 40.0, 10.0, 5.0, 1.0, 3.0, 8)
        .unwrap()
        .render()
        .unwrap();
    assert_eq!(a.image.to_gray8(), b.image.to_gray8());
    assert_eq!(a.image.data, b.image.data);
    assert_ne!(a.image.to_gray8(), c.image.to_gray8());
    assert_eq!(a.truth, c.truth, "noise must not move the ground truth");
}

#[test]
fn sixteen_bit_output_is_257_times_the_grey_level() {
    let scene = Scene::single_marker(20, 40.0, 0.0, 0.0, 1.5, 0.0, 0).unwrap();
    let img = scene.render_image().unwrap();
    let g8 = img.to_gray8();
    let g16 = img.to_gray16();
    for (k, v) in img.data.iter().enumerate() {
        let (x, y) = (
            (k % img.width as usize) as u32,
            (k / img.width as usize) as u32,
        );
        let a = f64::from(g16.get_pixel(x, y)[0]);
        let b = f64::from(g8.get_pixel(x, y)[0]);
        assert!((a - 257.0 * v).abs() <= 0.5 + 1e-9, "16-bit {a} for {v}");
        assert!((b - v).abs() <= 0.5 + 1e-9, "8-bit {b} for {v}");
    }
    assert!(
        g16.pixels().any(|p| p[0] % 257 != 0),
        "16 bits keep fractional grey levels"
    );
}

#[test]
fn nanopositioner_ground_truth_matches_the_paper_geometry() {
    let nano = Nanopositioner {
        noise: 0.0,
        blur: 0.0,
        ..Nanopositioner::default()
    };
    let f0 = nano.frame(0).unwrap().ground_truth().unwrap();
    let f5 = nano.frame(5).unwrap().ground_truth().unwrap();
    let f10 = nano.frame(10).unwrap().ground_truth().unwrap();
    let [a, b, c] = nano.ids;
    let (pb, pc) = (f0.marker(b).unwrap().center, f0.marker(c).unwrap().center);
    let bc = (pc[0] - pb[0]).hypot(pc[1] - pb[1]);
    assert!((bc * 0.74 - 244.29).abs() < 1e-6, "B-C distance {bc} px");
    assert_eq!(f10.displacement, Some(17.731));
    assert!((f5.displacement.unwrap() - 17.731 / 2.0).abs() < 1e-12);
    let dx = f10.marker(a).unwrap().center[0] - f0.marker(a).unwrap().center[0];
    assert!((dx * 0.74 - 17.731).abs() < 1e-6, "A moved {dx} px");
    assert_eq!(f10.marker(b).unwrap().center, pb, "B is fixed");
    assert!(
        f0.markers
            .iter()
            .all(|m| m.in_image && m.facing && m.rotation == 0)
    );
    assert_eq!((f0.width, f0.height), (1600, 1200));
}

#[test]
fn waveforms() {
    assert_eq!(Waveform::Triangle.value(0.25), 0.5);
    assert_eq!(Waveform::Triangle.value(0.5), 1.0);
    assert_eq!(Waveform::Triangle.value(1.0), 0.0);
    assert_eq!(Waveform::Square.value(0.2), 0.0);
    assert_eq!(Waveform::Square.value(0.7), 1.0);
    assert!((Waveform::Sine.value(0.5) - 1.0).abs() < 1e-15);
    assert_eq!(Waveform::Static.value(0.3), 0.0);
}

#[test]
fn multi_marker_clutter_and_chessboard_presets() {
    let scene = MultiMarker {
        count: 6,
        width: 640,
        height: 480,
        side_px: [30.0, 50.0],
        ..MultiMarker::default()
    }
    .scene()
    .unwrap();
    let truth = scene.ground_truth().unwrap();
    assert_eq!(truth.markers.len(), 6);
    assert!(truth.markers.iter().all(|m| m.in_image));
    for (i, m) in truth.markers.iter().enumerate() {
        for n in &truth.markers[i + 1..] {
            let d = (m.center[0] - n.center[0]).hypot(m.center[1] - n.center[1]);
            assert!(d > 30.0, "markers {} and {} overlap ({d} px)", m.id, n.id);
        }
    }
    let clutter = Clutter::default().scene().unwrap();
    let t = clutter.ground_truth().unwrap();
    assert!(t.markers.is_empty() && t.chessboards.is_empty());
    let views = ChessboardViews {
        count: 3,
        ..ChessboardViews::default()
    }
    .scenes()
    .unwrap();
    assert_eq!(views.len(), 3);
    for v in &views {
        let t = v.ground_truth().unwrap();
        let board = &t.chessboards[0];
        assert_eq!(board.corners.len(), 54);
        assert!(board.in_image);
        // First corner and the one next along X are one square apart on the board.
        let p = board.object_points();
        assert_eq!((p[1].x - p[0].x, p[9].y - p[0].y), (25.0, 25.0));
    }
}

#[test]
fn scene_and_truth_round_trip_through_json() {
    let scene = Nanopositioner::default().frame(3).unwrap();
    let json = serde_json::to_string(&scene).unwrap();
    let back: Scene = serde_json::from_str(&json).unwrap();
    assert_eq!(back, scene);
    let truth = scene.ground_truth().unwrap();
    let json = serde_json::to_string(&truth).unwrap();
    let back: microfid_synth::GroundTruth = serde_json::from_str(&json).unwrap();
    assert_eq!(back.markers.len(), truth.markers.len());
    assert!(json.contains("\"polarity\":\"bright\""));
}

#[test]
fn example_scene_descriptions_parse_and_render() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../testdata/synth");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json")
            && !path.to_string_lossy().ends_with(".truth.json")
        {
            let text = std::fs::read_to_string(&path).unwrap();
            let mut scene: Scene =
                serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path:?}: {e}"));
            // Keep the test fast: render a reduced copy.
            scene.camera.width = scene.camera.width.min(320);
            scene.camera.height = scene.camera.height.min(240);
            scene.render().unwrap_or_else(|e| panic!("{path:?}: {e}"));
            count += 1;
        }
    }
    assert!(count >= 2, "expected example scenes in {dir:?}");
}

#[test]
fn invalid_parameters_are_rejected() {
    assert!(Scene::single_marker(4000, 60.0, 0.0, 0.0, 0.0, 0.0, 0).is_err());
    assert!(Scene::single_marker(1, -1.0, 0.0, 0.0, 0.0, 0.0, 0).is_err());
    assert!(Scene::single_marker(1, 60.0, 89.0, 0.0, 0.0, 0.0, 0).is_err());
    let mut scene = flat_scene(16, 16);
    scene.sampling.n = 0;
    assert!(scene.render().is_err());
    let mut scene = flat_scene(16, 16);
    scene.camera.width = 0;
    assert!(scene.render().is_err());
    let mut scene = flat_scene(16, 16);
    scene.optics.blur_sigma = f64::NAN;
    assert!(scene.render().is_err());
}
