#![doc = include_str!("../README.md")]

/// The image crate of every frame type here ([`GrayImage`] is `image::GrayImage`), re-exported
/// so callers use the exact same version.
pub use image;
/// The linear-algebra crate of every point and matrix here, re-exported so callers use the
/// exact same version.
pub use nalgebra;

pub use image::GrayImage;

pub use microfid_detect::{
    DetectError, Detection, Detector, DetectorConfig, FrameStats, HiddenSide, Polarity,
    PolarityMode, Region, Smoothing, ThresholdMean, TouchingSide,
};
pub use microfid_threshold::{
    FrameError, FrameLoader, Gray16Scaling, decode_frame, effective_bit_depth, load_frame, to_gray,
};

/// The camera model: pinhole intrinsics, Brown–Conrady distortion (OpenCV's convention),
/// rigid poses typed by their frames.
pub mod camera {
    pub use microfid_camera::{
        CameraError, CameraModel, Distortion, Intrinsics, Pose, UndistortCriteria, frame,
        matrix_to_rvec, rvec_to_matrix,
    };
}

/// Camera calibration (Zhang's method with Levenberg–Marquardt) and the calibration file
/// that `microfid calibrate --output` writes.
pub mod calib {
    pub use microfid_calib::{
        BoardTarget, CalibError, CalibWarning, Calibration, CalibrationFlags, CalibrationOptions,
        CalibrationRecord, CalibrationResult, ChessboardConfig, ChessboardSpec, IntrinsicStdDevs,
        MarkerBoardView, MarkerObservation, StopReason, ViewOutcome, ViewPoints, ViewReport,
        ViewSet, ViewSetCalibration, calibrate, find_chessboard, marker_board_view,
    };
}

/// Marker pose: homography and planar PnP (IPPE, both solutions).
pub mod pose {
    pub use microfid_pose::{
        PlanarPose, PnpConfig, PoseError, PoseSolution, RefinedPose, reprojection_rms,
        solve_planar_pnp, solve_square_marker, square_marker_points,
    };
}

/// Markers over frame sequences: the tracker, the self-calibrated displacement sensor,
/// jitter analysis and monitoring.
pub mod track {
    pub use microfid_track::{
        AllanPoint, Axis, DisplacementConfig, DisplacementLine, DisplacementSample,
        DisplacementSensor, EventKind, FrameResult, InPlaneModel, JitterReport, MarkerDetector,
        MonitorOptions, MonitorRecord, MonitoredMarker, OutputUnit, PlaneModel, RelativeInPlane,
        RelativePose, Scale, StabilityRecord, Summary, TrackError, TrackEvent, TrackedFrame,
        Tracker, TrackerConfig, analyze_jitter,
    };
}

/// Recorded sequences of frame files, tracked on all cores.
pub mod io {
    pub use microfid_io::{FrameInput, FrameOutcome, IoError, OfflineOptions, track_files};
}

mod records;

/// The typed records of `microfid detect --json` (`cli-contract.md`): serializing one gives
/// the contract's JSON line; the command line prints its human report from the same record.
pub mod record {
    pub use crate::records::{
        AmbiguityRecord, ImageError, ImageLine, ImageRecord, MarkerPoser, MarkerRecord, PoseRecord,
        PoseRecordError, RelativeRecord, SolutionRecord, round_to,
    };
}
