//! Analytic Jacobians of the projection `pixel = project(K, D, R(rvec) X + t)`.

use nalgebra::{Matrix2, Matrix2x3, Matrix2x4, Matrix3, Point2, Point3, SMatrix, Vector2, Vector3};

use crate::error::CameraError;
use crate::model::CameraModel;
use crate::rodrigues::{rotate_point_jacobian, rvec_to_matrix};

/// Derivatives of one projected pixel `(u, v)` with respect to every parameter.
///
/// Row 0 is `∂u`, row 1 is `∂v`; units are pixels per unit of the parameter (per pixel for
/// intrinsics, per dimensionless coefficient for distortion, per radian for rvec, per object
/// unit for tvec and the point).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectionJacobian {
    /// Columns `fx, fy, cx, cy`.
    pub d_intrinsics: Matrix2x4<f64>,
    /// Column for the skew `K[0][1]`.
    pub d_skew: Vector2<f64>,
    /// Columns `k1, k2, p1, p2, k3` (OpenCV's order).
    pub d_distortion: SMatrix<f64, 2, 5>,
    /// Columns `r_x, r_y, r_z` of the rotation vector.
    pub d_rvec: Matrix2x3<f64>,
    /// Columns `t_x, t_y, t_z`.
    pub d_tvec: Matrix2x3<f64>,
    /// Columns `X, Y, Z` of the object point (in the object frame).
    pub d_point: Matrix2x3<f64>,
}

impl CameraModel {
    /// Projects `object_point` through the pose `(rvec, tvec)` (object → camera, OpenCV's
    /// convention) and returns the pixel with its analytic Jacobian.
    ///
    /// Same value as [`CameraModel::project`] of `R(rvec)·X + t`; errors on the same inputs.
    pub fn project_with_jacobian(
        &self,
        rvec: &Vector3<f64>,
        tvec: &Vector3<f64>,
        object_point: &Point3<f64>,
    ) -> Result<(Point2<f64>, ProjectionJacobian), CameraError> {
        let rot = rvec_to_matrix(rvec);
        let pc = rot * object_point.coords + tvec;
        let pixel = self.project(&Point3::from(pc))?;
        let (iz, x, y) = (1.0 / pc.z, pc.x / pc.z, pc.y / pc.z);
        let normalized = Point2::new(x, y);
        let d = &self.distortion;
        let k = &self.intrinsics;
        let xd = d.distort(&normalized);

        // ∂(u, v)/∂(x_d, y_d).
        let d_pix_d_dist = Matrix2::new(k.fx, k.skew, 0.0, k.fy);
        // ∂(x_d, y_d)/∂(x, y).
        let d_dist_d_norm = d.distort_jacobian(&normalized);
        // ∂(x, y)/∂P_cam.
        let d_norm_d_pc = Matrix2x3::new(iz, 0.0, -x * iz, 0.0, iz, -y * iz);
        let d_pix_d_pc = d_pix_d_dist * d_dist_d_norm * d_norm_d_pc;

        let r2 = x * x + y * y;
        let d_dist_d_coef = SMatrix::<f64, 2, 5>::new(
            x * r2,
            x * r2 * r2,
            2.0 * x * y,
            r2 + 2.0 * x * x,
            x * r2 * r2 * r2,
            y * r2,
            y * r2 * r2,
            r2 + 2.0 * y * y,
            2.0 * x * y,
            y * r2 * r2 * r2,
        );

        let jac = ProjectionJacobian {
            d_intrinsics: Matrix2x4::new(xd.x, 0.0, 1.0, 0.0, 0.0, xd.y, 0.0, 1.0),
            d_skew: Vector2::new(xd.y, 0.0),
            d_distortion: d_pix_d_dist * d_dist_d_coef,
            d_rvec: d_pix_d_pc * rotate_point_jacobian(rvec, &object_point.coords),
            d_tvec: d_pix_d_pc,
            d_point: d_pix_d_pc * Matrix3::from(*rot.matrix()),
        };
        Ok((pixel, jac))
    }
}
