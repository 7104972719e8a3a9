//! The renderer's error type.

use microfid_camera::CameraError;
use microfid_codec::CodecError;
use thiserror::Error;

/// Everything that can go wrong while building or rendering a scene.
///
/// Every parameter is validated before rendering starts, so a render either fails early with
/// one of these or produces a complete image and its ground truth.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SynthError {
    /// A scene parameter is out of its valid range (non-finite, non-positive size, …).
    #[error("invalid scene parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter's name as written in the scene description.
        name: &'static str,
        /// Why it is rejected, with the offending value.
        reason: String,
    },
    /// The image size is zero or too large (at most 16384 × 16384 pixels).
    #[error("invalid image size {width} x {height} (1..=16384 pixels per side)")]
    InvalidImageSize {
        /// Requested width in pixels.
        width: u32,
        /// Requested height in pixels.
        height: u32,
    },
    /// The marker ID cannot be encoded.
    #[error("marker: {0}")]
    Codec(#[from] CodecError),
    /// The camera model rejected a parameter or a projection failed (e.g. a ground-truth point
    /// behind the camera).
    #[error("camera model: {0}")]
    Camera(#[from] CameraError),
    /// A preset could not place its objects (e.g. too many markers for the image).
    #[error("cannot build scene: {0}")]
    Placement(String),
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, SynthError>;

/// Returns an [`SynthError::InvalidParameter`] unless `value` is finite.
pub(crate) fn check_finite(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(SynthError::InvalidParameter {
            name,
            reason: format!("{value} is not finite"),
        })
    }
}

/// Returns an [`SynthError::InvalidParameter`] unless `value` is finite and `> 0`.
pub(crate) fn check_positive(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SynthError::InvalidParameter {
            name,
            reason: format!("{value} must be > 0"),
        })
    }
}

/// Returns an [`SynthError::InvalidParameter`] unless `value` is finite and `>= 0`.
pub(crate) fn check_non_negative(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SynthError::InvalidParameter {
            name,
            reason: format!("{value} must be >= 0"),
        })
    }
}
