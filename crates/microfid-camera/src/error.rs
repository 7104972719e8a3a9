//! The camera crate's error type.

use thiserror::Error;

/// Everything that can go wrong in the camera model.
///
/// Every variant carries the values needed to understand the failure; none of them is ever
/// produced by a panic path.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum CameraError {
    /// The point lies on or behind the camera's projection plane (`z <= 0` in the camera
    /// frame), so it has no image.
    #[error("point is not in front of the camera (z = {z})")]
    BehindCamera {
        /// The camera-frame depth of the point.
        z: f64,
    },
    /// An input or an intermediate value is NaN or infinite.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Which quantity was not finite.
        what: &'static str,
    },
    /// The intrinsic parameters cannot describe a camera (non-finite, or a focal length that is
    /// not strictly positive).
    #[error("invalid intrinsics: {reason}")]
    InvalidIntrinsics {
        /// Human-readable reason.
        reason: &'static str,
    },
    /// The distortion coefficient list has a length other than 0, 4 or 5. OpenCV's rational
    /// (8), thin-prism (12) and tilted (14) models are not supported.
    #[error("unsupported number of distortion coefficients: {count} (supported: 0, 4 or 5)")]
    UnsupportedDistortion {
        /// The number of coefficients given.
        count: usize,
    },
    /// The 3 × 3 matrix is not of the form `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`.
    #[error("not an upper-triangular camera matrix with K[2][2] = 1: {reason}")]
    InvalidCameraMatrix {
        /// Human-readable reason.
        reason: &'static str,
    },
    /// Iterative undistortion did not reach its tolerance.
    #[error(
        "undistortion did not converge after {iterations} iterations (residual {residual:e} in normalised units)"
    )]
    UndistortNotConverged {
        /// Iterations performed.
        iterations: usize,
        /// Final residual |distort(x) - x_d| in normalised image units.
        residual: f64,
    },
    /// Undistortion found a preimage beyond the fold of the distortion model (radial factor
    /// or Jacobian determinant not positive there), which is not a physical solution.
    #[error("distortion model is not invertible here (preimage radius {radius} beyond the fold)")]
    DistortionNotInvertible {
        /// Radius `r` (normalised) of the rejected preimage.
        radius: f64,
    },
    /// A matrix given as a rotation is not orthonormal with determinant +1.
    #[error(
        "not a proper rotation matrix (orthonormality error {orthogonality_error:e}, det {determinant})"
    )]
    NotARotation {
        /// max |RᵀR − I| entry.
        orthogonality_error: f64,
        /// The determinant.
        determinant: f64,
    },
}
