//! The microfid marker detector: the paper's section 3 in pure Rust.
//!
//! grayscale → (smoothing) → adaptive threshold → contour tracing → polygon simplification →
//! quad candidates → subpixel edge refinement → unwarp to the 6 × 6 grid → decode.
//!
//! Pixel coordinates follow OpenCV: the centre of the top-left pixel is (0, 0), x to the right,
//! y down. Corners are reported origin first, counter-clockwise seen face-on
//! (`marker-spec.md`).

pub mod cells;
/// The marker codec this detector decodes (`GRID_SIZE`, `SIDE_CELLS`, `encode`, …).
pub use microfid_codec as codec;
pub mod codebook;
mod config;
mod detection;
mod detector;
mod error;
pub mod gridfit;
pub mod markerfit;
pub mod nested;
pub mod occluded;
pub mod openside;
pub mod outline;
pub mod quad;

pub use detector::{Detector, FrameStats, Region};

pub use config::{DetectorConfig, PolarityMode, Smoothing, ThresholdMean};
pub use detection::{Detection, HiddenSide, Polarity, TouchingSide};
pub use error::DetectError;
