//! Quad candidates (paper section 3.2): which simplified contours may be markers.
//!
//! A candidate is a convex four-vertex polygon of plausible size, away from the image border,
//! whose contour fills the polygon (area check) and is centred on it (centre check). The
//! vertices are returned clockwise on the image (y down), which is counter-clockwise seen
//! face-on for a marker whose face looks at the camera.

use microfid_codec::SIDE_CELLS;
use microfid_contour::{Point, is_convex, signed_area};
use nalgebra::Point2;

use crate::DetectorConfig;

/// An integer contour point as a subpixel point (pixel centres at integer coordinates).
#[inline]
pub fn to_f64(p: Point) -> Point2<f64> {
    Point2::new(f64::from(p.x), f64::from(p.y))
}

/// A quadrilateral that passed every geometric check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quad {
    /// Vertices in pixels, in the order that is counter-clockwise seen face-on (clockwise in
    /// the y-down image).
    pub corners: [Point2<f64>; 4],
    /// Perimeter of the quadrilateral, in pixels.
    pub perimeter: f64,
    /// The side `k` (from `corners[k]` to `corners[k + 1]`) that was not on the traced
    /// outline, for a candidate closed from three sides of an outline that a touching
    /// structure made non-quadrilateral ([`crate::outline::touching_quads`]); `None` for a
    /// traced quadrilateral.
    pub open_side: Option<u8>,
    /// For a candidate that may be the visible part of a marker an occluder hides
    /// ([`crate::occluded::extended_quads`]): how far (cells) the occluder reaches in from the
    /// open side, per column of cells along it (column 0 at corner `open_side`). The corners
    /// are then the traced ones, the perimeter the square's
    /// ([`crate::occluded::square_of`]). `None` for every other candidate.
    pub hidden_depths: Option<[f32; 6]>,
}

impl Quad {
    /// The open side and the depths an occluder hides along it, for a candidate that may be
    /// the visible part of a hidden marker ([`Quad::hidden_depths`]).
    pub fn occluded_side(&self) -> Option<(usize, [f32; 6])> {
        Some((usize::from(self.open_side?) % 4, self.hidden_depths?))
    }

    /// The same quad moved by `(dx, dy)` pixels.
    #[must_use]
    pub fn translated(&self, dx: f64, dy: f64) -> Self {
        Self {
            corners: self.corners.map(|c| Point2::new(c.x + dx, c.y + dy)),
            ..*self
        }
    }

    /// Mean side length in pixels.
    pub fn mean_side(&self) -> f64 {
        self.perimeter / 4.0
    }

    /// The mean cell size, pixels: the mean side over [`SIDE_CELLS`] (6).
    pub fn cell_px(&self) -> f64 {
        self.mean_side() / SIDE_CELLS
    }

    /// Shortest side length in pixels.
    pub fn min_side(&self) -> f64 {
        (0..4)
            .map(|i| (self.corners[(i + 1) % 4] - self.corners[i]).norm())
            .fold(f64::INFINITY, f64::min)
    }

    /// Intersection of the diagonals, the image of the centre for any projective view.
    pub fn diagonal_center(&self) -> Option<Point2<f64>> {
        line_intersection(
            self.corners[0],
            self.corners[2],
            self.corners[1],
            self.corners[3],
        )
    }
}

/// Centroid of the closed polygon's area, in pixels; `None` for a degenerate (zero-area)
/// polygon.
pub fn polygon_centroid(points: &[Point]) -> Option<Point2<f64>> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let p = to_f64(points[i]);
        let q = to_f64(points[(i + 1) % n]);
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

/// Width (pixels) of the band along the perimeter that the area check allows besides
/// [`DetectorConfig::max_area_mismatch`].
pub const AREA_BAND_PX: f64 = 0.5;

/// Applies the geometric checks of paper section 3.2 to a simplified contour.
///
/// `polygon` is the Douglas–Peucker simplification of `contour` (both closed, in pixels);
/// `image_size` is (width, height). Returns the quad with its vertices ordered clockwise on
/// the image, or `None` if any check fails.
pub fn quad_candidate(
    contour: &[Point],
    polygon: &[Point],
    image_size: (u32, u32),
    config: &DetectorConfig,
) -> Option<Quad> {
    if polygon.len() != 4 || !is_convex(polygon) {
        return None;
    }
    let mut corners = [0, 1, 2, 3].map(|i| to_f64(polygon[i]));
    // Clockwise on the y-down image: positive shoelace area.
    let quad_area = signed_area(polygon);
    if quad_area < 0.0 {
        corners.swap(1, 3);
    }
    let quad_area = quad_area.abs();

    let sides = [0, 1, 2, 3].map(|i| (corners[(i + 1) % 4] - corners[i]).norm());
    let perimeter: f64 = sides.iter().sum();
    let (w, h) = (f64::from(image_size.0), f64::from(image_size.1));
    if perimeter < 4.0 * config.min_side_px || perimeter > config.max_perimeter_rate * 2.0 * (w + h)
    {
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
    if corners
        .iter()
        .any(|c| c.x < m || c.y < m || c.x > w - 1.0 - m || c.y > h - 1.0 - m)
    {
        return None;
    }

    // Area check: the traced contour should fill its quadrilateral. Besides the relative
    // tolerance, a band of half a pixel along the perimeter: the quad's vertices are contour
    // points, inside corners that blur rounds, so small quads lose a share of their area that
    // does not depend on their size (14 px tilted markers differed by up to 21 %).
    let contour_area = signed_area(contour).abs();
    let tolerance = config.max_area_mismatch * quad_area + AREA_BAND_PX * perimeter;
    if quad_area <= 0.0 || (contour_area - quad_area).abs() > tolerance {
        return None;
    }

    // Centre check: the contour's centroid lies at the quad's centre. For a projective view the
    // centroid and the diagonal intersection differ slightly, hence a tolerance.
    let quad = Quad {
        corners,
        perimeter,
        open_side: None,
        hidden_depths: None,
    };
    let centre = quad.diagonal_center()?;
    let centroid = polygon_centroid(contour)?;
    if (centroid - centre).norm() > config.max_center_offset * quad.mean_side() {
        return None;
    }
    Some(quad)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x0: i32, y0: i32, s: i32) -> Vec<Point> {
        vec![
            Point::new(x0, y0),
            Point::new(x0 + s, y0),
            Point::new(x0 + s, y0 + s),
            Point::new(x0, y0 + s),
        ]
    }

    #[test]
    fn accepts_a_square_and_orders_it_clockwise_on_the_image() {
        let mut sq = square(10, 10, 40);
        sq.reverse();
        let q = quad_candidate(&sq, &sq, (100, 100), &DetectorConfig::default()).unwrap();
        let back: Vec<Point> = q
            .corners
            .iter()
            .map(|c| Point::new(c.x as i32, c.y as i32))
            .collect();
        assert!(signed_area(&back) > 0.0);
        assert!((q.perimeter - 160.0).abs() < 1e-9);
        let c = q.diagonal_center().unwrap();
        assert!((c - Point2::new(30.0, 30.0)).norm() < 1e-12);
    }

    #[test]
    fn rejects_small_concave_border_touching_and_unfilled() {
        let cfg = DetectorConfig::default();
        // Under the smallest side: a perimeter under 4 × `min_side_px`.
        let small = square(10, 10, cfg.min_side_px as i32 - 2);
        assert!(quad_candidate(&small, &small, (100, 100), &cfg).is_none());
        let border = square(0, 10, 40);
        assert!(quad_candidate(&border, &border, (100, 100), &cfg).is_none());
        let concave = vec![
            Point::new(10, 10),
            Point::new(50, 10),
            Point::new(20, 20),
            Point::new(10, 50),
        ];
        assert!(quad_candidate(&concave, &concave, (100, 100), &cfg).is_none());
        // A contour shaped like an L does not fill its bounding quad.
        let l_shape = vec![
            Point::new(10, 10),
            Point::new(20, 10),
            Point::new(20, 40),
            Point::new(50, 40),
            Point::new(50, 50),
            Point::new(10, 50),
        ];
        let quad = square(10, 10, 40);
        assert!(quad_candidate(&l_shape, &quad, (100, 100), &cfg).is_none());
    }

    #[test]
    fn line_intersection_of_diagonals_and_parallels() {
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
    }
}
