//! The crate's error type.

use thiserror::Error;

/// Everything that can go wrong in `microfid-threshold`.
///
/// Every public function validates its parameters and image sizes up front and returns one
/// of these instead of panicking.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ThresholdError {
    /// The adaptive-threshold block size is even (OpenCV requires an odd size).
    #[error("block size {0} must be odd")]
    EvenBlockSize(u32),
    /// The adaptive-threshold block size is smaller than 3.
    #[error("block size {0} must be at least 3")]
    BlockSizeTooSmall(u32),
    /// The block size of a [`BinnedPolarityMasks`](crate::BinnedPolarityMasks) is under its
    /// [`MIN_BLOCK_SIZE`](crate::BinnedPolarityMasks::MIN_BLOCK_SIZE).
    #[error("block size {0} must be at least 7 for a mean on the binned frame")]
    BlockSizeTooSmallForBinning(u32),
    /// A block or kernel size exceeds [`crate::MAX_KERNEL_SIZE`].
    #[error("size {size} exceeds the maximum of {max}")]
    KernelTooLarge {
        /// The requested size (pixels).
        size: u32,
        /// The largest size accepted (pixels).
        max: u32,
    },
    /// A smoothing kernel size is even (or zero where zero is not allowed).
    #[error("kernel size {0} must be odd and at least 1")]
    InvalidKernelSize(u32),
    /// Gaussian sigma is NaN or infinite.
    #[error("Gaussian sigma must be finite, got {0}")]
    InvalidSigma(f64),
    /// A Gaussian kernel size of 0 (derive from sigma) was given with sigma <= 0.
    #[error("Gaussian kernel size 0 needs a positive sigma, got {0}")]
    NoKernelSize(f64),
    /// The adaptive-threshold constant `C` is NaN or infinite.
    #[error("threshold constant C must be finite, got {0}")]
    NonFiniteC(f64),
    /// The destination image does not have the source's dimensions.
    #[error("destination is {dst_width}x{dst_height} but the source is {src_width}x{src_height}")]
    SizeMismatch {
        /// Source width (pixels).
        src_width: u32,
        /// Source height (pixels).
        src_height: u32,
        /// Destination width (pixels).
        dst_width: u32,
        /// Destination height (pixels).
        dst_height: u32,
    },
    /// The input image has no pixels.
    #[error("image is empty ({width}x{height})")]
    EmptyImage {
        /// Width (pixels).
        width: u32,
        /// Height (pixels).
        height: u32,
    },
    /// The `DynamicImage` colour type is not supported by the grayscale conversion.
    #[error("unsupported colour type {0:?}")]
    UnsupportedColorType(image::ColorType),
    /// A bit depth for 16-bit scaling outside `1..=16`.
    #[error("bit depth {0} must be in 1..=16")]
    InvalidBitDepth(u8),
}

/// Checks that `(w, h)` is not empty.
pub(crate) fn check_not_empty(width: u32, height: u32) -> Result<(), ThresholdError> {
    if width == 0 || height == 0 {
        Err(ThresholdError::EmptyImage { width, height })
    } else {
        Ok(())
    }
}

/// Checks that `dst` has the dimensions `(w, h)` of the source.
pub(crate) fn check_same_size(src: (u32, u32), dst: (u32, u32)) -> Result<(), ThresholdError> {
    if src != dst {
        Err(ThresholdError::SizeMismatch {
            src_width: src.0,
            src_height: src.1,
            dst_width: dst.0,
            dst_height: dst.1,
        })
    } else {
        Ok(())
    }
}
