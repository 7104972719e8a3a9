//! Parity with OpenCV's `calibrateCameraExtended` on the same correspondences.
//!
//! References are written by `tools/opencv_ref/calib.py` to `testdata/opencv/calib/`:
//! `synthetic.json` (a known camera, noisy projections) and `left.json` (OpenCV's own
//! `findChessboardCorners` + `cornerSubPix` corners on the 13 `left*.jpg` sample photos).
//! Given the same corners and flags, our solver must reach OpenCV's optimum. Regenerate with
//! `.venv-opencv/bin/python tools/opencv_reference.py calib` (docs/opencv-parity.md).
#![allow(clippy::unwrap_used)] // Tests may unwrap.

use std::path::PathBuf;

use microfid_calib::{CalibrationFlags, CalibrationOptions, ViewPoints, calibrate};
use microfid_testkit::assert_pinned_opencv;
use nalgebra::{Point2, Point3};
use serde_json::Value;

fn load(name: &str) -> Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../testdata/opencv/calib")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

#[test]
fn references_record_pinned_opencv_version() {
    for name in ["synthetic.json", "left.json"] {
        let file = format!("testdata/opencv/calib/{name}");
        assert_pinned_opencv(load(name)["cv2_version"].as_str(), &file, "calib");
    }
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

fn points2(v: &Value) -> Vec<Point2<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| Point2::new(f(&p[0]), f(&p[1])))
        .collect()
}

fn flags(name: &str) -> CalibrationFlags {
    let mut fl = CalibrationFlags::default();
    for part in name.split('+') {
        match part {
            "default" => {}
            "fix_aspect_ratio" => fl.fix_aspect_ratio = true,
            "fix_principal_point" => fl.fix_principal_point = true,
            "zero_tangent_dist" => fl.zero_tangent_dist = true,
            "fix_k3" => fl.fix_k3 = true,
            "fix_k2_k3" => {
                fl.fix_k2 = true;
                fl.fix_k3 = true;
            }
            other => panic!("unknown flag set {other}"),
        }
    }
    fl
}

/// Runs every flag set of `data` on `views` and compares with OpenCV's result.
fn compare_all(data: &Value, views: &[ViewPoints]) {
    let size = (
        data["image_size"][0].as_u64().unwrap() as u32,
        data["image_size"][1].as_u64().unwrap() as u32,
    );
    let results = data["results"].as_object().unwrap();
    assert!(results.len() >= 8);
    for (name, cv) in results {
        let options = CalibrationOptions {
            flags: flags(name),
            ..Default::default()
        };
        let r = calibrate(views, size, &options).unwrap_or_else(|e| panic!("{name}: {e}"));
        let k = &cv["camera_matrix"];
        let cv_k = [f(&k[0][0]), f(&k[1][1]), f(&k[0][2]), f(&k[1][2])];
        let ours_k = [
            r.camera.intrinsics.fx,
            r.camera.intrinsics.fy,
            r.camera.intrinsics.cx,
            r.camera.intrinsics.cy,
        ];
        let cv_rms = f(&cv["rms"]);
        println!(
            "{name}: rms ours {:.9} opencv {cv_rms:.9}, K ours {ours_k:?} opencv {cv_k:?}",
            r.rms
        );
        // Never worse than OpenCV; equal within 1e-6 px.
        assert!(
            (r.rms - cv_rms).abs() < 1e-6,
            "{name}: rms {} vs {cv_rms}",
            r.rms
        );
        for (a, b) in ours_k.iter().zip(&cv_k) {
            assert!(
                (a - b).abs() <= 1e-5 * b.abs(),
                "{name}: K {ours_k:?} vs {cv_k:?}"
            );
        }
        let cv_d: Vec<f64> = cv["dist_coeffs"]
            .as_array()
            .unwrap()
            .iter()
            .map(f)
            .collect();
        for (a, b) in r.camera.dist_coeffs().iter().zip(&cv_d) {
            assert!(
                (a - b).abs() <= 1e-5,
                "{name}: dist {:?} vs {cv_d:?}",
                r.camera.dist_coeffs()
            );
        }
        for (i, (a, b)) in r
            .view_rms
            .iter()
            .zip(cv["per_view_errors"].as_array().unwrap())
            .enumerate()
        {
            assert!(
                (a - f(b)).abs() < 1e-5,
                "{name}: view {i} rms {a} vs {}",
                f(b)
            );
        }
        for (i, pose) in r.poses.iter().enumerate() {
            let rv = pose.rvec();
            let tv = pose.tvec();
            for c in 0..3 {
                assert!(
                    (rv[c] - f(&cv["rvecs"][i][c])).abs() < 1e-5,
                    "{name}: view {i} rvec {rv:?}"
                );
                let t = f(&cv["tvecs"][i][c]);
                assert!(
                    (tv[c] - t).abs() < 1e-5 * (1.0 + t.abs()),
                    "{name}: view {i} tvec {tv:?}"
                );
            }
        }
        // Standard deviations: within SIGMA_REL_TOL (plus 1e-12 for parameters OpenCV fixes).
        let sd = &cv["std_devs"];
        let ours = [
            ("fy", r.std_devs.fy),
            ("cx", r.std_devs.cx),
            ("cy", r.std_devs.cy),
            ("k1", r.std_devs.k1),
            ("k2", r.std_devs.k2),
            ("p1", r.std_devs.p1),
            ("p2", r.std_devs.p2),
            ("k3", r.std_devs.k3),
        ];
        let mut worst_in: f64 = 0.0;
        for (key, ours) in ours {
            let theirs = f(&sd[key]);
            if theirs > 0.0 {
                worst_in = worst_in.max((ours - theirs).abs() / theirs);
            }
            assert!(
                (ours - theirs).abs() <= SIGMA_REL_TOL * theirs + 1e-12,
                "{name}: σ {key} {ours} vs {theirs}"
            );
        }
        if options.flags.fix_aspect_ratio {
            // fx = a·fy is not a free parameter: OpenCV reports σ(fx) = 0, microfid a·σ(fy),
            // which must be a times OpenCV's σ(fy) within the same 1 %.
            assert_eq!(
                f(&sd["fx"]),
                0.0,
                "{name}: OpenCV's σ fx under fix_aspect_ratio"
            );
            let a = r.camera.intrinsics.fx / r.camera.intrinsics.fy;
            assert!(
                (r.std_devs.fx - a * r.std_devs.fy).abs() <= 1e-12 * r.std_devs.fx,
                "{name}: σ fx {} is not a·σ fy = {}",
                r.std_devs.fx,
                a * r.std_devs.fy
            );
            let theirs = a * f(&sd["fy"]);
            worst_in = worst_in.max((r.std_devs.fx - theirs).abs() / theirs);
            assert!(
                (r.std_devs.fx - theirs).abs() <= SIGMA_REL_TOL * theirs,
                "{name}: σ fx {} vs a·σ fy (OpenCV) {theirs}",
                r.std_devs.fx
            );
        } else {
            let theirs = f(&sd["fx"]);
            worst_in = worst_in.max((r.std_devs.fx - theirs).abs() / theirs);
            assert!(
                (r.std_devs.fx - theirs).abs() <= SIGMA_REL_TOL * theirs,
                "{name}: σ fx {} vs {theirs}",
                r.std_devs.fx
            );
        }
        // Extrinsic standard deviations (calibrateCameraExtended's stdDeviationsExtrinsics:
        // [rx, ry, rz, tx, ty, tz] per view), same tolerance.
        let ex: Vec<f64> = cv["std_devs_extrinsics"]
            .as_array()
            .unwrap()
            .iter()
            .map(f)
            .collect();
        assert_eq!(ex.len(), 6 * r.pose_std_devs.len(), "{name}");
        let mut worst: f64 = 0.0;
        for (i, sds) in r.pose_std_devs.iter().enumerate() {
            for (c, &ours) in sds.iter().enumerate() {
                let theirs = ex[6 * i + c];
                let rel = (ours - theirs).abs() / theirs;
                worst = worst.max(rel);
                assert!(
                    rel <= SIGMA_REL_TOL,
                    "{name}: view {i} extrinsic σ[{c}] {ours} vs {theirs} ({rel:.2e})"
                );
            }
        }
        println!(
            "{name}: worst relative difference of the σ: intrinsics {worst_in:.2e}, \
             extrinsics {worst:.2e}"
        );
    }
}

/// Standard deviations, relative. OpenCV takes JᵀJ at its last LM iterate rather than at the
/// exact optimum; with the tight criteria of the references (200 iterations, DBL_EPSILON) both
/// sides have converged and the measured worst difference is 6.1e-8 (docs/opencv-parity.md).
const SIGMA_REL_TOL: f64 = 1e-6;

#[test]
fn synthetic_correspondences_reach_opencv_optimum() {
    let data = load("synthetic.json");
    let views: Vec<ViewPoints> = data["object_points"]
        .as_array()
        .unwrap()
        .iter()
        .zip(data["image_points"].as_array().unwrap())
        .map(|(o, i)| ViewPoints {
            object: o
                .as_array()
                .unwrap()
                .iter()
                .map(|p| Point3::new(f(&p[0]), f(&p[1]), f(&p[2])))
                .collect(),
            image: points2(i),
        })
        .collect();
    assert_eq!(views.len(), 14);
    compare_all(&data, &views);
}

#[test]
fn photo_corners_reach_opencv_optimum() {
    let data = load("left.json");
    let object: Vec<Point3<f64>> = (0..54)
        .map(|i| Point3::new(f64::from(i % 9), f64::from(i / 9), 0.0))
        .collect();
    let views: Vec<ViewPoints> = data["views"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|v| v["found"].as_bool().unwrap())
        .map(|v| ViewPoints {
            object: object.clone(),
            // OpenCV calibrates on float32 corners; use the same values.
            image: points2(&v["corners"])
                .iter()
                .map(|p| Point2::new(p.x as f32 as f64, p.y as f32 as f64))
                .collect(),
        })
        .collect();
    assert_eq!(views.len(), 13);
    compare_all(&data, &views);
}
