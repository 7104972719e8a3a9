//! The shared camera model of microfid: pinhole intrinsics, Brown–Conrady distortion (OpenCV's
//! convention), rigid poses typed by their frames, Rodrigues, projection, iterative
//! undistortion and analytic Jacobians.
//!
//! The renderer (`microfid-synth`), the calibration (`microfid-calib`) and pose estimation
//! (`microfid-pose`) all use this one model, so a camera calibrated by one is understood by the
//! others.
//!
//! # Conventions
//!
//! - Pixels: OpenCV's — the centre of the top-left pixel is `(0, 0)`, x right, y down.
//! - Camera frame: X right, Y down, Z along the optical axis into the scene.
//! - Normalised coordinates: `(X/Z, Y/Z)`; "ideal" before distortion, "distorted" after.
//! - [`Pose<From, To>`] maps coordinates in `From` to `To`; OpenCV's `(rvec, tvec)` from
//!   `solvePnP` is a `Pose<Marker, Camera>`.
//!
//! ```
//! use microfid_camera::{CameraModel, Pose, frame};
//! use nalgebra::{Point3, Vector3};
//!
//! let camera = CameraModel::pinhole(1000.0, 1000.0, 320.0, 240.0);
//! let pose: Pose<frame::Marker, frame::Camera> =
//!     Pose::from_rvec_tvec(&Vector3::new(0.1, 0.0, 0.0), &Vector3::new(0.0, 0.0, 10.0));
//! let px = camera.project(&pose.transform_point(&Point3::origin())).unwrap();
//! assert!((px.x - 320.0).abs() < 1e-12 && (px.y - 240.0).abs() < 1e-12);
//! ```

mod error;
mod homogeneous;
mod jacobian;
mod model;
mod pose;
pub mod rodrigues;

/// The linear-algebra crate of every public type here, re-exported so dependants (benches,
/// tools) use the exact same version.
pub use nalgebra;

pub use error::CameraError;
pub use homogeneous::{MIN_RELATIVE_W, dehomogenize};
pub use jacobian::ProjectionJacobian;
pub use model::{CameraModel, Distortion, Intrinsics, UndistortCriteria};
pub use pose::{Pose, frame};
pub use rodrigues::{matrix_to_rvec, rvec_to_matrix, rvec_to_matrix_jacobian};
