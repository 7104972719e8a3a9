//! Rigid transforms typed by the frames they connect.
//!
//! `Pose<From, To>` maps coordinates expressed in frame `From` to frame `To`:
//! `p_to = R · p_from + t`. With OpenCV's `solvePnP` output, `(rvec, tvec)` is a
//! `Pose<Marker, Camera>` (object → camera). Composition checks the frames at compile time:
//! `Pose<B, C> * Pose<A, B> = Pose<A, C>`.

use core::fmt;
use core::marker::PhantomData;
use core::ops::Mul;

use nalgebra::{Matrix3, Matrix4, Point3, Rotation3, Vector3};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::CameraError;
use crate::rodrigues::{matrix_to_rvec, rvec_to_matrix};

/// Zero-sized coordinate-frame tags for [`Pose`].
///
/// Frames are types, not values, so a `Pose<Marker, Camera>` cannot be used where a
/// `Pose<Camera, Marker>` is expected. Marker IDs are runtime values; code that relates two
/// markers uses [`ReferenceMarker`](frame::ReferenceMarker) and
/// [`TargetMarker`](frame::TargetMarker) and keeps the IDs next to the pose.
pub mod frame {
    /// The frame of one marker: origin at the marker's origin corner, X and Y in its plane along
    /// its edges, Z out of the printed face (`marker-spec.md`). Units: the marker size's unit.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct Marker;
    /// The camera frame: origin at the optical centre, X right, Y down (image axes), Z along the
    /// optical axis into the scene (OpenCV's convention).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct Camera;
    /// The frame of a rigid board or sheet carrying many markers or a chessboard.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct Board;
    /// A fixed world / laboratory frame.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct World;
    /// The marker chosen as reference when relating two markers (runtime ID kept alongside).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct ReferenceMarker;
    /// The marker whose pose is expressed relative to a [`ReferenceMarker`] (runtime ID kept
    /// alongside).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct TargetMarker;
}

/// A proper rigid transform from frame `From` to frame `To`: `p_to = rotation · p_from +
/// translation`.
///
/// The rotation is always proper (det = +1): every constructor either builds it from a rotation
/// vector or checks it. Translation is in the unit of the object coordinates (e.g. the marker
/// size's unit). Serialises as `{"rvec": [..], "tvec": [..]}` (OpenCV's convention).
pub struct Pose<From, To> {
    rotation: Rotation3<f64>,
    translation: Vector3<f64>,
    _frames: PhantomData<fn(From) -> To>,
}

impl<From, To> Pose<From, To> {
    /// Builds a pose from a rotation and a translation.
    ///
    /// `Rotation3` is trusted to be proper; use [`Pose::try_from_matrix`] for arbitrary
    /// matrices.
    pub fn new(rotation: Rotation3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
            _frames: PhantomData,
        }
    }

    /// The identity transform.
    pub fn identity() -> Self {
        Self::new(Rotation3::identity(), Vector3::zeros())
    }

    /// Builds a pose from OpenCV's rotation vector (radians, axis × angle) and translation.
    pub fn from_rvec_tvec(rvec: &Vector3<f64>, tvec: &Vector3<f64>) -> Self {
        Self::new(rvec_to_matrix(rvec), *tvec)
    }

    /// Builds a pose from a 3 × 3 matrix that must be a proper rotation to within `tolerance`
    /// (max entry of |RᵀR − I|, and |det − 1|). The matrix is used as given (not re-orthonormalised).
    pub fn try_from_matrix(
        rotation: &Matrix3<f64>,
        translation: &Vector3<f64>,
        tolerance: f64,
    ) -> Result<Self, CameraError> {
        if !rotation
            .iter()
            .chain(translation.iter())
            .all(|v| v.is_finite())
        {
            return Err(CameraError::NonFinite {
                what: "pose matrix",
            });
        }
        let ortho = (rotation.transpose() * rotation - Matrix3::identity())
            .abs()
            .max();
        let det = rotation.determinant();
        if ortho > tolerance || (det - 1.0).abs() > tolerance {
            return Err(CameraError::NotARotation {
                orthogonality_error: ortho,
                determinant: det,
            });
        }
        Ok(Self::new(
            Rotation3::from_matrix_unchecked(*rotation),
            *translation,
        ))
    }

    /// The rotation part.
    pub fn rotation(&self) -> &Rotation3<f64> {
        &self.rotation
    }

    /// The translation part: the origin of `From` expressed in `To`.
    pub fn translation(&self) -> &Vector3<f64> {
        &self.translation
    }

    /// OpenCV's rotation vector of the rotation (angle in [0, π] radians).
    pub fn rvec(&self) -> Vector3<f64> {
        matrix_to_rvec(&self.rotation)
    }

    /// OpenCV's translation vector (same as [`Pose::translation`]).
    pub fn tvec(&self) -> Vector3<f64> {
        self.translation
    }

    /// Maps a point from `From` coordinates to `To` coordinates.
    pub fn transform_point(&self, point: &Point3<f64>) -> Point3<f64> {
        self.rotation * point + self.translation
    }

    /// Rotates a free vector (directions are not translated).
    pub fn transform_vector(&self, vector: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * vector
    }

    /// The inverse transform, from `To` to `From`.
    pub fn inverse(&self) -> Pose<To, From> {
        let rot = self.rotation.inverse();
        Pose::new(rot, -(rot * self.translation))
    }

    /// The 4 × 4 homogeneous matrix `[[R, t], [0, 1]]`.
    pub fn to_homogeneous(&self) -> Matrix4<f64> {
        let mut m = self.rotation.to_homogeneous();
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// The rotation angle of `self.rotation⁻¹ · other.rotation` (radians, in [0, π]): how far
    /// apart two poses between the same frames are in orientation.
    pub fn rotation_angle_to(&self, other: &Self) -> f64 {
        matrix_to_rvec(&(self.rotation.inverse() * other.rotation)).norm()
    }

    /// Re-labels the frames without changing the numbers.
    ///
    /// This is the one escape hatch from frame typing, for frames known only at run time (for
    /// example "marker 17" becoming the [`frame::ReferenceMarker`]). Use it only where the
    /// meaning of the frames really is the same.
    pub fn relabel<NewFrom, NewTo>(&self) -> Pose<NewFrom, NewTo> {
        Pose::new(self.rotation, self.translation)
    }
}

impl<From, To> Clone for Pose<From, To> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<From, To> Copy for Pose<From, To> {}

impl<From, To> PartialEq for Pose<From, To> {
    fn eq(&self, other: &Self) -> bool {
        self.rotation == other.rotation && self.translation == other.translation
    }
}

impl<From, To> fmt::Debug for Pose<From, To> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self.rvec();
        let t = self.translation;
        f.debug_struct("Pose")
            .field("from", &core::any::type_name::<From>())
            .field("to", &core::any::type_name::<To>())
            .field("rvec", &[r.x, r.y, r.z])
            .field("tvec", &[t.x, t.y, t.z])
            .finish()
    }
}

impl<From, To> Default for Pose<From, To> {
    fn default() -> Self {
        Self::identity()
    }
}

/// Composition: `(b_to_c * a_to_b).transform_point(p) == b_to_c.transform_point(&a_to_b.transform_point(p))`.
impl<A, B, C> Mul<Pose<A, B>> for Pose<B, C> {
    type Output = Pose<A, C>;
    fn mul(self, rhs: Pose<A, B>) -> Pose<A, C> {
        Pose::new(
            self.rotation * rhs.rotation,
            self.rotation * rhs.translation + self.translation,
        )
    }
}

/// Borrowed composition, same meaning as the owned one.
impl<A, B, C> Mul<&Pose<A, B>> for &Pose<B, C> {
    type Output = Pose<A, C>;
    fn mul(self, rhs: &Pose<A, B>) -> Pose<A, C> {
        *self * *rhs
    }
}

/// The serialised form of a pose: OpenCV's rvec (radians) and tvec.
#[derive(Serialize, Deserialize)]
struct PoseRepr {
    rvec: [f64; 3],
    tvec: [f64; 3],
}

impl<From, To> Serialize for Pose<From, To> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let r = self.rvec();
        let t = self.translation;
        PoseRepr {
            rvec: [r.x, r.y, r.z],
            tvec: [t.x, t.y, t.z],
        }
        .serialize(serializer)
    }
}

impl<'de, From, To> Deserialize<'de> for Pose<From, To> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let repr = PoseRepr::deserialize(deserializer)?;
        Ok(Self::from_rvec_tvec(
            &Vector3::from(repr.rvec),
            &Vector3::from(repr.tvec),
        ))
    }
}
