//! Straight lines in the image plane: weighted total-least-squares fit and intersection.

use nalgebra::{Point2, Vector2};

/// A line `{ p : normal · p = offset }` in pixel coordinates, with a unit `normal`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// Unit normal of the line.
    pub normal: Vector2<f64>,
    /// Signed distance of the line from the origin along `normal`, in pixels.
    pub offset: f64,
}

impl Line {
    /// Signed distance of `p` from the line (pixels), positive on the side `normal` points to.
    pub fn signed_distance(&self, p: &Point2<f64>) -> f64 {
        self.normal.dot(&p.coords) - self.offset
    }

    /// The same line with the normal flipped.
    pub fn flipped(&self) -> Self {
        Self {
            normal: -self.normal,
            offset: -self.offset,
        }
    }

    /// Intersection with `other`, or `None` when the lines are parallel to within
    /// `min_sin` (the sine of the angle between them).
    pub fn intersect(&self, other: &Line, min_sin: f64) -> Option<Point2<f64>> {
        let det = self.normal.x * other.normal.y - self.normal.y * other.normal.x;
        if det.is_nan() || det.abs() <= min_sin {
            return None;
        }
        let x = (self.offset * other.normal.y - self.normal.y * other.offset) / det;
        let y = (self.normal.x * other.offset - self.offset * other.normal.x) / det;
        Some(Point2::new(x, y))
    }
}

/// Weighted total-least-squares line through `points` (weights `> 0`), minimising
/// `Σ wᵢ dᵢ²` over the perpendicular distances `dᵢ`. Only entries with `mask[i] == true` are
/// used. Returns `None` with fewer than two points, zero total weight, or when the points
/// do not define a direction (all coincident).
pub fn fit_line_tls(points: &[Point2<f64>], weights: &[f64], mask: &[bool]) -> Option<Line> {
    let mut sw = 0.0;
    let mut sx = 0.0;
    let mut sy = 0.0;
    let mut n = 0usize;
    for ((p, &w), &m) in points.iter().zip(weights).zip(mask) {
        if m {
            sw += w;
            sx += w * p.x;
            sy += w * p.y;
            n += 1;
        }
    }
    if n < 2 || sw.is_nan() || sw <= 0.0 {
        return None;
    }
    let (mx, my) = (sx / sw, sy / sw);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for ((p, &w), &m) in points.iter().zip(weights).zip(mask) {
        if m {
            let (dx, dy) = (p.x - mx, p.y - my);
            sxx += w * dx * dx;
            sxy += w * dx * dy;
            syy += w * dy * dy;
        }
    }
    // Direction of largest spread: angle of the principal axis of the 2 x 2 scatter matrix.
    if (sxx + syy).is_nan() || sxx + syy <= 0.0 {
        return None;
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let normal = Vector2::new(-theta.sin(), theta.cos());
    Some(Line {
        normal,
        offset: normal.x * mx + normal.y * my,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tls_recovers_a_steep_line_exactly() {
        // x = 3 + 0.1 y: near-vertical, where ordinary least squares in y(x) would fail.
        let pts: Vec<_> = (0..20)
            .map(|i| Point2::new(3.0 + 0.1 * i as f64, i as f64))
            .collect();
        let w = vec![1.0; pts.len()];
        let m = vec![true; pts.len()];
        let line = fit_line_tls(&pts, &w, &m).unwrap();
        for p in &pts {
            assert!(line.signed_distance(p).abs() < 1e-9);
        }
    }

    #[test]
    fn intersection_of_axes_and_parallel_rejection() {
        let a = Line {
            normal: Vector2::new(1.0, 0.0),
            offset: 2.0,
        }; // x = 2
        let b = Line {
            normal: Vector2::new(0.0, 1.0),
            offset: -5.0,
        }; // y = -5
        let p = a.intersect(&b, 1e-6).unwrap();
        assert!((p - Point2::new(2.0, -5.0)).norm() < 1e-12);
        assert!(a.intersect(&a.flipped(), 1e-6).is_none());
    }
}
