//! Pinhole intrinsics, Brown–Conrady distortion and the camera model that combines them.

use nalgebra::{Matrix2, Matrix3, Point2, Point3, Vector2};
use serde::{Deserialize, Serialize};

use crate::error::CameraError;
use crate::pose::{Pose, frame::Camera};

/// Pinhole intrinsics in pixels.
///
/// `K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`: a point with normalised (distorted)
/// coordinates `(x, y)` lands on pixel `u = fx·x + skew·y + cx`, `v = fy·y + cy`. Pixel centres
/// are at integer coordinates (OpenCV), x right, y down.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Skew `K[0][1]`, pixels; 0 for all practical cameras (and for OpenCV's calibration).
    #[serde(default)]
    pub skew: f64,
}

impl Intrinsics {
    /// Zero-skew intrinsics.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            fx,
            fy,
            cx,
            cy,
            skew: 0.0,
        }
    }

    /// Checks that every value is finite and both focal lengths are strictly positive.
    pub fn validate(&self) -> Result<(), CameraError> {
        if ![self.fx, self.fy, self.cx, self.cy, self.skew]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(CameraError::InvalidIntrinsics {
                reason: "non-finite value",
            });
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(CameraError::InvalidIntrinsics {
                reason: "focal length must be > 0",
            });
        }
        Ok(())
    }

    /// The camera matrix `K`.
    pub fn camera_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx, self.skew, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0,
        )
    }

    /// Applies `K` to normalised (already distorted) coordinates: normalised → pixel.
    pub fn to_pixel(&self, normalized: &Point2<f64>) -> Point2<f64> {
        Point2::new(
            self.fx * normalized.x + self.skew * normalized.y + self.cx,
            self.fy * normalized.y + self.cy,
        )
    }

    /// Applies `K⁻¹`: pixel → normalised (still distorted) coordinates.
    pub fn to_normalized(&self, pixel: &Point2<f64>) -> Point2<f64> {
        let y = (pixel.y - self.cy) / self.fy;
        Point2::new((pixel.x - self.cx - self.skew * y) / self.fx, y)
    }
}

/// Brown–Conrady lens distortion in OpenCV's convention (`distCoeffs = [k1, k2, p1, p2, k3]`).
///
/// For undistorted normalised coordinates `(x, y)` and `r² = x² + y²`:
/// `x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²)`,
/// `y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y²) + 2 p2 x y`. All coefficients are
/// dimensionless (normalised units). `Default` is no distortion.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distortion {
    /// Radial coefficient of r².
    #[serde(default)]
    pub k1: f64,
    /// Radial coefficient of r⁴.
    #[serde(default)]
    pub k2: f64,
    /// First tangential coefficient.
    #[serde(default)]
    pub p1: f64,
    /// Second tangential coefficient.
    #[serde(default)]
    pub p2: f64,
    /// Radial coefficient of r⁶.
    #[serde(default)]
    pub k3: f64,
}

impl Distortion {
    /// No distortion.
    pub fn none() -> Self {
        Self::default()
    }

    /// From OpenCV's coefficient list: 0, 4 (`k1, k2, p1, p2`) or 5 (`k1, k2, p1, p2, k3`)
    /// values. Longer OpenCV models (8, 12, 14) are rejected.
    pub fn from_coefficients(coefficients: &[f64]) -> Result<Self, CameraError> {
        if !coefficients.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "distortion coefficients",
            });
        }
        match *coefficients {
            [] => Ok(Self::none()),
            [k1, k2, p1, p2] => Ok(Self {
                k1,
                k2,
                p1,
                p2,
                k3: 0.0,
            }),
            [k1, k2, p1, p2, k3] => Ok(Self { k1, k2, p1, p2, k3 }),
            _ => Err(CameraError::UnsupportedDistortion {
                count: coefficients.len(),
            }),
        }
    }

    /// The coefficients in OpenCV's order `[k1, k2, p1, p2, k3]`.
    pub fn coefficients(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// True when every coefficient is exactly zero.
    pub fn is_zero(&self) -> bool {
        self.coefficients().iter().all(|&v| v == 0.0)
    }

    /// Distorts undistorted normalised coordinates (the forward model above).
    pub fn distort(&self, p: &Point2<f64>) -> Point2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Point2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The 2 × 2 Jacobian `∂(x_d, y_d)/∂(x, y)` of [`Distortion::distort`].
    pub fn distort_jacobian(&self, p: &Point2<f64>) -> Matrix2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d radial / d r².
        let dr = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2);
        let xy = 2.0 * x * y * dr;
        Matrix2::new(
            radial + 2.0 * x * x * dr + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
            xy + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
            xy + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
            radial + 2.0 * y * y * dr + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
        )
    }

    /// Undistorts with the default criteria ([`UndistortCriteria::default`]).
    pub fn undistort(&self, distorted: &Point2<f64>) -> Result<Point2<f64>, CameraError> {
        self.undistort_with(distorted, &UndistortCriteria::default())
    }

    /// Inverts [`Distortion::distort`] by Newton's method on `distort(x) = x_d`, starting at
    /// `x_d`, until the residual `|distort(x) − x_d|` (normalised units) is at most
    /// `criteria.tolerance`; errors if that does not happen within `criteria.max_iterations` or
    /// the iteration leaves the region where the model is invertible. A solution beyond the fold
    /// of the model (radial factor or Jacobian determinant ≤ 0) is rejected with
    /// [`CameraError::DistortionNotInvertible`].
    pub fn undistort_with(
        &self,
        distorted: &Point2<f64>,
        criteria: &UndistortCriteria,
    ) -> Result<Point2<f64>, CameraError> {
        if !(distorted.x.is_finite() && distorted.y.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "distorted point",
            });
        }
        if self.is_zero() {
            return Ok(*distorted);
        }
        let mut x = *distorted;
        let mut residual = f64::INFINITY;
        for iteration in 0..=criteria.max_iterations {
            let err: Vector2<f64> = self.distort(&x) - distorted;
            residual = err.norm();
            if !residual.is_finite() {
                break;
            }
            if residual <= criteria.tolerance {
                return self.check_preimage(x);
            }
            if iteration == criteria.max_iterations {
                break;
            }
            let Some(inv) = self.distort_jacobian(&x).try_inverse() else {
                break;
            };
            x -= inv * err;
        }
        Err(CameraError::UndistortNotConverged {
            iterations: criteria.max_iterations,
            residual,
        })
    }

    /// Accepts an undistortion result only on the physical side of the fold: positive radial
    /// factor and positive Jacobian determinant.
    fn check_preimage(&self, x: Point2<f64>) -> Result<Point2<f64>, CameraError> {
        let r2 = x.x * x.x + x.y * x.y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        if radial > 0.0 && self.distort_jacobian(&x).determinant() > 0.0 {
            Ok(x)
        } else {
            Err(CameraError::DistortionNotInvertible { radius: r2.sqrt() })
        }
    }

    /// OpenCV's `undistortPoints` fixed-point iteration, reproduced for compatibility:
    /// `x ← (x_d − δ_tangential(x)) / radial(x)`, `iterations` times (OpenCV's default is 5),
    /// stopping early when `eps_px` is given and the reprojection error in pixels through
    /// `intrinsics` falls below it (`cv::undistortPointsIter` with `COUNT | EPS`). As in OpenCV,
    /// a negative radial factor stops the iteration and returns `x_d`. Never fails; it does not
    /// guarantee convergence — prefer [`Distortion::undistort_with`].
    pub fn undistort_opencv(
        &self,
        distorted: &Point2<f64>,
        intrinsics: &Intrinsics,
        iterations: usize,
        eps_px: Option<f64>,
    ) -> Point2<f64> {
        let x0 = *distorted;
        let mut x = x0;
        let target = intrinsics.to_pixel(distorted);
        let mut error = f64::MAX;
        for _ in 0..iterations {
            if let Some(eps) = eps_px
                && error < eps
            {
                break;
            }
            let r2 = x.x * x.x + x.y * x.y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            if radial < 0.0 {
                return x0;
            }
            let icdist = 1.0 / radial;
            let dx = 2.0 * self.p1 * x.x * x.y + self.p2 * (r2 + 2.0 * x.x * x.x);
            let dy = self.p1 * (r2 + 2.0 * x.y * x.y) + 2.0 * self.p2 * x.x * x.y;
            x = Point2::new((x0.x - dx) * icdist, (x0.y - dy) * icdist);
            if eps_px.is_some() {
                let back = intrinsics.to_pixel(&self.distort(&x));
                error = (back - target).norm();
            }
        }
        x
    }
}

/// Stopping rule for iterative undistortion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UndistortCriteria {
    /// Maximum Newton iterations.
    pub max_iterations: usize,
    /// Required residual `|distort(x) − x_d|`, normalised image units (1e-12 by default, i.e.
    /// about 1e-9 px for a 1000 px focal length).
    pub tolerance: f64,
}

impl Default for UndistortCriteria {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            tolerance: 1e-12,
        }
    }
}

/// The one camera model: pinhole intrinsics plus Brown–Conrady distortion (OpenCV's).
///
/// A camera-frame point `P = (X, Y, Z)` with `Z > 0` projects to normalised `(X/Z, Y/Z)`, is
/// distorted by [`Distortion::distort`] and mapped to pixels by [`Intrinsics::to_pixel`] — the
/// same as `cv::projectPoints`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    /// Pinhole intrinsics, pixels.
    pub intrinsics: Intrinsics,
    /// Lens distortion, OpenCV's convention.
    #[serde(default)]
    pub distortion: Distortion,
}

impl CameraModel {
    /// A distortion-free, zero-skew camera.
    pub fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            intrinsics: Intrinsics::new(fx, fy, cx, cy),
            distortion: Distortion::none(),
        }
    }

    /// A camera from its parts.
    pub fn new(intrinsics: Intrinsics, distortion: Distortion) -> Self {
        Self {
            intrinsics,
            distortion,
        }
    }

    /// From OpenCV's `cameraMatrix` and `distCoeffs` (0, 4 or 5 coefficients).
    ///
    /// `K` must be upper triangular with `K[2][2] = 1` (to 1e-12) and valid focal lengths.
    pub fn from_camera_matrix(k: &Matrix3<f64>, dist_coeffs: &[f64]) -> Result<Self, CameraError> {
        if !k.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "camera matrix",
            });
        }
        if k[(1, 0)] != 0.0 || k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 {
            return Err(CameraError::InvalidCameraMatrix {
                reason: "not upper triangular",
            });
        }
        if (k[(2, 2)] - 1.0).abs() > 1e-12 {
            return Err(CameraError::InvalidCameraMatrix {
                reason: "K[2][2] != 1",
            });
        }
        let intrinsics = Intrinsics {
            fx: k[(0, 0)],
            fy: k[(1, 1)],
            cx: k[(0, 2)],
            cy: k[(1, 2)],
            skew: k[(0, 1)],
        };
        intrinsics.validate()?;
        Ok(Self {
            intrinsics,
            distortion: Distortion::from_coefficients(dist_coeffs)?,
        })
    }

    /// The camera matrix `K`.
    pub fn camera_matrix(&self) -> Matrix3<f64> {
        self.intrinsics.camera_matrix()
    }

    /// OpenCV's `distCoeffs`, `[k1, k2, p1, p2, k3]`.
    pub fn dist_coeffs(&self) -> [f64; 5] {
        self.distortion.coefficients()
    }

    /// Checks the intrinsics ([`Intrinsics::validate`]) and that the distortion is finite.
    pub fn validate(&self) -> Result<(), CameraError> {
        self.intrinsics.validate()?;
        if !self.distortion.coefficients().iter().all(|v| v.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "distortion coefficients",
            });
        }
        Ok(())
    }

    /// Distorts undistorted normalised coordinates ([`Distortion::distort`]).
    pub fn distort(&self, normalized: Point2<f64>) -> Point2<f64> {
        self.distortion.distort(&normalized)
    }

    /// Undistorts distorted normalised coordinates to the default tolerance (1e-12 normalised,
    /// Newton iteration; see [`Distortion::undistort_with`]).
    pub fn undistort(&self, distorted_normalized: Point2<f64>) -> Result<Point2<f64>, CameraError> {
        self.distortion.undistort(&distorted_normalized)
    }

    /// Ideal (undistorted) normalised coordinates → pixel: distortion, then `K`.
    pub fn normalized_to_pixel(&self, normalized: Point2<f64>) -> Point2<f64> {
        self.intrinsics
            .to_pixel(&self.distortion.distort(&normalized))
    }

    /// Pixel → ideal (undistorted) normalised coordinates: `K⁻¹`, then iterative undistortion
    /// to the default tolerance. This is `cv::undistortPoints` without `R`/`P`, but converged.
    pub fn pixel_to_normalized(&self, pixel: Point2<f64>) -> Result<Point2<f64>, CameraError> {
        if !(pixel.x.is_finite() && pixel.y.is_finite()) {
            return Err(CameraError::NonFinite { what: "pixel" });
        }
        self.distortion
            .undistort(&self.intrinsics.to_normalized(&pixel))
    }

    /// Projects a camera-frame point to pixels. Errors when `z <= 0` or anything is non-finite.
    pub fn project(&self, p_cam: &Point3<f64>) -> Result<Point2<f64>, CameraError> {
        if !(p_cam.x.is_finite() && p_cam.y.is_finite() && p_cam.z.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "camera-frame point",
            });
        }
        if p_cam.z <= 0.0 {
            return Err(CameraError::BehindCamera { z: p_cam.z });
        }
        let px = self.normalized_to_pixel(Point2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z));
        if !(px.x.is_finite() && px.y.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "projected pixel",
            });
        }
        Ok(px)
    }

    /// Projects object points through a pose into pixels (`cv::projectPoints`). Fails on the
    /// first point that cannot be projected.
    pub fn project_points<F>(
        &self,
        pose: &Pose<F, Camera>,
        object_points: &[Point3<f64>],
    ) -> Result<Vec<Point2<f64>>, CameraError> {
        object_points
            .iter()
            .map(|p| self.project(&pose.transform_point(p)))
            .collect()
    }
}
