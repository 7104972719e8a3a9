//! The detector's error type.

/// What can go wrong when configuring or running the detector.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DetectError {
    /// A configuration parameter is out of range.
    #[error("invalid detector parameter `{name}`: {reason}")]
    InvalidConfig {
        /// The parameter's field name in [`DetectorConfig`](crate::DetectorConfig).
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The image has no pixels.
    #[error("the image is empty ({width} × {height})")]
    EmptyImage {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
}
