//! The calibration crate's error type.

use microfid_camera::CameraError;
use thiserror::Error;

/// Everything that can go wrong while detecting a calibration target or calibrating.
///
/// Variants carry the values needed to understand the failure; none is produced by a panic.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum CalibError {
    /// Fewer usable views than Zhang's method needs (3 for a planar target).
    #[error("too few usable views: {usable} (at least {required} needed)")]
    TooFewViews {
        /// Views that could be used.
        usable: usize,
        /// Views required.
        required: usize,
    },
    /// Images of different sizes were given for one calibration.
    #[error("image {index} is {got:?} pixels but the first image is {expected:?}")]
    MismatchedImageSize {
        /// Index of the offending view.
        index: usize,
        /// Size of the first image (width, height).
        expected: (u32, u32),
        /// Size of this image (width, height).
        got: (u32, u32),
    },
    /// A view's object and image point lists differ in length.
    #[error("view {view}: {object} object points but {image} image points")]
    MismatchedCorrespondences {
        /// Index of the view.
        view: usize,
        /// Number of object points.
        object: usize,
        /// Number of image points.
        image: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("view {view}: correspondence {index} is not finite")]
    NonFinite {
        /// Index of the view.
        view: usize,
        /// Index of the correspondence within the view.
        index: usize,
    },
    /// A view's correspondences cannot determine a homography (too few points, collinear
    /// points, repeated points).
    #[error("view {view} is degenerate: {reason}")]
    DegenerateView {
        /// Index of the view.
        view: usize,
        /// Human-readable reason.
        reason: String,
    },
    /// The object points of a view are not on the plane z = 0 (Zhang's method needs a planar
    /// target in its own frame).
    #[error(
        "view {view}: object point {index} has z = {z}; calibration targets must be planar (z = 0)"
    )]
    NonPlanarTarget {
        /// Index of the view.
        view: usize,
        /// Index of the point.
        index: usize,
        /// Its z coordinate.
        z: f64,
    },
    /// The closed-form initialisation found no valid camera (e.g. every view parallel to the
    /// image plane and the principal point not fixed).
    #[error("closed-form initialisation failed: {reason}")]
    InitializationFailed {
        /// Human-readable reason.
        reason: String,
    },
    /// Levenberg–Marquardt stopped without converging.
    #[error(
        "no convergence after {iterations} iterations (rms {rms:.4} px, last relative step {last_step:e})"
    )]
    NoConvergence {
        /// Iterations performed.
        iterations: usize,
        /// RMS reprojection error when it stopped, pixels.
        rms: f64,
        /// Relative size of the last accepted step.
        last_step: f64,
    },
    /// An option is out of range (e.g. a non-positive image size or aspect ratio).
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// The board was not found in an image.
    #[error("board not found: {0}")]
    BoardNotFound(String),
    /// A calibration file could not be read or written.
    #[error("calibration file: {0}")]
    File(String),
    /// The camera model rejected a value.
    #[error(transparent)]
    Camera(#[from] CameraError),
}
