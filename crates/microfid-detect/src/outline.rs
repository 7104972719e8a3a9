//! Quad candidates from an outline that is not a quadrilateral.
//!
//! On a real die a gold trace or pad flush against a gold marker (or a trench along a dark
//! one) has the border's colour, so on the threshold mask it merges with the border and the
//! marker's outer contour is the outline of both. That outline still runs along three of
//! the marker's sides in a row: the structure sits on the fourth side (a trace narrower than
//! the side leaves the fourth side's two ends on the outline too, a pad wider than the marker
//! meets the outline at the fourth side's corners). [`touching_quads`] finds such runs of
//! three sides on a finely simplified outline and closes them into candidates whose side
//! from corner 2 to corner 3 ([`Quad::open_side`]) is the one the structure may hide.

use microfid_contour::{Point, approx_poly_dp_into, signed_area};
use nalgebra::{Point2, Vector2};

use crate::DetectorConfig;
use crate::quad::{Quad, line_intersection, to_f64};

/// Douglas–Peucker tolerance of the fine outline, pixels: blur rounds a marker's corners
/// over a pixel or two, noise roughens its sides by about a pixel.
const FINE_EPSILON_PX: f64 = 1.5;
/// Outlines with more vertices than this after simplification are textures, not a marker
/// with a structure on it, and are not searched.
const MAX_VERTICES: usize = 40;
/// Vertices at which the outline turns by less than this (radians, about 14°) are dropped:
/// noise and texture split a straight side into nearly collinear pieces.
const MERGE_TURN_RAD: f64 = 0.25;
/// Sides meet at 35°–145° (a square seen at 60° tilt and turned 45° in the image has
/// 53° and 127°).
const MIN_CORNER_SIN: f64 = 0.57;
/// A short piece between two sides (a corner that blur rounded into a bevel) may be up to
/// this share of the middle side.
const MAX_BEVEL_SHARE: f64 = 0.3;
/// Each of the two outer sides is 0.4–2.5 times the middle one (tilt foreshortens one pair),
/// and …
const SIDE_RATIO: (f64, f64) = (0.4, 2.5);
/// … the longer of the two outer sides is cut to this many times the shorter (they are
/// opposite sides of the marker; a trace's edge can continue one of them).
const MAX_OPPOSITE_RATIO: f64 = 1.1;

/// The candidates of one outer contour that did not simplify to a quadrilateral: every run
/// of three long sides turning the same way, closed at the ends of the outer two, that
/// passes the size and border checks of [`crate::quad::quad_candidate`] and lies inside the
/// outline (the outline's area is at least the quad's, within `max_area_mismatch`). `poly`
/// is scratch space. Corners are clockwise on the image; side 2 → 3 is open. With
/// `concave_only` (for an outline that already gave a quad), only an outline with a concave
/// vertex is searched: a free marker's is convex.
pub fn touching_quads(
    contour: &[Point],
    image_size: (u32, u32),
    config: &DetectorConfig,
    concave_only: bool,
    poly: &mut Vec<Point>,
) -> Vec<Quad> {
    outline_quads(contour, image_size, config, concave_only, false, poly).touching
}

/// What [`outline_quads`] finds on one outline.
#[derive(Debug, Default)]
pub struct OutlineQuads {
    /// Runs of three sides turning the outline's way: a marker of the outline's colour with a
    /// structure of that colour on its open side ([`touching_quads`]).
    pub touching: Vec<Quad>,
    /// Runs turning against it: a marker of the other colour in a pocket of the outline, the
    /// structure on its open side joining it to the ground around the outline (a dark marker
    /// on a gold pad with a trench from it across the pad's edge: the pad's outline runs
    /// round three of the marker's sides).
    pub pockets: Vec<Quad>,
}

/// The runs of three long sides of `contour` (see [`touching_quads`]) closed into candidates,
/// and with `pockets` those that turn against the outline ([`OutlineQuads::pockets`]; an
/// outline without a concave vertex has none). Pocket candidates lie outside the outline,
/// so only the size and border checks apply to them.
pub fn outline_quads(
    contour: &[Point],
    image_size: (u32, u32),
    config: &DetectorConfig,
    concave_only: bool,
    pockets: bool,
    poly: &mut Vec<Point>,
) -> OutlineQuads {
    let mut out = OutlineQuads::default();
    if approx_poly_dp_into(contour, FINE_EPSILON_PX, true, poly).is_err()
        || poly.len() < 5
        || poly.len() > MAX_VERTICES
    {
        return out;
    }
    let vertices = merge_collinear(poly);
    if vertices.len() < 4 {
        return out;
    }
    // Turning direction of a convex corner: the sign of the outline's area.
    let area = signed_area(contour);
    let (orientation, contour_area) = (area.signum(), area.abs());
    let concave = has_concave_vertex(&vertices, orientation);
    if !concave_only || concave {
        out.touching = runs(
            &vertices,
            orientation,
            Some(contour_area),
            image_size,
            config,
        );
    }
    if pockets && concave {
        out.pockets = runs(&vertices, -orientation, None, image_size, config);
        out.pockets.retain(|q| q.cell_px() >= POCKET_MIN_CELL_PX);
    }
    out
}

/// The runs of three long sides of the closed polygon `vertices` turning the way of
/// `orientation` (the sign of a convex turn), closed by [`close_run`], that pass
/// [`plausible`] (against the outline's area when given).
fn runs(
    vertices: &[Point2<f64>],
    orientation: f64,
    contour_area: Option<f64>,
    image_size: (u32, u32),
    config: &DetectorConfig,
) -> Vec<Quad> {
    let n = vertices.len();
    let mut quads = Vec::new();
    let long = 0.8 * min_side_px(config);
    let side = |i: usize| (vertices[i % n], vertices[(i + 1) % n]);
    let len = |i: usize| {
        let (a, b) = side(i);
        (b - a).norm()
    };
    for b in 0..n {
        let lb = len(b);
        if lb < long {
            continue;
        }
        // The neighbouring long sides, past at most one bevel.
        let before = [n - 1, n - 2].map(|k| (b + k) % n);
        let after = [1, 2].map(|k| (b + k) % n);
        let (Some(a), Some(c)) = (
            neighbour_side(before, lb, long, &len),
            neighbour_side(after, lb, long, &len),
        ) else {
            continue;
        };
        if a == c {
            continue;
        }
        if let Some(q) = close_run(side(a), side(b), side(c), orientation)
            && plausible(&q, contour_area, image_size, config)
        {
            quads.push(q);
        }
    }
    quads
}

/// The side next to a middle side of length `lb` (`[near, far]`: the adjacent side and the
/// one past it): the adjacent one if it is long and 0.4–2.5 times `lb`, else the one past it
/// if it is and the adjacent one is a short bevel.
fn neighbour_side(
    [near, far]: [usize; 2],
    lb: f64,
    long: f64,
    len: &impl Fn(usize) -> f64,
) -> Option<usize> {
    let ok = |s: usize| {
        let l = len(s);
        l >= long && (SIDE_RATIO.0 * lb..=SIDE_RATIO.1 * lb).contains(&l)
    };
    if ok(near) {
        return Some(near);
    }
    (len(near) <= MAX_BEVEL_SHARE * lb && ok(far)).then_some(far)
}

/// The quad of three consecutive sides `a`, `b`, `c` (each from its first to its second
/// point along the outline): corners `a ∩ b` and `b ∩ c`, and the far ends of `a` and `c`,
/// the longer cut to [`MAX_OPPOSITE_RATIO`] times the shorter. `None` unless both corners
/// turn the outline's way at 35°–145°. Returned clockwise on the image with the open side
/// (between the far ends) from corner 2 to corner 3.
fn close_run(
    a: (Point2<f64>, Point2<f64>),
    b: (Point2<f64>, Point2<f64>),
    c: (Point2<f64>, Point2<f64>),
    orientation: f64,
) -> Option<Quad> {
    let turn = |u: Vector2<f64>, v: Vector2<f64>| {
        let s = (u.x * v.y - u.y * v.x) / (u.norm() * v.norm());
        s * orientation >= MIN_CORNER_SIN
    };
    let (da, db, dc) = (a.1 - a.0, b.1 - b.0, c.1 - c.0);
    if !turn(da, db) || !turn(db, dc) {
        return None;
    }
    let ab = line_intersection(a.0, a.1, b.0, b.1)?;
    let bc = line_intersection(b.0, b.1, c.0, c.1)?;
    let (la, lc) = ((ab - a.0).norm(), (c.1 - bc).norm());
    let keep = la.min(lc) * MAX_OPPOSITE_RATIO;
    let start = ab + (a.0 - ab) * (keep.min(la) / la.max(1e-9));
    let end = bc + (c.1 - bc) * (keep.min(lc) / lc.max(1e-9));
    // Along the outline: start → ab → bc → end; clockwise on the image means a positive
    // shoelace area, which is the outline's own orientation when it is positive.
    let corners = if orientation > 0.0 {
        [start, ab, bc, end]
    } else {
        [bc, ab, start, end]
    };
    let perimeter = (0..4)
        .map(|i| (corners[(i + 1) % 4] - corners[i]).norm())
        .sum();
    Some(Quad {
        corners,
        perimeter,
        open_side: Some(2),
        hidden_depths: None,
    })
}

/// Smallest cell (pixels; 30 px markers) of a pocket candidate ([`OutlineQuads::pockets`]):
/// smaller ones decoded through the plain cell reading with corners 1–4 px off on the MEMS-die
/// frames (`examples/die_frames.rs`), the pocket's closing sides cut at the wrong length.
pub const POCKET_MIN_CELL_PX: f64 = 5.0;

/// Smallest marker side (pixels) searched for an open side, whatever
/// `DetectorConfig::min_side_px` says: an open-side candidate is read only with cells of at
/// least 5 px, and runs of sides shorter than this are mostly texture.
pub const TOUCHING_MIN_SIDE_PX: f64 = 12.0;

/// The side under which no open-side candidate is made: `min_side_px`, at least
/// [`TOUCHING_MIN_SIDE_PX`].
fn min_side_px(config: &DetectorConfig) -> f64 {
    config.min_side_px.max(TOUCHING_MIN_SIDE_PX)
}

/// The size and border checks of a traced quad, and that the quad fits inside an outline of
/// area `contour_area` (when given).
fn plausible(
    q: &Quad,
    contour_area: Option<f64>,
    image_size: (u32, u32),
    config: &DetectorConfig,
) -> bool {
    let (w, h) = (f64::from(image_size.0), f64::from(image_size.1));
    let min_side = min_side_px(config);
    if q.perimeter < 4.0 * min_side
        || q.perimeter > config.max_perimeter_rate * 2.0 * (w + h)
        || q.min_side() < 0.5 * min_side
    {
        return false;
    }
    let m = config.min_border_distance_px;
    if q.corners
        .iter()
        .any(|c| c.x < m || c.y < m || c.x > w - 1.0 - m || c.y > h - 1.0 - m)
    {
        return false;
    }
    let area = shoelace(&q.corners);
    area > 0.0 && contour_area.is_none_or(|a| a >= (1.0 - config.max_area_mismatch) * area)
}

/// Twice-halved shoelace area of a polygon (positive when clockwise on the y-down image).
fn shoelace(p: &[Point2<f64>; 4]) -> f64 {
    0.5 * (0..4)
        .map(|i| {
            let (a, b) = (p[i], p[(i + 1) % 4]);
            a.x * b.y - a.y * b.x
        })
        .sum::<f64>()
}

/// Whether the closed polygon turns against `orientation` (the sign of its area) at a vertex
/// by more than [`MERGE_TURN_RAD`].
fn has_concave_vertex(v: &[Point2<f64>], orientation: f64) -> bool {
    let n = v.len();
    (0..n).any(|i| {
        let (p, q, r) = (v[(i + n - 1) % n], v[i], v[(i + 1) % n]);
        let (u, w) = (q - p, r - q);
        let turn = (u.x * w.y - u.y * w.x).atan2(u.dot(&w));
        turn * orientation < -MERGE_TURN_RAD
    })
}

/// The polygon's vertices without those where it turns by less than [`MERGE_TURN_RAD`],
/// repeated until none is left (a side split into nearly collinear pieces becomes one).
fn merge_collinear(poly: &[Point]) -> Vec<Point2<f64>> {
    let mut v: Vec<Point2<f64>> = poly.iter().map(|&p| to_f64(p)).collect();
    loop {
        let n = v.len();
        if n < 4 {
            return v;
        }
        let flat = (0..n).find(|&i| {
            let (p, q, r) = (v[(i + n - 1) % n], v[i], v[(i + 1) % n]);
            let (u, w) = (q - p, r - q);
            let angle = (u.x * w.y - u.y * w.x).atan2(u.dot(&w)).abs();
            angle < MERGE_TURN_RAD
        });
        match flat {
            Some(i) => {
                v.remove(i);
            }
            None => return v,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pixel outline of a union of axis-aligned rectangles: its boundary points, in order,
    /// as the contour tracer would give them (every boundary pixel of the filled region).
    fn outline_of(rects: &[(i32, i32, i32, i32)]) -> Vec<Point> {
        let inside = |x: i32, y: i32| {
            rects
                .iter()
                .any(|&(x0, y0, x1, y1)| x >= x0 && x <= x1 && y >= y0 && y <= y1)
        };
        let mut mask = image::GrayImage::new(200, 200);
        for (x, y, p) in mask.enumerate_pixels_mut() {
            if inside(x as i32, y as i32) {
                p.0[0] = 255;
            }
        }
        let mut tracer = microfid_contour::ContourTracer::new();
        let contours = tracer
            .trace(
                &mask,
                microfid_contour::RetrievalMode::External,
                microfid_contour::ApproxMethod::None,
            )
            .unwrap();
        assert_eq!(contours.len(), 1);
        contours[0].points.clone()
    }

    /// The touching candidates of the outline of `rects` in a 200 × 200 frame.
    fn candidates_of(rects: &[(i32, i32, i32, i32)]) -> Vec<Quad> {
        let contour = outline_of(rects);
        let config = DetectorConfig::default();
        touching_quads(&contour, (200, 200), &config, false, &mut Vec::new())
    }

    fn has_square(quads: &[Quad], corners: [(f64, f64); 4], tol: f64) -> bool {
        quads.iter().any(|q| {
            corners.iter().all(|&(x, y)| {
                q.corners
                    .iter()
                    .any(|c| (c - Point2::new(x, y)).norm() <= tol)
            })
        })
    }

    #[test]
    fn a_square_with_a_trace_on_one_side_gives_the_square() {
        // A 60 px square with a 16 px wide trace leaving its right side.
        let quads = candidates_of(&[(50, 50, 109, 109), (110, 70, 160, 85)]);
        let square = [(50.0, 50.0), (109.0, 50.0), (109.0, 109.0), (50.0, 109.0)];
        assert!(has_square(&quads, square, 2.0), "{quads:?}");
        assert!(quads.iter().all(|q| q.open_side == Some(2)));
        assert!(quads.iter().all(|q| shoelace(&q.corners) > 0.0));
    }

    #[test]
    fn a_square_against_a_wider_pad_gives_the_square() {
        let quads = candidates_of(&[(60, 40, 109, 89), (40, 90, 130, 140)]);
        let square = [(60.0, 40.0), (109.0, 40.0), (109.0, 89.0), (60.0, 89.0)];
        assert!(has_square(&quads, square, 2.5), "{quads:?}");
    }

    #[test]
    fn a_pad_with_a_trench_from_a_pocket_gives_the_pocket_as_the_other_printing() {
        // A 140 px pad round a 60 px pocket (the dark marker), a 20 px trench from the
        // pocket's right side across the pad's edge.
        let pad = [
            (30, 30, 69, 169),
            (70, 30, 169, 69),
            (70, 130, 169, 169),
            (130, 70, 169, 89),
            (130, 110, 169, 129),
        ];
        let contour = outline_of(&pad);
        let config = DetectorConfig::default();
        let found = outline_quads(&contour, (200, 200), &config, false, true, &mut Vec::new());
        let pocket = [(69.5, 69.5), (129.5, 69.5), (129.5, 129.5), (69.5, 129.5)];
        assert!(
            has_square(&found.pockets, pocket, 2.5),
            "{:?}",
            found.pockets
        );
        assert!(found.pockets.iter().all(|q| q.open_side == Some(2)));
        assert!(found.pockets.iter().all(|q| shoelace(&q.corners) > 0.0));
        // Not asked for, none; and a square with a trace on it has none.
        let without = outline_quads(&contour, (200, 200), &config, false, false, &mut Vec::new());
        assert!(without.pockets.is_empty());
        let square = outline_of(&[(40, 40, 150, 150), (151, 80, 180, 100)]);
        let plain = outline_quads(&square, (200, 200), &config, false, true, &mut Vec::new());
        assert!(plain.pockets.is_empty(), "{:?}", plain.pockets);
    }

    #[test]
    fn a_plain_square_or_a_thin_line_gives_nothing_odd() {
        // A long thin bar: no run of three long sides of comparable length.
        assert!(candidates_of(&[(20, 90, 180, 96)]).is_empty());
        // A plain square simplifies to four vertices: not searched.
        assert!(candidates_of(&[(50, 50, 100, 100)]).is_empty());
    }
}
