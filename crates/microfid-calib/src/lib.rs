//! Camera calibration for microfid: chessboard and marker-board targets, Zhang's closed form
//! and Levenberg–Marquardt refinement of every parameter, with OpenCV's model flags and outputs.
//!
//! Pixels follow OpenCV (centre of the top-left pixel at (0, 0), x right, y down). The camera
//! model is [`microfid_camera::CameraModel`] (pinhole + Brown–Conrady `k1, k2, p1, p2, k3`).
//!
//! - [`calibrate`] — the solver: per-view homographies, closed-form intrinsics, per-view poses,
//!   then LM over intrinsics, distortion and poses (Schur complement over the pose blocks).
//! - [`find_chessboard`] — chessboard corners (saddle points, grid growing, validation,
//!   OpenCV-compatible ordering, `cornerSubPix` refinement).
//! - [`marker_board_view`] — correspondences from a marker sheet's `LAYOUT.json` and the
//!   markers detected in an image.
//! - [`Calibration`] — the calibration file (`calibrate --output`, read by `detect --calib`),
//!   with OpenCV YAML export.

pub mod board;
pub mod chessboard;
mod error;
pub mod file;
pub mod markers;
pub mod solver;
pub mod views;
pub mod zhang;

pub use board::{BoardSpec, BoardSpecError};
pub use chessboard::{ChessboardConfig, ChessboardSpec, find_chessboard};
pub use error::CalibError;
pub use file::{Calibration, ViewReport};
pub use markers::{MarkerBoardView, MarkerObservation, marker_board_view};
pub use solver::{
    CalibWarning, CalibrationFlags, CalibrationOptions, CalibrationResult, IntrinsicStdDevs,
    StopReason, ViewPoints, calibrate,
};
pub use views::{BoardTarget, CalibrationRecord, ViewOutcome, ViewSet, ViewSetCalibration};
