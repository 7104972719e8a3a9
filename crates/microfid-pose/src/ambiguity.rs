//! Which IPPE solution is true? A likelihood-ratio test with a corner-noise model.
//!
//! [`PlanarPose::error_ratio`] compares the two solutions' RMS errors; with four corners the
//! best fit is sometimes nearly exact by chance and the ratio then explodes without meaning
//! anything. [`PlanarPose::chi2_gap`] fixes that but assumes independent isotropic corner
//! noise of one known σ, which the detector's corners are not: they come from intersecting
//! fitted edge lines, so neighbouring corners share errors, and their noise grows with the
//! marker's foreshortening.
//!
//! [`assess_ambiguity`] instead takes a [`CornerNoise`] model with a full covariance of the
//! image points and computes, for each solution, the minimum Mahalanobis residual
//! `min_ξ (r + J ξ)ᵀ Σ⁻¹ (r + J ξ)` over a pose perturbation `ξ` (linearised at the
//! least-squares pose). Their difference, [`Ambiguity::chi2_gap`], is twice the log likelihood
//! ratio of the two hypotheses under Gaussian noise with that covariance; the choice is clear
//! when it is large ([`Ambiguity::is_clear`], threshold [`CLEAR_CHI2_GAP`], calibrated on
//! rendered images through the real detector, `docs/pose.md`).
//!
//! ```
//! use microfid_camera::{CameraModel, Pose, frame};
//! use microfid_pose::{CornerNoise, assess_square_marker, solve_square_marker, square_marker_points};
//! use nalgebra::Vector3;
//!
//! // A 48 µm marker 800 µm in front of an f = 1000 px camera (about 60 px on the image),
//! // tilted by 0.6 rad. In practice the corners come from `microfid-detect`.
//! let camera = CameraModel::pinhole(1000.0, 1000.0, 319.5, 239.5);
//! let truth: Pose<frame::Marker, frame::Camera> =
//!     Pose::from_rvec_tvec(&Vector3::new(3.0, 0.6, 0.0), &Vector3::new(-20.0, 10.0, 800.0));
//! let p = camera.project_points(&truth, &square_marker_points(48.0)).unwrap();
//! let corners = [p[0], p[1], p[2], p[3]];
//! let solved = solve_square_marker(&camera, 48.0, &corners).unwrap();
//! let noise = CornerNoise::microfid_detector();
//! let ambiguity = assess_square_marker(&camera, 48.0, &corners, &solved, &noise).unwrap();
//! assert!(ambiguity.is_clear()); // strong perspective: the flipped pose is ruled out
//! assert!(ambiguity.p_alternative() < 1e-6);
//! ```

use microfid_camera::frame::Camera;
use microfid_camera::{CameraModel, Pose};
use nalgebra::{DMatrix, DVector, Matrix2, Point2, Point3, SMatrix, SVector, Vector2};

use crate::error::PoseError;
use crate::pnp::{PlanarPose, point_jacobian, square_marker_points};

/// Recommended threshold on [`Ambiguity::chi2_gap`] for [`Ambiguity::is_clear`]: at this
/// gap the alternative's posterior probability is 1 / (1 + e⁶) ≈ 0.25 % under the noise model.
///
/// Chosen with [`CornerNoise::microfid_detector`] on rendered 60 px markers through
/// `microfid-detect` (tilts 0–60°, f = 1000–50000 px; the largest gap of a wrong choice on the
/// tuning set was 7.7 with the joint quad fit's calibration, 9.9 with the earlier per-edge
/// fit's) and checked on a hold-out set (`docs/pose.md`).
pub const CLEAR_CHI2_GAP: f64 = 12.0;

/// A noise model for the image points given to PnP, used to weigh their residuals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CornerNoise {
    /// Independent isotropic Gaussian noise of `sigma_px` pixels on every coordinate (what
    /// [`PlanarPose::chi2_gap`] assumes).
    Isotropic {
        /// Standard deviation per coordinate, pixels.
        sigma_px: f64,
    },
    /// Corners found by intersecting straight lines fitted to the edges of each quad, as
    /// `microfid-detect` does (see [`EdgeLineNoise`]). The image points must be whole quads:
    /// points `4k .. 4k + 4` are the corners of one marker, in order around it.
    EdgeLines(EdgeLineNoise),
}

/// Noise of corners that are intersections of fitted edge lines.
///
/// Each edge `i` of a quad (from corner `i` to corner `i + 1`, image length `L` px) is
/// fitted over a span `L' = L − 2 m` (at least `L / 4`) that skips `m = margin_fraction ×
/// mean side` at both ends (`m = 0`, the whole edge, for `microfid-detect`'s joint quad fit). A least-squares line through evenly spaced
/// samples of equal noise has, at the span's centre, a normal offset of variance
/// `sigma_offset² / L'` and a slope (radians) of variance `12 sigma_slope² / L'³`, independent
/// of each other and of the other edges. The corners inherit these errors through the
/// intersections, so neighbouring corners are correlated and the corners at the ends of
/// short (foreshortened) edges are noisier, as measured on the detector's corners.
///
/// Only the slopes matter for telling the two IPPE solutions apart: offset errors of the
/// four lines keep opposite edges parallel and are absorbed by the pose, while the
/// perspective that separates the two solutions is the convergence of opposite edges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeLineNoise {
    /// Normal-offset noise of one pixel of fitted edge, px·√px: an edge fitted over `L'` px
    /// has an offset standard deviation of `sigma_offset / √L'` px at its centre.
    pub sigma_offset: f64,
    /// Slope noise of one pixel of fitted edge, px·√px: an edge fitted over `L'` px has a
    /// slope standard deviation of `√12 · sigma_slope / L'^1.5` radians.
    pub sigma_slope: f64,
    /// Length skipped at each end of every edge, as a fraction of the quad's mean side: 0 for
    /// a fit over the whole edge, as `microfid-detect`'s joint quad fit does (the model of
    /// [`CornerNoise::microfid_detector`]); 0.125 for its earlier per-edge fits, which skipped
    /// 0.75 cell at each end.
    pub margin_fraction: f64,
}

impl CornerNoise {
    /// The model measured for `microfid-detect`'s corners (its joint Levenberg–Marquardt fit
    /// of a blurred quad to the whole boundary, so `margin_fraction` 0) on a 60 px marker,
    /// blur σ 1 px, read noise σ 4 grey levels, contrast 140 grey levels (the `pose_rendered`
    /// conditions, `docs/pose.md`): `sigma_slope` 0.057 px·√px, measured on the convergence of
    /// opposite edges (what separates the two IPPE solutions), the same at every tilt 0–60°;
    /// `sigma_offset` 0.060 px·√px (tilts 0–45°; 0.09 with a +0.008 px bias at 60°, which does
    /// not affect the decision). At tilts ≥ 45° the fit also turns opposite edges together
    /// (a change of the corner angles, 2.6 × the modelled slope noise per edge at 60°): the
    /// pose absorbs it as rotation error, it leaves no residual, and the model leaves it out. For other images scale both by the noise to
    /// contrast ratio, `(noise / contrast) / (4 / 140)`, to first order; or check the scale on
    /// your own frames: the mean of [`Ambiguity::best_chi2`] should be
    /// [`Ambiguity::degrees_of_freedom`] (2 for one marker), and if it is `m` instead, use
    /// [`CornerNoise::scaled`] with `√(m / 2)`. A mean below 2 makes [`Ambiguity::is_clear`]
    /// conservative (fewer frames called clear), above 2 over-confident. The values are tied
    /// to the detector's corner refinement: re-measure them when it changes
    /// (`pose_rendered` prints the mean per row).
    pub fn microfid_detector() -> Self {
        Self::EdgeLines(EdgeLineNoise {
            sigma_offset: 0.060,
            sigma_slope: 0.057,
            margin_fraction: 0.0,
        })
    }

    /// The same model with every standard deviation multiplied by `factor` (the covariance by
    /// `factor²`), e.g. `√(mean best_chi2 / degrees_of_freedom)` measured on your own frames.
    ///
    /// Errors: [`PoseError::InvalidParameter`] unless `factor` is finite and > 0.
    pub fn scaled(&self, factor: f64) -> Result<Self, PoseError> {
        if !(factor > 0.0 && factor.is_finite()) {
            return Err(PoseError::InvalidParameter {
                reason: "noise scale factor must be finite and > 0",
            });
        }
        Ok(match *self {
            CornerNoise::Isotropic { sigma_px } => CornerNoise::Isotropic {
                sigma_px: sigma_px * factor,
            },
            CornerNoise::EdgeLines(m) => CornerNoise::EdgeLines(EdgeLineNoise {
                sigma_offset: m.sigma_offset * factor,
                sigma_slope: m.sigma_slope * factor,
                ..m
            }),
        })
    }

    /// The covariance (px²) of the `2N` image coordinates `(x0, y0, x1, y1, …)`.
    ///
    /// Errors: [`PoseError::InvalidParameter`] for a non-finite or non-positive σ, or with
    /// [`CornerNoise::EdgeLines`] a point count that is not a multiple of 4;
    /// [`PoseError::Degenerate`] for a quad with a vanishing edge or parallel neighbouring
    /// edges.
    pub fn covariance(&self, image: &[Point2<f64>]) -> Result<DMatrix<f64>, PoseError> {
        let n = image.len();
        match *self {
            CornerNoise::Isotropic { sigma_px } => {
                if !(sigma_px > 0.0 && sigma_px.is_finite()) {
                    return Err(PoseError::InvalidParameter {
                        reason: "sigma_px must be finite and > 0",
                    });
                }
                Ok(DMatrix::identity(2 * n, 2 * n) * (sigma_px * sigma_px))
            }
            CornerNoise::EdgeLines(model) => {
                model.validate()?;
                if n == 0 || !n.is_multiple_of(4) {
                    return Err(PoseError::InvalidParameter {
                        reason: "edge-line noise needs whole quads (a multiple of 4 points)",
                    });
                }
                let mut cov = DMatrix::zeros(2 * n, 2 * n);
                for (k, quad) in image.chunks_exact(4).enumerate() {
                    let q = model.quad_covariance([quad[0], quad[1], quad[2], quad[3]])?;
                    cov.view_mut((8 * k, 8 * k), (8, 8)).copy_from(&q);
                }
                Ok(cov)
            }
        }
    }
}

impl EdgeLineNoise {
    fn validate(&self) -> Result<(), PoseError> {
        let positive = |v: f64| v > 0.0 && v.is_finite();
        if !(positive(self.sigma_offset) && positive(self.sigma_slope)) {
            return Err(PoseError::InvalidParameter {
                reason: "sigma_offset and sigma_slope must be finite and > 0",
            });
        }
        if !(0.0..0.5).contains(&self.margin_fraction) {
            return Err(PoseError::InvalidParameter {
                reason: "margin_fraction must be in [0, 0.5)",
            });
        }
        Ok(())
    }

    /// 8 × 8 covariance of one quad's corners (px²).
    fn quad_covariance(&self, c: [Point2<f64>; 4]) -> Result<SMatrix<f64, 8, 8>, PoseError> {
        let degenerate = PoseError::Degenerate {
            reason: "quad has a vanishing edge or parallel neighbouring edges",
        };
        let mut length = [0.0; 4];
        let mut normal = [Vector2::zeros(); 4];
        for i in 0..4 {
            let d = c[(i + 1) % 4] - c[i];
            length[i] = d.norm();
            if !(length[i] > 0.0 && length[i].is_finite()) {
                return Err(degenerate);
            }
            normal[i] = Vector2::new(-d.y, d.x) / length[i];
        }
        let margin = self.margin_fraction * length.iter().sum::<f64>() / 4.0;
        // Variances of (offset at the span centre, slope) of each edge line.
        let mut var = SVector::<f64, 8>::zeros();
        for i in 0..4 {
            let span = (length[i] - 2.0 * margin).max(0.25 * length[i]);
            var[2 * i] = self.sigma_offset.powi(2) / span;
            var[2 * i + 1] = 12.0 * self.sigma_slope.powi(2) / span.powi(3);
        }
        // Corner i = edge (i-1) ∩ edge i: its normal offsets from the two lines are the
        // lines' errors at its arclength (+L/2 from the centre of edge i-1, −L/2 on edge i).
        let mut a = SMatrix::<f64, 8, 8>::zeros();
        for i in 0..4 {
            let prev = (i + 3) % 4;
            let n = Matrix2::from_rows(&[normal[prev].transpose(), normal[i].transpose()]);
            let n_inv = n.try_inverse().ok_or(degenerate.clone())?;
            let mut m = SMatrix::<f64, 2, 8>::zeros();
            m[(0, 2 * prev)] = 1.0;
            m[(0, 2 * prev + 1)] = 0.5 * length[prev];
            m[(1, 2 * i)] = 1.0;
            m[(1, 2 * i + 1)] = -0.5 * length[i];
            a.fixed_view_mut::<2, 8>(2 * i, 0).copy_from(&(n_inv * m));
        }
        let cov = a * SMatrix::<f64, 8, 8>::from_diagonal(&var) * a.transpose();
        if cov.iter().all(|v| v.is_finite()) {
            Ok(cov)
        } else {
            Err(degenerate)
        }
    }
}

/// How clearly the data prefer [`PlanarPose::best`] over the alternative under a
/// [`CornerNoise`] model (all values dimensionless).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct Ambiguity {
    /// Minimum Mahalanobis residual `min_ξ (r + Jξ)ᵀ Σ⁻¹ (r + Jξ)` near the best pose:
    /// χ²-distributed with [`Ambiguity::degrees_of_freedom`] if the model is right.
    pub best_chi2: f64,
    /// The same near the alternative (`f64::INFINITY` without a distinct alternative, or if
    /// the alternative cannot be projected, e.g. puts points behind the camera).
    pub alternative_chi2: f64,
    /// `alternative_chi2 − best_chi2`: twice the log likelihood ratio in favour of the best
    /// pose (negative if the weighted residuals prefer the alternative; `f64::INFINITY`
    /// without a distinct alternative).
    pub chi2_gap: f64,
    /// `2N − 6` for `N` points: the residual's degrees of freedom.
    pub degrees_of_freedom: usize,
}

impl Ambiguity {
    /// Probability that the alternative is the true pose, under the noise model with equal
    /// prior odds: `1 / (1 + exp(chi2_gap / 2))`.
    pub fn p_alternative(&self) -> f64 {
        1.0 / (1.0 + (0.5 * self.chi2_gap).exp())
    }

    /// True when the best pose explains the points as well as the noise model allows:
    /// `best_chi2` is at most the 99.9 % quantile of χ² with
    /// [`Ambiguity::degrees_of_freedom`] (13.8 for one marker). A frame failing this has
    /// corner errors the model does not describe (occlusion, a wrong corner …), so its
    /// likelihood ratio means little.
    pub fn best_fits(&self) -> bool {
        self.best_chi2 <= chi2_quantile_999(self.degrees_of_freedom)
    }

    /// The recommended rule: [`Ambiguity::is_clear_at`] with [`CLEAR_CHI2_GAP`].
    pub fn is_clear(&self) -> bool {
        self.is_clear_at(CLEAR_CHI2_GAP)
    }

    /// True when the choice of [`PlanarPose::best`] is clear: `chi2_gap ≥ min_gap` and
    /// [`Ambiguity::best_fits`].
    pub fn is_clear_at(&self, min_gap: f64) -> bool {
        self.chi2_gap >= min_gap && self.best_fits()
    }
}

/// The 99.9 % quantile of χ² with `dof` degrees of freedom: exact `2 ln 1000` for 2, else
/// the Wilson–Hilferty approximation (within 3 % for `dof ≥ 1`).
fn chi2_quantile_999(dof: usize) -> f64 {
    if dof == 2 {
        return 2.0 * 1000f64.ln();
    }
    let k = dof.max(1) as f64;
    let z = 3.090_232_306;
    let c = 2.0 / (9.0 * k);
    k * (1.0 - c + z * c.sqrt()).powi(3)
}

/// Weighs the two solutions of `planar` (from `solve_planar_pnp(camera, object, image)`) by
/// the corner-noise model `noise`; see the module docs.
///
/// Errors: the inputs' [`PoseError`]s (length mismatch, fewer than 4 points, non-finite
/// points), the noise model's ([`CornerNoise::covariance`]), a singular covariance or pose
/// Jacobian ([`PoseError::Degenerate`]), and camera errors of the projection.
pub fn assess_ambiguity<F>(
    camera: &CameraModel,
    object: &[Point3<f64>],
    image: &[Point2<f64>],
    planar: &PlanarPose<F>,
    noise: &CornerNoise,
) -> Result<Ambiguity, PoseError> {
    crate::pnp::validate(object, image)?;
    let cov = noise.covariance(image)?;
    let weight = cov
        .cholesky()
        .map(|c| c.inverse())
        .ok_or(PoseError::Degenerate {
            reason: "corner covariance is not positive definite",
        })?;
    let best_chi2 = weighted_chi2(camera, &planar.best.pose, object, image, &weight)?;
    let alternative_chi2 = match &planar.alternative {
        // An alternative that puts points behind the camera (left unrefined by PnP) cannot
        // be the truth.
        Some(alt) if alt.rms_error_px.is_finite() => {
            match weighted_chi2(camera, &alt.pose, object, image, &weight) {
                Err(PoseError::Camera(_)) => f64::INFINITY,
                other => other?,
            }
        }
        Some(_) | None => f64::INFINITY,
    };
    Ok(Ambiguity {
        best_chi2,
        alternative_chi2,
        chi2_gap: alternative_chi2 - best_chi2,
        degrees_of_freedom: 2 * object.len() - 6,
    })
}

/// [`assess_ambiguity`] for one square marker of side `side` (object points
/// [`square_marker_points`]) and its four detected corners, e.g. with
/// [`CornerNoise::microfid_detector`] and the result of `solve_square_marker`.
///
/// Errors: as [`assess_ambiguity`], and [`PoseError::InvalidParameter`] for a side that is not
/// finite and positive.
pub fn assess_square_marker<F>(
    camera: &CameraModel,
    side: f64,
    corners: &[Point2<f64>; 4],
    planar: &PlanarPose<F>,
    noise: &CornerNoise,
) -> Result<Ambiguity, PoseError> {
    if !(side > 0.0 && side.is_finite()) {
        return Err(PoseError::InvalidParameter {
            reason: "marker side must be > 0",
        });
    }
    assess_ambiguity(camera, &square_marker_points(side), corners, planar, noise)
}

/// `min_ξ (r + Jξ)ᵀ W (r + Jξ) = rᵀWr − rᵀWJ (JᵀWJ)⁻¹ JᵀWr` at `pose`.
fn weighted_chi2<F>(
    camera: &CameraModel,
    pose: &Pose<F, Camera>,
    object: &[Point3<f64>],
    image: &[Point2<f64>],
    weight: &DMatrix<f64>,
) -> Result<f64, PoseError> {
    let n = object.len();
    let mut r = DVector::zeros(2 * n);
    let mut j = DMatrix::zeros(2 * n, 6);
    for (i, (x, q)) in object.iter().zip(image).enumerate() {
        let (px, jac) = point_jacobian(camera, pose, x)?;
        r[2 * i] = px.x - q.x;
        r[2 * i + 1] = px.y - q.y;
        j.view_mut((2 * i, 0), (2, 6)).copy_from(&jac);
    }
    let wr = weight * &r;
    let wj = weight * &j;
    let jtwj = j.transpose() * &wj;
    let jtwr = j.transpose() * &wr;
    let step = jtwj.cholesky().ok_or(PoseError::Degenerate {
        reason: "pose is not observable (singular JᵀWJ)",
    })?;
    let chi2 = r.dot(&wr) - jtwr.dot(&step.solve(&jtwr));
    if chi2.is_finite() {
        Ok(chi2.max(0.0))
    } else {
        Err(PoseError::Degenerate {
            reason: "non-finite weighted residual",
        })
    }
}
