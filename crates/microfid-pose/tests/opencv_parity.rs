//! Parity with OpenCV 4.12 (`tools/opencv_ref/pose.py` → `testdata/opencv/pose/`, run
//! through `tools/opencv_reference.py pose`).

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use microfid_camera::frame::{Board, Camera};
use microfid_camera::{CameraModel, Pose};
use microfid_pose::{
    PnpConfig, apply_homography, homography_dlt, refine_homography, solve_planar_pnp_with,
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
    for name in ["homography.json", "pnp.json"] {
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

/// `‖a − b‖_F / ‖b‖_F`; both are normalised to `H[2][2] = 1`.
fn h_diff(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (a - b).norm() / b.norm()
}

#[test]
fn homography_matches_find_homography() {
    let data = load("homography.json");
    let (mut exact, mut over) = (0, 0);
    let mut worst_refined: f64 = 0.0;
    for (i, case) in data["cases"].as_array().unwrap().iter().enumerate() {
        let src = points2(&case["src"]);
        let dst = points2(&case["dst"]);
        let cv = mat3(&case["findHomography"]);
        let ours = homography_dlt(&src, &dst).unwrap();
        let kind = case["kind"].as_str().unwrap();
        // Unrefined DLT: the numpy restatement of the same algorithm (isotropic Hartley
        // normalisation, smallest right singular vector) on every case.
        let hartley = mat3(&case["dlt_hartley"]);
        let err = h_diff(&ours, &hartley);
        assert!(
            err < 1e-9,
            "case {i} ({kind}): DLT vs numpy Hartley DLT {err:e}"
        );
        let kernel = mat3(&case["dlt_opencv_kernel"]);
        let vs_kernel = h_diff(&ours, &kernel);
        if src.len() == 4 || kind == "exact" {
            // Four points (exact solve on both sides), or exactly consistent data (> 4 points,
            // where OpenCV's LM cannot move its kernel's solution): findHomography itself.
            let err = h_diff(&ours, &cv);
            assert!(
                err < 1e-9,
                "case {i} ({kind}, {} points): {err:e}",
                src.len()
            );
            let refined = refine_homography(&ours, &src, &dst, 10).unwrap();
            let err = h_diff(&refined, &cv);
            assert!(err < 1e-9, "case {i} ({kind}): refined {err:e}");
            exact += 1;
        } else {
            // More points, inconsistent data (float32 rounding or noise): OpenCV refines its
            // kernel's DLT by LM on the geometric error; so do we, for comparison. The kernel
            // normalises per axis by the mean absolute deviation, microfid isotropically, so
            // the unrefined algebraic minimisers differ (printed, see docs/opencv-parity.md).
            let refined = refine_homography(&ours, &src, &dst, 10).unwrap();
            let err = h_diff(&refined, &cv);
            let cost = |h: &Matrix3<f64>| -> f64 {
                src.iter()
                    .zip(&dst)
                    .map(|(s, d)| (apply_homography(h, s).unwrap() - d).norm_squared())
                    .sum()
            };
            let (ours_cost, cv_cost) = (cost(&refined), cost(&cv));
            println!(
                "case {i} (noise {}): unrefined vs OpenCV's kernel {vs_kernel:.2e}; refined \
                 |H - H_cv|/|H_cv| = {err:.2e}, cost {ours_cost:.6e} vs OpenCV {cv_cost:.6e}",
                f(&case["noise_px"])
            );
            worst_refined = worst_refined.max(err);
            // With noise, OpenCV's LM converges to the geometric minimum and so does ours. On
            // the noise-free float32-rounded cases the cost is ~1e-9 px² and OpenCV's LM stops
            // (relative step below FLT_EPSILON) within 2e-10 of its kernel's algebraic
            // solution, so there parity is limited by the normalisation difference above;
            // microfid's minimum must be at least as good.
            let tol = if f(&case["noise_px"]) > 0.0 {
                REFINED_TOL_NOISY
            } else {
                REFINED_TOL_ROUNDED
            };
            assert!(
                err < tol,
                "case {i} (noise {}): {err:e}",
                f(&case["noise_px"])
            );
            assert!(
                ours_cost <= cv_cost * (1.0 + 1e-9),
                "case {i}: {ours_cost} > {cv_cost}"
            );
            over += 1;
        }
    }
    println!("worst refined difference {worst_refined:.2e}");
    assert!(
        exact >= 7 && over >= 6,
        "{exact} exact, {over} refined cases"
    );
}

/// Refined homographies on noisy data (> 4 points; measured 1.5e-10).
const REFINED_TOL_NOISY: f64 = 1e-9;
/// Refined homographies on noise-free data rounded to float32 (> 4 points; measured 8.3e-8):
/// see the comment at its use.
const REFINED_TOL_ROUNDED: f64 = 1e-7;

/// Our two unrefined IPPE solutions on OpenCV's own undistorted points
/// (`cv::undistortPoints`, 5 iterations, which is what `solvePnPGeneric` hands to IPPE), through
/// an identity camera: the same input on both sides, so the comparison is of IPPE alone.
fn raw_ippe(case: &Value) -> Vec<Pose<Board, Camera>> {
    let identity = CameraModel::from_camera_matrix(&Matrix3::identity(), &[]).unwrap();
    let obj = points3(&case["object_points"]);
    let normalized = points2(&case["normalized_points_undistortPoints"]);
    let unrefined = PnpConfig {
        refine: false,
        ..PnpConfig::default()
    };
    let raw = solve_planar_pnp_with::<Board>(&identity, &obj, &normalized, &unrefined).unwrap();
    let mut out = vec![raw.best.pose];
    out.extend(raw.alternative.map(|a| a.pose));
    out
}

/// Worst (rotation, translation) difference of OpenCV's raw solutions, each matched to the
/// closer of ours.
fn raw_diff(ours: &[Pose<Board, Camera>], case: &Value) -> (f64, f64) {
    let sols = case["solutions"].as_array().unwrap();
    assert_eq!(sols.len(), 2, "OpenCV's IPPE returns two solutions");
    let mut worst: (f64, f64) = (0.0, 0.0);
    for sol in sols {
        let cv = cv_pose(sol);
        let (dr, dt) = ours
            .iter()
            .map(|p| pose_diff(p, &cv))
            .min_by(|a, b| (a.0 + a.1).total_cmp(&(b.0 + b.1)))
            .unwrap();
        worst = (worst.0.max(dr), worst.1.max(dt));
    }
    worst
}

fn check_group(group: &str, tol: f64) -> (f64, f64) {
    let data = load("pnp.json");
    let mut worst_raw: (f64, f64) = (0.0, 0.0);
    for (i, case) in data[group].as_array().unwrap().iter().enumerate() {
        let cam = camera(case);
        let obj = points3(&case["object_points"]);
        let img = points2(&case["image_points"]);
        let ours = solve_planar_pnp_with::<Board>(&cam, &obj, &img, &PnpConfig::default()).unwrap();
        let refined_cv = cv_pose(&case["refined_best"]);
        let raw_cv = cv_pose(&case["solutions"][0]);
        let (dr, dt) = pose_diff(&ours.best.pose, &refined_cv);
        let (raw_dr, raw_dt) = pose_diff(&ours.best.pose, &raw_cv);
        let (cv_dr, cv_dt) = pose_diff(&raw_cv, &refined_cv);
        println!(
            "{group} {i} (noise {}): vs refined OpenCV {dr:.1e} rad {dt:.1e}; ours refined vs \
             OpenCV's raw {raw_dr:.1e} rad {raw_dt:.1e}; OpenCV raw vs its refined {cv_dr:.1e} \
             rad {cv_dt:.1e}",
            f(&case["noise_px"])
        );
        assert!(
            dr < tol && dt < tol,
            "{group} {i}: refined differs by {dr:e} rad, {dt:e}"
        );
        if group == "iterative_board" {
            // SOLVEPNP_ITERATIVE's own output (its LM, before solvePnPRefineLM) against our
            // converged pose.
            assert!(
                raw_dr < tol && raw_dt < tol,
                "{group} {i}: OpenCV's raw ITERATIVE differs by {raw_dr:e} rad, {raw_dt:e}"
            );
            worst_raw = (worst_raw.0.max(raw_dr), worst_raw.1.max(raw_dt));
        } else {
            // IPPE / IPPE_SQUARE before any refinement, both solutions, same input points.
            let (dr, dt) = raw_diff(&raw_ippe(case), case);
            println!("{group} {i}: raw IPPE, both solutions: {dr:.1e} rad {dt:.1e}");
            if group == "ippe_square" || f(&case["noise_px"]) == 0.0 {
                assert!(
                    dr < tol && dt < tol,
                    "{group} {i}: raw IPPE differs by {dr:e} rad, {dt:e}"
                );
            }
            worst_raw = (worst_raw.0.max(dr), worst_raw.1.max(dt));
        }
    }
    println!(
        "{group}: worst raw difference {:.1e} rad {:.1e}",
        worst_raw.0, worst_raw.1
    );
    worst_raw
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
