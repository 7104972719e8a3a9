//! Parity with OpenCV 4.12 (`tools/opencv_ref/pose.py` → `testdata/opencv/pose/`).

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use microfid_camera::frame::{Board, Camera};
use microfid_camera::{CameraModel, Pose};
use microfid_pose::{
    PnpConfig, apply_homography, homography_dlt, refine_homography, solve_planar_pnp_with,
};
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

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

fn vec3(v: &Value) -> Vector3<f64> {
    Vector3::new(f(&v[0]), f(&v[1]), f(&v[2]))
}

fn mat3(v: &Value) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| f(&v[i][j]))
}

fn points2(v: &Value) -> Vec<Point2<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| Point2::new(f(&p[0]), f(&p[1])))
        .collect()
}

fn points3(v: &Value) -> Vec<Point3<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| Point3::from(vec3(p)))
        .collect()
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

fn cv_pose(v: &Value) -> Pose<Board, Camera> {
    Pose::from_rvec_tvec(&vec3(&v["rvec"]), &vec3(&v["tvec"]))
}

/// (rotation difference in rad, relative translation difference).
fn pose_diff(a: &Pose<Board, Camera>, b: &Pose<Board, Camera>) -> (f64, f64) {
    (
        a.rotation_angle_to(b),
        (a.tvec() - b.tvec()).norm() / b.tvec().norm(),
    )
}

#[test]
fn homography_matches_find_homography() {
    let data = load("homography.json");
    for (i, case) in data["cases"].as_array().unwrap().iter().enumerate() {
        let src = points2(&case["src"]);
        let dst = points2(&case["dst"]);
        let cv = mat3(&case["findHomography"]);
        let ours = homography_dlt(&src, &dst).unwrap();
        if src.len() == 4 {
            // Four points: both solve exactly.
            let err = (ours - cv).norm() / cv.norm();
            assert!(err < 1e-9, "case {i}: {err:e}");
        } else {
            // More points (inputs rounded to float32 by the script, so inconsistent at 1e-5 px
            // even without noise): OpenCV refines the DLT by LM on the geometric error; so do
            // we, for comparison.
            // OpenCV's LM stops at a relative step of FLT_EPSILON (~1.2e-7), so parity is
            // limited to ~1e-7; microfid's minimum must be at least as good.
            let refined = refine_homography(&ours, &src, &dst, 10).unwrap();
            let err = (refined - cv).norm() / cv.norm();
            let cost = |h: &Matrix3<f64>| -> f64 {
                src.iter()
                    .zip(&dst)
                    .map(|(s, d)| (apply_homography(h, s).unwrap() - d).norm_squared())
                    .sum()
            };
            let (ours_cost, cv_cost) = (cost(&refined), cost(&cv));
            println!(
                "case {i}: |H - H_cv|/|H_cv| = {err:.2e}, cost {ours_cost:.6e} vs OpenCV {cv_cost:.6e}"
            );
            assert!(
                err < 1e-6,
                "case {i} (noise {}): {err:e}",
                f(&case["noise_px"])
            );
            assert!(
                ours_cost <= cv_cost * (1.0 + 1e-9),
                "case {i}: {ours_cost} > {cv_cost}"
            );
        }
    }
}

fn check_group(group: &str, tol: f64) {
    let data = load("pnp.json");
    let unrefined = PnpConfig {
        refine: false,
        ..PnpConfig::default()
    };
    for (i, case) in data[group].as_array().unwrap().iter().enumerate() {
        let cam = camera(case);
        let obj = points3(&case["object_points"]);
        let img = points2(&case["image_points"]);
        let ours = solve_planar_pnp_with::<Board>(&cam, &obj, &img, &PnpConfig::default()).unwrap();
        let refined_cv = cv_pose(&case["refined_best"]);
        let (dr, dt) = pose_diff(&ours.best.pose, &refined_cv);
        let (raw_dr, raw_dt) = pose_diff(&ours.best.pose, &cv_pose(&case["solutions"][0]));
        println!(
            "{group} {i}: vs refined OpenCV {dr:.1e} rad {dt:.1e}; vs OpenCV's unrefined {raw_dr:.1e} rad {raw_dt:.1e}"
        );
        assert!(
            dr < tol && dt < tol,
            "{group} {i}: refined differs by {dr:e} rad, {dt:e}"
        );
        if f(&case["noise_px"]) == 0.0 && group != "iterative_board" {
            // Noise-free: OpenCV's IPPE solutions themselves, both of them, without refinement.
            let raw = solve_planar_pnp_with::<Board>(&cam, &obj, &img, &unrefined).unwrap();
            let sols = case["solutions"].as_array().unwrap();
            let (dr, dt) = pose_diff(&raw.best.pose, &cv_pose(&sols[0]));
            assert!(
                dr < tol && dt < tol,
                "{group} {i}: IPPE best differs by {dr:e} rad, {dt:e}"
            );
            let alt = raw.alternative.expect("two solutions");
            let (dr, dt) = pose_diff(&alt.pose, &cv_pose(&sols[1]));
            assert!(
                dr < tol && dt < tol,
                "{group} {i}: IPPE alternative differs by {dr:e} rad, {dt:e}"
            );
        }
    }
}

#[test]
fn ippe_square_matches_opencv() {
    check_group("ippe_square", 1e-6);
}

#[test]
fn board_pnp_matches_opencv_iterative() {
    check_group("iterative_board", 1e-6);
}

#[test]
fn general_planar_ippe_matches_opencv() {
    check_group("ippe_general", 1e-6);
}
