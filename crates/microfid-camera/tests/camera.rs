//! Camera model, Rodrigues, poses and Jacobians.

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use microfid_camera::rodrigues::skew;
use microfid_camera::{
    CameraError, CameraModel, Distortion, Intrinsics, Pose, UndistortCriteria, frame,
    matrix_to_rvec, rvec_to_matrix, rvec_to_matrix_jacobian,
};
use nalgebra::{DVector, Matrix3, Point2, Point3, Rotation3, Vector3};
use proptest::prelude::*;

type MarkerToCamera = Pose<frame::Marker, frame::Camera>;

fn camera(p: &[f64]) -> CameraModel {
    CameraModel {
        intrinsics: Intrinsics {
            fx: p[0],
            fy: p[1],
            cx: p[2],
            cy: p[3],
            skew: p[4],
        },
        distortion: Distortion {
            k1: p[5],
            k2: p[6],
            p1: p[7],
            p2: p[8],
            k3: p[9],
        },
    }
}

/// Projection as a function of the 19 stacked parameters
/// `[fx, fy, cx, cy, skew, k1, k2, p1, p2, k3, r(3), t(3), X(3)]`.
fn project_params(p: &DVector<f64>) -> Point2<f64> {
    let cam = camera(p.as_slice());
    let r = Vector3::new(p[10], p[11], p[12]);
    let t = Vector3::new(p[13], p[14], p[15]);
    let x = Point3::new(p[16], p[17], p[18]);
    let pc = rvec_to_matrix(&r) * x + t;
    cam.project(&pc).expect("point in front of the camera")
}

fn arb_camera() -> impl Strategy<Value = Vec<f64>> {
    (
        300.0..5000.0f64,
        0.9..1.1f64,
        100.0..900.0f64,
        100.0..700.0f64,
        -1.0..1.0f64,
        -0.3..0.3f64,
        -0.1..0.1f64,
        -0.01..0.01f64,
        -0.01..0.01f64,
        -0.05..0.05f64,
    )
        .prop_map(|(fx, ar, cx, cy, s, k1, k2, p1, p2, k3)| {
            vec![fx, fx * ar, cx, cy, s, k1, k2, p1, p2, k3]
        })
}

fn arb_vec3(lo: f64, hi: f64) -> impl Strategy<Value = Vector3<f64>> {
    (lo..hi, lo..hi, lo..hi).prop_map(|(a, b, c)| Vector3::new(a, b, c))
}

fn assert_close(analytic: f64, numeric: f64, what: &str) {
    let tol = 1e-6 * analytic.abs().max(numeric.abs()).max(1.0);
    assert!(
        (analytic - numeric).abs() <= tol,
        "{what}: analytic {analytic} vs numeric {numeric}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn every_jacobian_block_matches_central_differences(
        cam in arb_camera(),
        rvec in arb_vec3(-1.8, 1.8),
        txy in (-0.5..0.5f64, -0.5..0.5f64),
        tz in 2.0..20.0f64,
        point in arb_vec3(-1.0, 1.0),
    ) {
        let tvec = Vector3::new(txy.0 * tz, txy.1 * tz, tz);
        let model = camera(&cam);
        let (px, jac) = model
            .project_with_jacobian(&rvec, &tvec, &Point3::from(point))
            .unwrap();
        let mut params = DVector::from_vec(cam.clone());
        params.extend(rvec.iter().copied());
        params.extend(tvec.iter().copied());
        params.extend(point.iter().copied());
        let direct = project_params(&params);
        prop_assert!((direct - px).norm() < 1e-9);
        for col in 0..19 {
            let h = 1e-6 * params[col].abs().max(1.0);
            let mut plus = params.clone();
            let mut minus = params.clone();
            plus[col] += h;
            minus[col] -= h;
            let fd = (project_params(&plus) - project_params(&minus)) / (2.0 * h);
            let analytic = match col {
                0..=3 => jac.d_intrinsics.column(col).into_owned(),
                4 => jac.d_skew,
                5..=9 => jac.d_distortion.column(col - 5).into_owned(),
                10..=12 => jac.d_rvec.column(col - 10).into_owned(),
                13..=15 => jac.d_tvec.column(col - 13).into_owned(),
                _ => jac.d_point.column(col - 16).into_owned(),
            };
            for row in 0..2 {
                assert_close(analytic[row], fd[row], &format!("param {col} row {row}"));
            }
        }
    }

    #[test]
    fn rodrigues_jacobian_matches_central_differences(rvec in arb_vec3(-2.0, 2.0)) {
        let jac = rvec_to_matrix_jacobian(&rvec);
        for k in 0..3 {
            let h = 1e-6;
            let mut plus = rvec;
            let mut minus = rvec;
            plus[k] += h;
            minus[k] -= h;
            let fd = (rvec_to_matrix(&plus).matrix() - rvec_to_matrix(&minus).matrix()) / (2.0 * h);
            for i in 0..3 {
                for j in 0..3 {
                    assert_close(jac[(3 * i + j, k)], fd[(i, j)], "dR/dr");
                }
            }
        }
    }

    #[test]
    fn rodrigues_round_trip(axis in arb_vec3(-1.0, 1.0), angle in 0.0..std::f64::consts::PI) {
        prop_assume!(axis.norm() > 1e-3);
        let rvec = axis.normalize() * angle;
        let rot = rvec_to_matrix(&rvec);
        prop_assert!((rot.matrix().determinant() - 1.0).abs() < 1e-12);
        prop_assert!((rot.matrix().transpose() * rot.matrix() - Matrix3::identity()).abs().max() < 1e-12);
        let back = matrix_to_rvec(&rot);
        prop_assert!((back - rvec).norm() < 1e-9, "{rvec} -> {back}");
        // Agrees with nalgebra's independent implementation.
        let na = Rotation3::from_scaled_axis(rvec);
        prop_assert!((na.matrix() - rot.matrix()).abs().max() < 1e-12);
    }

    #[test]
    fn undistort_inverts_distort(cam in arb_camera(), x in -0.4..0.4f64, y in -0.4..0.4f64) {
        let model = camera(&cam);
        let ideal = Point2::new(x, y);
        let distorted = model.distort(ideal);
        let back = model.undistort(distorted).unwrap();
        prop_assert!((back - ideal).norm() < 1e-11);
        let px = model.normalized_to_pixel(ideal);
        let n = model.pixel_to_normalized(px).unwrap();
        prop_assert!((n - ideal).norm() < 1e-11);
    }

    #[test]
    fn pose_inverse_and_composition(
        r1 in arb_vec3(-3.0, 3.0), t1 in arb_vec3(-5.0, 5.0),
        r2 in arb_vec3(-3.0, 3.0), t2 in arb_vec3(-5.0, 5.0),
        p in arb_vec3(-2.0, 2.0),
    ) {
        let a: Pose<frame::Marker, frame::Board> = Pose::from_rvec_tvec(&r1, &t1);
        let b: Pose<frame::Board, frame::Camera> = Pose::from_rvec_tvec(&r2, &t2);
        let p = Point3::from(p);
        let ab: Pose<frame::Marker, frame::Camera> = b * a;
        prop_assert!((ab.transform_point(&p) - b.transform_point(&a.transform_point(&p))).norm() < 1e-12);
        prop_assert!((ab.rotation().matrix().determinant() - 1.0).abs() < 1e-12);
        let inv = ab.inverse();
        prop_assert!((inv.transform_point(&ab.transform_point(&p)) - p).norm() < 1e-12);
        let id = inv * ab;
        prop_assert!(id.translation().norm() < 1e-12);
        prop_assert!(id.rvec().norm() < 1e-12);
        // rvec()/tvec() reproduce the pose.
        let again = MarkerToCamera::from_rvec_tvec(&ab.rvec(), &ab.tvec());
        prop_assert!((again.rotation().matrix() - ab.rotation().matrix()).abs().max() < 1e-12);
    }
}

#[test]
fn rodrigues_near_zero_is_accurate() {
    for &angle in &[0.0, 1e-300, 1e-12, 1e-8, 1e-5, 0.009_999, 0.010_001] {
        let rvec = Vector3::new(0.6, -0.8, 0.0) * angle;
        let rot = rvec_to_matrix(&rvec);
        let expected = Rotation3::from_scaled_axis(rvec);
        assert!(
            (rot.matrix() - expected.matrix()).abs().max() < 1e-15,
            "angle {angle}"
        );
        let back = matrix_to_rvec(&rot);
        assert!(
            (back - rvec).norm() <= 1e-15 + 1e-12 * angle,
            "angle {angle}: {back}"
        );
    }
    // At zero the Jacobian is the generator basis: dR/dr_k = [e_k]x.
    let jac = rvec_to_matrix_jacobian(&Vector3::zeros());
    for k in 0..3 {
        let g = skew(&Vector3::ith(k, 1.0));
        for i in 0..3 {
            for j in 0..3 {
                assert!((jac[(3 * i + j, k)] - g[(i, j)]).abs() < 1e-15);
            }
        }
    }
}

#[test]
fn rodrigues_near_pi_is_accurate() {
    let pi = std::f64::consts::PI;
    for &eps in &[0.0, 1e-14, 1e-10, 1e-6, 1e-3, 0.1] {
        for axis in [
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(1.0, 2.0, -3.0).normalize(),
            Vector3::new(-0.3, 0.1, 0.95).normalize(),
        ] {
            let rvec = axis * (pi - eps);
            let rot = rvec_to_matrix(&rvec);
            let back = matrix_to_rvec(&rot);
            assert!(back.norm() <= pi + 1e-15);
            // Compare as rotations (at exactly π, ±axis are the same rotation).
            let err = (rvec_to_matrix(&back).matrix() - rot.matrix()).abs().max();
            assert!(err < 1e-14, "eps {eps} axis {axis}: {err}");
            if eps > 1e-10 {
                assert!((back - rvec).norm() < 1e-9, "eps {eps}: {back} vs {rvec}");
            }
        }
    }
}

#[test]
fn projection_known_values_and_errors() {
    let cam = CameraModel::pinhole(800.0, 810.0, 320.0, 240.0);
    let px = cam.project(&Point3::new(1.0, -2.0, 4.0)).unwrap();
    assert_eq!(px, Point2::new(320.0 + 200.0, 240.0 - 405.0));
    assert!(matches!(
        cam.project(&Point3::new(0.0, 0.0, 0.0)),
        Err(CameraError::BehindCamera { .. })
    ));
    assert!(matches!(
        cam.project(&Point3::new(0.0, 0.0, -1.0)),
        Err(CameraError::BehindCamera { .. })
    ));
    assert!(matches!(
        cam.project(&Point3::new(f64::NAN, 0.0, 1.0)),
        Err(CameraError::NonFinite { .. })
    ));

    // Distortion by hand for one point.
    let mut cam = cam;
    cam.distortion = Distortion {
        k1: 0.1,
        k2: 0.01,
        p1: 0.001,
        p2: -0.002,
        k3: 0.003,
    };
    let (x, y) = (0.25, -0.5);
    let r2 = x * x + y * y;
    let radial = 1.0 + 0.1 * r2 + 0.01 * r2 * r2 + 0.003 * r2 * r2 * r2;
    let xd = x * radial + 2.0 * 0.001 * x * y - 0.002 * (r2 + 2.0 * x * x);
    let yd = y * radial + 0.001 * (r2 + 2.0 * y * y) + 2.0 * -0.002 * x * y;
    let px = cam.project(&Point3::new(x * 2.0, y * 2.0, 2.0)).unwrap();
    assert!((px.x - (800.0 * xd + 320.0)).abs() < 1e-12);
    assert!((px.y - (810.0 * yd + 240.0)).abs() < 1e-12);
}

#[test]
fn project_points_uses_the_pose() {
    let cam = CameraModel::pinhole(1000.0, 1000.0, 500.0, 500.0);
    let pose = MarkerToCamera::from_rvec_tvec(&Vector3::zeros(), &Vector3::new(0.0, 0.0, 10.0));
    let pts = cam
        .project_points(
            &pose,
            &[Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 1.0, 0.0)],
        )
        .unwrap();
    assert_eq!(
        pts,
        vec![Point2::new(500.0, 500.0), Point2::new(600.0, 600.0)]
    );
    let behind = MarkerToCamera::from_rvec_tvec(&Vector3::zeros(), &Vector3::new(0.0, 0.0, -1.0));
    assert!(cam.project_points(&behind, &[Point3::origin()]).is_err());
}

#[test]
fn camera_matrix_round_trip_and_rejections() {
    let k = Matrix3::new(900.0, 0.5, 310.0, 0.0, 905.0, 250.0, 0.0, 0.0, 1.0);
    let cam = CameraModel::from_camera_matrix(&k, &[0.1, -0.2, 0.001, 0.002, 0.05]).unwrap();
    assert_eq!(cam.camera_matrix(), k);
    assert_eq!(cam.dist_coeffs(), [0.1, -0.2, 0.001, 0.002, 0.05]);
    let four = CameraModel::from_camera_matrix(&k, &[0.1, -0.2, 0.001, 0.002]).unwrap();
    assert_eq!(four.distortion.k3, 0.0);
    assert!(
        CameraModel::from_camera_matrix(&k, &[])
            .unwrap()
            .distortion
            .is_zero()
    );
    for n in [1, 8, 12, 14] {
        assert_eq!(
            CameraModel::from_camera_matrix(&k, &vec![0.0; n]),
            Err(CameraError::UnsupportedDistortion { count: n })
        );
    }
    let mut bad = k;
    bad[(1, 0)] = 1.0;
    assert!(matches!(
        CameraModel::from_camera_matrix(&bad, &[]),
        Err(CameraError::InvalidCameraMatrix { .. })
    ));
    let mut bad = k;
    bad[(0, 0)] = -1.0;
    assert!(matches!(
        CameraModel::from_camera_matrix(&bad, &[]),
        Err(CameraError::InvalidIntrinsics { .. })
    ));
}

#[test]
fn undistort_reports_non_convergence() {
    // Strong barrel distortion folds over beyond r ≈ 1.3: no preimage exists for this x_d.
    let d = Distortion {
        k1: -0.5,
        ..Distortion::none()
    };
    let err = d.undistort(&Point2::new(2.0, 0.0)).unwrap_err();
    assert!(
        matches!(
            err,
            CameraError::UndistortNotConverged { .. } | CameraError::DistortionNotInvertible { .. }
        ),
        "{err:?}"
    );
    // A mirrored preimage (x = -2 maps to x_d = 2 through a negative radial factor) exists but
    // is not physical; whichever the solver meets, it must not be returned.
    // With enough iterations a normal point converges; zero iterations cannot.
    let ok = d.undistort(&Point2::new(0.3, 0.1)).unwrap();
    assert!((d.distort(&ok) - Point2::new(0.3, 0.1)).norm() < 1e-12);
    let none = UndistortCriteria {
        max_iterations: 0,
        tolerance: 1e-12,
    };
    assert!(d.undistort_with(&Point2::new(0.3, 0.1), &none).is_err());
    assert!(d.undistort(&Point2::new(f64::NAN, 0.0)).is_err());
}

#[test]
fn opencv_compatible_undistort_converges_slowly() {
    let d = Distortion {
        k1: -0.3,
        k2: 0.1,
        p1: 0.002,
        p2: -0.001,
        k3: 0.0,
    };
    let k = Intrinsics::new(1000.0, 1000.0, 0.0, 0.0);
    let xd = Point2::new(0.45, -0.35);
    let exact = d.undistort(&xd).unwrap();
    let five = d.undistort_opencv(&xd, &k, 5, None);
    let many = d.undistort_opencv(&xd, &k, 500, Some(1e-12));
    assert!((many - exact).norm() < 1e-12);
    // Five fixed-point iterations leave a visible error at this radius (documented difference).
    assert!((five - exact).norm() > 1e-6);
}

#[test]
fn pose_serde_and_matrix_checks() {
    let pose =
        MarkerToCamera::from_rvec_tvec(&Vector3::new(0.1, -0.2, 0.3), &Vector3::new(1.0, 2.0, 3.0));
    let json = serde_json::to_string(&pose).unwrap();
    assert!(json.contains("rvec") && json.contains("tvec"));
    let back: MarkerToCamera = serde_json::from_str(&json).unwrap();
    assert!(
        (back.rotation().matrix() - pose.rotation().matrix())
            .abs()
            .max()
            < 1e-15
    );
    assert_eq!(back.tvec(), pose.tvec());

    let reflection = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
    assert!(matches!(
        MarkerToCamera::try_from_matrix(&reflection, &Vector3::zeros(), 1e-9),
        Err(CameraError::NotARotation { .. })
    ));
    let good =
        MarkerToCamera::try_from_matrix(pose.rotation().matrix(), &pose.tvec(), 1e-9).unwrap();
    assert_eq!(good, pose);
    let h = pose.to_homogeneous();
    assert_eq!(h[(0, 3)], 1.0);
    assert_eq!(h[(3, 3)], 1.0);

    let cam = CameraModel::pinhole(500.0, 500.0, 1.0, 2.0);
    let s = serde_json::to_string(&cam).unwrap();
    let back: CameraModel = serde_json::from_str(&s).unwrap();
    assert_eq!(back, cam);
}
