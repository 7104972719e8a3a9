//! Parity with OpenCV 4.12 (`tools/opencv_ref/pose.py` → `testdata/opencv/pose/`, run
//! through `tools/opencv_reference.py pose`).

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use microfid_camera::{
    CameraModel, Pose, frame, matrix_to_rvec, rvec_to_matrix, rvec_to_matrix_jacobian,
};
use microfid_testkit::assert_pinned_opencv;
use nalgebra::{Matrix3, Point2, Point3, Vector3};
use serde_json::Value;

fn load(name: &str) -> Value {
    let path = format!(
        "{}/../../testdata/opencv/pose/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap()
}

#[test]
fn references_record_pinned_opencv_version() {
    for name in ["projection.json", "undistortion.json"] {
        let file = format!("testdata/opencv/pose/{name}");
        assert_pinned_opencv(load(name)["opencv_version"].as_str(), &file, "pose");
    }
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

fn vec3(v: &Value) -> Vector3<f64> {
    Vector3::new(f(&v[0]), f(&v[1]), f(&v[2]))
}

fn mat3(v: &Value) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| f(&v[i][j]))
}

fn camera(case: &Value) -> CameraModel {
    let d: Vec<f64> = case["dist_coeffs"]
        .as_array()
        .unwrap()
        .iter()
        .map(f)
        .collect();
    CameraModel::from_camera_matrix(&mat3(&case["camera_matrix"]), &d).unwrap()
}

#[test]
fn project_points_and_jacobian_match_opencv() {
    let data = load("projection.json");
    for case in data["cases"].as_array().unwrap() {
        let cam = camera(case);
        let (rvec, tvec) = (vec3(&case["rvec"]), vec3(&case["tvec"]));
        let pose: Pose<frame::Marker, frame::Camera> = Pose::from_rvec_tvec(&rvec, &tvec);
        let obj: Vec<Point3<f64>> = case["object_points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| Point3::from(vec3(p)))
            .collect();
        let img = cam.project_points(&pose, &obj).unwrap();
        let jac = &case["jacobian"];
        for (i, (p, x)) in img.iter().zip(&obj).enumerate() {
            let expected = &case["image_points"][i];
            assert!((p.x - f(&expected[0])).abs() < 1e-9 && (p.y - f(&expected[1])).abs() < 1e-9);
            let (_, j) = cam.project_with_jacobian(&rvec, &tvec, x).unwrap();
            for row in 0..2 {
                let cv = &jac[2 * i + row];
                let ours: Vec<f64> = (0..3)
                    .map(|c| j.d_rvec[(row, c)])
                    .chain((0..3).map(|c| j.d_tvec[(row, c)]))
                    .chain((0..4).map(|c| j.d_intrinsics[(row, c)]))
                    .chain((0..5).map(|c| j.d_distortion[(row, c)]))
                    .collect();
                for (c, value) in ours.iter().enumerate() {
                    let reference = f(&cv[c]);
                    assert!(
                        (value - reference).abs() <= 1e-6 * reference.abs().max(1.0),
                        "point {i} row {row} col {c}: {value} vs {reference}"
                    );
                }
            }
        }
    }
}

#[test]
fn rodrigues_matches_opencv() {
    let data = load("projection.json");
    for case in data["rodrigues"].as_array().unwrap() {
        let rvec = vec3(&case["rvec"]);
        let m = rvec_to_matrix(&rvec);
        assert!(
            (m.matrix() - mat3(&case["matrix"])).abs().max() < 1e-12,
            "{rvec}"
        );
        let j = rvec_to_matrix_jacobian(&rvec);
        for k in 0..3 {
            for e in 0..9 {
                let reference = f(&case["jacobian_3x9"][k][e]);
                assert!(
                    (j[(e, k)] - reference).abs() < 1e-9,
                    "{rvec}: d R[{e}] / d r[{k}]"
                );
            }
        }
        let back = matrix_to_rvec(&m);
        let cv_back = vec3(&case["matrix_to_rvec"]);
        // Documented difference: below sin θ = 1e-5 OpenCV returns the zero vector, microfid the
        // accurate small rotation vector (checked against the input instead).
        if cv_back == Vector3::zeros() && rvec.norm() < 1e-5 {
            assert!((back - rvec).norm() <= 1e-12 * rvec.norm().max(1e-300));
            continue;
        }
        // microfid round-trips exactly (all inputs have angle <= π) …
        assert!(
            (back - rvec).norm() <= 1e-12 * rvec.norm().max(1.0),
            "{back} vs {rvec}"
        );
        // … and agrees with OpenCV to OpenCV's own accuracy, which near π is only ~1e-7
        // (documented in docs/pose.md).
        let tol = if rvec.norm() > 3.0 { 1e-6 } else { 1e-9 };
        assert!((back - cv_back).norm() < tol, "{back} vs {cv_back}");
    }
}

#[test]
fn undistortion_matches_opencv() {
    let data = load("undistortion.json");
    let mut worst_default: f64 = 0.0;
    for case in data["cases"].as_array().unwrap() {
        let cam = camera(case);
        let fx = cam.intrinsics.fx;
        for (i, px) in case["pixels"].as_array().unwrap().iter().enumerate() {
            let px = Point2::new(f(&px[0]), f(&px[1]));
            let xd = cam.intrinsics.to_normalized(&px);
            let get = |key: &str| Point2::new(f(&case[key][i][0]), f(&case[key][i][1]));
            // OpenCV's default: 5 fixed-point iterations.
            let five = cam
                .distortion
                .undistort_opencv(&xd, &cam.intrinsics, 5, None);
            assert!((five - get("undistortPoints_default")).norm() * fx < 1e-6);
            let five_eps = cam
                .distortion
                .undistort_opencv(&xd, &cam.intrinsics, 5, Some(0.01));
            assert!((five_eps - get("undistortPointsIter_5_0p01")).norm() * fx < 1e-6);
            // Converged: microfid's Newton iteration against OpenCV with tight criteria.
            let ours = cam.pixel_to_normalized(px).unwrap();
            let tight = get("undistortPointsIter_tight");
            assert!(
                (ours - tight).norm() * fx < 1e-6,
                "pixel {px}: {} px",
                (ours - tight).norm() * fx
            );
            worst_default = worst_default.max((ours - get("undistortPoints_default")).norm() * fx);
        }
    }
    // The documented difference: OpenCV's default stops before convergence.
    println!("largest difference converged vs OpenCV default: {worst_default:.3e} px");
}
