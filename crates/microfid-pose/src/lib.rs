//! Homographies and planar pose for microfid: normalised DLT, IPPE with both solutions,
//! Levenberg–Marquardt refinement through the full camera model, a calibrated test of which
//! solution is true ([`assess_ambiguity`]), pose covariance and relative poses between markers.
//!
//! # Conventions
//!
//! - Poses are [`microfid_camera::Pose<From, To>`]; PnP returns object → camera
//!   (`Pose<Marker, Camera>` for one marker, `Pose<Board, Camera>` for a sheet), OpenCV's
//!   `(rvec, tvec)`.
//! - Object units (the marker side's unit) are the unit of every translation.
//! - Pixels follow OpenCV (pixel centres at integers, x right, y down).
//! - Marker corners are in `marker-spec.md` order; [`square_marker_points`] gives the matching
//!   object points.
//!
//! ```
//! use microfid_camera::{CameraModel, Pose, frame};
//! use microfid_pose::{solve_square_marker, square_marker_points};
//! use nalgebra::Vector3;
//!
//! let camera = CameraModel::pinhole(2000.0, 2000.0, 640.0, 480.0);
//! let truth: Pose<frame::Marker, frame::Camera> =
//!     Pose::from_rvec_tvec(&Vector3::new(0.5, -0.3, 0.1), &Vector3::new(-10.0, 5.0, 300.0));
//! let corners = camera.project_points(&truth, &square_marker_points(30.0)).unwrap();
//! let corners = [corners[0], corners[1], corners[2], corners[3]];
//! let solved = solve_square_marker(&camera, 30.0, &corners).unwrap();
//! assert!(solved.best.pose.rotation_angle_to(&truth) < 1e-9);
//! assert!((solved.best.pose.tvec() - truth.tvec()).norm() < 1e-9 * 300.0);
//! ```

/// `Clone` + `Copy` without the `F: Copy` bound `derive` would add (frame tags are phantom).
macro_rules! impl_copy {
    ($name:ident < $f:ident >) => {
        impl<$f> Clone for $name<$f> {
            fn clone(&self) -> Self {
                *self
            }
        }
        impl<$f> Copy for $name<$f> {}
    };
}
pub(crate) use impl_copy;

mod ambiguity;
mod covariance;
mod error;
mod homography;
mod ippe;
mod pnp;

pub use ambiguity::{
    Ambiguity, CLEAR_CHI2_GAP, CornerNoise, EdgeLineNoise, assess_ambiguity, assess_square_marker,
};
pub use covariance::{
    PoseWithCovariance, RelativeMarkerPose, pose_covariance, relative_marker_pose, relative_pose,
};
pub use error::PoseError;
pub use homography::{
    apply_homography, homography_dlt, homography_from_square, invert_homography, refine_homography,
};
/// The one homogeneous divide (from `microfid-camera`), for the crates that map points through
/// homographies.
pub use microfid_camera::dehomogenize;
pub use pnp::{
    PlanarPose, PnpConfig, PoseSolution, RefinedPose, refine_pose, reprojection_rms,
    solve_planar_pnp, solve_planar_pnp_with, solve_square_marker, square_marker_points,
};
