//! First-order pose uncertainty and its propagation through inversion and composition.
//!
//! # Convention
//!
//! A [`PoseWithCovariance<From, To>`] holds a 6 × 6 covariance of the perturbation
//! `ξ = (δ, dt)` with `R = exp([δ]ₓ) R̂` and `t = t̂ + dt`: `δ` is a small rotation (radians)
//! about the axes of the **`To` frame**, `dt` a translation (object units) in the `To` frame.
//! Rows/columns 0–2 are rotation, 3–5 translation.

use core::ops::Mul;

use microfid_camera::frame::{Camera, ReferenceMarker, TargetMarker};
use microfid_camera::rodrigues::skew;
use microfid_camera::{CameraModel, Pose};
use nalgebra::{Matrix3, Matrix6, Point3, Vector3};

use crate::error::PoseError;
use crate::pnp::normal_equations;

/// A pose with its first-order covariance (see the module docs for the parametrisation).
#[derive(Debug, PartialEq)]
pub struct PoseWithCovariance<From, To> {
    /// The pose estimate.
    pub pose: Pose<From, To>,
    /// Covariance of `(δ, dt)`: rad², rad·unit, unit².
    pub covariance: Matrix6<f64>,
}

impl<From, To> PoseWithCovariance<From, To> {
    /// Standard deviations of the rotation about the `To` frame's x, y, z axes, radians.
    pub fn rotation_std(&self) -> Vector3<f64> {
        Vector3::new(
            self.covariance[(0, 0)].max(0.0).sqrt(),
            self.covariance[(1, 1)].max(0.0).sqrt(),
            self.covariance[(2, 2)].max(0.0).sqrt(),
        )
    }

    /// Standard deviations of the translation along the `To` frame's axes, object units.
    pub fn translation_std(&self) -> Vector3<f64> {
        Vector3::new(
            self.covariance[(3, 3)].max(0.0).sqrt(),
            self.covariance[(4, 4)].max(0.0).sqrt(),
            self.covariance[(5, 5)].max(0.0).sqrt(),
        )
    }

    /// RMS rotation error angle, `sqrt(trace Σ_δδ)`, radians.
    pub fn rotation_angle_std(&self) -> f64 {
        (self.covariance[(0, 0)] + self.covariance[(1, 1)] + self.covariance[(2, 2)])
            .max(0.0)
            .sqrt()
    }

    /// RMS translation error length, `sqrt(trace Σ_tt)`, object units.
    pub fn translation_norm_std(&self) -> f64 {
        (self.covariance[(3, 3)] + self.covariance[(4, 4)] + self.covariance[(5, 5)])
            .max(0.0)
            .sqrt()
    }

    /// The inverse pose with its covariance, to first order.
    pub fn inverse(&self) -> PoseWithCovariance<To, From> {
        let rt = self.pose.rotation().matrix().transpose();
        let t = self.pose.translation();
        let mut j = Matrix6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-rt));
        j.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-rt * skew(t)));
        j.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-rt));
        PoseWithCovariance {
            pose: self.pose.inverse(),
            covariance: j * self.covariance * j.transpose(),
        }
    }

    /// Relabels the frames (see [`Pose::relabel`]).
    pub fn relabel<NewFrom, NewTo>(&self) -> PoseWithCovariance<NewFrom, NewTo> {
        PoseWithCovariance {
            pose: self.pose.relabel(),
            covariance: self.covariance,
        }
    }
}

impl<From, To> Clone for PoseWithCovariance<From, To> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<From, To> Copy for PoseWithCovariance<From, To> {}

/// Composition of independent estimates: `Σ = J_a Σ_a J_aᵀ + J_b Σ_b J_bᵀ` (first order; the
/// two covariances are assumed uncorrelated).
impl<A, B, C> Mul<PoseWithCovariance<A, B>> for PoseWithCovariance<B, C> {
    type Output = PoseWithCovariance<A, C>;
    fn mul(self, rhs: PoseWithCovariance<A, B>) -> PoseWithCovariance<A, C> {
        let ra: Matrix3<f64> = *self.pose.rotation().matrix();
        let rotated_t = ra * rhs.pose.translation();
        // Left factor (self): δ = δ_l, dt = −[R_l t_r]ₓ δ_l + dt_l.
        let mut jl = Matrix6::identity();
        jl.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(-skew(&rotated_t)));
        // Right factor (rhs): δ = R_l δ_r, dt = R_l dt_r.
        let mut jr = Matrix6::zeros();
        jr.fixed_view_mut::<3, 3>(0, 0).copy_from(&ra);
        jr.fixed_view_mut::<3, 3>(3, 3).copy_from(&ra);
        PoseWithCovariance {
            pose: self.pose * rhs.pose,
            covariance: jl * self.covariance * jl.transpose()
                + jr * rhs.covariance * jr.transpose(),
        }
    }
}

/// Covariance of a pose estimated from `object` points with independent isotropic Gaussian
/// pixel noise of standard deviation `sigma_px` on every image coordinate:
/// `Σ = σ² (JᵀJ)⁻¹`, with `J` the Jacobian of the projected pixels at `pose` (through the full
/// camera model). Valid to first order at a (near-)least-squares solution.
pub fn pose_covariance<F>(
    camera: &CameraModel,
    pose: &Pose<F, Camera>,
    object: &[Point3<f64>],
    sigma_px: f64,
) -> Result<PoseWithCovariance<F, Camera>, PoseError> {
    if !(sigma_px >= 0.0 && sigma_px.is_finite()) {
        return Err(PoseError::InvalidParameter {
            reason: "sigma_px must be finite and >= 0",
        });
    }
    if object.len() < 3 {
        return Err(PoseError::TooFewPoints {
            needed: 3,
            got: object.len(),
        });
    }
    let (jtj, _, _) = normal_equations(camera, pose, object, None)?;
    let inv = jtj
        .try_inverse()
        .filter(|m| m.iter().all(|v| v.is_finite()))
        .ok_or(PoseError::Degenerate {
            reason: "pose is not observable (singular JᵀJ)",
        })?;
    Ok(PoseWithCovariance {
        pose: *pose,
        covariance: inv * (sigma_px * sigma_px),
    })
}

/// The pose of a target marker in the frame of a reference marker, with first-order
/// uncertainty, and the runtime IDs that say which markers the frames are.
///
/// `pose` maps target-marker coordinates to reference-marker coordinates; its translation is
/// the target's origin expressed in the reference frame (object units).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct RelativeMarkerPose {
    /// ID of the reference marker (frame `ReferenceMarker`).
    pub reference_id: u16,
    /// ID of the target marker (frame `TargetMarker`).
    pub target_id: u16,
    /// Target → reference, with covariance in the reference frame.
    pub pose: PoseWithCovariance<TargetMarker, ReferenceMarker>,
}

/// Relates two markers seen by one camera: `T_ref←target = T_cam←ref⁻¹ · T_cam←target`, with the
/// covariances of the two (independent) estimates propagated to first order.
///
/// Each marker's frame type is relabelled from whatever it was (typically `Marker`) to
/// `ReferenceMarker` / `TargetMarker`; the IDs record which physical markers those are.
pub fn relative_marker_pose<R, T>(
    reference_id: u16,
    reference: &PoseWithCovariance<R, Camera>,
    target_id: u16,
    target: &PoseWithCovariance<T, Camera>,
) -> RelativeMarkerPose {
    let r: PoseWithCovariance<ReferenceMarker, Camera> = reference.relabel();
    let t: PoseWithCovariance<TargetMarker, Camera> = target.relabel();
    RelativeMarkerPose {
        reference_id,
        target_id,
        pose: r.inverse() * t,
    }
}

/// The relative pose without uncertainty: `reference⁻¹ · target`.
pub fn relative_pose<R, T>(reference: &Pose<R, Camera>, target: &Pose<T, Camera>) -> Pose<T, R> {
    reference.inverse() * *target
}
