//! Infinitesimal Plane-based Pose Estimation (Collins & Bartoli, IJCV 2014).
//!
//! Given the homography from a plane (object coordinates `(u, v, 0)`, centred on the points'
//! centroid) to normalised image coordinates, IPPE returns the two rotations that are
//! consistent with the homography's first-order behaviour at the plane origin. For a plane
//! seen with perspective the right one has the lower reprojection error; near-affine or small
//! views make both nearly equally good (the planar pose ambiguity).

use nalgebra::{Matrix2, Matrix3, Matrix3x2, Point2, Rotation3, Vector2, Vector3};

use crate::error::PoseError;

/// The two IPPE rotations of the plane frame into the camera frame.
pub(crate) fn ippe_rotations(h: &Matrix3<f64>) -> Result<[Rotation3<f64>; 2], PoseError> {
    let h = h / h[(2, 2)];
    // Jacobian of the homography at the plane origin and the image of the origin.
    let j = Matrix2::new(
        h[(0, 0)] - h[(2, 0)] * h[(0, 2)],
        h[(0, 1)] - h[(2, 1)] * h[(0, 2)],
        h[(1, 0)] - h[(2, 0)] * h[(1, 2)],
        h[(1, 1)] - h[(2, 1)] * h[(1, 2)],
    );
    let v = Vector2::new(h[(0, 2)], h[(1, 2)]);
    if !(j.iter().all(|x| x.is_finite()) && v.iter().all(|x| x.is_finite())) {
        return Err(PoseError::Degenerate {
            reason: "non-finite homography",
        });
    }
    // Rv rotates the viewing direction of the origin, (v, 1), onto the optical axis's
    // counterpart so the problem becomes fronto-parallel.
    let t = v.norm();
    let rv = if t < f64::EPSILON {
        Matrix3::identity()
    } else {
        let s = (1.0 + t * t).sqrt();
        let cos_th = 1.0 / s;
        let sin_th = (1.0 - 1.0 / (s * s)).max(0.0).sqrt();
        let k = Matrix3::new(0.0, 0.0, v.x, 0.0, 0.0, v.y, -v.x, -v.y, 0.0) / t;
        Matrix3::identity() + k * sin_th + k * k * (1.0 - cos_th)
    };
    let rv2: Matrix3x2<f64> = rv.fixed_columns::<2>(0).into_owned();
    let proj = nalgebra::Matrix2x3::new(1.0, 0.0, -v.x, 0.0, 1.0, -v.y);
    let b = proj * rv2;
    let b_inv = b.try_inverse().ok_or(PoseError::Degenerate {
        reason: "IPPE correction",
    })?;
    let a = b_inv * j;
    // Largest singular value of A.
    let aat = a * a.transpose();
    let gamma = (0.5
        * (aat[(0, 0)]
            + aat[(1, 1)]
            + ((aat[(0, 0)] - aat[(1, 1)]).powi(2) + 4.0 * aat[(0, 1)].powi(2)).sqrt()))
    .sqrt();
    if !(gamma > 0.0 && gamma.is_finite()) {
        return Err(PoseError::Degenerate {
            reason: "homography has no scale",
        });
    }
    let r22 = a / gamma;
    let hh = Matrix2::identity() - r22.transpose() * r22;
    let mut bvec = Vector2::new(hh[(0, 0)].max(0.0).sqrt(), hh[(1, 1)].max(0.0).sqrt());
    if hh[(0, 1)] < 0.0 {
        bvec.y = -bvec.y;
    }
    let d = Vector3::new(r22[(0, 0)], r22[(1, 0)], bvec.x).cross(&Vector3::new(
        r22[(0, 1)],
        r22[(1, 1)],
        bvec.y,
    ));
    let (c, a33) = (Vector2::new(d.x, d.y), d.z);
    let build = |sign: f64| {
        let m = Matrix3::new(
            r22[(0, 0)],
            r22[(0, 1)],
            sign * c.x,
            r22[(1, 0)],
            r22[(1, 1)],
            sign * c.y,
            sign * bvec.x,
            sign * bvec.y,
            a33,
        );
        orthonormalize(&(rv * m))
    };
    Ok([build(1.0), build(-1.0)])
}

/// Nearest rotation (polar decomposition via SVD), with det = +1 enforced.
pub(crate) fn orthonormalize(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let mut r = u * v_t;
            if r.determinant() < 0.0 {
                let mut u2 = u;
                let mut col = u2.column_mut(2);
                col.neg_mut();
                r = u2 * v_t;
            }
            Rotation3::from_matrix_unchecked(r)
        }
        _ => Rotation3::from_matrix_unchecked(*m),
    }
}

/// Least-squares translation for a known rotation: minimises the algebraic error
/// `Σ |(R X_i + t)_xy − q_i (R X_i + t)_z|²` over normalised image points `q_i`.
pub(crate) fn translation_for_rotation(
    rotation: &Rotation3<f64>,
    plane_points: &[Point2<f64>],
    normalized: &[Point2<f64>],
) -> Result<Vector3<f64>, PoseError> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (p, q) in plane_points.iter().zip(normalized) {
        let pr = rotation * Vector3::new(p.x, p.y, 0.0);
        let rows = [
            (Vector3::new(1.0, 0.0, -q.x), q.x * pr.z - pr.x),
            (Vector3::new(0.0, 1.0, -q.y), q.y * pr.z - pr.y),
        ];
        for (row, rhs) in rows {
            ata += row * row.transpose();
            atb += row * rhs;
        }
    }
    ata.cholesky()
        .map(|c| c.solve(&atb))
        .ok_or(PoseError::Degenerate {
            reason: "translation system is singular",
        })
}
