//! Plane-to-plane homographies by the normalised direct linear transform (DLT).
//!
//! A homography `H` maps `src` points to `dst` points: `(u, v, 1)ᵀ ∝ H (x, y, 1)ᵀ`. Every
//! homography returned here is normalised so that `H[(2, 2)] = 1` (as OpenCV's
//! `findHomography`), which is possible whenever the source origin does not map to infinity.

use std::convert::Infallible;

use microfid_lm::{Damping, LmOptions, NormalEquations, Problem, minimize};
use nalgebra::{DMatrix, Matrix3, Point2, SMatrix, SVector, Vector3};

use microfid_camera::dehomogenize;

use crate::error::PoseError;

/// Relative threshold, in Hartley-normalised coordinates (mean distance √2 from the centroid),
/// below which points count as repeated and triangles as collinear.
const DEGENERACY_EPS: f64 = 1e-9;

/// Similarity transform that moves the centroid to the origin and scales the mean distance to
/// √2 (Hartley's normalisation). Returns `T` and the transformed points.
fn hartley(points: &[Point2<f64>]) -> Result<(Matrix3<f64>, Vec<Point2<f64>>), PoseError> {
    let (c, s) = hartley_centre_and_scale(points)?;
    let t = Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0);
    let pts = points
        .iter()
        .map(|p| Point2::new(s * (p.x - c.x), s * (p.y - c.y)))
        .collect();
    Ok((t, pts))
}

/// [`hartley`]'s centroid and scale: the points' centroid and √2 over their mean distance
/// from it.
fn hartley_centre_and_scale(points: &[Point2<f64>]) -> Result<(Point2<f64>, f64), PoseError> {
    let n = points.len() as f64;
    let c = points
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + p.coords.push(0.0))
        / n;
    let mean_dist = points
        .iter()
        .map(|p| ((p.x - c.x).powi(2) + (p.y - c.y).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    if !(mean_dist > 0.0 && mean_dist.is_finite()) {
        return Err(PoseError::Degenerate {
            reason: "all points coincide",
        });
    }
    Ok((Point2::new(c.x, c.y), std::f64::consts::SQRT_2 / mean_dist))
}

/// Twice the signed area of the triangle `a, b, c`.
fn cross3(a: &Point2<f64>, b: &Point2<f64>, c: &Point2<f64>) -> f64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

/// Rejects repeated and collinear configurations of Hartley-normalised points.
fn check_configuration(points: &[Point2<f64>]) -> Result<(), PoseError> {
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            if (a - b).norm() < DEGENERACY_EPS {
                return Err(PoseError::Degenerate {
                    reason: "repeated point",
                });
            }
        }
    }
    if points.len() == 4 {
        // A homography from four points needs no three of them collinear.
        for [i, j, k] in [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]] {
            if cross3(&points[i], &points[j], &points[k]).abs() < DEGENERACY_EPS {
                return Err(PoseError::Degenerate {
                    reason: "three of four points are collinear",
                });
            }
        }
    } else {
        // All points on one line: the 2 × 2 scatter matrix (centroid at 0) is singular.
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in points {
            sxx += p.x * p.x;
            sxy += p.x * p.y;
            syy += p.y * p.y;
        }
        let n = points.len() as f64;
        let det = (sxx * syy - sxy * sxy) / (n * n);
        if det < DEGENERACY_EPS {
            return Err(PoseError::Degenerate {
                reason: "all points are collinear",
            });
        }
    }
    Ok(())
}

/// Scales `h` so that `h[(2, 2)] = 1`.
fn normalize(h: Matrix3<f64>) -> Result<Matrix3<f64>, PoseError> {
    let scale = h[(2, 2)];
    if scale.abs() <= 1e-14 * h.norm() || !scale.is_finite() {
        return Err(PoseError::Degenerate {
            reason: "H[2][2] vanishes (origin maps to infinity)",
        });
    }
    let out = h / scale;
    if out.iter().all(|v| v.is_finite()) {
        Ok(out)
    } else {
        Err(PoseError::Degenerate {
            reason: "non-finite homography",
        })
    }
}

/// Exact 4-point solve with `h33 = 1` on normalised coordinates (an 8 × 8 LU system).
fn solve_four(src: &[Point2<f64>], dst: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut b = SVector::<f64, 8>::zeros();
    for (i, (s, d)) in src.iter().zip(dst).enumerate() {
        let (x, y, u, v) = (s.x, s.y, d.x, d.y);
        let r = 2 * i;
        a.row_mut(r)
            .copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y]);
        a.row_mut(r + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y]);
        b[r] = u;
        b[r + 1] = v;
    }
    let h = a.lu().solve(&b)?;
    Some(Matrix3::new(
        h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0,
    ))
}

/// Least-squares DLT: the right singular vector of the 2N × 9 system for the smallest
/// singular value; rejects a rank-deficient system.
fn solve_svd(src: &[Point2<f64>], dst: &[Point2<f64>]) -> Result<Matrix3<f64>, PoseError> {
    let n = src.len();
    let rows = (2 * n).max(9);
    let mut a = DMatrix::<f64>::zeros(rows, 9);
    for (i, (s, d)) in src.iter().zip(dst).enumerate() {
        let (x, y, u, v) = (s.x, s.y, d.x, d.y);
        for (c, val) in [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]
            .into_iter()
            .enumerate()
        {
            a[(2 * i, c)] = val;
        }
        for (c, val) in [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]
            .into_iter()
            .enumerate()
        {
            a[(2 * i + 1, c)] = val;
        }
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t.ok_or(PoseError::Degenerate {
        reason: "SVD failed",
    })?;
    let sv = &svd.singular_values;
    let mut order: Vec<usize> = (0..sv.len()).collect();
    order.sort_by(|&i, &j| sv[i].total_cmp(&sv[j]));
    let (smallest, second) = (order[0], order[1]);
    if sv[second] <= 1e-10 * sv[order[sv.len() - 1]] {
        return Err(PoseError::Degenerate {
            reason: "rank-deficient DLT system",
        });
    }
    let h = v_t.row(smallest);
    Ok(Matrix3::new(
        h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8],
    ))
}

fn validate(src: &[Point2<f64>], dst: &[Point2<f64>]) -> Result<(), PoseError> {
    if src.len() != dst.len() {
        return Err(PoseError::LengthMismatch {
            left: src.len(),
            right: dst.len(),
        });
    }
    if src.len() < 4 {
        return Err(PoseError::TooFewPoints {
            needed: 4,
            got: src.len(),
        });
    }
    if !src.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
        return Err(PoseError::NonFinite {
            what: "source points",
        });
    }
    if !dst.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
        return Err(PoseError::NonFinite {
            what: "destination points",
        });
    }
    Ok(())
}

/// Homography mapping `src[i]` to `dst[i]` by the Hartley-normalised DLT.
///
/// Exactly four correspondences are solved exactly (8 × 8 linear system); more are solved in
/// the algebraic least-squares sense (SVD of the 2N × 9 system). Points are in any consistent
/// units (pixels, cell units, normalised image coordinates). The result is normalised so that
/// `H[(2, 2)] = 1`.
///
/// For noise-free data this agrees with `cv::findHomography(src, dst, 0)`; for noisy data
/// OpenCV additionally refines the geometric error, see [`refine_homography`].
///
/// # Errors
/// [`PoseError::TooFewPoints`], [`PoseError::LengthMismatch`], [`PoseError::NonFinite`], and
/// [`PoseError::Degenerate`] for repeated points, three collinear points among four, all points
/// collinear, or a rank-deficient system.
///
/// ```
/// use microfid_pose::{apply_homography, homography_dlt};
/// use nalgebra::Point2;
/// let src = [Point2::new(0.0, 0.0), Point2::new(6.0, 0.0), Point2::new(6.0, 6.0), Point2::new(0.0, 6.0)];
/// let dst = [Point2::new(10.0, 20.0), Point2::new(70.0, 22.0), Point2::new(68.0, 80.0), Point2::new(9.0, 77.0)];
/// let h = homography_dlt(&src, &dst).unwrap();
/// let p = apply_homography(&h, &src[2]).unwrap();
/// assert!((p - dst[2]).norm() < 1e-9);
/// ```
pub fn homography_dlt(src: &[Point2<f64>], dst: &[Point2<f64>]) -> Result<Matrix3<f64>, PoseError> {
    validate(src, dst)?;
    let (t_src, n_src) = hartley(src)?;
    let (t_dst, n_dst) = hartley(dst)?;
    check_configuration(&n_src)?;
    check_configuration(&n_dst)?;
    let h_norm = if src.len() == 4 {
        match solve_four(&n_src, &n_dst) {
            Some(h) => h,
            None => solve_svd(&n_src, &n_dst)?,
        }
    } else {
        solve_svd(&n_src, &n_dst)?
    };
    let t_dst_inv = t_dst.try_inverse().ok_or(PoseError::Degenerate {
        reason: "normalisation",
    })?;
    normalize(t_dst_inv * h_norm * t_src)
}

/// The homography that maps the square `(0, 0), (side, 0), (side, side), (0, side)` onto
/// `quad`, corner for corner: what [`homography_dlt`] gives for those four correspondences
/// (to rounding), in closed form (Heckbert's projective mapping of the unit square) and
/// without allocating. The detector maps its 6 × 6 cell square onto every candidate with it.
/// Normalised so that `H[(2, 2)] = 1`.
///
/// # Errors
/// [`PoseError::NonFinite`] for a non-finite corner or side, [`PoseError::Degenerate`] for a
/// side that is not positive, repeated corners or three collinear ones (the thresholds of
/// [`homography_dlt`]), or a result that is not finite.
///
/// ```
/// use microfid_pose::{homography_dlt, homography_from_square};
/// use nalgebra::Point2;
/// let quad = [Point2::new(10.0, 20.0), Point2::new(70.0, 22.0), Point2::new(68.0, 80.0), Point2::new(9.0, 77.0)];
/// let square = [Point2::new(0.0, 0.0), Point2::new(6.0, 0.0), Point2::new(6.0, 6.0), Point2::new(0.0, 6.0)];
/// let h = homography_from_square(6.0, &quad).unwrap();
/// assert!((h - homography_dlt(&square, &quad).unwrap()).norm() < 1e-9);
/// ```
pub fn homography_from_square(
    side: f64,
    quad: &[Point2<f64>; 4],
) -> Result<Matrix3<f64>, PoseError> {
    if !side.is_finite() || !quad.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
        return Err(PoseError::NonFinite {
            what: "square side or quad corners",
        });
    }
    if side <= 0.0 {
        return Err(PoseError::Degenerate {
            reason: "square side not positive",
        });
    }
    check_configuration(&hartley_four(quad)?)?;
    let [p0, p1, p2, p3] = quad;
    // Unit square → quad: x = (a·u + b·v + c) / (g·u + h·v + 1), likewise y.
    let (sx, sy) = (p0.x - p1.x + p2.x - p3.x, p0.y - p1.y + p2.y - p3.y);
    let (dx1, dy1) = (p1.x - p2.x, p1.y - p2.y);
    let (dx2, dy2) = (p3.x - p2.x, p3.y - p2.y);
    let det = dx1 * dy2 - dx2 * dy1;
    let g = (sx * dy2 - dx2 * sy) / det;
    let h = (dx1 * sy - sx * dy1) / det;
    let inv = 1.0 / side;
    let m = Matrix3::new(
        (p1.x - p0.x + g * p1.x) * inv,
        (p3.x - p0.x + h * p3.x) * inv,
        p0.x,
        (p1.y - p0.y + g * p1.y) * inv,
        (p3.y - p0.y + h * p3.y) * inv,
        p0.y,
        g * inv,
        h * inv,
        1.0,
    );
    if m.iter().all(|v| v.is_finite()) {
        Ok(m)
    } else {
        Err(PoseError::Degenerate {
            reason: "non-finite homography",
        })
    }
}

/// [`hartley`]'s normalised points for four points, without allocating.
fn hartley_four(points: &[Point2<f64>; 4]) -> Result<[Point2<f64>; 4], PoseError> {
    let (c, s) = hartley_centre_and_scale(points)?;
    Ok(points.map(|p| Point2::new(s * (p.x - c.x), s * (p.y - c.y))))
}

/// Maps a point through a homography. Errors when the point maps to infinity or on
/// non-finite values ([`dehomogenize`]).
pub fn apply_homography(h: &Matrix3<f64>, p: &Point2<f64>) -> Result<Point2<f64>, PoseError> {
    dehomogenize(&(h * Vector3::new(p.x, p.y, 1.0))).ok_or(PoseError::Degenerate {
        reason: "point maps to infinity",
    })
}

/// The inverse homography, normalised so that `H⁻¹[(2, 2)] = 1`.
pub fn invert_homography(h: &Matrix3<f64>) -> Result<Matrix3<f64>, PoseError> {
    if !h.iter().all(|v| v.is_finite()) {
        return Err(PoseError::NonFinite { what: "homography" });
    }
    let inv = h.try_inverse().ok_or(PoseError::Degenerate {
        reason: "singular homography",
    })?;
    normalize(inv)
}

/// `refine_homography`'s Levenberg–Marquardt: Marquardt damping `diag(JᵀJ)·(1 + λ)`, λ from
/// 1e-3 within [1e-12, 1e12), stop on a relative decrease of at most 1e-16 (the iteration
/// count is the caller's).
const REFINE_LM: LmOptions = LmOptions {
    damping: Damping::Marquardt { floor: 0.0 },
    lambda_initial: 1e-3,
    lambda_min: 1e-12,
    lambda_max: 1e12,
    relative_decrease: Some(1e-16),
    ..LmOptions::DEFAULT
};

/// `Σ |dst_i − H(src_i)|²`; infinite if a point maps to infinity.
fn geometric_cost(h: &Matrix3<f64>, src: &[Point2<f64>], dst: &[Point2<f64>]) -> f64 {
    src.iter()
        .zip(dst)
        .map(|(s, d)| apply_homography(h, s).map_or(f64::INFINITY, |p| (p - d).norm_squared()))
        .sum()
}

/// The geometric-error fit of [`refine_homography`]: the 8 entries of `H` but `H[(2, 2)] = 1`
/// (row-major), with the cost at `h` and the candidate of the last trial.
struct HomographyFit<'a> {
    src: &'a [Point2<f64>],
    dst: &'a [Point2<f64>],
    h: Matrix3<f64>,
    cost: f64,
    candidate: (Matrix3<f64>, f64),
}

impl Problem<8> for HomographyFit<'_> {
    type Error = Infallible;

    fn normal_equations(&mut self) -> Result<NormalEquations<8>, Infallible> {
        let mut jtj = SMatrix::<f64, 8, 8>::zeros();
        let mut jtr = SVector::<f64, 8>::zeros();
        for (s, d) in self.src.iter().zip(self.dst) {
            let q = self.h * Vector3::new(s.x, s.y, 1.0);
            let iw = 1.0 / q.z;
            let (u, v) = (q.x * iw, q.y * iw);
            let ju = SVector::<f64, 8>::from_column_slice(&[
                s.x * iw,
                s.y * iw,
                iw,
                0.0,
                0.0,
                0.0,
                -u * s.x * iw,
                -u * s.y * iw,
            ]);
            let jv = SVector::<f64, 8>::from_column_slice(&[
                0.0,
                0.0,
                0.0,
                s.x * iw,
                s.y * iw,
                iw,
                -v * s.x * iw,
                -v * s.y * iw,
            ]);
            jtj += ju * ju.transpose() + jv * jv.transpose();
            jtr += ju * (u - d.x) + jv * (v - d.y);
        }
        Ok(NormalEquations::new(jtj, jtr, self.cost))
    }

    fn cost_after(&mut self, step: &SVector<f64, 8>) -> f64 {
        let mut h = self.h;
        for (i, d) in step.iter().enumerate() {
            h[(i / 3, i % 3)] += d;
        }
        self.candidate = (h, geometric_cost(&h, self.src, self.dst));
        self.candidate.1
    }

    fn accept(&mut self, _step: &SVector<f64, 8>, _evaluated: bool) -> Result<(), Infallible> {
        // Every step is evaluated (no `step_size`): the candidate is this step's.
        (self.h, self.cost) = self.candidate;
        Ok(())
    }
}

/// Refines a homography by Gauss–Newton/Levenberg–Marquardt on the geometric error
/// `Σ |dst_i − H(src_i)|²` (in `dst` units), as `cv::findHomography` does after its DLT.
/// Returns the refined matrix with `H[(2, 2)] = 1`. `max_iterations` of 10 matches OpenCV.
pub fn refine_homography(
    h: &Matrix3<f64>,
    src: &[Point2<f64>],
    dst: &[Point2<f64>],
    max_iterations: usize,
) -> Result<Matrix3<f64>, PoseError> {
    validate(src, dst)?;
    let h = normalize(*h)?;
    let cost = geometric_cost(&h, src, dst);
    let mut fit = HomographyFit {
        src,
        dst,
        h,
        cost,
        candidate: (h, cost),
    };
    let options = LmOptions {
        max_iterations,
        ..REFINE_LM
    };
    let Ok(_) = minimize(&mut fit, &options);
    Ok(fit.h)
}
