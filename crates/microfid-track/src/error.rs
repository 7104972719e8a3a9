//! The error type of `microfid-track`.

use std::path::PathBuf;

/// Everything that can go wrong while tracking markers over a sequence of frames.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrackError {
    /// A frame could not be read from disk.
    #[error("cannot read frame {path}: {source}")]
    Io {
        /// The file that failed.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A frame's bytes are not a decodable image (corrupt or unsupported format).
    #[error("cannot decode frame {name}: {message}")]
    Decode {
        /// The frame's name (file name, or `stdin#N` for a piped frame).
        name: String,
        /// What the decoder said.
        message: String,
    },
    /// A frame exceeds a stated limit (file size, pixels, side); see `docs/reliability.md`.
    #[error("frame {name}: {message}")]
    Limit {
        /// The frame's name.
        name: String,
        /// Which limit, and by how much.
        message: String,
    },
    /// A piped byte stream is neither binary PGM (`P5`) nor PNG, or is truncated.
    #[error("bad frame stream at byte {offset}: {message}")]
    Stream {
        /// Byte offset of the frame that failed, from the start of the stream.
        offset: u64,
        /// What was wrong.
        message: String,
    },
    /// A timestamp sidecar file is malformed.
    #[error("bad timestamp sidecar {path}: {message}")]
    Sidecar {
        /// The sidecar file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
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
    /// The marker detector could not be built (bad configuration).
    #[error("detector: {0}")]
    Detector(String),
    /// Not enough data for a statistic (e.g. fewer than two frames).
    #[error("not enough data: {0}")]
    NotEnoughData(String),
}

/// Shorthand for results of this crate.
pub type Result<T, E = TrackError> = std::result::Result<T, E>;
