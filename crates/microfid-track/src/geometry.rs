//! Planar least-squares fits between point sets: similarity and affine transforms.
//!
//! The displacement sensor maps its reference template (micrometres on the device plane) to
//! the image (pixels) with one of these fits, using every corner of the fixed markers.

use nalgebra::{Matrix2, Point2, Vector2};

use crate::error::{Result, TrackError};

/// A 2-D affine transform `q = linear · p + translation`.
///
/// A similarity is the special case `linear = s·R(θ)` (proper rotation, uniform scale).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine2 {
    /// The linear part.
    pub linear: Matrix2<f64>,
    /// The translation, in the destination's units.
    pub translation: Vector2<f64>,
}

/// Which family of planar transforms a fit uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlaneModel {
    /// Translation, rotation and one scale (4 parameters): the least noisy; exact for a device
    /// seen face-on, and unbiased along the reference direction under a small tilt.
    #[default]
    Similarity,
    /// A general affine map (6 parameters): also models the foreshortening of a tilted device
    /// under a microscope's weak perspective, at the cost of more noise away from the
    /// reference line.
    Affine,
}

impl Affine2 {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            linear: Matrix2::identity(),
            translation: Vector2::zeros(),
        }
    }

    /// Applies the transform to a point.
    pub fn apply(&self, p: &Point2<f64>) -> Point2<f64> {
        Point2::from(self.linear * p.coords + self.translation)
    }

    /// Applies the linear part only (for directions).
    pub fn apply_vector(&self, v: &Vector2<f64>) -> Vector2<f64> {
        self.linear * v
    }

    /// The inverse transform, or `None` when the linear part is singular.
    pub fn inverse(&self) -> Option<Self> {
        let inv = self.linear.try_inverse()?;
        Some(Self {
            linear: inv,
            translation: -(inv * self.translation),
        })
    }

    /// The mean scale, `sqrt(|det linear|)`: destination units per source unit.
    pub fn scale(&self) -> f64 {
        self.linear.determinant().abs().sqrt()
    }

    /// The rotation angle of the source x axis in the destination, radians.
    pub fn rotation(&self) -> f64 {
        let x = self.linear.column(0);
        x[1].atan2(x[0])
    }

    /// Fits the transform of `model` to the correspondences `src[i] → dst[i]` by least squares.
    pub fn fit(model: PlaneModel, src: &[Point2<f64>], dst: &[Point2<f64>]) -> Result<Self> {
        match model {
            PlaneModel::Similarity => Self::fit_similarity(src, dst),
            PlaneModel::Affine => Self::fit_affine(src, dst),
        }
    }

    /// Least-squares similarity (proper rotation, uniform scale, translation) mapping `src` to
    /// `dst` (Umeyama's closed form in 2-D). Needs at least two distinct source points.
    pub fn fit_similarity(src: &[Point2<f64>], dst: &[Point2<f64>]) -> Result<Self> {
        let (cs, cd) = centroids(src, dst, 2)?;
        let (mut a, mut b, mut norm) = (0.0, 0.0, 0.0);
        for (p, q) in src.iter().zip(dst) {
            let (p, q) = (p.coords - cs, q.coords - cd);
            a += p.dot(&q);
            b += p.x * q.y - p.y * q.x;
            norm += p.norm_squared();
        }
        if norm <= f64::EPSILON * 1e3 {
            return Err(TrackError::DegenerateFit("all source points coincide"));
        }
        let (a, b) = (a / norm, b / norm);
        let linear = Matrix2::new(a, -b, b, a);
        Ok(Self {
            linear,
            translation: cd - linear * cs,
        })
    }

    /// Least-squares affine map from `src` to `dst`. Needs at least three non-collinear
    /// source points.
    pub fn fit_affine(src: &[Point2<f64>], dst: &[Point2<f64>]) -> Result<Self> {
        let (cs, cd) = centroids(src, dst, 3)?;
        let mut spp = Matrix2::zeros();
        let mut sqp = Matrix2::zeros();
        for (p, q) in src.iter().zip(dst) {
            let (p, q) = (p.coords - cs, q.coords - cd);
            spp += p * p.transpose();
            sqp += q * p.transpose();
        }
        let scale = spp.trace();
        if scale <= f64::EPSILON * 1e3 || spp.determinant().abs() <= 1e-12 * scale * scale {
            return Err(TrackError::DegenerateFit("source points are collinear"));
        }
        let inv = spp
            .try_inverse()
            .ok_or(TrackError::DegenerateFit("source points are collinear"))?;
        let linear = sqp * inv;
        Ok(Self {
            linear,
            translation: cd - linear * cs,
        })
    }

    /// Root-mean-square residual `|apply(src) − dst|` of the correspondences, in destination
    /// units.
    pub fn rms_residual(&self, src: &[Point2<f64>], dst: &[Point2<f64>]) -> f64 {
        if src.is_empty() {
            return 0.0;
        }
        let sum: f64 = src
            .iter()
            .zip(dst)
            .map(|(p, q)| (self.apply(p) - q).norm_squared())
            .sum();
        (sum / src.len().min(dst.len()) as f64).sqrt()
    }
}

fn centroids(
    src: &[Point2<f64>],
    dst: &[Point2<f64>],
    min: usize,
) -> Result<(Vector2<f64>, Vector2<f64>)> {
    if src.len() != dst.len() {
        return Err(TrackError::DegenerateFit("point lists differ in length"));
    }
    if src.len() < min {
        return Err(TrackError::DegenerateFit("too few points"));
    }
    let n = src.len() as f64;
    let cs = src.iter().fold(Vector2::zeros(), |acc, p| acc + p.coords) / n;
    let cd = dst.iter().fold(Vector2::zeros(), |acc, p| acc + p.coords) / n;
    Ok((cs, cd))
}

/// A unit vector at `angle` radians from the x axis.
pub fn unit(angle: f64) -> Vector2<f64> {
    Vector2::new(angle.cos(), angle.sin())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Vec<Point2<f64>> {
        vec![
            Point2::new(0.0, 0.0),
            Point2::new(2.0, 0.0),
            Point2::new(2.0, 1.0),
            Point2::new(0.0, 1.0),
            Point2::new(5.0, 3.0),
        ]
    }

    #[test]
    fn similarity_recovers_exact_transform() {
        let truth = Affine2 {
            linear: Matrix2::new(0.5, -1.2, 1.2, 0.5),
            translation: Vector2::new(3.0, -7.0),
        };
        let src = square();
        let dst: Vec<_> = src.iter().map(|p| truth.apply(p)).collect();
        let fit = Affine2::fit_similarity(&src, &dst).unwrap();
        assert!((fit.linear - truth.linear).norm() < 1e-12);
        assert!((fit.translation - truth.translation).norm() < 1e-12);
        assert!((fit.scale() - 1.3).abs() < 1e-12);
        assert!((fit.rotation() - 1.2f64.atan2(0.5)).abs() < 1e-12);
        let inv = fit.inverse().unwrap();
        assert!((inv.apply(&dst[4]) - src[4]).norm() < 1e-12);
    }

    #[test]
    fn affine_recovers_shear_and_similarity_does_not() {
        let truth = Affine2 {
            linear: Matrix2::new(1.0, 0.3, 0.0, 0.8),
            translation: Vector2::new(1.0, 2.0),
        };
        let src = square();
        let dst: Vec<_> = src.iter().map(|p| truth.apply(p)).collect();
        let fit = Affine2::fit_affine(&src, &dst).unwrap();
        assert!((fit.linear - truth.linear).norm() < 1e-12);
        assert!(fit.rms_residual(&src, &dst) < 1e-12);
        let sim = Affine2::fit_similarity(&src, &dst).unwrap();
        assert!(sim.rms_residual(&src, &dst) > 1e-3);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let p = vec![Point2::new(1.0, 1.0); 4];
        assert!(Affine2::fit_similarity(&p, &p).is_err());
        let line: Vec<_> = (0..4)
            .map(|i| Point2::new(f64::from(i), 2.0 * f64::from(i)))
            .collect();
        assert!(Affine2::fit_affine(&line, &line).is_err());
        assert!(Affine2::fit_similarity(&line[..1], &line[..1]).is_err());
    }
}
