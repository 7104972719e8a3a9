//! Quad candidates (paper section 3.2): which simplified contours may be markers.
//!
//! A candidate is a convex four-vertex polygon of plausible size, away from the image border,
//! whose contour fills the polygon (area check) and is centred on it (centre check). The
//! vertices are returned clockwise on the image (y down), which is counter-clockwise seen
//! face-on for a marker whose face looks at the camera.

use nalgebra::Point2;

use crate::DetectorConfig;

/// A quadrilateral that passed every geometric check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quad {
    /// Vertices in pixels, in the order that is counter-clockwise seen face-on (clockwise in
    /// the y-down image).
    pub corners: [Point2<f64>; 4],
    /// Perimeter of the quadrilateral, in pixels.
    pub perimeter: f64,
}

impl Quad {
    /// Mean side length in pixels.
    pub fn mean_side(&self) -> f64 {
        self.perimeter / 4.0
    }

    /// Intersection of the diagonals, the image of the centre for any projective view.
    pub fn diagonal_center(&self) -> Option<Point2<f64>> {
        line_intersection(self.corners[0], self.corners[2], self.corners[1], self.corners[3])
    }
}

/// Signed area of a closed polygon by the shoelace formula, in square pixels. Positive when the
/// vertices run clockwise on the y-down image (counter-clockwise in a y-up frame).
pub fn signed_area(points: impl ExactSizeIterator<Item = Point2<f64>> + Clone) -> f64 {
    let n = points.len();
    if n < 3 {
        return 0.0;
    }
    let mut it = points.clone().cycle().skip(1);
    let mut twice = 0.0;
    for p in points {
        let Some(q) = it.next() else { break };
        twice += p.x * q.y - q.x * p.y;
    }
    0.5 * twice
}

/// Centroid of the closed polygon's area; `None` for a degenerate (zero-area) polygon.
pub fn polygon_centroid(points: &[Point2<f64>]) -> Option<Point2<f64>> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let p = points[i];
        let q = points[(i + 1) % n];
        let cross = p.x * q.y - q.x * p.y;
        a += cross;
        cx += (p.x + q.x) * cross;
        cy += (p.y + q.y) * cross;
    }
    if a.abs() < 1e-12 {
        return None;
    }
    Some(Point2::new(cx / (3.0 * a), cy / (3.0 * a)))
}

/// Intersection of line p1–p2 with line p3–p4; `None` when they are (nearly) parallel.
pub fn line_intersection(
    p1: Point2<f64>,
    p2: Point2<f64>,
    p3: Point2<f64>,
    p4: Point2<f64>,
) -> Option<Point2<f64>> {
    let d1 = p2 - p1;
    let d2 = p4 - p3;
    let den = d1.x * d2.y - d1.y * d2.x;
    if den.abs() < 1e-12 * (d1.norm() * d2.norm()).max(1e-300) {
        return None;
    }
    let t = ((p3.x - p1.x) * d2.y - (p3.y - p1.y) * d2.x) / den;
    Some(p1 + d1 * t)
}

/// Whether the four points form a strictly convex quadrilateral (any orientation).
pub fn is_convex(c: &[Point2<f64>; 4]) -> bool {
    let mut sign = 0.0f64;
    for i in 0..4 {
        let a = c[i];
        let b = c[(i + 1) % 4];
        let d = c[(i + 2) % 4];
        let cross = (b - a).perp(&(d - b));
        if cross.abs() < 1e-9 {
            return false;
        }
        if sign == 0.0 {
            sign = cross.signum();
        } else if cross.signum() != sign {
            return false;
        }
    }
    true
}

/// Applies the geometric checks of paper section 3.2 to a simplified contour.
///
/// `polygon` is the Douglas–Peucker simplification of `contour` (both closed, in pixels);
/// `image_size` is (width, height). Returns the quad with its vertices ordered clockwise on
/// the image, or `None` if any check fails.
pub fn quad_candidate(
    contour: &[Point2<f64>],
    polygon: &[Point2<f64>],
    image_size: (u32, u32),
    config: &DetectorConfig,
) -> Option<Quad> {
    if polygon.len() != 4 {
        return None;
    }
    let mut corners = [polygon[0], polygon[1], polygon[2], polygon[3]];
    if !is_convex(&corners) {
        return None;
    }
    // Clockwise on the y-down image: positive shoelace area.
    let quad_area = signed_area(corners.iter().copied());
    if quad_area < 0.0 {
        corners.swap(1, 3);
    }
    let quad_area = quad_area.abs();

    let sides = [0, 1, 2, 3].map(|i| (corners[(i + 1) % 4] - corners[i]).norm());
    let perimeter: f64 = sides.iter().sum();
    let (w, h) = (f64::from(image_size.0), f64::from(image_size.1));
    if perimeter < 4.0 * config.min_side_px || perimeter > config.max_perimeter_rate * 2.0 * (w + h) {
        return None;
    }
    // Every side and both diagonals long enough: rejects slivers and near-triangles.
    let min_side = config.min_side_px * 0.5;
    if sides.iter().any(|&s| s < min_side) {
        return None;
    }
    if (corners[2] - corners[0]).norm() < min_side || (corners[3] - corners[1]).norm() < min_side {
        return None;
    }
    let m = config.min_border_distance_px;
    if corners.iter().any(|c| c.x < m || c.y < m || c.x > w - 1.0 - m || c.y > h - 1.0 - m) {
        return None;
    }

    // Area check: the traced contour should fill its quadrilateral.
    let contour_area = signed_area(contour.iter().copied()).abs();
    if quad_area <= 0.0 || (contour_area - quad_area).abs() > config.max_area_mismatch * quad_area {
        return None;
    }

    // Centre check: the contour's centroid lies at the quad's centre. For a projective view the
    // centroid and the diagonal intersection differ slightly, hence a tolerance.
    let quad = Quad { corners, perimeter };
    let centre = quad.diagonal_center()?;
    let centroid = polygon_centroid(contour)?;
    if (centroid - centre).norm() > config.max_center_offset * quad.mean_side() {
        return None;
    }
    Some(quad)
}

/// Keeps one candidate out of each group that describes the same marker: two candidates whose
/// diagonal centres are closer than a quarter of the smaller one's side and whose sizes are
/// within a factor of two (for instance the outer and inner contour of one border ring).
/// The larger candidate survives. `quads` is reordered.
pub fn dedup_nested(quads: &mut Vec<Quad>) {
    quads.sort_by(|a, b| b.perimeter.total_cmp(&a.perimeter));
    let mut kept: Vec<Quad> = Vec::with_capacity(quads.len());
    for q in quads.drain(..) {
        let Some(c) = q.diagonal_center() else { continue };
        let duplicate = kept.iter().any(|k| {
            k.diagonal_center().is_some_and(|kc| {
                (kc - c).norm() < 0.25 * q.mean_side() && k.perimeter < 2.0 * q.perimeter
            })
        });
        if !duplicate {
            kept.push(q);
        }
    }
    *quads = kept;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x0: f64, y0: f64, s: f64) -> Vec<Point2<f64>> {
        vec![
            Point2::new(x0, y0),
            Point2::new(x0 + s, y0),
            Point2::new(x0 + s, y0 + s),
            Point2::new(x0, y0 + s),
        ]
    }

    #[test]
    fn accepts_a_square_and_orders_it_clockwise_on_the_image() {
        let mut sq = square(10.0, 10.0, 40.0);
        sq.reverse();
        let q = quad_candidate(&sq, &sq, (100, 100), &DetectorConfig::default()).unwrap();
        assert!(signed_area(q.corners.iter().copied()) > 0.0);
        assert!((q.perimeter - 160.0).abs() < 1e-9);
        let c = q.diagonal_center().unwrap();
        assert!((c - Point2::new(30.0, 30.0)).norm() < 1e-12);
    }

    #[test]
    fn rejects_small_concave_border_touching_and_unfilled() {
        let cfg = DetectorConfig::default();
        let small = square(10.0, 10.0, 8.0);
        assert!(quad_candidate(&small, &small, (100, 100), &cfg).is_none());
        let border = square(0.0, 10.0, 40.0);
        assert!(quad_candidate(&border, &border, (100, 100), &cfg).is_none());
        let concave = vec![
            Point2::new(10.0, 10.0),
            Point2::new(50.0, 10.0),
            Point2::new(20.0, 20.0),
            Point2::new(10.0, 50.0),
        ];
        assert!(quad_candidate(&concave, &concave, (100, 100), &cfg).is_none());
        // A contour shaped like an L does not fill its bounding quad.
        let l_shape = vec![
            Point2::new(10.0, 10.0),
            Point2::new(20.0, 10.0),
            Point2::new(20.0, 40.0),
            Point2::new(50.0, 40.0),
            Point2::new(50.0, 50.0),
            Point2::new(10.0, 50.0),
        ];
        let quad = square(10.0, 10.0, 40.0);
        assert!(quad_candidate(&l_shape, &quad, (100, 100), &cfg).is_none());
    }

    #[test]
    fn dedup_keeps_the_outer_of_nested_quads() {
        let cfg = DetectorConfig::default();
        let outer = square(10.0, 10.0, 60.0);
        let inner = square(20.0, 20.0, 40.0);
        let far = square(100.0, 100.0, 40.0);
        let mut quads: Vec<Quad> = [inner, outer, far]
            .iter()
            .map(|p| quad_candidate(p, p, (200, 200), &cfg).unwrap())
            .collect();
        dedup_nested(&mut quads);
        assert_eq!(quads.len(), 2);
        assert!((quads[0].perimeter - 240.0).abs() < 1e-9);
    }

    #[test]
    fn line_intersection_and_convexity() {
        let p = line_intersection(
            Point2::new(0.0, 0.0),
            Point2::new(2.0, 2.0),
            Point2::new(0.0, 2.0),
            Point2::new(2.0, 0.0),
        )
        .unwrap();
        assert!((p - Point2::new(1.0, 1.0)).norm() < 1e-12);
        assert!(
            line_intersection(
                Point2::new(0.0, 0.0),
                Point2::new(1.0, 0.0),
                Point2::new(0.0, 1.0),
                Point2::new(1.0, 1.0)
            )
            .is_none()
        );
        let sq = square(0.0, 0.0, 1.0);
        assert!(is_convex(&[sq[0], sq[1], sq[2], sq[3]]));
        assert!(!is_convex(&[sq[0], sq[2], sq[1], sq[3]]));
    }
}
