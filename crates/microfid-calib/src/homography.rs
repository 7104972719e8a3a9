//! Plane-to-image homographies for the closed-form initialisation.
//!
//! Normalised DLT (Hartley): both point sets are centred and scaled to mean distance √2, the
//! 2n × 9 system is solved by the smallest eigenvector of its 9 × 9 normal matrix, and the
//! result is de-normalised. Used only for initial values; the final parameters come from the
//! Levenberg–Marquardt refinement of the reprojection error.
//
// TODO(integration): switch to `microfid_pose::homography_dlt` once that crate publishes it
// (it was not available while this crate was written); this module is the only user.

use nalgebra::{Matrix3, Point2, SMatrix, SymmetricEigen};

/// Similarity that centres `points` and scales them to mean distance √2; `None` if degenerate.
fn normalizer(points: impl Iterator<Item = Point2<f64>> + Clone) -> Option<Matrix3<f64>> {
    let n = points.clone().count() as f64;
    let (sx, sy) = points.clone().fold((0.0, 0.0), |a, p| (a.0 + p.x, a.1 + p.y));
    let (mx, my) = (sx / n, sy / n);
    let mean_d = points.map(|p| ((p.x - mx).powi(2) + (p.y - my).powi(2)).sqrt()).sum::<f64>() / n;
    if !(mean_d > 0.0 && mean_d.is_finite()) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_d;
    Some(Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0))
}

/// The homography `H` with `image ~ H · (x, y, 1)` from ≥ 4 correspondences, or `None` when the
/// points are degenerate (fewer than 4, all collinear, coincident).
pub(crate) fn homography_dlt(plane: &[Point2<f64>], image: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    if plane.len() < 4 || plane.len() != image.len() {
        return None;
    }
    let tp = normalizer(plane.iter().copied())?;
    let ti = normalizer(image.iter().copied())?;
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (p, q) in plane.iter().zip(image) {
        let a = tp * p.to_homogeneous();
        let b = ti * q.to_homogeneous();
        let (x, y) = (a.x, a.y);
        let (u, v) = (b.x, b.y);
        let r1 = SMatrix::<f64, 1, 9>::from_row_slice(&[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
        let r2 = SMatrix::<f64, 1, 9>::from_row_slice(&[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
        ata += r1.transpose() * r1 + r2.transpose() * r2;
    }
    let eig = SymmetricEigen::new(ata);
    let mut order: Vec<usize> = (0..9).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    // A rank-deficient system (collinear points) has two near-zero eigenvalues.
    let (l0, l1, lmax) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[1]], eig.eigenvalues[order[8]]);
    if !(l1 > 1e-10 * lmax) || !l0.is_finite() {
        return None;
    }
    let h = eig.eigenvectors.column(order[0]);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let hm = ti.try_inverse()? * hn * tp;
    let scale = hm[(2, 2)];
    let hm = if scale.abs() > 1e-300 { hm / scale } else { hm / hm.norm() };
    hm.iter().all(|v| v.is_finite()).then_some(hm)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_homography_and_degenerate_input() {
        let h = Matrix3::new(2.0, 0.1, 30.0, -0.2, 1.8, 40.0, 1e-4, 2e-4, 1.0);
        let plane: Vec<Point2<f64>> =
            (0..20).map(|i| Point2::new(f64::from(i % 5) * 10.0, f64::from(i / 5) * 10.0)).collect();
        let image: Vec<Point2<f64>> =
            plane.iter().map(|p| Point2::from_homogeneous(h * p.to_homogeneous()).unwrap()).collect();
        let est = homography_dlt(&plane, &image).unwrap();
        assert!((est - h).abs().max() < 1e-8, "{est}");
        let line: Vec<Point2<f64>> = (0..6).map(|i| Point2::new(f64::from(i), 2.0 * f64::from(i))).collect();
        assert!(homography_dlt(&line, &line).is_none());
    }
}
