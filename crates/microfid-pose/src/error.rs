//! The pose crate's error type.

use microfid_camera::CameraError;
use thiserror::Error;

/// Everything that can go wrong estimating homographies and poses.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum PoseError {
    /// Fewer correspondences than the problem needs.
    #[error("need at least {needed} correspondences, got {got}")]
    TooFewPoints {
        /// Minimum number of correspondences.
        needed: usize,
        /// Number given.
        got: usize,
    },
    /// The two point lists have different lengths.
    #[error("point lists differ in length ({left} vs {right})")]
    LengthMismatch {
        /// Length of the first list.
        left: usize,
        /// Length of the second list.
        right: usize,
    },
    /// An input coordinate is NaN or infinite.
    #[error("non-finite coordinate in {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// The configuration cannot determine a unique answer (repeated or collinear points, a
    /// rank-deficient system, a homography sending the origin to infinity …).
    #[error("degenerate configuration: {reason}")]
    Degenerate {
        /// Human-readable reason.
        reason: &'static str,
    },
    /// The object points of a planar problem are not coplanar (to 1e-6 of their extent).
    #[error("object points are not coplanar (max distance {max_distance:e} from the fitted plane)")]
    NotPlanar {
        /// Largest distance of a point from the best-fit plane, object units.
        max_distance: f64,
    },
    /// A parameter is out of range (e.g. a negative noise level or marker size).
    #[error("invalid parameter: {reason}")]
    InvalidParameter {
        /// Human-readable reason.
        reason: &'static str,
    },
    /// The camera model failed (point behind the camera, undistortion did not converge, …).
    #[error(transparent)]
    Camera(#[from] CameraError),
}
