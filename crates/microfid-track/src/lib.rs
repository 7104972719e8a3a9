//! Tracking micro fiducial markers over frame sequences: the paper's two applications.
//!
//! - [`displacement`]: the self-calibrated linear displacement sensor of the paper's
//!   section 4 — two fixed markers at a known distance calibrate every frame, a third on the
//!   moving part gives the displacement.
//! - [`jitter`]: the stability test of section 4.3 — standard deviation of static markers
//!   against the number of markers averaged, and the overlapping Allan deviation.
//! - [`monitor`]: section 5 — every marker's position and rotation relative to a reference
//!   marker, one record per frame for control software.
//!
//! Around them: [`tracker`] follows each ID from frame to frame, searching near its predicted
//! position first and the whole frame when a marker is missing, and reports dropped and
//! reacquired markers.
//!
//! This crate is pure and deterministic: it takes decoded frames and detections, and times
//! only from its callers; it reads no files, opens no sockets and starts no threads. Getting
//! frames (files, watched folders, piped PGM/PNG streams, timestamps), running a recorded
//! sequence on all cores and streaming records to control software are `microfid-io`'s.
//!
//! Pixel coordinates follow OpenCV (centre of the top-left pixel at (0, 0), x right, y down);
//! marker corners are origin first, counter-clockwise seen face-on (`marker-spec.md`).

pub mod displacement;
mod error;
pub mod geometry;
pub mod jitter;
pub mod monitor;
pub mod stats;
#[cfg(any(test, feature = "test-support"))]
pub mod testing;
pub mod tracker;

pub use displacement::{
    Axis, DisplacementConfig, DisplacementLine, DisplacementSample, DisplacementSensor,
    FrameResult, OutputUnit,
};
pub use error::{Result, TrackError};
pub use geometry::{Affine2, PlaneModel};
pub use jitter::{JitterReport, Scale, StabilityRecord, analyze as analyze_jitter};
pub use monitor::{
    InPlaneModel, MonitorLine, MonitorOptions, MonitorRecord, MonitoredMarker, RelativeInPlane,
    RelativePose,
};
pub use stats::{AllanPoint, Summary};
pub use tracker::{EventKind, MarkerDetector, TrackEvent, TrackedFrame, Tracker, TrackerConfig};
