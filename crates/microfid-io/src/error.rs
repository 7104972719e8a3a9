//! The error type of `microfid-io`.

use std::path::PathBuf;

use microfid_track::TrackError;

/// Everything that can go wrong while getting frames and their times, or while tracking a
/// recorded sequence of files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// A file (a frame, a timestamp sidecar) or a watched folder could not be read.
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
    /// A live frame is not of the size its calibration was made for.
    #[error("the frame is {width} × {height} but the calibration is for {} × {}", expected.0, expected.1)]
    WrongSize {
        /// The frame's width, pixels.
        width: u32,
        /// The frame's height, pixels.
        height: u32,
        /// The size required (the calibration's).
        expected: (u32, u32),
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
    /// A parameter of the input is outside its valid range (frame rate, frame times, bit
    /// depth).
    #[error("invalid parameter `{name}`: {message}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Why it is invalid.
        message: String,
    },
    /// The marker detector could not be built (bad configuration).
    #[error("detector: {0}")]
    Detector(String),
    /// A tracking error (e.g. an invalid tracker configuration).
    #[error(transparent)]
    Track(#[from] TrackError),
}

/// Shorthand for results of this crate.
pub type Result<T, E = IoError> = std::result::Result<T, E>;
