//! The error type of `microfid-track`.

/// Everything that can go wrong while tracking markers over a sequence of frames. (Reading
/// frames, streams and timestamp sidecars fails with `microfid_io::IoError`.)
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrackError {
    /// A parameter is outside its valid range.
    #[error("invalid parameter `{name}`: {message}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Why it is invalid.
        message: String,
    },
    /// The two reference markers of the displacement sensor coincide on the image.
    #[error("reference markers {b} and {c} are {distance_px:.3} px apart: the scale is undefined")]
    DegenerateReference {
        /// The first reference marker's ID.
        b: u16,
        /// The second reference marker's ID.
        c: u16,
        /// Their centre-to-centre distance on the image, pixels.
        distance_px: f64,
    },
    /// A marker the measurement needs was seen more than once in one frame.
    #[error("marker {id} is seen {count} times in the frame: which one is meant is ambiguous")]
    AmbiguousMarker {
        /// The marker's ID.
        id: u16,
        /// How many times it was seen.
        count: usize,
    },
    /// A least-squares fit had no unique solution (too few or degenerate points).
    #[error("degenerate fit: {0}")]
    DegenerateFit(&'static str),
    /// Not enough data for a statistic (e.g. fewer than two frames).
    #[error("not enough data: {0}")]
    NotEnoughData(String),
}

/// Shorthand for results of this crate.
pub type Result<T, E = TrackError> = std::result::Result<T, E>;
