//! Tracking micro fiducial markers over frame sequences: the paper's two applications.
//!
//! - [`displacement`]: the self-calibrated linear displacement sensor of the paper's
//!   section 4 — two fixed markers at a known distance calibrate every frame, a third on the
//!   moving part gives the displacement.
//! - [`jitter`]: the stability test of section 4.3 — standard deviation of static markers
//!   against the number of markers averaged, and the overlapping Allan deviation.
//! - [`monitor`]: section 5 — every marker's position and rotation relative to a reference
//!   marker, streamed to control software ([`output`]).
//!
//! Around them: [`tracker`] follows each ID from frame to frame, searching near its predicted
//! position first and the whole frame when a marker is missing, and reports dropped and
//! reacquired markers; [`offline`] runs a recorded sequence on all cores; [`sequence`] and
//! [`stream`] get frames from files, watched folders and piped PGM/PNG streams, with
//! timestamps.
//!
//! Pixel coordinates follow OpenCV (centre of the top-left pixel at (0, 0), x right, y down);
//! marker corners are origin first, counter-clockwise seen face-on (`marker-spec.md`).

pub mod displacement;
mod error;
pub mod geometry;
pub mod jitter;
pub mod monitor;
pub mod offline;
pub mod output;
pub mod sequence;
pub mod stats;
pub mod stream;
pub mod tracker;

pub use displacement::{
    Axis, DisplacementConfig, DisplacementLine, DisplacementSample, DisplacementSensor,
    FrameResult, OutputUnit,
};
pub use error::{Result, TrackError};
pub use geometry::{Affine2, PlaneModel};
pub use jitter::{JitterReport, Scale, StabilityRecord, analyze as analyze_jitter};
pub use monitor::{
    InPlaneModel, MonitorOptions, MonitorRecord, MonitoredMarker, RelativeInPlane, RelativePose,
};
pub use offline::{FrameOutcome, OfflineOptions, track_files};
pub use output::{LineWriter, Sink};
pub use sequence::{FrameInput, TimeBase, Timestamps, WatchDir};
pub use stats::{AllanPoint, Summary};
pub use stream::FrameStreamReader;
pub use tracker::{
    EventKind, MarkerDetector, SearchRegion, TrackEvent, TrackedFrame, Tracker, TrackerConfig,
};
