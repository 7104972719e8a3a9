//! Grayscale conversion, smoothing and adaptive thresholding with OpenCV semantics.
//!
//! The first stages of the microfid detector, in pure Rust:
//!
//! * [`to_gray`] / [`to_gray_into`]: any supported [`image::DynamicImage`] (8/16-bit grey,
//!   RGB, RGBA, 32-bit float RGB and RGBA) to [`image::GrayImage`]. 8-bit colour is bit-exact with
//!   `cv2.cvtColor(RGB2GRAY)`; 16-bit frames are scaled to 8 bits by [`Gray16Scaling`]
//!   (default: a fixed scale from the frame's effective bit depth, [`effective_bit_depth`]).
//! * [`load_frame`] / [`FrameLoader`]: **the** frame loader of the CLI, `microfid-io`, the
//!   `microfid` facade and the C API — decode a file, then one documented rule for 8/10/12/16-bit
//!   and colour frames, with one mapping for a whole sequence (see [`frame`]).
//! * [`BoxFilter`] / [`box_filter`]: normalised box filter, bit-exact with `cv::boxFilter`.
//! * [`GaussianBlur`] / [`gaussian_blur`]: Gaussian blur, bit-exact with OpenCV's fixed-point
//!   8-bit `cv::GaussianBlur` (kernel rules of `getGaussianKernel`: [`gaussian_kernel`]).
//! * [`BinnedPolarityMasks`]: both masks of a symmetric adaptive threshold whose local mean
//!   is computed on the frame's 2 × 2 blocks over a window as wide as the block: the
//!   detector's default, about 0.6× the time of the exact masks, full-resolution masks.
//! * [`noise_sigma`]: a robust estimate of the frame's additive noise σ (whether smoothing
//!   before the threshold pays).
//! * [`AdaptiveThreshold`] / [`adaptive_threshold`]: `cv::adaptiveThreshold` with
//!   `ADAPTIVE_THRESH_MEAN_C` (bit-exact) and `ADAPTIVE_THRESH_GAUSSIAN_C` (OpenCV's `f32`
//!   path reproduced; a tiny fraction of pixels may round differently where OpenCV uses FMA).
//!
//! Conventions: images are row-major, pixel `(x, y)` has its centre at integer coordinates
//! (x right, y down, OpenCV's convention); all filters use the replicated border
//! (`BORDER_REPLICATE`, with `BORDER_ISOLATED` semantics: there is never a parent image).
//! Sizes are in pixels.
//!
//! Reuse: the struct forms ([`AdaptiveThreshold`], [`BoxFilter`], [`GaussianBlur`]) own their
//! scratch buffers; their `apply_into` does not allocate after the first frame of a given
//! size. The plain functions allocate scratch on every call.
//!
//! Parallelism: with the `rayon` feature (default), images are processed in horizontal bands
//! on the rayon pool. Every pixel is computed by the same arithmetic either way, so results
//! are identical with and without it (`with_parallel(false)` switches it off at run time).
//!
//! ```
//! use image::{DynamicImage, GrayImage};
//! use microfid_threshold::{adaptive_threshold, to_gray, AdaptiveParams, Gray16Scaling, ThresholdType};
//!
//! let rgb = DynamicImage::new_rgb8(32, 24);
//! let gray: GrayImage = to_gray(&rgb, Gray16Scaling::default())?;
//! let params = AdaptiveParams::mean(11, 7.0).with_type(ThresholdType::BinaryInv);
//! let mask = adaptive_threshold(&gray, &params)?;
//! // A constant image is everywhere brighter than its mean minus 7: BINARY_INV gives 0
//! // (BINARY would give 255).
//! assert!(mask.pixels().all(|p| p[0] == 0));
//! # Ok::<(), microfid_threshold::ThresholdError>(())
//! ```

mod adaptive;
mod binned;
mod boxfilter;
mod error;
pub mod frame;
mod gaussian;
mod gray;
mod kernel;
mod noise;
mod par;

pub use adaptive::{
    AdaptiveMethod, AdaptiveParams, AdaptiveThreshold, ThresholdType, adaptive_threshold,
    adaptive_threshold_into,
};
pub use binned::{BinnedMean, BinnedPolarityMasks, MaskSide};
pub use boxfilter::{BoxFilter, box_filter, box_filter_into};
pub use error::ThresholdError;
pub use frame::{FrameError, FrameLoader, decode_frame, decode_image, load_frame};
pub use gaussian::{GaussianBlur, gaussian_blur, gaussian_blur_into};
pub use gray::{
    CAMERA_BIT_DEPTHS, Gray16Scaling, RGB2GRAY_WEIGHTS, effective_bit_depth, hot_pixel_allowance,
    image_bit_depth, rgb_to_gray, rgb16_to_gray16, to_gray, to_gray_into,
};
pub use kernel::{
    gaussian_kernel, gaussian_kernel_f32, gaussian_kernel_fixed8, ksize_for_sigma_u8,
    sigma_for_ksize,
};
pub use noise::noise_sigma;

/// Largest accepted block / kernel size (pixels). Keeps every window sum of 8-bit values
/// within `u32` (255 · 2047² < 2³²) and rejects sizes that are surely a mistake.
pub const MAX_KERNEL_SIZE: u32 = 2047;
