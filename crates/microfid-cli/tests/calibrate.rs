//! `microfid calibrate` end to end: rendered chessboards and marker sheets with known cameras
//! (from `microfid synth`), OpenCV's sample photos (when `../shared/datasets/opencv-left` is
//! present), the output files (`--output`, `--opencv-yaml`, `--report`) and the error paths.
#![allow(clippy::unwrap_used)] // Tests may unwrap.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn microfid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_microfid"))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("microfid-calibrate-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    if !out.status.success() {
        eprintln!("stderr: {}", String::from_utf8_lossy(&out.stderr));
    }
    out
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

/// Renders `frames` chessboard views with the `chessboard` preset; returns the frame paths and
/// the truth of the first frame (the camera is the same in every frame).
fn render_chessboards(dir: &Path, frames: usize, seed: u64) -> (Vec<PathBuf>, Value) {
    let out = run(microfid()
        .args(["synth", "--preset", "chessboard", "--noise", "2"])
        .args(["--frames", &frames.to_string(), "--seed", &seed.to_string()])
        .arg("--output-dir")
        .arg(dir));
    assert!(out.status.success());
    let truth = std::fs::read_to_string(dir.join("truth.jsonl")).unwrap();
    let first: Value = serde_json::from_str(truth.lines().next().unwrap()).unwrap();
    let paths = (0..frames)
        .map(|i| dir.join(format!("frame{i:04}.png")))
        .collect();
    (paths, first)
}

#[test]
fn rendered_chessboards_recover_the_camera_and_write_every_output() {
    let dir = temp_dir("chess");
    let (frames, truth) = render_chessboards(&dir, 16, 3);
    let calib = dir.join("calib.json");
    let yaml = dir.join("calib.yml");
    let report = dir.join("report");
    let out = run(microfid()
        .args(["calibrate", "--board", "chessboard:9x6:25mm", "--json"])
        .arg("--output")
        .arg(&calib)
        .arg("--opencv-yaml")
        .arg(&yaml)
        .arg("--report")
        .arg(&report)
        .args(&frames));
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();

    // The contract's fields.
    assert_eq!(v["image_size"], serde_json::json!([640, 480]));
    let k = &v["camera_matrix"];
    let d: Vec<f64> = v["dist_coeffs"].as_array().unwrap().iter().map(f).collect();
    assert_eq!(d.len(), 5);
    assert!(f(&v["rms"]) > 0.0 && f(&v["rms"]) < 0.2, "rms {}", v["rms"]);
    for key in ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"] {
        assert!(f(&v["std_devs"][key]) > 0.0, "std_devs.{key}");
    }
    let views = v["views"].as_array().unwrap();
    assert_eq!(views.len(), 16);
    assert!(
        views
            .iter()
            .all(|w| w["used"] == true && f(&w["rms"]) > 0.0)
    );

    // Against the renderer's camera (noise σ = 2 grey levels, blur 0.7 px).
    let t = &truth["camera"];
    let (tfx, tfy) = (f(&t["intrinsics"]["fx"]), f(&t["intrinsics"]["fy"]));
    let (tcx, tcy) = (f(&t["intrinsics"]["cx"]), f(&t["intrinsics"]["cy"]));
    let (fx, fy, cx, cy) = (f(&k[0][0]), f(&k[1][1]), f(&k[0][2]), f(&k[1][2]));
    println!(
        "fx {fx:.3} ({:+.3} %), fy {fy:.3} ({:+.3} %), cx {cx:.3} ({:+.3}), cy {cy:.3} ({:+.3}), k1 {:.5} (truth {})",
        100.0 * (fx / tfx - 1.0),
        100.0 * (fy / tfy - 1.0),
        cx - tcx,
        cy - tcy,
        d[0],
        t["distortion"]["k1"]
    );
    assert!((fx / tfx - 1.0).abs() < 2e-3 && (fy / tfy - 1.0).abs() < 2e-3);
    assert!((cx - tcx).abs() < 0.5 && (cy - tcy).abs() < 0.5);
    assert!((d[0] - f(&t["distortion"]["k1"])).abs() < 0.005);

    // --output: what `detect --calib` reads (camera_matrix, dist_coeffs, image_size), same
    // values as --json.
    let file: Value = serde_json::from_str(&std::fs::read_to_string(&calib).unwrap()).unwrap();
    assert_eq!(file["camera_matrix"], v["camera_matrix"]);
    assert_eq!(file["dist_coeffs"], v["dist_coeffs"]);
    assert_eq!(file["image_size"], v["image_size"]);
    let loaded = microfid_calib::Calibration::load(&calib).unwrap();
    assert_eq!(loaded.camera().unwrap().intrinsics.fx, fx);

    // --opencv-yaml: FileStorage YAML whose matrices hold the same numbers.
    let text = std::fs::read_to_string(&yaml).unwrap();
    assert!(text.starts_with("%YAML:1.0\n"));
    let data = |name: &str| -> Vec<f64> {
        let block = text
            .split(&format!("{name}: !!opencv-matrix"))
            .nth(1)
            .unwrap();
        let inside = block
            .split("data: [")
            .nth(1)
            .unwrap()
            .split(']')
            .next()
            .unwrap();
        inside
            .split(',')
            .map(|s| s.trim().parse().unwrap())
            .collect()
    };
    let km = data("camera_matrix");
    assert_eq!(km.len(), 9);
    assert_eq!((km[0], km[2], km[4], km[5]), (fx, cx, fy, cy));
    assert_eq!(data("distortion_coefficients"), d);

    // --report: one residual picture per view, a coverage map, and the arrow scale.
    for name in [
        "coverage.png",
        "residuals_frame0000.png",
        "residuals_frame0015.png",
    ] {
        let img = image::open(report.join(name)).unwrap();
        assert_eq!((img.width(), img.height()), (640, 480), "{name}");
    }
    let index: Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("report.json")).unwrap())
            .unwrap();
    assert!(f(&index["residual_arrow_scale"]) > 0.0);
    assert_eq!(index["views"].as_array().unwrap().len(), 16);
}

#[test]
fn unusable_views_are_reported_and_bad_input_is_an_error() {
    let dir = temp_dir("errors");
    let (frames, _) = render_chessboards(&dir, 4, 5);
    let blank = dir.join("blank.png");
    image::GrayImage::from_pixel(640, 480, image::Luma([128]))
        .save(&blank)
        .unwrap();
    let small = dir.join("small.png");
    image::GrayImage::from_pixel(320, 240, image::Luma([128]))
        .save(&small)
        .unwrap();

    // A view without the board is listed as unused with the reason; the rest calibrate, with
    // a warning about the few views.
    let out = run(microfid()
        .args(["calibrate", "--board", "chessboard:9x6:25mm", "--json"])
        .args(&frames)
        .arg(&blank));
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let views = v["views"].as_array().unwrap();
    assert_eq!(views.len(), 5);
    assert_eq!(views[4]["used"], false);
    assert!(
        views[4]["reason"]
            .as_str()
            .unwrap()
            .contains("board not found")
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("warning: only 4 views"), "{stderr}");
    assert!(
        v["warning_details"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w["kind"] == "few_views")
    );

    // Fewer than 3 usable views.
    let out = run(microfid()
        .args(["calibrate", "--board", "chessboard:9x6:25mm"])
        .args(&frames[..2])
        .arg(&blank));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("too few usable views: 2"), "{stderr}");

    // Views of different sizes.
    let out = run(microfid()
        .args(["calibrate", "--board", "chessboard:9x6:25mm"])
        .args(&frames)
        .arg(&small));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("is (320, 240) pixels but the first image is (640, 480)"),
        "{stderr}"
    );

    // No convergence within the iteration limit.
    let out = run(microfid()
        .args(["calibrate", "--board", "chessboard:9x6:25mm"])
        .args(["--max-iterations", "1"])
        .args(&frames));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("no convergence after 1 iterations"),
        "{stderr}"
    );
}

#[test]
fn opencv_sample_photos_calibrate_no_worse_than_opencv() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let photos = root.join("../shared/datasets/opencv-left");
    if !photos.is_dir() {
        println!(
            "skipped: OpenCV sample photos not found at {}",
            photos.display()
        );
        return;
    }
    let reference: Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("testdata/opencv/calib/left.json")).unwrap(),
    )
    .unwrap();
    let mut images: Vec<PathBuf> = std::fs::read_dir(&photos)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    images.sort();
    let out = run(microfid()
        .args(["calibrate", "--board", "chessboard:9x6:1", "--json"])
        .args(&images));
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let used = v["views"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w["used"] == true)
        .count();
    let cv_found = reference["views"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w["found"] == true)
        .count();
    let cv_rms = f(&reference["results"]["default"]["rms"]);
    println!(
        "views used: ours {used}, OpenCV {cv_found}; rms ours {:.4}, OpenCV {cv_rms:.4}",
        f(&v["rms"])
    );
    assert!(used >= cv_found);
    assert!(f(&v["rms"]) <= cv_rms);
}

#[test]
fn marker_sheet_views_calibrate_including_partial_views() {
    let dir = temp_dir("markers");
    let out = run(microfid()
        .current_dir(&dir)
        .args(["marker", "--ids", "0-11", "--cols", "4", "--pitch", "12mm"])
        .args(["--cell", "1mm", "--output", "sheet.svg"]));
    assert!(out.status.success());
    let layout: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("LAYOUT.json")).unwrap()).unwrap();
    let side = f(&layout["marker_size"]);
    let markers: Vec<Value> = layout["markers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            serde_json::json!({"id": m["id"], "side": side, "x": m["center"][0], "y": m["center"][1]})
        })
        .collect();
    let (w, h) = (f(&layout["sheet_size"][0]), f(&layout["sheet_size"][1]));
    // (rotation°, tilt°, tilt axis°, shift x, shift y): the last view is shifted so that part
    // of the sheet is outside the image.
    let poses = [
        (0.0, 25.0, 0.0, 0.0, 0.0),
        (20.0, 30.0, 90.0, 10.0, -5.0),
        (-15.0, 30.0, 45.0, -8.0, 4.0),
        (40.0, 28.0, 135.0, 5.0, 8.0),
        (-30.0, 25.0, 200.0, 0.0, -6.0),
        (10.0, 35.0, 270.0, -5.0, 0.0),
        (70.0, 22.0, 315.0, 6.0, 3.0),
        (-60.0, 30.0, 20.0, -10.0, -8.0),
        (5.0, 20.0, 160.0, 30.0, 0.0),
    ];
    let (fx, cx, cy, k1) = (800.0, 322.0, 237.5, -0.12);
    let mut frames = Vec::new();
    for (i, (rot, tilt, axis, dx, dy)) in poses.iter().enumerate() {
        let (c, s) = (f64::to_radians(*rot).cos(), f64::to_radians(*rot).sin());
        // The sheet's frame origin is its lower-left corner (y up): put its centre near the
        // optical axis.
        let centre = [
            dx - 0.5 * w * c + 0.5 * h * s,
            dy + 0.5 * h * c + 0.5 * w * s,
            95.0,
        ];
        let scene = serde_json::json!({
            "camera": {"width": 640, "height": 480, "model": {
                "intrinsics": {"fx": fx, "fy": fx, "cx": cx, "cy": cy},
                "distortion": {"k1": k1, "k2": 0.05, "p1": 0.0005, "p2": -0.0003, "k3": 0.0}}},
            "unit": "mm", "levels": {"dark": 40, "bright": 210}, "background": {"level": 40},
            "objects": [{"type": "sheet", "polarity": "bright", "markers": markers,
                "pose": {"center": centre, "rotation_deg": rot, "tilt_deg": tilt, "tilt_axis_deg": axis}}],
            "optics": {"blur_sigma": 0.8}, "sensor": {"read_noise": 2.0, "seed": i}
        });
        let scene_path = dir.join(format!("scene{i}.json"));
        std::fs::write(&scene_path, scene.to_string()).unwrap();
        let frame = dir.join(format!("view{i}.png"));
        let out = run(microfid()
            .args(["synth", "--scene"])
            .arg(&scene_path)
            .arg("--output")
            .arg(&frame));
        assert!(out.status.success());
        frames.push(frame);
    }
    let out = run(microfid()
        .args(["calibrate", "--json", "--board"])
        .arg(format!("markers:{}", dir.join("LAYOUT.json").display()))
        .args(&frames));
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let views = v["views"].as_array().unwrap();
    let points: Vec<u64> = views
        .iter()
        .map(|w| w["points"].as_u64().unwrap_or(0))
        .collect();
    println!("correspondences per view: {points:?}");
    assert!(views.iter().all(|w| w["used"] == true));
    // 4 correspondences per detected marker; the shifted view sees only part of the sheet.
    assert!(points.iter().all(|p| p % 4 == 0));
    assert!(points[8] < 48 && points[8] >= 16, "{points:?}");
    let k = &v["camera_matrix"];
    let d0 = f(&v["dist_coeffs"][0]);
    println!(
        "fx {:.3} fy {:.3} cx {:.3} cy {:.3} k1 {d0:.5}, rms {:.4}",
        f(&k[0][0]),
        f(&k[1][1]),
        f(&k[0][2]),
        f(&k[1][2]),
        f(&v["rms"])
    );
    assert!((f(&k[0][0]) / fx - 1.0).abs() < 2e-3 && (f(&k[1][1]) / fx - 1.0).abs() < 2e-3);
    assert!((f(&k[0][2]) - cx).abs() < 0.5 && (f(&k[1][2]) - cy).abs() < 0.5);
    assert!((d0 - k1).abs() < 0.005);
}
