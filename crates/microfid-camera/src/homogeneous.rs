//! The one homogeneous divide: a point `(x, y, w)` of the projective plane to `(x/w, y/w)`.
//!
//! Homographies (marker cells → pixels, pixels → a reference plane) produce such points; a
//! point on or near the line at infinity (`w` ≈ 0) has no image. Every divide in microfid goes
//! through [`dehomogenize`], so "maps to infinity" means one thing everywhere.

use nalgebra::{Point2, Vector3};

/// The smallest `|w|` accepted, relative to the larger of `|x|` and `|y|`: below it the
/// quotient would exceed 1e14 times the point's other coordinates (far beyond any image).
pub const MIN_RELATIVE_W: f64 = 1e-14;

/// `(x/w, y/w)`, or `None` when `w` is zero or too small relative to `x` and `y`
/// ([`MIN_RELATIVE_W`]) or any coordinate is not finite.
///
/// ```
/// use microfid_camera::dehomogenize;
/// use nalgebra::Vector3;
///
/// assert_eq!(dehomogenize(&Vector3::new(4.0, 6.0, 2.0)).map(|p| (p.x, p.y)), Some((2.0, 3.0)));
/// assert_eq!(dehomogenize(&Vector3::new(1.0, 0.0, 0.0)), None);
/// assert_eq!(dehomogenize(&Vector3::new(0.0, 0.0, 0.0)), None);
/// ```
#[inline]
#[must_use]
pub fn dehomogenize(q: &Vector3<f64>) -> Option<Point2<f64>> {
    let finite = q.x.is_finite() && q.y.is_finite() && q.z.is_finite();
    (finite && q.z.abs() > MIN_RELATIVE_W * q.x.abs().max(q.y.abs()))
        .then(|| Point2::new(q.x / q.z, q.y / q.z))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_near_infinity_have_no_image() {
        // |w| against 1e-14 × 1e3 = 1e-11.
        assert!(dehomogenize(&Vector3::new(1e3, 1e3, 1e-10)).is_some());
        assert!(dehomogenize(&Vector3::new(1e3, -1e3, 1e-12)).is_none());
        assert!(dehomogenize(&Vector3::new(f64::NAN, 1.0, 1.0)).is_none());
        assert!(dehomogenize(&Vector3::new(1.0, 1.0, f64::INFINITY)).is_none());
        let p = dehomogenize(&Vector3::new(-3.0, 1.5, -1.5)).expect("finite");
        assert_eq!((p.x, p.y), (2.0, -1.0));
    }
}
