//! Douglas–Peucker polygon simplification with `cv::approxPolyDP` semantics.
//!
//! OpenCV's variant differs from the textbook open-curve algorithm (and from
//! `imageproc::geometry::approximate_polygon_dp`) in three ways that matter for closed
//! contours, and all three are reproduced here:
//!
//! 1. **Initial split of a closed curve.** A closed contour has no natural end points, so
//!    OpenCV first looks for a far-apart pair: starting at point 0 it finds the point farthest
//!    from it, then the point farthest from that one, then once more (three passes), and splits
//!    the contour into the two arcs between the last start point `B` and its farthest point `C`.
//!    A textbook implementation run on the point list as an open curve keeps the arbitrary
//!    start pixel as a vertex, so a traced square comes out with five vertices instead of four.
//! 2. **Distance to the chord line**, not to the segment: a point's deviation is its
//!    perpendicular distance to the infinite line through the arc's end points, and an arc is
//!    kept when `max_distance² <= epsilon² · chord²`. Arcs are processed with an explicit
//!    stack, first arc first, so the output starts at `B` and runs in input order.
//! 3. **Clean-up pass.** Afterwards, a vertex is dropped when it lies within
//!    `epsilon / sqrt(2)` of the line through its neighbours, lies between them (non-negative
//!    successive inner product) and the neighbours' chord is neither horizontal nor vertical.
//!    The pass works in place with wrap-around, so the output can be rotated with respect to
//!    the input order.
//!
//! Open curves whose first and last points coincide are treated as closed (one search pass),
//! as in OpenCV.

use crate::{ContourError, Point};

/// Validates epsilon like OpenCV (`epsilon < 0 || !(epsilon < 1e30)` is an error).
fn check_epsilon(epsilon: f64) -> Result<(), ContourError> {
    if !(0.0..1e30).contains(&epsilon) {
        return Err(ContourError::InvalidEpsilon(epsilon));
    }
    Ok(())
}

/// Simplifies a polyline or polygon with the Douglas–Peucker algorithm, exactly as
/// `cv2.approxPolyDP(points, epsilon, closed)` does for integer points (see the module
/// documentation for OpenCV's closed-curve behaviour, which this reproduces).
///
/// `epsilon` is the maximum distance in pixels between the input and the approximation.
/// The result consists of input points (for `closed`, a cyclic rotation of a subsequence of the
/// input). An empty input gives an empty output.
///
/// ```
/// use microfid_contour::{approx_poly_dp, Point};
/// // The border of a 5 x 5 square, as traced (counter-clockwise, starting top-left).
/// let mut square = Vec::new();
/// for y in 0..4 { square.push(Point::new(0, y)); }
/// for x in 0..4 { square.push(Point::new(x, 4)); }
/// for y in (1..=4).rev() { square.push(Point::new(4, y)); }
/// for x in (1..=4).rev() { square.push(Point::new(x, 0)); }
/// let quad = approx_poly_dp(&square, 1.0, true).unwrap();
/// assert_eq!(quad.len(), 4);
/// ```
///
/// # Errors
/// [`ContourError::InvalidEpsilon`] if `epsilon` is negative, NaN or `>= 1e30`.
pub fn approx_poly_dp(
    points: &[Point],
    epsilon: f64,
    closed: bool,
) -> Result<Vec<Point>, ContourError> {
    let mut out = Vec::new();
    approx_poly_dp_into(points, epsilon, closed, &mut out)?;
    Ok(out)
}

/// As [`approx_poly_dp`], writing into `out` (cleared first) so a caller can reuse the buffer.
///
/// # Errors
/// [`ContourError::InvalidEpsilon`] if `epsilon` is negative, NaN or `>= 1e30`.
pub fn approx_poly_dp_into(
    points: &[Point],
    epsilon: f64,
    closed: bool,
    out: &mut Vec<Point>,
) -> Result<(), ContourError> {
    check_epsilon(epsilon)?;
    let kept = dp_indices(
        points.len(),
        |i| (f64::from(points[i].x), f64::from(points[i].y)),
        epsilon,
        closed,
    );
    out.clear();
    out.extend(kept.iter().map(|&i| points[i]));
    Ok(())
}

/// Douglas–Peucker for floating-point points (`[x, y]` in pixels) with the same algorithm as
/// [`approx_poly_dp`], computed in `f64` (OpenCV's `Point2f` path computes in `f32`, so
/// results can differ from OpenCV's on ties at the 1e-7 level).
///
/// # Errors
/// [`ContourError::InvalidEpsilon`] for an invalid `epsilon`, [`ContourError::NonFinitePoint`]
/// if a coordinate is NaN or infinite.
pub fn approx_poly_dp_f64(
    points: &[[f64; 2]],
    epsilon: f64,
    closed: bool,
) -> Result<Vec<[f64; 2]>, ContourError> {
    check_epsilon(epsilon)?;
    if let Some(index) = points
        .iter()
        .position(|p| !p[0].is_finite() || !p[1].is_finite())
    {
        return Err(ContourError::NonFinitePoint { index });
    }
    let kept = dp_indices(
        points.len(),
        |i| (points[i][0], points[i][1]),
        epsilon,
        closed,
    );
    Ok(kept.iter().map(|&i| points[i]).collect())
}

/// The core of OpenCV's `approxPolyDP_`, on indices: returns the indices of the kept points
/// in output order. `xy(i)` gives the coordinates of point `i` (`i < n`).
///
/// Hot loop (every traced contour of every frame): kept in one function, in the shape of
/// OpenCV's, so the two can be compared line by line.
fn dp_indices(
    n: usize,
    xy: impl Fn(usize) -> (f64, f64),
    epsilon: f64,
    closed0: bool,
) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let eps2 = epsilon * epsilon;
    let next = |i: usize| if i + 1 >= n { 0 } else { i + 1 };
    // Slices are (start, end) index pairs, walked forwards with wrap-around.
    let mut stack: Vec<(usize, usize)> = Vec::new();
    let mut dst: Vec<usize> = Vec::with_capacity(n);
    let mut closed = closed0;
    let mut init_iters = 3;

    if !closed {
        let (fx, fy) = xy(0);
        let (lx, ly) = xy(n - 1);
        if fx != lx || fy != ly {
            stack.push((0, n - 1));
        } else {
            closed = true;
            init_iters = 1;
        }
    }

    if closed {
        // 1. Approximately the two farthest points: repeatedly the farthest from the last one.
        let mut far_offset = 0usize;
        let mut pos = 0usize;
        let mut le_eps = false;
        for _ in 0..init_iters {
            pos = (pos + far_offset) % n;
            let (sx, sy) = xy(pos);
            let mut max_dist = 0.0;
            let mut p = next(pos);
            for j in 1..n {
                let (x, y) = xy(p);
                p = next(p);
                let (dx, dy) = (x - sx, y - sy);
                let dist = dx * dx + dy * dy;
                if dist > max_dist {
                    max_dist = dist;
                    far_offset = j;
                }
            }
            le_eps = max_dist <= eps2;
        }
        // 2. Initialise the stack with the two arcs B → C and C → B.
        if le_eps {
            dst.push(pos);
        } else {
            let b = pos % n;
            let c = (far_offset + b) % n;
            stack.push((c, b));
            stack.push((b, c));
        }
    }

    // 3. Recursive splitting.
    while let Some((start, end)) = stack.pop() {
        let (ex, ey) = xy(end);
        let (sx, sy) = xy(start);
        let mut pos = next(start);
        if pos != end {
            let (dx, dy) = (ex - sx, ey - sy);
            let mut max_dist = 0.0;
            let mut split = start;
            while pos != end {
                let (x, y) = xy(pos);
                let dist = ((y - sy) * dx - (x - sx) * dy).abs();
                if dist > max_dist {
                    max_dist = dist;
                    split = pos;
                }
                pos = next(pos);
            }
            if max_dist * max_dist <= eps2 * (dx * dx + dy * dy) {
                dst.push(start);
            } else {
                stack.push((split, end));
                stack.push((start, split));
            }
        } else {
            dst.push(start);
        }
    }

    if !closed {
        dst.push(n - 1);
    }

    // 4. Clean-up: drop vertices on (almost) straight lines, in place with wrap-around.
    let closed = closed0;
    let count = dst.len();
    let mut new_count = count;
    let wrap = |i: usize| if i + 1 >= count { 0 } else { i + 1 };
    let mut pos = if closed { count - 1 } else { 0 };
    let mut start_pt = dst[pos];
    pos = wrap(pos);
    let mut wpos = pos;
    let mut pt = dst[pos];
    pos = wrap(pos);
    let skip = usize::from(!closed);
    let mut i = skip;
    while i < count - skip && new_count > 2 {
        let end_pt = dst[pos];
        pos = wrap(pos);
        let (sx, sy) = xy(start_pt);
        let (px, py) = xy(pt);
        let (ex, ey) = xy(end_pt);
        let (dx, dy) = (ex - sx, ey - sy);
        let dist = ((px - sx) * dy - (py - sy) * dx).abs();
        let inner = (px - sx) * (ex - px) + (py - sy) * (ey - py);
        if dist * dist <= 0.5 * eps2 * (dx * dx + dy * dy) && dx != 0.0 && dy != 0.0 && inner >= 0.0
        {
            new_count -= 1;
            dst[wpos] = end_pt;
            start_pt = end_pt;
            wpos = wrap(wpos);
            pt = dst[pos];
            pos = wrap(pos);
            i += 2;
            continue;
        }
        dst[wpos] = pt;
        start_pt = pt;
        wpos = wrap(wpos);
        pt = end_pt;
        i += 1;
    }
    if !closed {
        dst[wpos] = pt;
    }
    dst.truncate(new_count);
    dst
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_epsilon_is_rejected() {
        let pts = [Point::new(0, 0), Point::new(1, 1)];
        for eps in [-1.0, f64::NAN, f64::INFINITY, 1e30] {
            assert!(matches!(
                approx_poly_dp(&pts, eps, true),
                Err(ContourError::InvalidEpsilon(_))
            ));
        }
        assert!(approx_poly_dp(&pts, 0.0, true).is_ok());
    }

    #[test]
    fn non_finite_points_are_rejected() {
        let pts = [[0.0, 0.0], [f64::NAN, 1.0]];
        assert_eq!(
            approx_poly_dp_f64(&pts, 1.0, false),
            Err(ContourError::NonFinitePoint { index: 1 })
        );
    }

    #[test]
    fn empty_and_single_point() {
        assert!(approx_poly_dp(&[], 1.0, true).unwrap().is_empty());
        let one = [Point::new(3, 4)];
        assert_eq!(approx_poly_dp(&one, 1.0, true).unwrap(), one);
        assert_eq!(approx_poly_dp(&one, 1.0, false).unwrap(), one);
    }

    #[test]
    fn open_polyline_keeps_end_points() {
        let pts: Vec<Point> = (0..10).map(|x| Point::new(x, 0)).collect();
        assert_eq!(
            approx_poly_dp(&pts, 0.5, false).unwrap(),
            [Point::new(0, 0), Point::new(9, 0)]
        );
    }

    #[test]
    fn float_variant_matches_integer_variant_on_integer_input() {
        let pts: Vec<Point> = (0..40)
            .map(|i| {
                let a = f64::from(i) * std::f64::consts::TAU / 40.0;
                Point::new(
                    (20.0 * a.cos()).round() as i32,
                    (12.0 * a.sin()).round() as i32,
                )
            })
            .collect();
        let f: Vec<[f64; 2]> = pts
            .iter()
            .map(|p| [f64::from(p.x), f64::from(p.y)])
            .collect();
        for eps in [0.5, 1.0, 2.5] {
            let a = approx_poly_dp(&pts, eps, true).unwrap();
            let b = approx_poly_dp_f64(&f, eps, true).unwrap();
            let b: Vec<Point> = b
                .iter()
                .map(|p| Point::new(p[0] as i32, p[1] as i32))
                .collect();
            assert_eq!(a, b);
        }
    }
}
