//! Planar PnP: IPPE initialisation (both solutions) and Levenberg–Marquardt refinement on the
//! pixel reprojection error through the full camera model.

use microfid_camera::frame::{Camera, Marker};
use microfid_camera::{CameraModel, Pose, rvec_to_matrix};
use microfid_lm::{Damping, LmOptions, NormalEquations, Problem, StepSize, minimize};
use nalgebra::{Matrix3, Matrix6, Point2, Point3, Rotation3, Vector3, Vector6};

use crate::error::PoseError;
use crate::homography::homography_dlt;
use crate::ippe::{ippe_rotations, orthonormalize, translation_for_rotation};

/// Object points of a square marker of side `side` in the order of `marker-spec.md`:
/// `(0,0,0)`, `(s,0,0)`, `(s,s,0)`, `(0,s,0)` — origin first, counter-clockwise seen face-on.
pub fn square_marker_points(side: f64) -> [Point3<f64>; 4] {
    [
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(side, 0.0, 0.0),
        Point3::new(side, side, 0.0),
        Point3::new(0.0, side, 0.0),
    ]
}

/// Settings for [`solve_planar_pnp_with`] and [`refine_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PnpConfig {
    /// Refine both IPPE solutions by Levenberg–Marquardt on the pixel error (default true).
    pub refine: bool,
    /// Maximum LM iterations (default 50).
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the squared error by less than this fraction
    /// (default 1e-15).
    pub relative_tolerance: f64,
}

impl Default for PnpConfig {
    fn default() -> Self {
        Self {
            refine: true,
            max_iterations: 50,
            relative_tolerance: 1e-15,
        }
    }
}

/// One pose hypothesis and how well it explains the image.
#[derive(Debug, PartialEq)]
#[non_exhaustive]
pub struct PoseSolution<F> {
    /// Object frame → camera frame.
    pub pose: Pose<F, Camera>,
    /// Root-mean-square reprojection error over all points, pixels.
    pub rms_error_px: f64,
}

/// The result of planar PnP: the chosen pose, the other IPPE solution, and how clear the
/// choice was.
///
/// A plane seen by a camera generally has two poses that explain its image almost equally
/// well (one tilted "towards" and one "away" from the camera about the same axis). They are
/// told apart only by perspective, so small or far (near-affine) markers are ambiguous.
/// `error_ratio = alternative.rms_error_px / best.rms_error_px` (≥ 1) measures this: with corner
/// noise of σ px, a ratio near 1 means the frame cannot say which pose is true. The best error
/// is floored at 1e-12 px for the ratio, and the ratio is `f64::INFINITY` when there is no
/// distinct alternative (the two solutions coincide, as in an exactly fronto-parallel view).
#[derive(Debug, PartialEq)]
#[non_exhaustive]
pub struct PlanarPose<F = Marker> {
    /// The solution with the lower reprojection error.
    pub best: PoseSolution<F>,
    /// The other solution, unless both coincide (rotation within 1e-9 rad).
    pub alternative: Option<PoseSolution<F>>,
    /// `alternative.rms_error_px / best.rms_error_px`, ≥ 1; see the type's docs.
    pub error_ratio: f64,
    /// Number of correspondences the errors are computed over.
    pub point_count: usize,
}

impl<F> PlanarPose<F> {
    /// True when the alternative explains the data almost as well as the best pose:
    /// `error_ratio < min_ratio` (e.g. 4). With four corners this test is unreliable in
    /// near-affine views (measured: frames with a ratio ≥ 4 chose the true pose in as few as
    /// 25 % of cases); use [`crate::assess_ambiguity`] and [`crate::Ambiguity::is_clear`].
    pub fn is_ambiguous(&self, min_ratio: f64) -> bool {
        self.error_ratio < min_ratio
    }

    /// How much worse the alternative fits, in units of the corner noise variance:
    /// `N (rms_alt² − rms_best²) / σ²`, i.e. the increase of the sum of squared pixel residuals
    /// divided by `sigma_px²` (`f64::INFINITY` without a distinct alternative).
    ///
    /// Unlike [`PlanarPose::error_ratio`] this does not explode when the best fit happens to be
    /// nearly exact. It is exact for independent isotropic Gaussian noise of `sigma_px`; the
    /// detector's corners are not (they are intersections of fitted edge lines), and on them
    /// frames with a gap ≥ 10 chose wrongly up to 15 % of the time in near-affine views. For
    /// detected markers use [`crate::assess_ambiguity`] with
    /// [`crate::CornerNoise::microfid_detector`] (`docs/pose.md`).
    pub fn chi2_gap(&self, sigma_px: f64) -> f64 {
        match self.alternative {
            Some(alt) => {
                self.point_count as f64
                    * (alt.rms_error_px.powi(2) - self.best.rms_error_px.powi(2))
                    / (sigma_px * sigma_px)
            }
            None => f64::INFINITY,
        }
    }
}

/// The plane of the object points: a proper rotation `basis` whose third column is the
/// plane normal, and the centroid. Plane coordinates are `basisᵀ (X − centroid)`.
struct PlaneFrame {
    basis: Matrix3<f64>,
    centroid: Vector3<f64>,
    coords: Vec<Point2<f64>>,
}

fn plane_frame(object: &[Point3<f64>]) -> Result<PlaneFrame, PoseError> {
    let n = object.len() as f64;
    let centroid = object.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let extent = object
        .iter()
        .map(|p| (p.coords - centroid).norm())
        .fold(0.0, f64::max);
    if !(extent > 0.0 && extent.is_finite()) {
        return Err(PoseError::Degenerate {
            reason: "object points coincide",
        });
    }
    let basis = if object.iter().all(|p| p.z == 0.0) {
        Matrix3::identity()
    } else {
        let mut scatter = Matrix3::zeros();
        for p in object {
            let d = p.coords - centroid;
            scatter += d * d.transpose();
        }
        let eig = scatter.symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
        let e1: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
        let normal: Vector3<f64> = eig.eigenvectors.column(order[2]).into_owned();
        let e2 = normal.cross(&e1);
        Matrix3::from_columns(&[e1, e2, normal])
    };
    let mut coords = Vec::with_capacity(object.len());
    let mut max_distance: f64 = 0.0;
    for p in object {
        let local = basis.transpose() * (p.coords - centroid);
        max_distance = max_distance.max(local.z.abs());
        coords.push(Point2::new(local.x, local.y));
    }
    if max_distance > 1e-6 * extent {
        return Err(PoseError::NotPlanar { max_distance });
    }
    Ok(PlaneFrame {
        basis,
        centroid,
        coords,
    })
}

/// Checks correspondences: equal lengths, at least 4, all finite.
pub(crate) fn validate(object: &[Point3<f64>], image: &[Point2<f64>]) -> Result<(), PoseError> {
    if object.len() != image.len() {
        return Err(PoseError::LengthMismatch {
            left: object.len(),
            right: image.len(),
        });
    }
    if object.len() < 4 {
        return Err(PoseError::TooFewPoints {
            needed: 4,
            got: object.len(),
        });
    }
    if !object
        .iter()
        .all(|p| p.coords.iter().all(|v| v.is_finite()))
    {
        return Err(PoseError::NonFinite {
            what: "object points",
        });
    }
    if !image.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
        return Err(PoseError::NonFinite {
            what: "image points",
        });
    }
    Ok(())
}

/// Root-mean-square pixel reprojection error of `pose` over the correspondences.
pub fn reprojection_rms<F>(
    camera: &CameraModel,
    pose: &Pose<F, Camera>,
    object: &[Point3<f64>],
    image: &[Point2<f64>],
) -> Result<f64, PoseError> {
    validate_lengths(object, image)?;
    let mut sum = 0.0;
    for (x, q) in object.iter().zip(image) {
        sum += (camera.project(&pose.transform_point(x))? - q).norm_squared();
    }
    Ok((sum / object.len() as f64).sqrt())
}

fn validate_lengths(object: &[Point3<f64>], image: &[Point2<f64>]) -> Result<(), PoseError> {
    if object.len() != image.len() {
        return Err(PoseError::LengthMismatch {
            left: object.len(),
            right: image.len(),
        });
    }
    if object.is_empty() {
        return Err(PoseError::TooFewPoints { needed: 1, got: 0 });
    }
    Ok(())
}

/// Planar PnP with the default [`PnpConfig`]: IPPE (both solutions) on undistorted normalised
/// points, then LM refinement of both on the pixel error through `camera` (distortion
/// included).
///
/// `object` must hold ≥ 4 coplanar points (any plane; z = 0 is the usual case) in the object
/// frame's units, which become the unit of the translation; `image` the matching pixels.
pub fn solve_planar_pnp<F>(
    camera: &CameraModel,
    object: &[Point3<f64>],
    image: &[Point2<f64>],
) -> Result<PlanarPose<F>, PoseError> {
    solve_planar_pnp_with(camera, object, image, &PnpConfig::default())
}

/// Pose of a square marker of side `side` from its four image corners in spec order
/// (origin, (6,0), (6,6), (0,6) in cells). The translation is in `side`'s unit.
pub fn solve_square_marker(
    camera: &CameraModel,
    side: f64,
    corners: &[Point2<f64>; 4],
) -> Result<PlanarPose<Marker>, PoseError> {
    if !(side > 0.0 && side.is_finite()) {
        return Err(PoseError::InvalidParameter {
            reason: "marker side must be > 0",
        });
    }
    solve_planar_pnp(camera, &square_marker_points(side), corners)
}

/// [`solve_planar_pnp`] with explicit settings.
pub fn solve_planar_pnp_with<F>(
    camera: &CameraModel,
    object: &[Point3<f64>],
    image: &[Point2<f64>],
    config: &PnpConfig,
) -> Result<PlanarPose<F>, PoseError> {
    validate(object, image)?;
    let plane = plane_frame(object)?;
    let normalized = image
        .iter()
        .map(|p| camera.pixel_to_normalized(*p))
        .collect::<Result<Vec<_>, _>>()?;
    let h = homography_dlt(&plane.coords, &normalized)?;
    let rotations = ippe_rotations(&h)?;
    let mut solutions = Vec::with_capacity(2);
    for rot_plane in rotations {
        let t_plane = translation_for_rotation(&rot_plane, &plane.coords, &normalized)?;
        // X_cam = R_p basisᵀ (X − c) + t_p.
        let rot = orthonormalize(&(rot_plane.matrix() * plane.basis.transpose()));
        let t = t_plane - rot * plane.centroid;
        let mut pose = Pose::<F, Camera>::new(rot, t);
        if config.refine {
            // A solution with points behind the camera cannot be refined; keep it unrefined.
            if let Ok(refined) = refine_pose(camera, object, image, &pose, config) {
                pose = refined.pose;
            }
        }
        let rms = reprojection_rms(camera, &pose, object, image).unwrap_or(f64::INFINITY);
        solutions.push(PoseSolution {
            pose,
            rms_error_px: rms,
        });
    }
    solutions.sort_by(|a, b| a.rms_error_px.total_cmp(&b.rms_error_px));
    let (best, other) = (solutions[0], solutions[1]);
    if !best.rms_error_px.is_finite() {
        return Err(PoseError::Degenerate {
            reason: "no solution puts the points in front",
        });
    }
    let distinct = best.pose.rotation_angle_to(&other.pose) > 1e-9;
    let (alternative, error_ratio) = if distinct {
        (
            Some(other),
            other.rms_error_px / best.rms_error_px.max(1e-12),
        )
    } else {
        (None, f64::INFINITY)
    };
    Ok(PlanarPose {
        best,
        alternative,
        error_ratio,
        point_count: object.len(),
    })
}

/// A refined pose and how the refinement went.
#[derive(Debug, PartialEq)]
#[non_exhaustive]
pub struct RefinedPose<F> {
    /// Object frame → camera frame.
    pub pose: Pose<F, Camera>,
    /// RMS reprojection error after refinement, pixels.
    pub rms_error_px: f64,
    /// Accepted LM iterations.
    pub iterations: usize,
}

/// The pixel of object point `x` under `pose` and its 2 × 6 Jacobian with respect to the
/// perturbation `(δ, dt)`, `R ← exp([δ]ₓ) R`, `t ← t + dt` (camera frame).
pub(crate) fn point_jacobian<F>(
    camera: &CameraModel,
    pose: &Pose<F, Camera>,
    x: &Point3<f64>,
) -> Result<(Point2<f64>, nalgebra::Matrix2x6<f64>), PoseError> {
    // Rotated point with rvec = 0: d_rvec is then the derivative w.r.t. δ.
    let rotated = Point3::from(pose.rotation() * x.coords);
    let (px, jac) =
        camera.project_with_jacobian(&Vector3::zeros(), pose.translation(), &rotated)?;
    let mut j = nalgebra::Matrix2x6::zeros();
    j.fixed_view_mut::<2, 3>(0, 0).copy_from(&jac.d_rvec);
    j.fixed_view_mut::<2, 3>(0, 3).copy_from(&jac.d_tvec);
    Ok((px, j))
}

/// Pixel residuals and the Gauss–Newton system `(JᵀJ, Jᵀr, Σ|r|²)` of a pose, with the rotation
/// perturbed on the left in camera coordinates: `R ← exp([δ]ₓ) R`, `t ← t + dt`.
pub(crate) fn normal_equations<F>(
    camera: &CameraModel,
    pose: &Pose<F, Camera>,
    object: &[Point3<f64>],
    image: Option<&[Point2<f64>]>,
) -> Result<(Matrix6<f64>, Vector6<f64>, f64), PoseError> {
    let mut jtj = Matrix6::zeros();
    let mut jtr = Vector6::zeros();
    let mut cost = 0.0;
    for (i, x) in object.iter().enumerate() {
        let (px, j) = point_jacobian(camera, pose, x)?;
        jtj += j.transpose() * j;
        if let Some(image) = image {
            let r = px - image[i];
            jtr += j.transpose() * r;
            cost += r.norm_squared();
        }
    }
    Ok((jtj, jtr, cost))
}

fn perturb<F>(pose: &Pose<F, Camera>, step: &Vector6<f64>) -> Pose<F, Camera> {
    let d_rot: Rotation3<f64> = rvec_to_matrix(&Vector3::new(step[0], step[1], step[2]));
    Pose::new(
        d_rot * pose.rotation(),
        pose.translation() + Vector3::new(step[3], step[4], step[5]),
    )
}

fn cost_of<F>(
    camera: &CameraModel,
    pose: &Pose<F, Camera>,
    object: &[Point3<f64>],
    image: &[Point2<f64>],
) -> f64 {
    let mut sum = 0.0;
    for (x, q) in object.iter().zip(image) {
        match camera.project(&pose.transform_point(x)) {
            Ok(p) => sum += (p - q).norm_squared(),
            Err(_) => return f64::INFINITY,
        }
    }
    sum
}

/// `refine_pose`'s Levenberg–Marquardt: Marquardt damping `JᵀJᵢᵢ + λ·max(JᵀJᵢᵢ, 1e-12)`, λ
/// from 1e-6 within [1e-12, 1e10), and a rejected step whose cost is within 1e-13 of the
/// current one ends the fit (flat to rounding: a stationary point). The iteration budget, the
/// relative-decrease test and the cost floor come from [`PnpConfig`] and the point count.
const REFINE_LM: LmOptions = LmOptions {
    damping: Damping::Marquardt { floor: 1e-12 },
    lambda_initial: 1e-6,
    lambda_min: 1e-12,
    lambda_max: 1e10,
    flat_tolerance: Some(1e-13),
    ..LmOptions::DEFAULT
};

/// The fit of [`refine_pose`]: the pose perturbed on the left in camera coordinates
/// ([`normal_equations`]), with the normal equations at `pose` (formed as soon as a step is
/// accepted, so that their errors are the fit's) and the candidate of the last trial.
struct PoseFit<'a, F> {
    camera: &'a CameraModel,
    object: &'a [Point3<f64>],
    image: &'a [Point2<f64>],
    pose: Pose<F, Camera>,
    normal: NormalEquations<6>,
    candidate: Pose<F, Camera>,
}

impl<F> PoseFit<'_, F> {
    fn linearise(&mut self) -> Result<(), PoseError> {
        let (jtj, jtr, cost) =
            normal_equations(self.camera, &self.pose, self.object, Some(self.image))?;
        self.normal = NormalEquations::new(jtj, jtr, cost);
        Ok(())
    }
}

impl<F> Problem<6> for PoseFit<'_, F> {
    type Error = PoseError;

    fn normal_equations(&mut self) -> Result<NormalEquations<6>, PoseError> {
        Ok(self.normal)
    }

    /// A step this small changes nothing representable: converged once it is taken.
    fn step_size(&self, step: &Vector6<f64>) -> StepSize {
        if step.fixed_rows::<3>(0).norm() < 1e-14
            && step.fixed_rows::<3>(3).norm() < 1e-14 * self.pose.translation().norm()
        {
            StepSize::Small
        } else {
            StepSize::Significant
        }
    }

    fn cost_after(&mut self, step: &Vector6<f64>) -> f64 {
        self.candidate = perturb(&self.pose, step);
        cost_of(self.camera, &self.candidate, self.object, self.image)
    }

    fn accept(&mut self, _step: &Vector6<f64>, _evaluated: bool) -> Result<(), PoseError> {
        // Every step is evaluated (no negligible steps): the candidate is this step's.
        self.pose = self.candidate;
        self.linearise()
    }
}

/// Levenberg–Marquardt refinement of any pose (planar or not) on the pixel reprojection error
/// `Σ |project(camera, pose · X_i) − x_i|²`, distortion included. Needs ≥ 3 points; starting
/// points must all be in front of the camera.
pub fn refine_pose<F>(
    camera: &CameraModel,
    object: &[Point3<f64>],
    image: &[Point2<f64>],
    initial: &Pose<F, Camera>,
    config: &PnpConfig,
) -> Result<RefinedPose<F>, PoseError> {
    validate_lengths(object, image)?;
    if object.len() < 3 {
        return Err(PoseError::TooFewPoints {
            needed: 3,
            got: object.len(),
        });
    }
    let n = object.len() as f64;
    let mut fit = PoseFit {
        camera,
        object,
        image,
        pose: *initial,
        normal: NormalEquations::new(Matrix6::zeros(), Vector6::zeros(), 0.0),
        candidate: *initial,
    };
    fit.linearise()?;
    let options = LmOptions {
        max_iterations: config.max_iterations,
        relative_decrease: Some(config.relative_tolerance),
        // An RMS error of 1e-14 px: nothing left to refine.
        min_cost: 1e-28 * n,
        ..REFINE_LM
    };
    let report = minimize(&mut fit, &options)?;
    Ok(RefinedPose {
        pose: fit.pose,
        rms_error_px: (fit.normal.cost / n).sqrt(),
        iterations: report.iterations,
    })
}

crate::impl_copy!(PoseSolution<F>);
crate::impl_copy!(PlanarPose<F>);
crate::impl_copy!(RefinedPose<F>);
