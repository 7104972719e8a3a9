//! The calibration solver: Zhang's closed form followed by Levenberg–Marquardt over every
//! parameter (intrinsics, distortion, one pose per view), with OpenCV's flags and outputs.
//!
//! # Method
//!
//! 1. Per view, a normalised-DLT homography from the board plane (`z = 0`) to the image.
//! 2. Intrinsics from all homographies ([`crate::zhang`]): Zhang's general solution with zero
//!    skew, or focal lengths only when the principal point is fixed (or the general solution is
//!    not a valid camera). Distortion starts at zero (or at the guess).
//! 3. One pose per view from its homography.
//! 4. Levenberg–Marquardt on the sum of squared reprojection errors over all free parameters at
//!    once, with the analytic Jacobian of [`microfid_camera::CameraModel::project_with_jacobian`].
//!    The normal equations have an arrow structure (intrinsics couple to every view, views do not
//!    couple to each other); the per-view 6 × 6 blocks are eliminated with the Schur complement,
//!    so one iteration costs `O(N + V·6³ + 9³)` for `N` points and `V` views. Damping is
//!    Marquardt's (`diag(JᵀJ)·(1 + λ)`), as in OpenCV's `CvLevMarq`.
//!
//! We use our own LM rather than the `levenberg-marquardt` crate (or `microfid-lm`, the dense
//! fixed-size loop of the small fits): the Schur complement needs access to the block
//! structure, and OpenCV-compatible stopping and covariance need the final `JᵀJ`, neither of
//! which a generic dense solver exposes.
//!
//! # Outputs
//!
//! RMS as OpenCV (`sqrt(Σ‖e‖² / N)`), per-view RMS, and standard deviations as
//! `calibrateCameraExtended`: `σ² = Σ‖e‖² / (2N − P)` with `P` free parameters, covariance
//! `σ² (JᵀJ)⁻¹` (pseudo-inverse) at the optimum.

use microfid_camera::{CameraModel, Distortion, Intrinsics, Pose, frame};
use nalgebra::{DMatrix, DVector, Matrix3, Point2, Point3, SMatrix, SVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::CalibError;
use crate::zhang::{
    InitConstraints, InitMethod, intrinsics_from_homographies, pose_from_homography,
};
use microfid_pose::homography_dlt;

/// One view of a planar target: object points on `z = 0` (board frame, any length unit) and
/// their observed pixels (OpenCV convention: pixel centres at integer coordinates).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ViewPoints {
    /// Board-frame points, `z = 0`.
    pub object: Vec<Point3<f64>>,
    /// Observed pixels, same order as `object`.
    pub image: Vec<Point2<f64>>,
}

/// OpenCV-style model flags (`cv::CALIB_*`). All `false` (the default) estimates
/// `fx, fy, cx, cy, k1, k2, p1, p2, k3`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CalibrationFlags {
    /// `CALIB_FIX_ASPECT_RATIO`: only `fy` is free and `fx = a · fy`, with `a` the ratio of the
    /// initial guess (1 without [`use_intrinsic_guess`](Self::use_intrinsic_guess)).
    pub fix_aspect_ratio: bool,
    /// `CALIB_FIX_PRINCIPAL_POINT`: `cx, cy` stay at the guess, or at the image centre
    /// `((w − 1)/2, (h − 1)/2)` without one.
    pub fix_principal_point: bool,
    /// `CALIB_ZERO_TANGENT_DIST`: `p1 = p2 = 0`, not estimated.
    pub zero_tangent_dist: bool,
    /// `CALIB_FIX_K1`: `k1` stays at the guess (0 without one).
    pub fix_k1: bool,
    /// `CALIB_FIX_K2`: `k2` stays at the guess (0 without one).
    pub fix_k2: bool,
    /// `CALIB_FIX_K3`: `k3` stays at the guess (0 without one).
    pub fix_k3: bool,
    /// `CALIB_USE_INTRINSIC_GUESS`: start from [`CalibrationOptions::initial`] instead of the
    /// closed form (the guess also supplies fixed values).
    pub use_intrinsic_guess: bool,
}

/// Options of [`calibrate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationOptions {
    /// Model flags.
    pub flags: CalibrationFlags,
    /// Initial camera, used with `use_intrinsic_guess`, and for its aspect ratio with
    /// `fix_aspect_ratio`. Required when `use_intrinsic_guess` is set.
    pub initial: Option<CameraModel>,
    /// Maximum number of LM iterations (accepted or rejected steps both count once per outer
    /// iteration).
    pub max_iterations: usize,
    /// Relative tolerance: stop when an accepted step changes the parameter vector by less than
    /// `epsilon · ‖params‖`, or the cost by less than `epsilon · cost`.
    pub epsilon: f64,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            flags: CalibrationFlags::default(),
            initial: None,
            max_iterations: 200,
            epsilon: 1e-15,
        }
    }
}

/// Why Levenberg–Marquardt stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The relative parameter step fell below `epsilon`.
    SmallStep,
    /// The relative cost decrease fell below `epsilon`.
    SmallCostDecrease,
    /// No damping found a step that lowers the cost: the optimum to machine precision.
    NoFurtherDecrease,
    /// `max_iterations` reached (the parameters had stopped moving; otherwise
    /// [`CalibError::NoConvergence`] is returned).
    MaxIterations,
}

/// Conditions under which a calibration is numerically valid but poorly determined.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum CalibWarning {
    /// Fewer views than recommended.
    FewViews {
        /// Views used.
        views: usize,
        /// Recommended minimum.
        recommended: usize,
    },
    /// Every view is nearly parallel to the image plane (near-affine imaging, typical of
    /// microscopes): the depth varies over the board by less than `max_depth_variation` of its
    /// distance in every view, so focal length and distance are hard to tell apart.
    NearlyParallelViews {
        /// Largest relative depth variation `(z_max − z_min) / z_mean` over the views.
        max_depth_variation: f64,
        /// Relative standard deviation of `fy` (`σ_fy / fy`).
        focal_relative_std: f64,
    },
    /// The board corners cover a small part of the image (e.g. board always in the centre):
    /// distortion near the borders is extrapolated.
    PoorCoverage {
        /// Fraction of the cells of a 4 × 4 grid over the image that contain a corner.
        covered_fraction: f64,
    },
}

impl std::fmt::Display for CalibWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::FewViews { views, recommended } => {
                write!(
                    f,
                    "only {views} views; at least {recommended} are recommended"
                )
            }
            Self::NearlyParallelViews {
                max_depth_variation,
                focal_relative_std,
            } => write!(
                f,
                "all views are nearly parallel to the image plane (depth varies by at most {:.1} % \
                 over the board): focal length and distance are poorly separated (σ_f/f = {:.2} %); \
                 tilt the board more",
                max_depth_variation * 100.0,
                focal_relative_std * 100.0
            ),
            Self::PoorCoverage { covered_fraction } => write!(
                f,
                "board corners cover only {:.0} % of the image (4 x 4 cells); move the board \
                 towards the image borders and corners",
                covered_fraction * 100.0
            ),
        }
    }
}

/// Standard deviations of the intrinsic parameters (same units as the parameters; 0 when fixed).
///
/// With `fix_aspect_ratio`, `fx = a·fy` is not free and its deviation is reported as `a·σ_fy`
/// (OpenCV reports 0 there).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct IntrinsicStdDevs {
    /// σ of fx, pixels.
    pub fx: f64,
    /// σ of fy, pixels.
    pub fy: f64,
    /// σ of cx, pixels.
    pub cx: f64,
    /// σ of cy, pixels.
    pub cy: f64,
    /// σ of k1.
    pub k1: f64,
    /// σ of k2.
    pub k2: f64,
    /// σ of p1.
    pub p1: f64,
    /// σ of p2.
    pub p2: f64,
    /// σ of k3.
    pub k3: f64,
}

/// The result of [`calibrate`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct CalibrationResult {
    /// The calibrated camera.
    pub camera: CameraModel,
    /// Image size `(width, height)`, pixels.
    pub image_size: (u32, u32),
    /// RMS reprojection error over all points, pixels (OpenCV's definition).
    pub rms: f64,
    /// RMS reprojection error of each view, pixels.
    pub view_rms: Vec<f64>,
    /// Board → camera pose of each view (`tvec` in the object points' unit).
    pub poses: Vec<Pose<frame::Board, frame::Camera>>,
    /// Standard deviations of the intrinsics and distortion.
    pub std_devs: IntrinsicStdDevs,
    /// Standard deviations of each view's `[rx, ry, rz, tx, ty, tz]`.
    pub pose_std_devs: Vec<[f64; 6]>,
    /// Residuals `projected − observed` of each point of each view, pixels.
    pub residuals: Vec<Vec<Vector2<f64>>>,
    /// LM iterations performed.
    pub iterations: usize,
    /// Why LM stopped.
    pub stop_reason: StopReason,
    /// How the initial intrinsics were obtained (`None` with `use_intrinsic_guess`).
    pub init_method: Option<InitMethod>,
    /// The closed-form (or guessed) camera LM started from.
    pub initial_camera: CameraModel,
    /// Poorly-determined conditions detected.
    pub warnings: Vec<CalibWarning>,
}

/// Number of intrinsic parameters in the full vector `[fx, fy, cx, cy, k1, k2, p1, p2, k3]`.
const NI: usize = 9;

/// Maps the free intrinsic parameters `p` to the full vector `θ = M p + c`.
#[derive(Debug, Clone)]
struct ParamMap {
    /// Columns of `M`.
    columns: Vec<[f64; NI]>,
    /// Fixed part `c`.
    fixed: [f64; NI],
}

impl ParamMap {
    fn new(flags: &CalibrationFlags, theta0: &[f64; NI], aspect: f64) -> Self {
        let mut columns = Vec::new();
        let mut fixed = [0.0; NI];
        let unit = |i: usize| {
            let mut c = [0.0; NI];
            c[i] = 1.0;
            c
        };
        if flags.fix_aspect_ratio {
            let mut c = [0.0; NI];
            c[0] = aspect;
            c[1] = 1.0;
            columns.push(c);
        } else {
            columns.push(unit(0));
            columns.push(unit(1));
        }
        let fixed_mask = [
            false,
            false,
            flags.fix_principal_point,
            flags.fix_principal_point,
            flags.fix_k1,
            flags.fix_k2,
            flags.zero_tangent_dist,
            flags.zero_tangent_dist,
            flags.fix_k3,
        ];
        for i in 2..NI {
            if fixed_mask[i] {
                fixed[i] = if (6..8).contains(&i) { 0.0 } else { theta0[i] };
            } else {
                columns.push(unit(i));
            }
        }
        Self { columns, fixed }
    }

    fn len(&self) -> usize {
        self.columns.len()
    }

    fn theta(&self, p: &DVector<f64>) -> [f64; NI] {
        let mut t = self.fixed;
        for (c, &pj) in self.columns.iter().zip(p.iter()) {
            for i in 0..NI {
                t[i] += c[i] * pj;
            }
        }
        t
    }

    /// Free parameters for `θ` (each column's last non-zero entry is its own parameter).
    fn params(&self, theta: &[f64; NI]) -> DVector<f64> {
        DVector::from_iterator(
            self.len(),
            self.columns.iter().map(|c| {
                let i = (0..NI).rev().find(|&i| c[i] != 0.0).unwrap_or(0);
                theta[i] / c[i]
            }),
        )
    }

    fn matrix(&self) -> DMatrix<f64> {
        DMatrix::from_fn(NI, self.len(), |i, j| self.columns[j][i])
    }
}

fn camera_from_theta(t: &[f64; NI]) -> CameraModel {
    CameraModel::new(
        Intrinsics::new(t[0], t[1], t[2], t[3]),
        Distortion {
            k1: t[4],
            k2: t[5],
            p1: t[6],
            p2: t[7],
            k3: t[8],
        },
    )
}

fn theta_from_camera(c: &CameraModel) -> [f64; NI] {
    let (i, d) = (&c.intrinsics, &c.distortion);
    [i.fx, i.fy, i.cx, i.cy, d.k1, d.k2, d.p1, d.p2, d.k3]
}

/// Full parameter state of the LM.
#[derive(Debug, Clone)]
struct State {
    p: DVector<f64>,
    views: Vec<SVector<f64, 6>>,
}

impl State {
    fn norm(&self) -> f64 {
        (self.p.norm_squared() + self.views.iter().map(|v| v.norm_squared()).sum::<f64>()).sqrt()
    }
}

/// Normal equations at one state.
struct Normal {
    u: DMatrix<f64>,
    g_a: DVector<f64>,
    w: Vec<DMatrix<f64>>,
    v: Vec<SMatrix<f64, 6, 6>>,
    g_v: Vec<SVector<f64, 6>>,
    cost: f64,
}

type View6 = SVector<f64, 6>;

fn split_view(v: &View6) -> (Vector3<f64>, Vector3<f64>) {
    (
        Vector3::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
    )
}

/// Sum of squared residuals, or `None` if a point cannot be projected.
fn cost(map: &ParamMap, views: &[ViewPoints], s: &State) -> Option<f64> {
    let cam = camera_from_theta(&map.theta(&s.p));
    let mut sum = 0.0;
    for (vp, pv) in views.iter().zip(&s.views) {
        let (r, t) = split_view(pv);
        let pose = Pose::<frame::Board, frame::Camera>::from_rvec_tvec(&r, &t);
        for (x, u) in vp.object.iter().zip(&vp.image) {
            let px = cam.project(&pose.transform_point(x)).ok()?;
            sum += (px - u).norm_squared();
        }
    }
    sum.is_finite().then_some(sum)
}

fn normal_equations(
    map: &ParamMap,
    m_mat: &DMatrix<f64>,
    views: &[ViewPoints],
    s: &State,
) -> Option<Normal> {
    let cam = camera_from_theta(&map.theta(&s.p));
    let m = map.len();
    let mut u_full = SMatrix::<f64, NI, NI>::zeros();
    let mut g_full = SVector::<f64, NI>::zeros();
    let mut w_full = Vec::with_capacity(views.len());
    let mut vs = Vec::with_capacity(views.len());
    let mut gvs = Vec::with_capacity(views.len());
    let mut total = 0.0;
    for (vp, pv) in views.iter().zip(&s.views) {
        let (r, t) = split_view(pv);
        let mut wi = SMatrix::<f64, NI, 6>::zeros();
        let mut vi = SMatrix::<f64, 6, 6>::zeros();
        let mut gi = SVector::<f64, 6>::zeros();
        for (x, obs) in vp.object.iter().zip(&vp.image) {
            let (px, j) = cam.project_with_jacobian(&r, &t, x).ok()?;
            let e = px - obs;
            total += e.norm_squared();
            let mut ja = SMatrix::<f64, 2, NI>::zeros();
            ja.fixed_view_mut::<2, 4>(0, 0).copy_from(&j.d_intrinsics);
            ja.fixed_view_mut::<2, 5>(0, 4).copy_from(&j.d_distortion);
            let mut jv = SMatrix::<f64, 2, 6>::zeros();
            jv.fixed_view_mut::<2, 3>(0, 0).copy_from(&j.d_rvec);
            jv.fixed_view_mut::<2, 3>(0, 3).copy_from(&j.d_tvec);
            u_full += ja.transpose() * ja;
            g_full += ja.transpose() * e;
            wi += ja.transpose() * jv;
            vi += jv.transpose() * jv;
            gi += jv.transpose() * e;
        }
        w_full.push(wi);
        vs.push(vi);
        gvs.push(gi);
    }
    if !total.is_finite() {
        return None;
    }
    let mt = m_mat.transpose();
    let u_dyn = DMatrix::from_fn(NI, NI, |i, j| u_full[(i, j)]);
    let g_dyn = DVector::from_fn(NI, |i, _| g_full[i]);
    let w = w_full
        .iter()
        .map(|wi| &mt * DMatrix::from_fn(NI, 6, |i, j| wi[(i, j)]))
        .collect();
    debug_assert_eq!(mt.nrows(), m);
    Some(Normal {
        u: &mt * u_dyn * m_mat,
        g_a: &mt * g_dyn,
        w,
        v: vs,
        g_v: gvs,
        cost: total,
    })
}

/// Solves the damped normal equations with the Schur complement; returns the step.
fn solve_step(n: &Normal, lambda: f64) -> Option<(DVector<f64>, Vec<View6>)> {
    let m = n.u.nrows();
    let damp = |d: f64| d * (1.0 + lambda) + 1e-12 * lambda.max(1e-6);
    let mut s = n.u.clone();
    for i in 0..m {
        s[(i, i)] = damp(n.u[(i, i)]);
    }
    let mut rhs = -n.g_a.clone();
    let mut v_inv = Vec::with_capacity(n.v.len());
    for ((vi, wi), gi) in n.v.iter().zip(&n.w).zip(&n.g_v) {
        let mut vd = *vi;
        for k in 0..6 {
            vd[(k, k)] = damp(vi[(k, k)]);
        }
        let inv = vd.cholesky()?.inverse();
        let wv = DMatrix::from_fn(m, 6, |r, c| {
            (wi * DMatrix::from_fn(6, 6, |a, b| inv[(a, b)]))[(r, c)]
        });
        s -= &wv * wi.transpose();
        rhs += &wv * DVector::from_fn(6, |k, _| gi[k]);
        v_inv.push(inv);
    }
    let da = if m > 0 {
        s.cholesky()?.solve(&rhs)
    } else {
        DVector::zeros(0)
    };
    let dv = v_inv
        .iter()
        .zip(&n.w)
        .zip(&n.g_v)
        .map(|((inv, wi), gi)| {
            let wtd = wi.transpose() * &da;
            let b = -(gi + View6::from_fn(|k, _| wtd[k]));
            inv * b
        })
        .collect();
    Some((da, dv))
}

/// Validates the input views; returns the total number of points.
fn validate(views: &[ViewPoints]) -> Result<usize, CalibError> {
    let mut total = 0;
    for (vi, v) in views.iter().enumerate() {
        if v.object.len() != v.image.len() {
            return Err(CalibError::MismatchedCorrespondences {
                view: vi,
                object: v.object.len(),
                image: v.image.len(),
            });
        }
        for (k, (o, i)) in v.object.iter().zip(&v.image).enumerate() {
            if !(o.iter().all(|c| c.is_finite()) && i.iter().all(|c| c.is_finite())) {
                return Err(CalibError::NonFinite { view: vi, index: k });
            }
            if o.z != 0.0 {
                let scale = v
                    .object
                    .iter()
                    .map(|p| p.x.abs().max(p.y.abs()))
                    .fold(0.0, f64::max);
                if o.z.abs() > 1e-9 * scale.max(1e-300) {
                    return Err(CalibError::NonPlanarTarget {
                        view: vi,
                        index: k,
                        z: o.z,
                    });
                }
            }
        }
        if v.object.len() < 4 {
            return Err(CalibError::DegenerateView {
                view: vi,
                reason: format!("{} correspondences (at least 4 needed)", v.object.len()),
            });
        }
        total += v.object.len();
    }
    if views.len() < 3 {
        return Err(CalibError::TooFewViews {
            usable: views.len(),
            required: 3,
        });
    }
    Ok(total)
}

/// Calibrates a camera from ≥ 3 views of a planar target; see the module docs.
///
/// `image_size` is `(width, height)` in pixels. Errors: [`CalibError::TooFewViews`],
/// [`CalibError::MismatchedCorrespondences`], [`CalibError::NonFinite`],
/// [`CalibError::NonPlanarTarget`], [`CalibError::DegenerateView`] (fewer than 4 points or no
/// homography), [`CalibError::InitializationFailed`], [`CalibError::NoConvergence`].
pub fn calibrate(
    views: &[ViewPoints],
    image_size: (u32, u32),
    options: &CalibrationOptions,
) -> Result<CalibrationResult, CalibError> {
    let total_points = validate(views)?;
    let (guess, aspect) = checked_options(image_size, options)?;
    let flags = options.flags;
    // 1. Homographies.
    let homographies = view_homographies(views)?;
    // 2. Initial intrinsics.
    let (initial_camera, init_method) = match guess {
        Some(g) => (g, None),
        None => {
            let (c, method) = closed_form_camera(&homographies, image_size, &flags, aspect)?;
            (c, Some(method))
        }
    };
    let theta0 = theta_from_camera(&initial_camera);
    let map = ParamMap::new(&flags, &theta0, aspect);
    let m_mat = map.matrix();
    // 3. Initial poses (undistorted homography poses; with a guess, undistort first).
    let p = map.params(&theta0);
    let init_cam = camera_from_theta(&map.theta(&p));
    let state = State {
        views: initial_poses(views, &homographies, &init_cam)?,
        p,
    };
    // 4. Levenberg–Marquardt.
    let (state, iterations, stop_reason) =
        levenberg_marquardt(&map, &m_mat, views, state, options)?;
    // Outputs.
    let normal = normal_equations(&map, &m_mat, views, &state).ok_or_else(|| {
        CalibError::InitializationFailed {
            reason: "non-finite optimum".into(),
        }
    })?;
    let theta = map.theta(&state.p);
    let camera = camera_from_theta(&theta);
    camera.validate()?;
    let poses: Vec<Pose<frame::Board, frame::Camera>> = state
        .views
        .iter()
        .map(|v| {
            let (r, t) = split_view(v);
            Pose::from_rvec_tvec(&r, &t)
        })
        .collect();
    let (residuals, view_rms) = view_residuals(views, &poses, &camera)?;
    let dof = (2 * total_points)
        .saturating_sub(map.len() + 6 * views.len())
        .max(1);
    let (std_devs, pose_std_devs) = std_devs(&normal, &m_mat, normal.cost / dof as f64);
    let warnings = warnings(
        views,
        &homographies,
        image_size,
        std_devs.fy / theta[1].abs(),
    );
    Ok(CalibrationResult {
        camera,
        image_size,
        rms: (normal.cost / total_points as f64).sqrt(),
        view_rms,
        poses,
        std_devs,
        pose_std_devs,
        residuals,
        iterations,
        stop_reason,
        init_method,
        initial_camera,
        warnings,
    })
}

/// Zhang's closed-form camera (no distortion) from the homographies, with the principal
/// point and aspect ratio held where the flags fix them.
fn closed_form_camera(
    homographies: &[Matrix3<f64>],
    image_size: (u32, u32),
    flags: &CalibrationFlags,
    aspect: f64,
) -> Result<(CameraModel, InitMethod), CalibError> {
    let constraints = InitConstraints {
        principal_point: flags.fix_principal_point.then(|| {
            (
                f64::from(image_size.0 - 1) * 0.5,
                f64::from(image_size.1 - 1) * 0.5,
            )
        }),
        aspect_ratio: flags.fix_aspect_ratio.then_some(aspect),
    };
    let (intr, method) = intrinsics_from_homographies(homographies, image_size, constraints)?;
    Ok((CameraModel::new(intr, Distortion::none()), method))
}

/// Checks the image size and the options; returns the intrinsic guess (with
/// `use_intrinsic_guess`) and the fixed aspect ratio fx / fy (1 without a guess).
fn checked_options(
    image_size: (u32, u32),
    options: &CalibrationOptions,
) -> Result<(Option<CameraModel>, f64), CalibError> {
    if image_size.0 == 0 || image_size.1 == 0 {
        return Err(CalibError::InvalidParameter(format!(
            "image size {image_size:?}"
        )));
    }
    if options.epsilon.is_nan() || options.epsilon < 0.0 {
        return Err(CalibError::InvalidParameter(format!(
            "epsilon {}",
            options.epsilon
        )));
    }
    let flags = options.flags;
    let guess = if flags.use_intrinsic_guess {
        let g = options.initial.ok_or_else(|| {
            CalibError::InvalidParameter("use_intrinsic_guess needs an initial camera".into())
        })?;
        g.validate()?;
        Some(g)
    } else {
        None
    };
    let aspect = match (flags.fix_aspect_ratio, options.initial) {
        (true, Some(c)) => {
            c.intrinsics.validate()?;
            c.intrinsics.fx / c.intrinsics.fy
        }
        _ => 1.0,
    };
    Ok((guess, aspect))
}

/// Each view's homography from the target plane to the image.
fn view_homographies(views: &[ViewPoints]) -> Result<Vec<Matrix3<f64>>, CalibError> {
    views
        .iter()
        .enumerate()
        .map(|(vi, v)| {
            let plane: Vec<Point2<f64>> = v.object.iter().map(|p| Point2::new(p.x, p.y)).collect();
            homography_dlt(&plane, &v.image).map_err(|e| CalibError::DegenerateView {
                view: vi,
                reason: format!("no homography: {e}"),
            })
        })
        .collect()
}

/// Each view's starting pose `[rvec, tvec]` from its homography through `init_cam` (with
/// distortion, the homography to the undistorted pixels).
fn initial_poses(
    views: &[ViewPoints],
    homographies: &[Matrix3<f64>],
    init_cam: &CameraModel,
) -> Result<Vec<View6>, CalibError> {
    let mut out = Vec::with_capacity(views.len());
    for (vi, (v, h)) in views.iter().zip(homographies).enumerate() {
        let h = if init_cam.distortion.is_zero() {
            *h
        } else {
            // Homography to ideal pixels, so the distortion-free pose formula applies.
            let ideal: Vec<Point2<f64>> = v
                .image
                .iter()
                .map(|&u| {
                    init_cam
                        .pixel_to_normalized(u)
                        .map(|n| init_cam.intrinsics.to_pixel(&n))
                        .unwrap_or(u)
                })
                .collect();
            let plane: Vec<Point2<f64>> = v.object.iter().map(|p| Point2::new(p.x, p.y)).collect();
            homography_dlt(&plane, &ideal).unwrap_or(*h)
        };
        let pose = pose_from_homography(&h, &init_cam.intrinsics).map_err(|_| {
            CalibError::DegenerateView {
                view: vi,
                reason: "no pose from the homography".into(),
            }
        })?;
        let (r, t) = (pose.rvec(), pose.tvec());
        out.push(View6::from_column_slice(&[r.x, r.y, r.z, t.x, t.y, t.z]));
    }
    Ok(out)
}

/// Reprojection residuals (projected − observed, pixels) of every point and each view's RMS.
#[allow(clippy::type_complexity)] // two parallel per-view lists
fn view_residuals(
    views: &[ViewPoints],
    poses: &[Pose<frame::Board, frame::Camera>],
    camera: &CameraModel,
) -> Result<(Vec<Vec<Vector2<f64>>>, Vec<f64>), CalibError> {
    let mut residuals = Vec::with_capacity(views.len());
    let mut view_rms = Vec::with_capacity(views.len());
    for (v, pose) in views.iter().zip(poses) {
        let res: Vec<Vector2<f64>> = v
            .object
            .iter()
            .zip(&v.image)
            .map(|(x, u)| camera.project(&pose.transform_point(x)).map(|p| p - u))
            .collect::<Result<_, _>>()?;
        let ss: f64 = res.iter().map(|e| e.norm_squared()).sum();
        view_rms.push((ss / res.len() as f64).sqrt());
        residuals.push(res);
    }
    Ok((residuals, view_rms))
}

/// Standard deviations of the intrinsics and of each view's pose from the normal equations
/// at the optimum, with the residual variance `sigma2` (cost over degrees of freedom).
fn std_devs(
    normal: &Normal,
    m_mat: &DMatrix<f64>,
    sigma2: f64,
) -> (IntrinsicStdDevs, Vec<[f64; 6]>) {
    let (cov_a, pose_var) = covariance(normal);
    let cov_theta = m_mat * cov_a * m_mat.transpose();
    let sd = |i: usize| (cov_theta[(i, i)].max(0.0) * sigma2).sqrt();
    let intrinsics = IntrinsicStdDevs {
        fx: sd(0),
        fy: sd(1),
        cx: sd(2),
        cy: sd(3),
        k1: sd(4),
        k2: sd(5),
        p1: sd(6),
        p2: sd(7),
        k3: sd(8),
    };
    let poses = pose_var
        .iter()
        .map(|d| d.map(|x| (x.max(0.0) * sigma2).sqrt()))
        .collect();
    (intrinsics, poses)
}

/// Levenberg–Marquardt over all free parameters from `state` (see the module docs); returns
/// the final state, the iterations and why it stopped. It keeps its own loop rather than
/// `microfid_lm::minimize` because its normal equations are sparse, one 6 × 6 block per view
/// coupled only to the intrinsics and eliminated by the Schur complement ([`solve_step`]),
/// which a dense fixed-size system would neither hold nor exploit.
fn levenberg_marquardt(
    map: &ParamMap,
    m_mat: &DMatrix<f64>,
    views: &[ViewPoints],
    mut state: State,
    options: &CalibrationOptions,
) -> Result<(State, usize, StopReason), CalibError> {
    let mut lambda = 1e-3;
    let mut last_step = f64::INFINITY;
    let mut normal = normal_equations(map, m_mat, views, &state).ok_or_else(|| {
        CalibError::InitializationFailed {
            reason: "the initial camera cannot project every point (board behind the camera?)"
                .into(),
        }
    })?;
    for iter in 1..=options.max_iterations {
        loop {
            let trial = solve_step(&normal, lambda).map(|(da, dv)| State {
                p: &state.p + &da,
                views: state.views.iter().zip(&dv).map(|(v, d)| v + d).collect(),
            });
            let trial_cost = trial.as_ref().and_then(|t| cost(map, views, t));
            match (trial, trial_cost) {
                (Some(t), Some(c)) if c < normal.cost => {
                    let step = {
                        let dp = (&t.p - &state.p).norm_squared();
                        let dv: f64 = t
                            .views
                            .iter()
                            .zip(&state.views)
                            .map(|(a, b)| (a - b).norm_squared())
                            .sum();
                        (dp + dv).sqrt() / state.norm().max(1e-300)
                    };
                    let decrease = (normal.cost - c) / normal.cost.max(1e-300);
                    state = t;
                    last_step = step;
                    lambda = (lambda / 10.0).max(1e-15);
                    normal = normal_equations(map, m_mat, views, &state).ok_or_else(|| {
                        CalibError::InitializationFailed {
                            reason: "non-finite Jacobian".into(),
                        }
                    })?;
                    if step <= options.epsilon {
                        return Ok((state, iter, StopReason::SmallStep));
                    }
                    if decrease <= options.epsilon {
                        return Ok((state, iter, StopReason::SmallCostDecrease));
                    }
                    break;
                }
                _ => {
                    lambda *= 10.0;
                    if lambda > 1e16 {
                        return Ok((state, iter, StopReason::NoFurtherDecrease));
                    }
                }
            }
        }
    }
    if last_step > 1e-6 {
        return Err(CalibError::NoConvergence {
            iterations: options.max_iterations,
            rms: (normal.cost / views.iter().map(|v| v.object.len()).sum::<usize>() as f64).sqrt(),
            last_step,
        });
    }
    Ok((state, options.max_iterations, StopReason::MaxIterations))
}

/// `(JᵀJ)⁻¹` blocks: the intrinsic block (pseudo-inverse of the Schur complement) and the
/// diagonal of each view's 6 × 6 block.
fn covariance(n: &Normal) -> (DMatrix<f64>, Vec<[f64; 6]>) {
    let m = n.u.nrows();
    let mut s = n.u.clone();
    let mut v_inv = Vec::with_capacity(n.v.len());
    for (vi, wi) in n.v.iter().zip(&n.w) {
        let inv = vi.try_inverse().unwrap_or_else(SMatrix::zeros);
        let inv_d = DMatrix::from_fn(6, 6, |a, b| inv[(a, b)]);
        s -= wi * &inv_d * wi.transpose();
        v_inv.push(inv_d);
    }
    let s_inv = if m > 0 {
        s.clone()
            .pseudo_inverse(1e-14 * s.norm())
            .unwrap_or_else(|_| DMatrix::zeros(m, m))
    } else {
        DMatrix::zeros(0, 0)
    };
    let pose_var = v_inv
        .iter()
        .zip(&n.w)
        .map(|(inv, wi)| {
            let b = inv * wi.transpose();
            let full = inv + &b * &s_inv * b.transpose();
            std::array::from_fn(|k| full[(k, k)])
        })
        .collect();
    (s_inv, pose_var)
}

/// Relative depth variation `(w_max − w_min) / w_mean` of the homography's projective
/// denominator over a view's points (0 for an affine view).
fn depth_variation(h: &Matrix3<f64>, v: &ViewPoints) -> f64 {
    let ws: Vec<f64> = v
        .object
        .iter()
        .map(|p| h[(2, 0)] * p.x + h[(2, 1)] * p.y + h[(2, 2)])
        .collect();
    let (lo, hi) = ws.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, &w| {
        (a.0.min(w), a.1.max(w))
    });
    let mean = ws.iter().sum::<f64>() / ws.len().max(1) as f64;
    ((hi - lo) / mean.abs().max(1e-300)).abs()
}

fn warnings(
    views: &[ViewPoints],
    homographies: &[Matrix3<f64>],
    image_size: (u32, u32),
    focal_relative_std: f64,
) -> Vec<CalibWarning> {
    let mut out = Vec::new();
    if views.len() < 10 {
        out.push(CalibWarning::FewViews {
            views: views.len(),
            recommended: 10,
        });
    }
    let max_dv = views
        .iter()
        .zip(homographies)
        .map(|(v, h)| depth_variation(h, v))
        .fold(0.0, f64::max);
    if max_dv < 0.05 || focal_relative_std > 0.01 {
        out.push(CalibWarning::NearlyParallelViews {
            max_depth_variation: max_dv,
            focal_relative_std,
        });
    }
    let (w, h) = (f64::from(image_size.0), f64::from(image_size.1));
    let mut cells = [false; 16];
    for p in views.iter().flat_map(|v| v.image.iter()) {
        let cx = ((p.x + 0.5) / w * 4.0).floor();
        let cy = ((p.y + 0.5) / h * 4.0).floor();
        if (0.0..4.0).contains(&cx) && (0.0..4.0).contains(&cy) {
            cells[cy as usize * 4 + cx as usize] = true;
        }
    }
    let covered = cells.iter().filter(|&&c| c).count() as f64 / 16.0;
    if covered < 0.75 {
        out.push(CalibWarning::PoorCoverage {
            covered_fraction: covered,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Synthetic views of a 9 × 6 board, exact projections.
    fn synthetic(camera: &CameraModel) -> Vec<ViewPoints> {
        let poses = [
            ([0.3, -0.2, 0.1], [-100.0, -60.0, 500.0]),
            ([-0.35, 0.1, -0.2], [-120.0, -50.0, 450.0]),
            ([0.1, 0.4, 0.3], [-70.0, -90.0, 550.0]),
            ([-0.2, -0.3, 0.0], [-90.0, -45.0, 480.0]),
            ([0.45, 0.2, -0.1], [-110.0, -70.0, 520.0]),
            ([0.0, -0.45, 0.2], [-80.0, -60.0, 470.0]),
        ];
        let object: Vec<Point3<f64>> = (0..54)
            .map(|i| Point3::new(f64::from(i % 9) * 25.0, f64::from(i / 9) * 25.0, 0.0))
            .collect();
        poses
            .iter()
            .map(|(r, t)| {
                let pose = Pose::<frame::Board, frame::Camera>::from_rvec_tvec(
                    &Vector3::from_column_slice(r),
                    &Vector3::from_column_slice(t),
                );
                let image = camera.project_points(&pose, &object).unwrap();
                ViewPoints {
                    object: object.clone(),
                    image,
                }
            })
            .collect()
    }

    fn truth() -> CameraModel {
        CameraModel::new(
            Intrinsics::new(820.0, 812.0, 331.0, 236.5),
            Distortion {
                k1: -0.25,
                k2: 0.12,
                p1: 0.0012,
                p2: -0.0008,
                k3: -0.03,
            },
        )
    }

    #[test]
    fn recovers_exact_camera_from_noise_free_views() {
        let cam = truth();
        let r = calibrate(&synthetic(&cam), (640, 480), &CalibrationOptions::default()).unwrap();
        assert!(r.rms < 1e-8, "rms {}", r.rms);
        let (a, b) = (theta_from_camera(&r.camera), theta_from_camera(&cam));
        for i in 0..NI {
            assert!(
                (a[i] - b[i]).abs() < 1e-6 * b[i].abs().max(1.0),
                "param {i}: {} vs {}",
                a[i],
                b[i]
            );
        }
        assert_eq!(r.view_rms.len(), 6);
        assert_eq!(r.init_method, Some(InitMethod::General));
    }

    #[test]
    fn flags_hold_parameters_fixed() {
        let cam = truth();
        let opts = CalibrationOptions {
            flags: CalibrationFlags {
                fix_aspect_ratio: true,
                fix_principal_point: true,
                zero_tangent_dist: true,
                fix_k3: true,
                ..Default::default()
            },
            ..Default::default()
        };
        let r = calibrate(&synthetic(&cam), (640, 480), &opts).unwrap();
        let c = r.camera;
        assert_eq!(c.intrinsics.fx, c.intrinsics.fy);
        assert_eq!((c.intrinsics.cx, c.intrinsics.cy), (319.5, 239.5));
        assert_eq!(
            (c.distortion.p1, c.distortion.p2, c.distortion.k3),
            (0.0, 0.0, 0.0)
        );
        assert_eq!(
            (r.std_devs.cx, r.std_devs.p1, r.std_devs.k3),
            (0.0, 0.0, 0.0)
        );
        assert!(r.std_devs.fy > 0.0 && r.std_devs.k1 > 0.0);
        assert!(
            r.rms > 0.01,
            "a restricted model cannot fit exactly: {}",
            r.rms
        );
    }

    /// Four views of a 9 × 6 board through a microscope-like camera (f = 8000 px), tilted by at
    /// most 0.03 rad at a distance of 1000 board units (the depth varies by < 0.1 % over the
    /// board), with ±0.05 px deterministic pseudo-noise.
    fn near_parallel_views() -> Vec<ViewPoints> {
        let cam = CameraModel::new(
            Intrinsics::new(8000.0, 8000.0, 320.0, 240.0),
            Distortion::none(),
        );
        let object: Vec<Point3<f64>> = (0..54)
            .map(|i| Point3::new(f64::from(i % 9) * 2.5, f64::from(i / 9) * 2.5, 0.0))
            .collect();
        // Tilts of at most 0.03 rad at a distance of 1000 (units of the board): the depth
        // varies by < 0.1 % over the board.
        let poses = [
            ([0.03, 0.0, 0.0], [-10.0, -6.0, 1000.0]),
            ([0.0, 0.03, 0.5], [-8.0, -7.0, 1000.0]),
            ([-0.02, 0.02, 1.0], [-9.0, -5.0, 1000.0]),
            ([0.02, -0.03, -0.4], [-11.0, -6.0, 1000.0]),
        ];
        let mut state = 12345u64;
        let mut noise = || {
            // Small deterministic pseudo-noise, ±0.05 px.
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1
        };
        poses
            .iter()
            .map(|(r, t)| {
                let pose = Pose::<frame::Board, frame::Camera>::from_rvec_tvec(
                    &Vector3::from_column_slice(r),
                    &Vector3::from_column_slice(t),
                );
                let image = cam
                    .project_points(&pose, &object)
                    .unwrap()
                    .into_iter()
                    .map(|p| Point2::new(p.x + noise(), p.y + noise()))
                    .collect();
                ViewPoints {
                    object: object.clone(),
                    image,
                }
            })
            .collect()
    }

    /// Microscope-like data: long focal length, boards nearly parallel to the image plane.
    /// Noise-free corners still determine the camera, but the warnings must say that the data
    /// barely constrain focal length versus distance; few views and poor coverage too.
    #[test]
    fn warns_about_weak_data() {
        let views = near_parallel_views();
        let opts = CalibrationOptions {
            flags: CalibrationFlags {
                fix_principal_point: true,
                zero_tangent_dist: true,
                fix_k2: true,
                fix_k3: true,
                ..Default::default()
            },
            ..Default::default()
        };
        let r = calibrate(&views, (640, 480), &opts).unwrap();
        let parallel = r.warnings.iter().find_map(|w| match w {
            CalibWarning::NearlyParallelViews {
                max_depth_variation,
                focal_relative_std,
            } => Some((*max_depth_variation, *focal_relative_std)),
            _ => None,
        });
        let (dv, rel) = parallel.expect("near-parallel warning");
        assert!(dv < 0.01, "depth variation {dv}");
        // The warning's σ_f/f is the solver's own.
        assert!((rel - r.std_devs.fy / r.camera.intrinsics.fy).abs() < 1e-12);
        assert!(r.warnings.contains(&CalibWarning::FewViews {
            views: 4,
            recommended: 10
        }));
        assert!(
            r.warnings
                .iter()
                .any(|w| matches!(w, CalibWarning::PoorCoverage { covered_fraction } if *covered_fraction < 0.75))
        );
        // Good data (the 6 tilted views of `synthetic`) give no near-parallel warning.
        let good = calibrate(
            &synthetic(&truth()),
            (640, 480),
            &CalibrationOptions::default(),
        )
        .unwrap();
        assert!(
            !good
                .warnings
                .iter()
                .any(|w| matches!(w, CalibWarning::NearlyParallelViews { .. })),
            "{:?}",
            good.warnings
        );
    }

    #[test]
    fn typed_errors() {
        let cam = truth();
        let mut views = synthetic(&cam);
        let o = CalibrationOptions::default();
        assert!(matches!(
            calibrate(&views[..2], (640, 480), &o),
            Err(CalibError::TooFewViews {
                usable: 2,
                required: 3
            })
        ));
        views[1].image[3].x = f64::NAN;
        assert!(matches!(
            calibrate(&views, (640, 480), &o),
            Err(CalibError::NonFinite { view: 1, index: 3 })
        ));
        let mut views = synthetic(&cam);
        views[2].image.pop();
        assert!(matches!(
            calibrate(&views, (640, 480), &o),
            Err(CalibError::MismatchedCorrespondences { view: 2, .. })
        ));
        let mut views = synthetic(&cam);
        for (k, p) in views[0].image.iter_mut().enumerate() {
            *p = Point2::new(k as f64, 2.0 * k as f64);
        }
        for (k, p) in views[0].object.iter_mut().enumerate() {
            *p = Point3::new(k as f64, 0.0, 0.0);
        }
        assert!(matches!(
            calibrate(&views, (640, 480), &o),
            Err(CalibError::DegenerateView { view: 0, .. })
        ));
    }
}
