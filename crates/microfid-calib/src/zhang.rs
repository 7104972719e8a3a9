//! Zhang's closed-form calibration: intrinsics from plane-to-image homographies, then one pose
//! per view.
//!
//! Z. Zhang, "A flexible new technique for camera calibration", IEEE TPAMI 22(11), 2000. Each
//! homography `H = λ K [r1 r2 t]` of a plane `z = 0` gives two linear constraints on the image of
//! the absolute conic `B = K⁻ᵀ K⁻¹`: `h1ᵀ B h2 = 0` and `h1ᵀ B h1 = h2ᵀ B h2`. With zero skew
//! (`B12 = 0`, added as one more weighted equation) three views determine all of `fx, fy, cx,
//! cy`. Pixels are pre-conditioned (centred on the image, scaled by its size) so the linear
//! system is well conditioned.
//!
//! When the principal point is known (fixed), or when the general solution is not a valid
//! camera (views nearly parallel to the image plane make `cx, cy` unobservable), only the focal
//! lengths are solved for, with the principal point at the given point — OpenCV's
//! `initIntrinsicParams2D`.

use microfid_camera::{Intrinsics, Pose, frame};
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, SMatrix, Vector3};

use crate::error::CalibError;

/// What the closed form may assume about the intrinsics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InitConstraints {
    /// Known principal point `(cx, cy)` in pixels; `None` solves for it.
    pub principal_point: Option<(f64, f64)>,
    /// Known aspect ratio `fx / fy`; `None` solves for both focal lengths.
    pub aspect_ratio: Option<f64>,
}

/// How the closed form obtained its intrinsics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitMethod {
    /// Zhang's general solution (principal point estimated, zero skew).
    General,
    /// Focal lengths only, principal point given (fixed, or because the general solution was
    /// not a valid camera; then the image centre is used).
    PrincipalPointGiven,
}

/// Intrinsics from `H` matrices (board plane → pixel, `z = 0`), see the module docs.
///
/// `image_size` is `(width, height)` in pixels; it sets the pre-conditioning and the fallback
/// principal point `((w − 1)/2, (h − 1)/2)` (OpenCV's). Needs at least 3 homographies without
/// constraints, 2 with a known principal point, 1 with both a principal point and an aspect ratio.
pub fn intrinsics_from_homographies(
    homographies: &[Matrix3<f64>],
    image_size: (u32, u32),
    constraints: InitConstraints,
) -> Result<(Intrinsics, InitMethod), CalibError> {
    let (w, h) = (f64::from(image_size.0), f64::from(image_size.1));
    if w < 1.0 || h < 1.0 {
        return Err(CalibError::InvalidParameter(format!(
            "image size {image_size:?}"
        )));
    }
    if let Some(a) = constraints.aspect_ratio
        && !(a.is_finite() && a > 0.0)
    {
        return Err(CalibError::InvalidParameter(format!("aspect ratio {a}")));
    }
    let s = 0.5 * (w + h);
    let t_inv = Matrix3::new(s, 0.0, 0.5 * w, 0.0, s, 0.5 * h, 0.0, 0.0, 1.0);
    let hs = preconditioned(homographies, w, h)?;
    let fallback_pp = ((w - 1.0) * 0.5, (h - 1.0) * 0.5);
    let to_pixels = |k: Matrix3<f64>| -> Intrinsics {
        let kp = t_inv * k;
        Intrinsics::new(
            kp[(0, 0)],
            kp[(1, 1)],
            kp[(0, 2)] / kp[(2, 2)],
            kp[(1, 2)] / kp[(2, 2)],
        )
    };
    let precondition_pp = |(cx, cy): (f64, f64)| ((cx - 0.5 * w) / s, (cy - 0.5 * h) / s);

    if constraints.principal_point.is_none()
        && hs.len() >= 3
        && let Some(k) = general(&hs)
    {
        {
            let mut intr = to_pixels(k);
            if let Some(a) = constraints.aspect_ratio {
                // Keep the geometric mean of the focal lengths, impose the ratio.
                let f = (intr.fx * intr.fy).sqrt();
                intr.fy = f / a.sqrt();
                intr.fx = intr.fy * a;
            }
            if intr.validate().is_ok() {
                return Ok((intr, InitMethod::General));
            }
        }
    }
    let pp = constraints.principal_point.unwrap_or(fallback_pp);
    let (fx, fy) = focal_with_principal_point(&hs, precondition_pp(pp), constraints.aspect_ratio)
        .ok_or_else(|| CalibError::InitializationFailed {
        reason: "the homographies do not determine the focal length \
                     (views parallel to the image plane?)"
            .into(),
    })?;
    let intr = Intrinsics::new(fx * s, fy * s, pp.0, pp.1);
    intr.validate()
        .map_err(|e| CalibError::InitializationFailed {
            reason: e.to_string(),
        })?;
    Ok((intr, InitMethod::PrincipalPointGiven))
}

/// The homographies pre-conditioned (`u' = (u − w/2) / s`, `v' = (v − h/2) / s` with
/// `s = (w + h) / 2`) and scaled to unit norm; an error for a non-finite or zero one.
fn preconditioned(
    homographies: &[Matrix3<f64>],
    w: f64,
    h: f64,
) -> Result<Vec<Matrix3<f64>>, CalibError> {
    let s = 0.5 * (w + h);
    let t = Matrix3::new(
        1.0 / s,
        0.0,
        -0.5 * w / s,
        0.0,
        1.0 / s,
        -0.5 * h / s,
        0.0,
        0.0,
        1.0,
    );
    let hs: Vec<Matrix3<f64>> = homographies
        .iter()
        .map(|hm| {
            let m = t * hm;
            let n = m.norm();
            if n > 0.0 { m / n } else { m }
        })
        .collect();
    if hs
        .iter()
        .any(|m| !m.iter().all(|v| v.is_finite()) || m.norm() == 0.0)
    {
        return Err(CalibError::InitializationFailed {
            reason: "non-finite homography".into(),
        });
    }
    Ok(hs)
}

/// Zhang's `v_ij` row for `h_iᵀ B h_j` with `b = [B11, B12, B22, B13, B23, B33]`.
fn v_row(hm: &Matrix3<f64>, i: usize, j: usize) -> [f64; 6] {
    let (hi, hj) = (hm.column(i), hm.column(j));
    [
        hi[0] * hj[0],
        hi[0] * hj[1] + hi[1] * hj[0],
        hi[1] * hj[1],
        hi[2] * hj[0] + hi[0] * hj[2],
        hi[2] * hj[1] + hi[1] * hj[2],
        hi[2] * hj[2],
    ]
}

/// General solution in pre-conditioned pixels; `None` when `B` is not a valid conic.
fn general(hs: &[Matrix3<f64>]) -> Option<Matrix3<f64>> {
    let rows = 2 * hs.len() + 1;
    let mut v = DMatrix::<f64>::zeros(rows, 6);
    for (n, hm) in hs.iter().enumerate() {
        let v12 = v_row(hm, 0, 1);
        let v11 = v_row(hm, 0, 0);
        let v22 = v_row(hm, 1, 1);
        for c in 0..6 {
            v[(2 * n, c)] = v12[c];
            v[(2 * n + 1, c)] = v11[c] - v22[c];
        }
    }
    // Zero skew: B12 = 0, weighted like an average equation.
    let weight = (v.norm_squared() / (rows - 1) as f64).sqrt().max(1e-12) * 10.0;
    v[(rows - 1, 1)] = weight;
    let b = smallest_right_singular_vector(&v)?;
    let (mut b11, mut b12, mut b22, mut b13, mut b23, mut b33) =
        (b[0], b[1], b[2], b[3], b[4], b[5]);
    if b11 < 0.0 {
        (b11, b12, b22, b13, b23, b33) = (-b11, -b12, -b22, -b13, -b23, -b33);
    }
    let den = b11 * b22 - b12 * b12;
    if !(b11 > 0.0 && den > 0.0) {
        return None;
    }
    let v0 = (b12 * b13 - b11 * b23) / den;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    if lambda / b11 <= 0.0 || (lambda / b11).is_nan() {
        return None;
    }
    let alpha = (lambda / b11).sqrt();
    let beta = (lambda * b11 / den).sqrt();
    let gamma = -b12 * alpha * alpha * beta / lambda;
    let u0 = gamma * v0 / beta - b13 * alpha * alpha / lambda;
    let k = Matrix3::new(alpha, 0.0, u0, 0.0, beta, v0, 0.0, 0.0, 1.0);
    k.iter().all(|x| x.is_finite()).then_some(k)
}

/// Right singular vector of the smallest singular value (via the 6 × 6 normal matrix).
fn smallest_right_singular_vector(v: &DMatrix<f64>) -> Option<DVector<f64>> {
    let vtv = v.transpose() * v;
    let eig = nalgebra::SymmetricEigen::new(vtv);
    let (idx, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    Some(eig.eigenvectors.column(idx).into_owned())
}

/// Focal lengths `(fx, fy)` (pre-conditioned units) with the principal point given.
///
/// With `H' = T_c H` (principal point moved to the origin) and `B = diag(u, v, 1)`,
/// `u = 1/fx²`, `v = 1/fy²`, each view gives `a·u + b·v = −c` twice; least squares.
fn focal_with_principal_point(
    hs: &[Matrix3<f64>],
    pp: (f64, f64),
    aspect: Option<f64>,
) -> Option<(f64, f64)> {
    let tc = Matrix3::new(1.0, 0.0, -pp.0, 0.0, 1.0, -pp.1, 0.0, 0.0, 1.0);
    let mut ata = nalgebra::Matrix2::<f64>::zeros();
    let mut atb = nalgebra::Vector2::<f64>::zeros();
    for hm in hs {
        let m = tc * hm;
        let m = m / m.norm();
        let (h1, h2) = (m.column(0), m.column(1));
        let eqs = [
            ([h1[0] * h2[0], h1[1] * h2[1]], -h1[2] * h2[2]),
            (
                [h1[0] * h1[0] - h2[0] * h2[0], h1[1] * h1[1] - h2[1] * h2[1]],
                -(h1[2] * h1[2] - h2[2] * h2[2]),
            ),
        ];
        for (a, rhs) in eqs {
            let a = nalgebra::Vector2::new(a[0], a[1]);
            ata += a * a.transpose();
            atb += a * rhs;
        }
    }
    match aspect {
        Some(r) => {
            // u = v / r²: one unknown v.
            let c = nalgebra::Vector2::new(1.0 / (r * r), 1.0);
            let den = (c.transpose() * ata * c)[(0, 0)];
            let v = (c.transpose() * atb)[(0, 0)] / den;
            (v > 0.0 && v.is_finite()).then(|| {
                let fy = 1.0 / v.sqrt();
                (fy * r, fy)
            })
        }
        None => {
            let sol = ata.try_inverse()? * atb;
            (sol[0] > 0.0 && sol[1] > 0.0 && sol.iter().all(|x| x.is_finite()))
                .then(|| (1.0 / sol[0].sqrt(), 1.0 / sol[1].sqrt()))
        }
    }
}

/// The board → camera pose of one view from its homography and the intrinsics (no distortion):
/// `[r1 r2 t] = λ K⁻¹ H`, `r3 = r1 × r2`, the rotation made orthonormal by SVD and the board put
/// in front of the camera (`t_z > 0`).
pub fn pose_from_homography(
    homography: &Matrix3<f64>,
    intrinsics: &Intrinsics,
) -> Result<Pose<frame::Board, frame::Camera>, CalibError> {
    let k_inv = intrinsics
        .camera_matrix()
        .try_inverse()
        .ok_or_else(|| CalibError::InvalidParameter("singular camera matrix".into()))?;
    let m = k_inv * homography;
    let (c1, c2, c3) = (
        m.column(0).into_owned(),
        m.column(1).into_owned(),
        m.column(2).into_owned(),
    );
    let n = (c1.norm() * c2.norm()).sqrt();
    if !(n > 0.0 && n.is_finite()) {
        return Err(CalibError::InitializationFailed {
            reason: "degenerate homography".into(),
        });
    }
    let mut lambda = 1.0 / n;
    if c3.z * lambda < 0.0 {
        lambda = -lambda;
    }
    let r1 = c1 * lambda;
    let r2 = c2 * lambda;
    let r3 = r1.cross(&r2);
    let r = SMatrix::<f64, 3, 3>::from_columns(&[r1, r2, r3]);
    let svd = r.svd(true, true);
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => (u, vt),
        _ => {
            return Err(CalibError::InitializationFailed {
                reason: "SVD failed".into(),
            });
        }
    };
    let mut rot = u * vt;
    if rot.determinant() < 0.0 {
        let mut d = Matrix3::identity();
        d[(2, 2)] = -1.0;
        rot = u * d * vt;
    }
    let t: Vector3<f64> = c3 * lambda;
    Ok(Pose::new(Rotation3::from_matrix_unchecked(rot), t))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn homography(k: &Matrix3<f64>, rvec: Vector3<f64>, t: Vector3<f64>) -> Matrix3<f64> {
        let r = microfid_camera::rvec_to_matrix(&rvec);
        let r = r.matrix();
        k * Matrix3::from_columns(&[r.column(0).into_owned(), r.column(1).into_owned(), t])
    }

    fn views(k: &Matrix3<f64>) -> Vec<Matrix3<f64>> {
        vec![
            homography(
                k,
                Vector3::new(0.3, -0.2, 0.1),
                Vector3::new(-50.0, -40.0, 500.0),
            ),
            homography(
                k,
                Vector3::new(-0.35, 0.1, -0.2),
                Vector3::new(-60.0, -30.0, 450.0),
            ),
            homography(
                k,
                Vector3::new(0.1, 0.4, 0.3),
                Vector3::new(-70.0, -50.0, 550.0),
            ),
            homography(
                k,
                Vector3::new(-0.2, -0.3, 0.0),
                Vector3::new(-40.0, -45.0, 480.0),
            ),
        ]
    }

    #[test]
    fn general_solution_recovers_exact_intrinsics() {
        let k = Matrix3::new(820.0, 0.0, 331.0, 0.0, 812.0, 236.5, 0.0, 0.0, 1.0);
        let (intr, method) =
            intrinsics_from_homographies(&views(&k), (640, 480), InitConstraints::default())
                .unwrap();
        assert_eq!(method, InitMethod::General);
        assert!((intr.fx - 820.0).abs() < 1e-6, "{intr:?}");
        assert!((intr.fy - 812.0).abs() < 1e-6);
        assert!((intr.cx - 331.0).abs() < 1e-6);
        assert!((intr.cy - 236.5).abs() < 1e-6);
    }

    #[test]
    fn known_principal_point_and_aspect() {
        let k = Matrix3::new(810.0, 0.0, 319.5, 0.0, 810.0, 239.5, 0.0, 0.0, 1.0);
        let c = InitConstraints {
            principal_point: Some((319.5, 239.5)),
            aspect_ratio: Some(1.0),
        };
        let (intr, method) = intrinsics_from_homographies(&views(&k)[..1], (640, 480), c).unwrap();
        assert_eq!(method, InitMethod::PrincipalPointGiven);
        assert!(
            (intr.fx - 810.0).abs() < 1e-6 && (intr.fy - 810.0).abs() < 1e-6,
            "{intr:?}"
        );
    }

    #[test]
    fn pose_from_exact_homography() {
        let k = Matrix3::new(820.0, 0.0, 331.0, 0.0, 812.0, 236.5, 0.0, 0.0, 1.0);
        let rvec = Vector3::new(0.3, -0.2, 0.1);
        let t = Vector3::new(-50.0, -40.0, 500.0);
        // Scale and sign of H are arbitrary.
        let hm = homography(&k, rvec, t) * -0.003;
        let pose = pose_from_homography(&hm, &Intrinsics::new(820.0, 812.0, 331.0, 236.5)).unwrap();
        assert!((pose.rvec() - rvec).norm() < 1e-9);
        assert!((pose.tvec() - t).norm() < 1e-6);
    }
}
