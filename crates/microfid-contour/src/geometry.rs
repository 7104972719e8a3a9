//! Small polygon measures used by the quad detector: perimeter, signed area, convexity and
//! bounding box of integer point sequences (pixel coordinates, x right, y down).

use crate::{Point, Rect};

/// Length of the polyline through `points` in pixels, closed (last → first segment included)
/// if `closed`; `cv2.arcLength(points, closed)`.
///
/// Like OpenCV, each segment length is computed in `f32` (`sqrtf(dx² + dy²)`) and summed in
/// `f64` in OpenCV's order, so the result is bit-identical to OpenCV's.
#[must_use]
pub fn arc_length(points: &[Point], closed: bool) -> f64 {
    let n = points.len();
    if n < 2 {
        return 0.0;
    }
    let sq = |a: Point, b: Point| {
        let dx = (b.x as f32) - (a.x as f32);
        let dy = (b.y as f32) - (a.y as f32);
        dx * dx + dy * dy
    };
    // OpenCV walks the segments from (last → first) when closed, else from (first → first);
    // the summation order matters in the last bit, so it is reproduced.
    let mut total = 0.0f64;
    let mut prev = if closed { points[n - 1] } else { points[0] };
    for &p in points {
        total += f64::from(sq(prev, p).sqrt());
        prev = p;
    }
    total
}

/// Signed area of the closed polygon `points` in square pixels (shoelace formula);
/// `cv2.contourArea(points, oriented=True)`.
///
/// With y pointing down, the area is **negative** for polygons that run counter-clockwise on
/// screen — which is how outer borders are traced — and positive for clockwise ones (holes).
/// Take `abs()` for the unsigned area. Fewer than three points give 0.
#[must_use]
pub fn signed_area(points: &[Point]) -> f64 {
    let n = points.len();
    if n < 3 {
        return 0.0;
    }
    let mut twice: i128 = 0;
    let mut prev = points[n - 1];
    for &p in points {
        twice += i128::from(prev.x) * i128::from(p.y) - i128::from(prev.y) * i128::from(p.x);
        prev = p;
    }
    twice as f64 * 0.5
}

/// Whether the closed polygon `points` is strictly convex: at least three vertices, every turn
/// (cross product of consecutive edges) has the same non-zero sign, and the boundary winds
/// around exactly once (so star polygons are rejected). Collinear or repeated consecutive
/// vertices make the polygon non-convex under this definition. Either orientation is accepted.
#[must_use]
pub fn is_convex(points: &[Point]) -> bool {
    let n = points.len();
    if n < 3 {
        return false;
    }
    let mut sign = 0i64;
    let mut turning = 0.0f64;
    for i in 0..n {
        let a = points[i];
        let b = points[(i + 1) % n];
        let c = points[(i + 2) % n];
        let (e1x, e1y) = (
            i64::from(b.x) - i64::from(a.x),
            i64::from(b.y) - i64::from(a.y),
        );
        let (e2x, e2y) = (
            i64::from(c.x) - i64::from(b.x),
            i64::from(c.y) - i64::from(b.y),
        );
        let cross = e1x * e2y - e1y * e2x;
        if cross == 0 {
            return false;
        }
        let s = cross.signum();
        if sign == 0 {
            sign = s;
        } else if s != sign {
            return false;
        }
        let dot = e1x * e2x + e1y * e2y;
        turning += (cross as f64).atan2(dot as f64);
    }
    // Same-signed turns sum to ±2πk; convex means k = 1.
    (turning.abs() - std::f64::consts::TAU).abs() < 1e-6
}

/// Smallest axis-aligned rectangle containing all `points` (`cv2.boundingRect` semantics:
/// inclusive, so a single point has width and height 1); `None` for no points.
#[must_use]
pub fn bounding_rect(points: &[Point]) -> Option<Rect> {
    let first = points.first()?;
    let (mut x0, mut y0, mut x1, mut y1) = (first.x, first.y, first.x, first.y);
    for p in points {
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    Some(Rect {
        x: x0,
        y: y0,
        width: x1 - x0 + 1,
        height: y1 - y0 + 1,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[(i32, i32)]) -> Vec<Point> {
        v.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    #[test]
    fn square_measures() {
        // Counter-clockwise on screen (y down): down the left side first.
        let sq = pts(&[(0, 0), (0, 10), (10, 10), (10, 0)]);
        assert_eq!(arc_length(&sq, true), 40.0);
        assert_eq!(arc_length(&sq, false), 30.0);
        assert_eq!(signed_area(&sq), -100.0);
        let rev: Vec<Point> = sq.iter().rev().copied().collect();
        assert_eq!(signed_area(&rev), 100.0);
        assert!(is_convex(&sq));
        assert!(is_convex(&rev));
        assert_eq!(
            bounding_rect(&sq),
            Some(Rect {
                x: 0,
                y: 0,
                width: 11,
                height: 11
            })
        );
    }

    #[test]
    fn diagonal_segment_uses_f32_sqrt() {
        let d = pts(&[(0, 0), (1, 1)]);
        assert_eq!(arc_length(&d, false), f64::from(2f32.sqrt()));
    }

    #[test]
    fn non_convex_shapes() {
        let arrow = pts(&[(0, 0), (5, 3), (10, 0), (5, 10)]);
        assert!(!is_convex(&arrow));
        let collinear = pts(&[(0, 0), (5, 0), (10, 0), (10, 10), (0, 10)]);
        assert!(!is_convex(&collinear));
        // Pentagram: all turns have the same sign but it winds twice.
        let star: Vec<Point> = (0..5)
            .map(|k| {
                let a = f64::from(k * 2) * std::f64::consts::TAU / 5.0;
                Point::new(
                    (100.0 * a.cos()).round() as i32,
                    (100.0 * a.sin()).round() as i32,
                )
            })
            .collect();
        assert!(!is_convex(&star));
        assert!(!is_convex(&pts(&[(0, 0), (1, 1)])));
        assert_eq!(bounding_rect(&[]), None);
        assert_eq!(signed_area(&pts(&[(0, 0), (3, 3)])), 0.0);
    }
}
