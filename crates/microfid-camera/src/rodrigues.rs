//! Rodrigues' rotation formula: rotation vectors (OpenCV's `rvec`) to rotation matrices and
//! back, and the derivative of the matrix with respect to the vector.
//!
//! A rotation vector `r = θ k` has the rotation angle `θ = |r|` (radians) and the unit axis `k`;
//! the matrix is `R = cos θ I + (1 − cos θ) k kᵀ + sin θ [k]ₓ`, exactly as `cv::Rodrigues`.

use nalgebra::{Matrix3, Rotation3, SMatrix, Vector3};

/// Below this angle (radians) the trigonometric coefficients are evaluated by Taylor series,
/// which avoids the cancellation in `(1 − cos θ)/θ²` and friends.
const SERIES_THRESHOLD: f64 = 1e-2;

/// The cross-product matrix `[v]ₓ`, such that `[v]ₓ w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Coefficients of `R = I + a [r]ₓ + b [r]ₓ²` and their derivatives divided by θ:
/// `(a, b, c, d)` with `a = sin θ/θ`, `b = (1 − cos θ)/θ²`, `c = (da/dθ)/θ`, `d = (db/dθ)/θ`.
fn coefficients(theta: f64) -> (f64, f64, f64, f64) {
    if theta < SERIES_THRESHOLD {
        let t2 = theta * theta;
        let t4 = t2 * t2;
        let t6 = t4 * t2;
        (
            1.0 - t2 / 6.0 + t4 / 120.0 - t6 / 5040.0,
            0.5 - t2 / 24.0 + t4 / 720.0 - t6 / 40320.0,
            -1.0 / 3.0 + t2 / 30.0 - t4 / 840.0 + t6 / 45360.0,
            -1.0 / 12.0 + t2 / 180.0 - t4 / 6720.0 + t6 / 453600.0,
        )
    } else {
        let (s, c) = theta.sin_cos();
        let t2 = theta * theta;
        (
            s / theta,
            (1.0 - c) / t2,
            (theta * c - s) / (t2 * theta),
            (theta * s - 2.0 * (1.0 - c)) / (t2 * t2),
        )
    }
}

/// Rotation matrix of a rotation vector (`cv::Rodrigues`, vector → matrix).
///
/// Exact and smooth at `θ = 0` (series evaluation near zero). The result is a proper rotation
/// to rounding error.
pub fn rvec_to_matrix(rvec: &Vector3<f64>) -> Rotation3<f64> {
    let (a, b, _, _) = coefficients(rvec.norm());
    let k = skew(rvec);
    Rotation3::from_matrix_unchecked(Matrix3::identity() + k * a + k * k * b)
}

/// Rotation vector of a rotation (`cv::Rodrigues`, matrix → vector), with `|r| = θ ∈ [0, π]`.
///
/// The angle comes from `atan2(sin θ, cos θ)` so it is accurate everywhere. Near `θ = π` the axis
/// is taken from the symmetric part `(R + Rᵀ)/2`, which stays well conditioned where the
/// antisymmetric part vanishes; at exactly `θ = π` both `±π k` are valid and the sign is chosen
/// so that the largest axis component is positive.
pub fn matrix_to_rvec(rotation: &Rotation3<f64>) -> Vector3<f64> {
    let m = rotation.matrix();
    let v = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5;
    let sin_t = v.norm();
    let cos_t = ((m.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let theta = sin_t.atan2(cos_t);
    if cos_t > -0.7 {
        // Far from π: r = θ / sin θ · v, with a series for θ/sin θ near zero.
        let scale = if theta < SERIES_THRESHOLD {
            let t2 = theta * theta;
            1.0 + t2 / 6.0 + 7.0 * t2 * t2 / 360.0 + 31.0 * t2 * t2 * t2 / 15120.0
        } else {
            theta / sin_t
        };
        return v * scale;
    }
    // Near π: k kᵀ = ((R + Rᵀ)/2 − cos θ I) / (1 − cos θ).
    let sym = (m + m.transpose()) * 0.5 - Matrix3::identity() * cos_t;
    let one_minus = 1.0 - cos_t;
    let mut best = 0;
    for i in 1..3 {
        if sym[(i, i)] > sym[(best, best)] {
            best = i;
        }
    }
    let mut axis: Vector3<f64> = sym.column(best) / one_minus;
    let n = axis.norm();
    if n > 0.0 {
        axis /= n;
    }
    // The antisymmetric part fixes the sign (it is sin θ k); if it is too small to tell,
    // any sign is a valid answer.
    if axis.dot(&v) < 0.0 {
        axis = -axis;
    }
    axis * theta
}

/// Derivative of the rotation matrix with respect to the rotation vector, 9 × 3.
///
/// Row `3 i + j` holds `∂R[i][j] / ∂(r_x, r_y, r_z)` (the matrix entries in row-major order).
/// This is the transpose of the 3 × 9 Jacobian `cv::Rodrigues` returns for vector → matrix.
/// Exact at and near `θ = 0`.
pub fn rvec_to_matrix_jacobian(rvec: &Vector3<f64>) -> SMatrix<f64, 9, 3> {
    let (a, b, c, d) = coefficients(rvec.norm());
    let k = skew(rvec);
    let k2 = k * k;
    let mut jac = SMatrix::<f64, 9, 3>::zeros();
    for axis in 0..3 {
        let e = Vector3::ith(axis, 1.0);
        let ek = skew(&e);
        let r_k = rvec[axis];
        let dm = k * (c * r_k) + ek * a + k2 * (d * r_k) + (ek * k + k * ek) * b;
        for i in 0..3 {
            for j in 0..3 {
                jac[(3 * i + j, axis)] = dm[(i, j)];
            }
        }
    }
    jac
}

/// Derivative of a rotated point `R(r) p` with respect to `r`, 3 × 3: column `k` is
/// `∂R/∂r_k · p`.
pub fn rotate_point_jacobian(rvec: &Vector3<f64>, point: &Vector3<f64>) -> Matrix3<f64> {
    let jac = rvec_to_matrix_jacobian(rvec);
    let mut out = Matrix3::zeros();
    for axis in 0..3 {
        for i in 0..3 {
            out[(i, axis)] = (0..3).map(|j| jac[(3 * i + j, axis)] * point[j]).sum();
        }
    }
    out
}
