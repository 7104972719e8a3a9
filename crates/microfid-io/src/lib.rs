//! Frame and record I/O around `microfid-track`, which stays pure (it reads no files, opens
//! no sockets and starts no threads).
//!
//! - [`sequence`]: frames from files ([`FrameInput`]) and watched folders ([`WatchDir`]), read
//!   and decoded within the frame limits, and their times ([`TimeBase`]: a [`Timestamps`]
//!   sidecar, a frame rate, file modification or arrival times).
//! - [`stream`]: frames piped as one byte stream, concatenated PGM/PPM/PAM and PNG
//!   ([`FrameStreamReader`]).
//! - [`offline`]: a recorded sequence of files tracked on all cores ([`track_files`]), with
//!   the same results as a single-threaded run.
//! - [`live`] and [`monitor`]: live frames as they arrive ([`FrameSource`]), tracked by a
//!   [`LiveMonitor`] whose messages are fanned out to the console and network peers
//!   ([`Fanout`]).
//! - [`output`]: records streamed to stdout, files, UDP and TCP peers through a writer thread
//!   ([`LineWriter`], [`Sink`]).
//!
//! Errors are [`IoError`]; a tracking error met on the way (e.g. an invalid tracker
//! configuration) is carried as [`IoError::Track`].

mod error;
pub mod live;
pub mod monitor;
pub mod offline;
pub mod output;
pub mod sequence;
pub mod stream;

pub use error::{IoError, Result};
pub use live::{Arrival, Fanout, FanoutConfig, FrameSource, SourceEvent};
pub use monitor::{ConsoleFormat, Delivery, LiveMonitor, MonitorSummary, error_text};
pub use offline::{FrameOutcome, OfflineOptions, track_files};
pub use output::{LineWriter, Sink};
pub use sequence::{FrameInput, TimeBase, Timestamps, WatchDir};
pub use stream::FrameStreamReader;
