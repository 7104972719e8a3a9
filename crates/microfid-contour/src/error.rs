//! The crate's error type.

use thiserror::Error;

/// Errors of `microfid-contour`.
///
/// Every public function that can receive invalid input reports it through this type instead of
/// panicking.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ContourError {
    /// The Douglas–Peucker tolerance was negative, NaN, infinite or absurdly large
    /// (OpenCV rejects `epsilon < 0` and `!(epsilon < 1e30)`; so do we).
    #[error("epsilon must be finite, non-negative and below 1e30, got {0}")]
    InvalidEpsilon(f64),
    /// A floating-point input point had a NaN or infinite coordinate.
    #[error("point {index} has a non-finite coordinate")]
    NonFinitePoint {
        /// Index of the offending point in the input slice.
        index: usize,
    },
    /// The image is too large for `i32` pixel coordinates (with OpenCV's one-pixel padding) or
    /// for the label buffer's `usize` indexing.
    #[error("image of {width} x {height} pixels is too large to trace")]
    ImageTooLarge {
        /// Image width in pixels.
        width: u32,
        /// Image height in pixels.
        height: u32,
    },
}
