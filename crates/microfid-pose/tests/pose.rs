//! Planar PnP, homographies, covariance and relative poses.

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use microfid_camera::frame::{Board, Camera, Marker};
use microfid_camera::{CameraModel, Distortion, Pose, rvec_to_matrix};
use microfid_pose::CornerNoise::EdgeLines;
use microfid_pose::{
    CLEAR_CHI2_GAP, CornerNoise, EdgeLineNoise, PnpConfig, PoseError, PoseWithCovariance,
    apply_homography, assess_ambiguity, assess_square_marker, homography_dlt, invert_homography,
    pose_covariance, refine_homography, refine_pose, relative_marker_pose, relative_pose,
    reprojection_rms, solve_planar_pnp, solve_planar_pnp_with, solve_square_marker,
    square_marker_points,
};
use nalgebra::{Matrix3, Matrix6, Point2, Point3, Rotation3, Vector2, Vector3, Vector6};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// A marker of side 1 whose centre is at `centre` (camera frame), tilted by `tilt` radians
/// about an in-plane axis at angle `axis_angle`, turned by `spin` about its normal, facing the
/// camera (marker Z towards the camera).
fn facing_pose(
    centre: Vector3<f64>,
    tilt: f64,
    axis_angle: f64,
    spin: f64,
) -> Pose<Marker, Camera> {
    let face = rvec_to_matrix(&Vector3::new(std::f64::consts::PI, 0.0, 0.0));
    let spin = rvec_to_matrix(&Vector3::new(0.0, 0.0, spin));
    let tilt = rvec_to_matrix(&(Vector3::new(axis_angle.cos(), axis_angle.sin(), 0.0) * tilt));
    let rot = tilt * face * spin;
    let t = centre - rot * Vector3::new(0.5, 0.5, 0.0);
    Pose::new(rot, t)
}

fn corners_of(camera: &CameraModel, pose: &Pose<Marker, Camera>, side: f64) -> [Point2<f64>; 4] {
    let p = camera
        .project_points(pose, &square_marker_points(side))
        .expect("in front");
    [p[0], p[1], p[2], p[3]]
}

fn scaled(pose: &Pose<Marker, Camera>, side: f64) -> Pose<Marker, Camera> {
    // The facing_pose helper is built for side 1; scale the translation for side `side`.
    Pose::new(*pose.rotation(), pose.translation() * side)
}

fn distorted_camera() -> CameraModel {
    CameraModel {
        distortion: Distortion {
            k1: -0.12,
            k2: 0.05,
            p1: 0.0008,
            p2: -0.0005,
            k3: -0.01,
        },
        ..CameraModel::pinhole(2000.0, 2010.0, 650.0, 470.0)
    }
}

fn assert_pose_close<F>(got: &Pose<F, Camera>, truth: &Pose<F, Camera>, tol: f64, what: &str) {
    let rot_err = got.rotation_angle_to(truth);
    let t_err = (got.tvec() - truth.tvec()).norm() / truth.tvec().norm();
    assert!(
        rot_err < tol && t_err < tol,
        "{what}: rotation {rot_err:e} rad, translation {t_err:e}"
    );
}

#[test]
fn noise_free_markers_recover_the_true_pose() {
    let mut rng = StdRng::seed_from_u64(1);
    // (camera, depth giving ~60 px markers)
    let cameras = [
        (
            CameraModel::pinhole(2000.0, 2000.0, 640.0, 480.0),
            2000.0 / 60.0,
        ),
        (distorted_camera(), 2000.0 / 60.0),
        // Near-affine: long focal length, far away.
        (
            CameraModel::pinhole(60_000.0, 60_000.0, 640.0, 480.0),
            1000.0,
        ),
    ];
    for (camera, depth) in cameras {
        let f = camera.intrinsics.fx;
        for i in 0..200 {
            let tilt = (i % 61) as f64 * std::f64::consts::PI / 180.0;
            let px = Vector3::new(
                rng.random_range(-500.0..500.0),
                rng.random_range(-400.0..400.0),
                f,
            );
            let centre = px / f * depth;
            let side = [1.0, 30.0, 0.05][i % 3];
            let truth = scaled(
                &facing_pose(
                    centre,
                    tilt,
                    rng.random_range(0.0..6.3),
                    rng.random_range(-3.1..3.1),
                ),
                side,
            );
            let corners = corners_of(&camera, &truth, side);
            let solved = solve_square_marker(&camera, side, &corners).unwrap();
            assert_pose_close(
                &solved.best.pose,
                &truth,
                1e-9,
                &format!("f {f} tilt {tilt} #{i}"),
            );
            assert!(solved.best.rms_error_px < 1e-9);
            if let Some(alt) = solved.alternative {
                assert!(alt.rms_error_px >= solved.best.rms_error_px);
                assert!(solved.error_ratio >= 1.0);
            }
        }
    }
}

#[test]
fn both_ippe_solutions_are_valid_in_a_near_affine_view() {
    let camera = CameraModel::pinhole(60_000.0, 60_000.0, 640.0, 480.0);
    let truth = facing_pose(Vector3::new(0.5, -0.3, 1000.0), 0.5, 0.7, 0.2);
    let corners = corners_of(&camera, &truth, 1.0);
    let unrefined = PnpConfig {
        refine: false,
        ..PnpConfig::default()
    };
    for config in [unrefined, PnpConfig::default()] {
        let solved =
            solve_planar_pnp_with::<Marker>(&camera, &square_marker_points(1.0), &corners, &config)
                .unwrap();
        let alt = solved.alternative.expect("two distinct solutions");
        // Both explain the image to well below the usual corner noise …
        assert!(solved.best.rms_error_px < 1e-9);
        assert!(
            alt.rms_error_px < 0.05,
            "alternative error {}",
            alt.rms_error_px
        );
        // … yet they differ: the alternative flips the tilt (about 2 × 0.5 rad apart).
        let angle = solved.best.pose.rotation_angle_to(&alt.pose);
        assert!(angle > 0.5, "solutions only {angle} rad apart");
        // Both put the marker in front of the camera, at about the same distance.
        assert!(alt.pose.tvec().z > 0.0);
        assert!((alt.pose.tvec().z - truth.tvec().z).abs() < 0.01 * truth.tvec().z);
        assert!(solved.error_ratio > 1.0);
        assert!(solved.is_ambiguous(f64::INFINITY) && !solved.is_ambiguous(1.0));
    }
}

#[test]
fn fronto_parallel_view_has_one_solution() {
    let camera = CameraModel::pinhole(2000.0, 2000.0, 640.0, 480.0);
    // Marker centred on the optical axis and exactly fronto-parallel.
    let truth = facing_pose(Vector3::new(0.0, 0.0, 30.0), 0.0, 0.0, 0.3);
    let solved = solve_square_marker(&camera, 1.0, &corners_of(&camera, &truth, 1.0)).unwrap();
    assert_pose_close(&solved.best.pose, &truth, 1e-9, "fronto");
    assert!(solved.alternative.is_none());
    assert_eq!(solved.error_ratio, f64::INFINITY);
}

fn board_points(rows: usize, cols: usize, pitch: f64) -> Vec<Point3<f64>> {
    (0..rows)
        .flat_map(|r| (0..cols).map(move |c| Point3::new(c as f64 * pitch, r as f64 * pitch, 0.0)))
        .collect()
}

#[test]
fn board_of_many_coplanar_points() {
    let camera = distorted_camera();
    let object = board_points(6, 8, 2.0);
    let truth: Pose<Board, Camera> = Pose::from_rvec_tvec(
        &Vector3::new(2.6, 0.3, -0.2),
        &Vector3::new(-6.0, -4.0, 120.0),
    );
    let image = camera.project_points(&truth, &object).unwrap();
    let solved = solve_planar_pnp::<Board>(&camera, &object, &image).unwrap();
    assert_pose_close(&solved.best.pose, &truth, 1e-9, "board");
    // The same board in a plane that is not z = 0.
    let to_tilted: Pose<Board, Board> =
        Pose::from_rvec_tvec(&Vector3::new(0.3, -0.4, 0.2), &Vector3::new(1.0, 2.0, 3.0));
    let tilted_object: Vec<_> = object
        .iter()
        .map(|p| to_tilted.transform_point(p))
        .collect();
    let tilted_truth = truth * to_tilted.inverse();
    let solved = solve_planar_pnp::<Board>(&camera, &tilted_object, &image).unwrap();
    assert_pose_close(&solved.best.pose, &tilted_truth, 1e-9, "tilted plane");
    // Not planar.
    let mut bent = object.clone();
    bent[5].z = 1.0;
    assert!(matches!(
        solve_planar_pnp::<Board>(&camera, &bent, &image),
        Err(PoseError::NotPlanar { .. })
    ));
}

#[test]
fn pnp_input_errors_are_typed() {
    let camera = CameraModel::pinhole(1000.0, 1000.0, 0.0, 0.0);
    let obj = square_marker_points(1.0);
    let img = [
        Point2::new(0.0, 0.0),
        Point2::new(10.0, 0.0),
        Point2::new(10.0, 10.0),
    ];
    assert!(matches!(
        solve_planar_pnp::<Marker>(&camera, &obj, &img),
        Err(PoseError::LengthMismatch { .. })
    ));
    assert!(matches!(
        solve_planar_pnp::<Marker>(&camera, &obj[..3], &img),
        Err(PoseError::TooFewPoints { .. })
    ));
    let nan = [Point2::new(f64::NAN, 0.0); 4];
    assert!(matches!(
        solve_square_marker(&camera, 1.0, &nan),
        Err(PoseError::NonFinite { .. })
    ));
    let ok = [
        Point2::new(0.0, 0.0),
        Point2::new(10.0, 0.0),
        Point2::new(10.0, 10.0),
        Point2::new(0.0, 10.0),
    ];
    assert!(matches!(
        solve_square_marker(&camera, -1.0, &ok),
        Err(PoseError::InvalidParameter { .. })
    ));
    let collinear = [
        Point2::new(0.0, 0.0),
        Point2::new(10.0, 0.0),
        Point2::new(20.0, 0.0),
        Point2::new(0.0, 10.0),
    ];
    assert!(matches!(
        solve_square_marker(&camera, 1.0, &collinear),
        Err(PoseError::Degenerate { .. })
    ));
}

fn random_homography(rng: &mut StdRng) -> Matrix3<f64> {
    Matrix3::new(
        rng.random_range(5.0..15.0),
        rng.random_range(-3.0..3.0),
        rng.random_range(100.0..500.0),
        rng.random_range(-3.0..3.0),
        rng.random_range(5.0..15.0),
        rng.random_range(100.0..500.0),
        rng.random_range(-0.02..0.02),
        rng.random_range(-0.02..0.02),
        1.0,
    )
}

#[test]
fn homography_recovers_exact_maps() {
    let mut rng = StdRng::seed_from_u64(7);
    for n in [4usize, 5, 9, 48] {
        for _ in 0..50 {
            let h = random_homography(&mut rng);
            let src: Vec<Point2<f64>> = (0..n)
                .map(|_| Point2::new(rng.random_range(0.0..6.0), rng.random_range(0.0..6.0)))
                .collect();
            let Ok(dst) = src
                .iter()
                .map(|p| apply_homography(&h, p))
                .collect::<Result<Vec<_>, _>>()
            else {
                continue;
            };
            let got = match homography_dlt(&src, &dst) {
                Ok(g) => g,
                // Random 4-point sets can be nearly collinear; those must be reported, not solved.
                Err(PoseError::Degenerate { .. }) if n == 4 => continue,
                Err(e) => panic!("{e}"),
            };
            assert_eq!(got[(2, 2)], 1.0);
            let err = (got - h).norm() / h.norm();
            assert!(err < 1e-9, "n = {n}: relative error {err:e}");
            let inv = invert_homography(&got).unwrap();
            assert!(((inv * got) / (inv * got)[(2, 2)] - Matrix3::identity()).norm() < 1e-9);
            assert_eq!(inv[(2, 2)], 1.0);
        }
    }
}

#[test]
fn homography_degeneracies_are_reported() {
    let sq = [
        Point2::new(0.0, 0.0),
        Point2::new(1.0, 0.0),
        Point2::new(1.0, 1.0),
        Point2::new(0.0, 1.0),
    ];
    assert!(matches!(
        homography_dlt(&sq[..3], &sq[..3]),
        Err(PoseError::TooFewPoints { .. })
    ));
    assert!(matches!(
        homography_dlt(&sq, &sq[..3]),
        Err(PoseError::LengthMismatch { .. })
    ));
    let mut nan = sq;
    nan[2].x = f64::INFINITY;
    assert!(matches!(
        homography_dlt(&nan, &sq),
        Err(PoseError::NonFinite { .. })
    ));
    assert!(matches!(
        homography_dlt(&sq, &nan),
        Err(PoseError::NonFinite { .. })
    ));
    let repeated = [sq[0], sq[1], sq[1], sq[3]];
    assert!(matches!(
        homography_dlt(&repeated, &sq),
        Err(PoseError::Degenerate { .. })
    ));
    let collinear = [sq[0], sq[1], Point2::new(2.0, 0.0), sq[3]];
    assert!(matches!(
        homography_dlt(&sq, &collinear),
        Err(PoseError::Degenerate { .. })
    ));
    let line: Vec<_> = (0..8)
        .map(|i| Point2::new(i as f64, 2.0 * i as f64))
        .collect();
    let other: Vec<_> = (0..8)
        .map(|i| Point2::new(i as f64, (i * i) as f64))
        .collect();
    assert!(matches!(
        homography_dlt(&line, &other),
        Err(PoseError::Degenerate { .. })
    ));
    let same = [sq[0]; 5];
    assert!(matches!(
        homography_dlt(&same, &same),
        Err(PoseError::Degenerate { .. })
    ));
    // A point on the horizon cannot be mapped.
    let h = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0);
    assert!(apply_homography(&h, &Point2::new(-1.0, 3.0)).is_err());
    assert!(invert_homography(&Matrix3::zeros()).is_err());
}

#[test]
fn homography_refinement_lowers_the_geometric_error() {
    let mut rng = StdRng::seed_from_u64(3);
    let noise = Normal::new(0.0, 0.5).unwrap();
    let h = random_homography(&mut rng);
    let src: Vec<_> = (0..30)
        .map(|_| Point2::new(rng.random_range(0.0..6.0), rng.random_range(0.0..6.0)))
        .collect();
    let dst: Vec<_> = src
        .iter()
        .map(|p| {
            apply_homography(&h, p).unwrap()
                + nalgebra::Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng))
        })
        .collect();
    let cost = |h: &Matrix3<f64>| -> f64 {
        src.iter()
            .zip(&dst)
            .map(|(s, d)| (apply_homography(h, s).unwrap() - d).norm_squared())
            .sum()
    };
    let dlt = homography_dlt(&src, &dst).unwrap();
    let refined = refine_homography(&dlt, &src, &dst, 10).unwrap();
    assert!(cost(&refined) < cost(&dlt));
    assert_eq!(refined[(2, 2)], 1.0);
    // The refined map is a stationary point: more iterations barely change it.
    let more = refine_homography(&refined, &src, &dst, 50).unwrap();
    assert!((cost(&more) - cost(&refined)).abs() <= 1e-9 * cost(&refined));
}

#[test]
fn refinement_converges_from_a_perturbed_start() {
    let camera = distorted_camera();
    let object = board_points(4, 4, 1.5);
    let truth: Pose<Board, Camera> =
        Pose::from_rvec_tvec(&Vector3::new(0.2, 2.9, 0.1), &Vector3::new(1.0, -2.0, 60.0));
    let image = camera.project_points(&truth, &object).unwrap();
    let start: Pose<Board, Camera> = Pose::from_rvec_tvec(
        &(truth.rvec() + Vector3::new(0.03, -0.02, 0.05)),
        &(truth.tvec() + Vector3::new(0.5, 0.3, -2.0)),
    );
    let refined = refine_pose(&camera, &object, &image, &start, &PnpConfig::default()).unwrap();
    assert_pose_close(&refined.pose, &truth, 1e-9, "refined");
    assert!(refined.rms_error_px < 1e-9 && refined.iterations > 0);
    assert!(reprojection_rms(&camera, &start, &object, &image).unwrap() > 1.0);
}

/// Monte Carlo: the covariance predicted from the Jacobian matches the scatter of solutions
/// under Gaussian corner noise, and scales with σ².
#[test]
fn covariance_matches_monte_carlo_and_scales_with_sigma_squared() {
    let camera = CameraModel::pinhole(2000.0, 2000.0, 640.0, 480.0);
    let object = board_points(6, 8, 1.0);
    let truth: Pose<Board, Camera> = Pose::from_rvec_tvec(
        &Vector3::new(2.7, 0.4, 0.1),
        &Vector3::new(-3.0, -2.0, 40.0),
    );
    let clean = camera.project_points(&truth, &object).unwrap();
    let sigma = 0.2;
    let predicted = pose_covariance(&camera, &truth, &object, sigma).unwrap();
    let doubled = pose_covariance(&camera, &truth, &object, 2.0 * sigma).unwrap();
    assert!(
        (doubled.covariance - predicted.covariance * 4.0).norm()
            <= 1e-12 * doubled.covariance.norm()
    );
    assert!(predicted.rotation_angle_std() > 0.0 && predicted.translation_norm_std() > 0.0);

    let mut rng = StdRng::seed_from_u64(11);
    let noise = Normal::new(0.0, sigma).unwrap();
    let trials = 400;
    let mut scatter = Matrix6::zeros();
    for _ in 0..trials {
        let noisy: Vec<_> = clean
            .iter()
            .map(|p| p + nalgebra::Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)))
            .collect();
        let est = solve_planar_pnp::<Board>(&camera, &object, &noisy)
            .unwrap()
            .best
            .pose;
        // Perturbation of the estimate from the truth in the convention of PoseWithCovariance.
        let d_rot = Rotation3::from_matrix_unchecked(
            est.rotation().matrix() * truth.rotation().matrix().transpose(),
        );
        let delta = microfid_camera::matrix_to_rvec(&d_rot);
        let dt = est.tvec() - truth.tvec();
        let xi = Vector6::new(delta.x, delta.y, delta.z, dt.x, dt.y, dt.z);
        scatter += xi * xi.transpose();
    }
    scatter /= trials as f64;
    for i in 0..6 {
        let ratio = scatter[(i, i)] / predicted.covariance[(i, i)];
        // 400 samples: the variance estimate is within ±25 % with overwhelming probability.
        assert!(
            (0.75..1.33).contains(&ratio),
            "parameter {i}: empirical/predicted = {ratio}"
        );
    }
}

/// Rank-one covariances make the propagated covariance equal `v vᵀ` with `v` the directional
/// derivative of the operation, which we check against finite differences.
#[test]
fn covariance_propagation_matches_finite_differences() {
    type Cam = PoseWithCovariance<Marker, Camera>;
    let a_pose: Pose<Marker, Camera> =
        Pose::from_rvec_tvec(&Vector3::new(0.3, -2.0, 0.5), &Vector3::new(1.0, 2.0, 30.0));
    let b_pose: Pose<Marker, Camera> = Pose::from_rvec_tvec(
        &Vector3::new(2.9, 0.1, -0.3),
        &Vector3::new(-3.0, 1.0, 28.0),
    );
    let xi_of = |est: &Pose<Marker, Marker>, base: &Pose<Marker, Marker>| {
        let d = Rotation3::from_matrix_unchecked(
            est.rotation().matrix() * base.rotation().matrix().transpose(),
        );
        let r = microfid_camera::matrix_to_rvec(&d);
        let t = est.tvec() - base.tvec();
        Vector6::new(r.x, r.y, r.z, t.x, t.y, t.z)
    };
    let perturb = |p: &Pose<Marker, Camera>, xi: &Vector6<f64>| -> Pose<Marker, Camera> {
        Pose::new(
            rvec_to_matrix(&Vector3::new(xi[0], xi[1], xi[2])) * p.rotation(),
            p.translation() + Vector3::new(xi[3], xi[4], xi[5]),
        )
    };
    let base = relative_pose(&a_pose, &b_pose);
    let h = 1e-6;
    for which in 0..2 {
        for k in 0..6 {
            let e = Vector6::ith(k, 1.0);
            let (ca, cb) = if which == 0 {
                (e * e.transpose(), Matrix6::zeros())
            } else {
                (Matrix6::zeros(), e * e.transpose())
            };
            let a = Cam {
                pose: a_pose,
                covariance: ca,
            };
            let b = Cam {
                pose: b_pose,
                covariance: cb,
            };
            let rel = relative_marker_pose(3, &a, 9, &b);
            assert_eq!((rel.reference_id, rel.target_id), (3, 9));
            let fd = |s: f64| {
                let (pa, pb) = if which == 0 {
                    (perturb(&a_pose, &(e * s)), b_pose)
                } else {
                    (a_pose, perturb(&b_pose, &(e * s)))
                };
                xi_of(&relative_pose(&pa, &pb), &base)
            };
            let v = (fd(h) - fd(-h)) / (2.0 * h);
            let expected = v * v.transpose();
            let err = (rel.pose.covariance - expected).norm();
            assert!(
                err < 1e-6 * expected.norm().max(1.0),
                "factor {which} dir {k}: {err:e}"
            );
            // The relative pose itself is exact.
            let r = rel.pose.pose;
            assert!((r.rotation().matrix() - base.rotation().matrix()).norm() < 1e-12);
        }
    }
    // Relative pose semantics: target point → reference frame.
    let p = Point3::new(0.2, 0.7, 0.0);
    let via_camera = a_pose
        .inverse()
        .transform_point(&b_pose.transform_point(&p));
    assert!((base.transform_point(&p) - via_camera).norm() < 1e-12);
}

#[test]
fn pnp_rotation_is_proper() {
    let camera = distorted_camera();
    let truth = facing_pose(Vector3::new(1.0, 2.0, 40.0), 0.9, 2.0, 1.0);
    let solved = solve_square_marker(&camera, 1.0, &corners_of(&camera, &truth, 1.0)).unwrap();
    for pose in [Some(solved.best.pose), solved.alternative.map(|a| a.pose)]
        .into_iter()
        .flatten()
    {
        let m = pose.rotation().matrix();
        assert!((m.determinant() - 1.0).abs() < 1e-12);
        assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
    }
}

// ---------------------------------------------------------------------------------------------
// Ambiguity test with a corner-noise model (`assess_ambiguity`).

/// A 60 px marker (side 1) seen by a camera of focal length `f` px, tilted by `tilt_deg`.
fn sixty_px_marker(f: f64, tilt_deg: f64) -> (CameraModel, Pose<Marker, Camera>) {
    let camera = CameraModel::pinhole(f, f, 319.5, 239.5);
    let depth = f / 60.0;
    let pose = facing_pose(
        Vector3::new(0.1, -0.05, 1.0) * depth,
        tilt_deg.to_radians(),
        0.4,
        0.3,
    );
    (camera, pose)
}

fn detector_noise() -> CornerNoise {
    CornerNoise::microfid_detector()
}

#[test]
fn ambiguity_is_clear_for_strong_perspective_and_not_for_near_affine_views() {
    // Noise-free corners: the best fit is exact, and the gap is the alternative's misfit in
    // units of the modelled corner noise.
    let (camera, truth) = sixty_px_marker(1000.0, 60.0);
    let corners = corners_of(&camera, &truth, 1.0);
    let solved = solve_square_marker(&camera, 1.0, &corners).unwrap();
    let a = assess_square_marker(&camera, 1.0, &corners, &solved, &detector_noise()).unwrap();
    assert!(a.best_chi2 < 1e-9, "{a:?}");
    assert!(a.chi2_gap > 1000.0, "{a:?}");
    assert!(a.is_clear() && a.best_fits() && a.p_alternative() < 1e-100);
    assert_eq!(a.degrees_of_freedom, 2);

    // The same tilt near-affine (f = 50000 px, marker 833 sides away): both solutions explain
    // the corners to well within the noise, so the test must not call it clear.
    let (camera, truth) = sixty_px_marker(50_000.0, 30.0);
    let corners = corners_of(&camera, &truth, 1.0);
    let solved = solve_square_marker(&camera, 1.0, &corners).unwrap();
    let a = assess_square_marker(&camera, 1.0, &corners, &solved, &detector_noise()).unwrap();
    assert!(solved.alternative.is_some());
    assert!(a.chi2_gap >= 0.0 && a.chi2_gap < CLEAR_CHI2_GAP, "{a:?}");
    assert!(!a.is_clear() && a.p_alternative() > 0.01);
    // The old ratio calls this noise-free frame "clear" for any threshold: it cannot tell.
    assert!(solved.error_ratio > 1e3);

    // Symmetric case: the two solutions swap roles when the corners are those of the
    // alternative; the gap is the same size either way (within the linearisation).
    let alt = solved.alternative.unwrap().pose;
    let swapped = corners_of(&camera, &alt, 1.0);
    let solved2 = solve_square_marker(&camera, 1.0, &swapped).unwrap();
    let a2 = assess_square_marker(&camera, 1.0, &swapped, &solved2, &detector_noise()).unwrap();
    assert!(solved2.best.pose.rotation_angle_to(&alt) < 1e-6);
    assert!(
        (a2.chi2_gap - a.chi2_gap).abs() < 0.05 * a.chi2_gap,
        "{a2:?} vs {a:?}"
    );

    // An exactly fronto-parallel marker has one solution: nothing to confuse.
    let camera = CameraModel::pinhole(1000.0, 1000.0, 319.5, 239.5);
    let truth = facing_pose(Vector3::new(0.0, 0.0, 1000.0 / 60.0), 0.0, 0.0, 0.3);
    let corners = corners_of(&camera, &truth, 1.0);
    let solved = solve_square_marker(&camera, 1.0, &corners).unwrap();
    let a = assess_square_marker(&camera, 1.0, &corners, &solved, &detector_noise()).unwrap();
    assert!(solved.alternative.is_none());
    assert_eq!(a.chi2_gap, f64::INFINITY);
    assert!(a.is_clear() && a.p_alternative() == 0.0);
}

#[test]
fn ambiguity_gap_grows_with_tilt_and_shrinks_with_focal_length() {
    let gap = |f: f64, tilt: f64| {
        let (camera, truth) = sixty_px_marker(f, tilt);
        let corners = corners_of(&camera, &truth, 1.0);
        let solved = solve_square_marker(&camera, 1.0, &corners).unwrap();
        assess_square_marker(&camera, 1.0, &corners, &solved, &detector_noise())
            .unwrap()
            .chi2_gap
    };
    let near_affine: Vec<f64> = [15.0, 30.0, 45.0]
        .iter()
        .map(|&t| gap(20_000.0, t))
        .collect();
    assert!(
        near_affine.windows(2).all(|w| w[1] > w[0]),
        "{near_affine:?}"
    );
    for tilt in [15.0, 30.0, 45.0] {
        let (g1, g2, g3) = (gap(1000.0, tilt), gap(20_000.0, tilt), gap(50_000.0, tilt));
        assert!(g1 > g2 && g2 > g3, "tilt {tilt}: {g1} {g2} {g3}");
        // Noise-free, the gap is the squared perspective signal: ∝ 1/z² at fixed image size.
        let ratio = g2 / g3;
        assert!(
            (ratio / 6.25 - 1.0).abs() < 0.1,
            "tilt {tilt}: ratio {ratio}"
        );
    }
}

#[test]
fn ambiguity_is_calibrated_under_its_own_noise_model() {
    // Corners with noise drawn from the model's own covariance: the best χ² has mean 2 and the
    // clear frames choose the true pose (a 45° marker, near-affine f = 30000 px, where about
    // half the frames are clear and about 4 % of all frames choose wrongly).
    let (camera, truth) = sixty_px_marker(30_000.0, 45.0);
    let exact = corners_of(&camera, &truth, 1.0);
    let noise = detector_noise();
    let cov = noise.covariance(&exact).unwrap();
    let chol = cov.clone().cholesky().unwrap();
    let mut rng = StdRng::seed_from_u64(66);
    let normal = Normal::new(0.0, 1.0).unwrap();
    let (trials, mut clear, mut clear_wrong, mut wrong, mut chi2_sum) = (400u32, 0u32, 0, 0, 0.0);
    for _ in 0..trials {
        let z = nalgebra::DVector::from_fn(8, |_, _| normal.sample(&mut rng));
        let e = chol.l() * z;
        let corners: [Point2<f64>; 4] =
            std::array::from_fn(|i| exact[i] + Vector2::new(e[2 * i], e[2 * i + 1]));
        let solved = solve_square_marker(&camera, 1.0, &corners).unwrap();
        let a = assess_square_marker(&camera, 1.0, &corners, &solved, &noise).unwrap();
        let alt_angle = solved
            .alternative
            .map_or(f64::INFINITY, |alt| alt.pose.rotation_angle_to(&truth));
        let correct = solved.best.pose.rotation_angle_to(&truth) <= alt_angle;
        chi2_sum += a.best_chi2;
        wrong += u32::from(!correct);
        if a.is_clear() {
            clear += 1;
            clear_wrong += u32::from(!correct);
        }
    }
    let mean_chi2 = chi2_sum / f64::from(trials);
    assert!((mean_chi2 - 2.0).abs() < 0.3, "mean best χ² {mean_chi2}");
    assert!(
        wrong > 10,
        "only {wrong} wrong choices: the case is not ambiguous enough"
    );
    assert!(
        clear > trials / 5 && clear < trials,
        "{clear} of {trials} clear"
    );
    assert!(
        clear_wrong * 100 <= clear,
        "{clear_wrong} wrong of {clear} clear"
    );
}

#[test]
fn corner_noise_models_are_consistent() {
    let (camera, truth) = sixty_px_marker(1000.0, 50.0);
    let corners = corners_of(&camera, &truth, 1.0);
    let EdgeLines(model) = detector_noise() else {
        panic!("the detector model is an edge-line model")
    };
    let cov = EdgeLines(model).covariance(&corners).unwrap();
    assert!((cov.clone() - cov.transpose()).norm() < 1e-15);
    assert!(cov.clone().symmetric_eigen().eigenvalues.min() > 0.0);
    // The corners of a foreshortened (short) edge are the noisier ones.
    let var = |i: usize| cov[(2 * i, 2 * i)] + cov[(2 * i + 1, 2 * i + 1)];
    let sides: Vec<f64> = (0..4)
        .map(|i| (corners[(i + 1) % 4] - corners[i]).norm())
        .collect();
    let mean_var = (0..4).map(var).sum::<f64>() / 4.0;
    assert!(
        mean_var.sqrt() > 0.02 && mean_var.sqrt() < 0.06,
        "{mean_var}"
    );
    let shortest = (0..4)
        .min_by(|&a, &b| sides[a].total_cmp(&sides[b]))
        .unwrap();
    let longest = (0..4)
        .max_by(|&a, &b| sides[a].total_cmp(&sides[b]))
        .unwrap();
    assert!(var(shortest) > var(longest), "{sides:?}");

    // Isotropic: σ² I, and the gap scales as 1/σ².
    let iso = |s: f64| CornerNoise::Isotropic { sigma_px: s };
    let c = iso(0.1).covariance(&corners).unwrap();
    assert!((c - nalgebra::DMatrix::identity(8, 8) * 0.01).norm() < 1e-15);
    let noisy: [Point2<f64>; 4] = std::array::from_fn(|i| {
        corners[i] + Vector2::new([0.03, -0.02, 0.01, 0.0][i], [0.0, 0.02, -0.03, 0.01][i])
    });
    let solved = solve_square_marker(&camera, 1.0, &noisy).unwrap();
    let g = |noise: CornerNoise| {
        assess_square_marker(&camera, 1.0, &noisy, &solved, &noise)
            .unwrap()
            .chi2_gap
    };
    let (g1, g2) = (g(iso(0.05)), g(iso(0.1)));
    assert!((g1 / g2 - 4.0).abs() < 1e-9, "{g1} {g2}");
    // With isotropic noise the gap is `PlanarPose::chi2_gap` (both fits are unweighted LS).
    assert!((g1 / solved.chi2_gap(0.05) - 1.0).abs() < 1e-6);
    // The edge offsets do not affect the decision (they keep opposite edges parallel).
    let offsets = |k: f64| {
        EdgeLines(EdgeLineNoise {
            sigma_offset: model.sigma_offset * k,
            ..model
        })
    };
    let (a, b) = (g(offsets(1.0)), g(offsets(3.0)));
    assert!((a / b - 1.0).abs() < 0.02, "{a} {b}");
    // `scaled` multiplies every σ: the gap scales as 1/k².
    let half = g(detector_noise().scaled(0.5).unwrap());
    assert!((half / a / 4.0 - 1.0).abs() < 1e-9, "{half} {a}");
    assert!(detector_noise().scaled(0.0).is_err());
    // … while the slopes do, as 1/σ².
    let slopes = EdgeLines(EdgeLineNoise {
        sigma_slope: model.sigma_slope * 2.0,
        ..model
    });
    assert!((a / g(slopes) / 4.0 - 1.0).abs() < 0.05);
}

#[test]
fn ambiguity_errors_are_typed() {
    let (camera, truth) = sixty_px_marker(1000.0, 30.0);
    let corners = corners_of(&camera, &truth, 1.0);
    let solved = solve_square_marker(&camera, 1.0, &corners).unwrap();
    let object = square_marker_points(1.0);
    let noise = detector_noise();
    let invalid = |r: Result<microfid_pose::Ambiguity, PoseError>| {
        matches!(r, Err(PoseError::InvalidParameter { .. }))
    };
    assert!(invalid(assess_square_marker(
        &camera, 0.0, &corners, &solved, &noise
    )));
    assert!(invalid(assess_square_marker(
        &camera,
        1.0,
        &corners,
        &solved,
        &CornerNoise::Isotropic { sigma_px: -1.0 }
    )));
    let bad_model = EdgeLines(EdgeLineNoise {
        margin_fraction: 0.5,
        sigma_offset: 0.1,
        sigma_slope: 0.1,
    });
    assert!(invalid(assess_square_marker(
        &camera, 1.0, &corners, &solved, &bad_model
    )));
    // Edge-line noise needs whole quads.
    let five: Vec<Point2<f64>> = corners.iter().copied().chain([corners[0]]).collect();
    assert!(matches!(
        noise.covariance(&five),
        Err(PoseError::InvalidParameter { .. })
    ));
    assert!(matches!(
        assess_ambiguity(&camera, &object[..3], &corners[..3], &solved, &noise),
        Err(PoseError::TooFewPoints { .. })
    ));
    assert!(matches!(
        assess_ambiguity(&camera, &object, &corners[..3], &solved, &noise),
        Err(PoseError::LengthMismatch { .. })
    ));
    let mut nan = corners;
    nan[2].x = f64::NAN;
    assert!(matches!(
        assess_square_marker(&camera, 1.0, &nan, &solved, &noise),
        Err(PoseError::NonFinite { .. })
    ));
    let mut flat = corners;
    flat[1] = flat[0];
    assert!(matches!(
        noise.covariance(&flat),
        Err(PoseError::Degenerate { .. })
    ));
}

/// The closed-form square-to-quad homography agrees with the DLT on convex and non-convex
/// quads, and refuses the degenerate ones the DLT refuses.
#[test]
fn homography_from_square_matches_the_dlt() {
    use microfid_pose::homography_from_square;
    let side = 6.0;
    let square = [
        Point2::new(0.0, 0.0),
        Point2::new(side, 0.0),
        Point2::new(side, side),
        Point2::new(0.0, side),
    ];
    let mut state = 12345u64;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut compared = 0;
    for _ in 0..500 {
        let quad: [Point2<f64>; 4] =
            std::array::from_fn(|_| Point2::new(2000.0 * next() - 500.0, 1500.0 * next() - 400.0));
        let dlt = homography_dlt(&square, &quad);
        let closed = homography_from_square(side, &quad);
        match (dlt, closed) {
            (Ok(a), Ok(b)) => {
                // Compare where it matters: the images of the square's points.
                for (u, v) in [(0.5, 0.5), (3.0, 3.0), (5.5, 1.0), (6.0, 6.0)] {
                    let pa = apply_homography(&a, &Point2::new(u, v));
                    let pb = apply_homography(&b, &Point2::new(u, v));
                    if let (Ok(pa), Ok(pb)) = (pa, pb) {
                        let scale = 1.0 + pa.coords.norm();
                        assert!((pa - pb).norm() < 1e-7 * scale, "{quad:?}: {pa} vs {pb}");
                        compared += 1;
                    }
                }
            }
            (Err(_), Err(_)) => {}
            (a, b) => panic!("{quad:?}: DLT {a:?}, closed form {b:?}"),
        }
    }
    // Most random quads have a homography (convex or not): the comparison above ran.
    assert!(compared > 1000, "only {compared} points compared");
    let collinear = [
        Point2::new(0.0, 0.0),
        Point2::new(5.0, 0.0),
        Point2::new(10.0, 0.0),
        Point2::new(3.0, 7.0),
    ];
    assert!(homography_from_square(side, &collinear).is_err());
    assert!(homography_from_square(0.0, &square).is_err());
    assert!(homography_from_square(f64::NAN, &square).is_err());
}
