//! Markers partly hidden by an occluder: a probe tip or a gripper jaw out of focus above the die.
//!
//! Under bright-field light an occluder is dark, darker than the silicon, so on the threshold
//! mask of a gold marker it joins the ground, and so do the marker's D cells next to it. What is
//! left of a marker with a jaw over one side is traced as a rectangle, or (where D cells joined
//! the jaw) closed from its three other sides ([`crate::outline::touching_quads`]); either
//! candidate reads as nothing through its corners. [`extended_quads`] turns it back into the
//! square it was cut from: the side the jaw covers is moved out along its two neighbours until
//! they are as long as the side opposite it ([`squared_up`]), and the cells under the jaw, found
//! by profiles across its edge ([`occluder_depth`]), are unknown ([`known_cells`]). The reading
//! treats them as erasures (`microfid_codec::decode_with_erasures`): the marker is reported only
//! when the visible cells fit no other, and its two corners on the hidden side are extrapolated,
//! not fitted. A jaw over a corner that leaves no side whole, and any occluder over a dark
//! marker (it joins the marker's own mask), are not handled.

use image::GrayImage;
use microfid_codec::{GRID_SIZE, ImageCells};
use microfid_pose::apply_homography;
use microfid_subpix::bilinear;
use nalgebra::{Matrix3, Point2};

use crate::cells::{
    CellMeans, GRID_SIZES, INNER_FRACTION, cell_homography, grid_fit_errors_visible,
};
use crate::quad::Quad;

/// Smallest cell (pixels; 30 px markers) of a square tried for a hidden marker: from there the
/// detector checks that the visible part is a 6 × 6 grid and not a 5 × 5, 7 × 7 or 8 × 8 one
/// (an 8 × 8 lookalike grid of 23 px beside a dark structure was read as a hidden marker
/// without it, `examples/die_frames.rs` frame 5).
pub const MIN_CELL_PX: f64 = 5.0;
/// Most squares tried per frame (a frame of rectangles has thousands of candidates).
pub const MAX_HYPOTHESES: usize = 64;

/// A side is taken for cut by an occluder when both of its neighbouring sides are this share
/// of the side opposite it or more (the occluder hides at most 40 % of the square) …
const MIN_VISIBLE_SHARE: f64 = 0.6;
/// … and this share or less (an occluder over the outer 9 % of a cell of a 40 px marker).
/// Squares seen tilted pass it too; [`occluder_depth`] then finds ground, not an occluder,
/// under the moved side.
const MAX_VISIBLE_SHARE: f64 = 0.985;
/// The two neighbouring sides agree to this share of the opposite side (a jaw's edge runs
/// along the side it covers; a candidate closed from three sides has them within 10 %) …
const MAX_SHARE_DIFFERENCE: f64 = 0.12;
/// … and the cut side is as long as the opposite one within this share.
const MAX_LENGTH_MISMATCH: f64 = 0.12;
/// How far below the ground level the occluder must lie, as a share of the span from it to
/// the border's level ([`occluder_depth`]). A rendered jaw lies at about a third of it.
const MIN_OCCLUDER_STEP: f64 = 0.2;
/// Profile step across the occluder's edge, cells.
const DEPTH_STEP_CELLS: f64 = 0.05;
/// Deepest occluder searched, cells (40 % of the square).
const MAX_DEPTH_CELLS: f64 = 2.4;
/// Columns the occluder must cover for a hypothesis (a jaw over one side covers all six).
const MIN_COVERED_COLUMNS: usize = 3;
/// A cell counts as unknown before decoding ([`known_cells`]) when the occluder reaches this far
/// into it (cells): the cell reading averages the central 60 % of each cell, and the
/// extrapolated side is uncertain by a few hundredths of a cell.
const HIDDEN_CELL_MARGIN: f64 = 0.15;
/// What a cell's visible part keeps clear of the occluder's edge, cells (blur).
const EDGE_MARGIN_CELLS: f64 = 0.15;
/// The least depth (cells) of a cell's central part an occluder must leave for the cell to be
/// read ([`visible_cells`]).
const MIN_VISIBLE_BAND_CELLS: f64 = 0.2;
/// The neighbours' lengths [`fit_hidden_side`] tries, as shares of the affine guess: from,
/// to, steps (0.5 % apart).
const PITCH_SEARCH: (f64, f64, usize) = (0.94, 1.06, 24);
/// Samples per axis over a cell's visible part.
const VISIBLE_SAMPLES: usize = 4;

/// The squares that `quad` (a candidate that read as nothing) may be the visible part of: for
/// each side whose two neighbours are 60–95 % of the side opposite it (and agree within
/// 12 %), where an occluder darker than the ground lies along it ([`occluder_depth`]), `quad`
/// with that side as [`Quad::open_side`] and the occluder's depths as [`Quad::hidden_depths`].
/// The corners stay the traced ones; [`square_of`] gives the square, whose perimeter the quad
/// carries. A traced rectangle gives up to two (the occluder on either end); a candidate closed
/// from three sides of an outline one at most, on its open side.
pub fn extended_quads(image: &GrayImage, quad: &Quad) -> Vec<Quad> {
    let c = quad.corners;
    let mut out = Vec::new();
    for k in 0..4 {
        if quad.open_side.is_some_and(|o| usize::from(o) != k) {
            continue;
        }
        // Side k runs p → q; its neighbours run a → p and q → b; the opposite side b → a.
        let (p, q) = (c[k], c[(k + 1) % 4]);
        let (a, b) = (c[(k + 3) % 4], c[(k + 2) % 4]);
        let opposite = (b - a).norm();
        let (la, lb) = ((p - a).norm(), (q - b).norm());
        if opposite <= 0.0 || la <= 0.0 || lb <= 0.0 {
            continue;
        }
        let (ra, rb) = (la / opposite, lb / opposite);
        let shares_fit = [ra, rb]
            .iter()
            .all(|r| (MIN_VISIBLE_SHARE..=MAX_VISIBLE_SHARE).contains(r));
        if !shares_fit
            || (ra - rb).abs() > MAX_SHARE_DIFFERENCE
            || ((q - p).norm() / opposite - 1.0).abs() > MAX_LENGTH_MISMATCH
        {
            continue;
        }
        let square = squared_up(&c, k);
        let Some(depths) = occluder_depth(image, &square, k) else {
            continue;
        };
        let perimeter = (0..4)
            .map(|i| (square[(i + 1) % 4] - square[i]).norm())
            .sum();
        out.push(Quad {
            corners: c,
            perimeter,
            open_side: Some(k as u8),
            hidden_depths: Some(depths),
        });
    }
    out
}

/// The side `k` of a decoded marker's `corners` (clockwise on the image) that an occluder
/// cuts, for a marker read whole from what the occluder left of it: a thin occluder (part of
/// the border ring) leaves a rectangle that still decodes, its cells squeezed, with the corners
/// of side `k` on the occluder's edge. Found as [`extended_quads`] finds it on a failed
/// candidate (one side only: an occluder on two sides is not told from a tilt); the square is
/// then [`squared_up`] on side `k`.
pub fn squeezed_side(image: &GrayImage, corners: &[Point2<f64>; 4]) -> Option<usize> {
    let quad = Quad {
        corners: *corners,
        perimeter: 0.0,
        open_side: None,
        hidden_depths: None,
    };
    match extended_quads(image, &quad).as_slice() {
        [one] => one.open_side.map(usize::from),
        _ => None,
    }
}

/// Candidate-frame cell coordinates `(u, v)` (0..=6, as for [`crate::cells::sample_cells`]) as
/// `(along, depth)` from side `k`: `depth` cells in from the side, `along` cells along it from
/// corner `k`. Side 0 is `v = 0`, side 1 `u = 6`, side 2 `v = 6`, side 3 `u = 0`.
pub fn along_and_depth(k: usize, u: f64, v: f64) -> (f64, f64) {
    let six = GRID_SIZE as f64;
    match k % 4 {
        0 => (u, v),
        1 => (v, six - u),
        2 => (six - u, six - v),
        _ => (six - v, u),
    }
}

/// The inverse of [`along_and_depth`].
fn cell_coordinates(k: usize, along: f64, depth: f64) -> (f64, f64) {
    let six = GRID_SIZE as f64;
    match k % 4 {
        0 => (along, depth),
        1 => (six - depth, along),
        2 => (six - along, six - depth),
        _ => (depth, six - along),
    }
}

/// How deep (cells) an occluder darker than the ground reaches into `square` (clockwise on the
/// image) from its side `k`, in each of the six columns of cells along the side (from corner
/// `k`), for a bright marker on a darker ground; `None` when fewer than
/// `MIN_COVERED_COLUMNS` columns start under an occluder or one of them does not leave it
/// within `MAX_DEPTH_CELLS`.
///
/// One profile runs down the middle of each column from the side inwards. The ground's level is
/// the mean half a cell outside the opposite side, the border's the middle of the opposite
/// border row. A column starts under an occluder when its first sample lies below the ground by
/// at least `MIN_OCCLUDER_STEP` of the span from there to the border; its depth is then where
/// the profile first rises through halfway between that sample and the ground (D cells have the
/// ground's colour, so the first rise is the occluder's edge whatever lies behind it); other
/// columns have depth 0.
pub fn occluder_depth(
    image: &GrayImage,
    square: &[Point2<f64>; 4],
    k: usize,
) -> Option<[f32; GRID_SIZE]> {
    let h = cell_homography(square).ok()?;
    let (w, hgt) = image.dimensions();
    let six = GRID_SIZE as f64;
    let level = |along: f64, depth: f64| {
        let (u, v) = cell_coordinates(k, along, depth);
        let m = apply_homography(&h, &Point2::new(u, v)).ok()?;
        let inside = m.x >= 0.0 && m.y >= 0.0 && m.x <= f64::from(w) - 1.0;
        (inside && m.y <= f64::from(hgt) - 1.0).then(|| bilinear(image, m.x, m.y))
    };
    let mut ground = 0.0;
    for i in 0..8 {
        ground += level(1.0 + 4.0 * f64::from(i) / 7.0, six + 0.5)?;
    }
    ground /= 8.0;
    let border = level(3.0, six - 0.5)?;
    let mut depths = [0.0f32; GRID_SIZE];
    let mut covered = 0;
    for (column, depth) in depths.iter_mut().enumerate() {
        let along = column as f64 + 0.5;
        let start = level(along, DEPTH_STEP_CELLS)?;
        if ground - start < MIN_OCCLUDER_STEP * (border - start) {
            continue;
        }
        let half = 0.5 * (start + ground);
        let mut previous = (DEPTH_STEP_CELLS, start);
        let mut d = 2.0 * DEPTH_STEP_CELLS;
        let edge = loop {
            if d > MAX_DEPTH_CELLS {
                return None;
            }
            let v = level(along, d)?;
            if v > half {
                let (d0, v0) = previous;
                break d0 + (d - d0) * (half - v0) / (v - v0).max(1e-9);
            }
            previous = (d, v);
            d += DEPTH_STEP_CELLS;
        };
        *depth = edge as f32;
        covered += 1;
    }
    (covered >= MIN_COVERED_COLUMNS).then_some(depths)
}

/// `corners` (clockwise on the image) with the two on side `k` moved along their other sides
/// to make those as long as the side opposite `k`: where a square's hidden side lies, given
/// the other three (to the affine order: the sides of a square tilted by θ differ by a share
/// of about 1 − cos θ).
pub fn squared_up(corners: &[Point2<f64>; 4], k: usize) -> [Point2<f64>; 4] {
    let (p, q) = (corners[k % 4], corners[(k + 1) % 4]);
    let (a, b) = (corners[(k + 3) % 4], corners[(k + 2) % 4]);
    let opposite = (b - a).norm();
    let out = |from: Point2<f64>, to: Point2<f64>| {
        let d = to - from;
        let len = d.norm();
        if len > 0.0 {
            from + d * (opposite / len)
        } else {
            to
        }
    };
    let mut c = *corners;
    c[k % 4] = out(a, p);
    c[(k + 1) % 4] = out(b, q);
    c
}

/// `corners` (a square from [`squared_up`] whose side `k` an occluder hides to `depths`) with
/// that side moved along its neighbours to where the visible cells put it: the length of the
/// neighbours (the share of the opposite side's, `PITCH_SEARCH`) whose 6 × 6 grid explains
/// the visible pixels best ([`grid_fit_errors_visible`]), refined by a parabola through the
/// best three. The affine guess assumes a face-on square; the cells see its tilt and
/// perspective. `None` when no length fits (the square maps to infinity).
pub fn fit_hidden_side(
    image: &GrayImage,
    corners: &[Point2<f64>; 4],
    k: usize,
    depths: &[f32; GRID_SIZE],
) -> Option<[Point2<f64>; 4]> {
    let (a, b) = (corners[(k + 3) % 4], corners[(k + 2) % 4]);
    let (p, q) = (corners[k % 4], corners[(k + 1) % 4]);
    let at = |scale: f64| {
        let mut c = *corners;
        c[k % 4] = a + (p - a) * scale;
        c[(k + 1) % 4] = b + (q - b) * scale;
        c
    };
    // Samples the occluder's edge may blur are left out too.
    let hidden = depths.map(|d| {
        if d > 0.0 {
            d + EDGE_MARGIN_CELLS as f32
        } else {
            0.0
        }
    });
    let six = GRID_SIZES.iter().position(|&n| n == GRID_SIZE)?;
    let (lo, hi, steps) = PITCH_SEARCH;
    let error = |scale: f64| {
        let h = cell_homography(&at(scale)).ok()?;
        Some(grid_fit_errors_visible(image, &h, Some((k, hidden)))?[six])
    };
    let scales: Vec<f64> = (0..=steps)
        .map(|i| lo + (hi - lo) * i as f64 / steps as f64)
        .collect();
    let errors: Vec<f64> = scales
        .iter()
        .map(|&s| error(s).unwrap_or(f64::INFINITY))
        .collect();
    let best = (0..errors.len()).min_by(|&i, &j| errors[i].total_cmp(&errors[j]))?;
    if !errors[best].is_finite() {
        return None;
    }
    let mut scale = scales[best];
    if best > 0 && best < steps {
        let (e0, e1, e2) = (errors[best - 1], errors[best], errors[best + 1]);
        let curvature = e0 - 2.0 * e1 + e2;
        if curvature > 0.0 && curvature.is_finite() {
            let step = (hi - lo) / steps as f64;
            scale += 0.5 * step * (e0 - e2) / curvature;
        }
    }
    Some(at(scale))
}

/// The marker square of a candidate: for one an occluder may hide ([`extended_quads`]), its
/// corners with the open side moved out to make the square ([`squared_up`]); otherwise its
/// corners.
pub fn square_of(quad: &Quad) -> [Point2<f64>; 4] {
    match quad.occluded_side() {
        Some((k, _)) => squared_up(&quad.corners, k),
        None => quad.corners,
    }
}

/// Which cells of `quad` can be read (in the candidate frame, `[row][col]`): all of them but
/// those an occluder ([`Quad::hidden_depths`]) reaches into by more than
/// `HIDDEN_CELL_MARGIN` in their column.
pub fn known_cells(quad: &Quad) -> ImageCells<bool> {
    let mut known = [[true; GRID_SIZE]; GRID_SIZE];
    let Some((side, depths)) = quad.occluded_side() else {
        return known;
    };
    for (row, line) in known.iter_mut().enumerate() {
        for (col, k) in line.iter_mut().enumerate() {
            let (along, depth) = along_and_depth(side, col as f64 + 0.5, row as f64 + 0.5);
            let column = (along as usize).min(GRID_SIZE - 1);
            // The cell spans depth − 0.5 to depth + 0.5 from the side.
            *k = depth - 0.5 >= f64::from(depths[column]) - HIDDEN_CELL_MARGIN;
        }
    }
    known
}

/// The cell means of a square an occluder hides along side `k` to `depths` (cells, per column;
/// [`occluder_depth`]), and which cells are known. `cells` holds the means over each cell's
/// central 60 % ([`crate::cells::sample_cells`] through `h`); a cell the occluder reaches
/// into is sampled again over what it leaves of that part, from `EDGE_MARGIN_CELLS` past
/// the occluder's edge, and is known when at least `MIN_VISIBLE_BAND_CELLS` of it is left.
pub fn visible_cells(
    image: &GrayImage,
    h: &Matrix3<f64>,
    k: usize,
    depths: &[f32; GRID_SIZE],
    cells: &mut CellMeans,
) -> Option<ImageCells<bool>> {
    let inner = 0.5 * (1.0 - INNER_FRACTION);
    let mut known = [[true; GRID_SIZE]; GRID_SIZE];
    for (row, line) in known.iter_mut().enumerate() {
        for (col, known) in line.iter_mut().enumerate() {
            let (along, depth) = along_and_depth(k, col as f64 + 0.5, row as f64 + 0.5);
            let (along0, depth0) = (along - 0.5, depth - 0.5);
            let column = (along0.max(0.0).round() as usize).min(GRID_SIZE - 1);
            let start = f64::from(depths[column]) + EDGE_MARGIN_CELLS;
            let (near, far) = (depth0 + inner, depth0 + 1.0 - inner);
            if start <= near {
                continue;
            }
            if far - start < MIN_VISIBLE_BAND_CELLS {
                *known = false;
                continue;
            }
            let mut sum = 0.0;
            for i in 0..VISIBLE_SAMPLES {
                let t = (i as f64 + 0.5) / VISIBLE_SAMPLES as f64;
                let d = start + (far - start) * t;
                for j in 0..VISIBLE_SAMPLES {
                    let a = along0
                        + inner
                        + (1.0 - 2.0 * inner) * (j as f64 + 0.5) / VISIBLE_SAMPLES as f64;
                    let (u, v) = cell_coordinates(k, a, d);
                    let m = apply_homography(h, &Point2::new(u, v)).ok()?;
                    sum += bilinear(image, m.x, m.y);
                }
            }
            cells.means[row][col] = sum / (VISIBLE_SAMPLES * VISIBLE_SAMPLES) as f64;
        }
    }
    Some(known)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(corners: [[f64; 2]; 4]) -> Quad {
        let corners = corners.map(|[x, y]| Point2::new(x, y));
        let perimeter = (0..4)
            .map(|i| (corners[(i + 1) % 4] - corners[i]).norm())
            .sum();
        Quad {
            corners,
            perimeter,
            open_side: None,
            hidden_depths: None,
        }
    }

    /// A bright 60 px square (pixels 10..=69 × 20..=79, level 190) on a ground of 70 with a
    /// dark jaw (level 14) over its top 12 px and beyond: the traced rectangle is
    /// 60 × 48 px.
    fn jawed_marker() -> (GrayImage, Quad) {
        let image = GrayImage::from_fn(100, 110, |x, y| {
            let level = if y <= 31 && (0..=90).contains(&x) {
                14
            } else if (10..=69).contains(&x) && (20..=79).contains(&y) {
                190
            } else {
                70
            };
            image::Luma([level])
        });
        let traced = quad([[9.5, 31.5], [69.5, 31.5], [69.5, 79.5], [9.5, 79.5]]);
        (image, traced)
    }

    #[test]
    fn a_jawed_rectangle_extends_to_its_square_under_the_jaw() {
        let (image, traced) = jawed_marker();
        let ext = extended_quads(&image, &traced);
        // The bottom side has ground below it, not an occluder: one hypothesis.
        assert_eq!(ext.len(), 1, "{ext:?}");
        let top = &ext[0];
        assert_eq!(top.open_side, Some(0));
        let depths = top.hidden_depths.unwrap();
        assert!(depths.iter().all(|d| (d - 1.2).abs() < 0.06), "{depths:?}");
        assert_eq!(top.corners, traced.corners);
        let square = square_of(top);
        assert!((square[0].y - 19.5).abs() < 1e-9 && (square[1].y - 19.5).abs() < 1e-9);
        assert!((top.perimeter - 240.0).abs() < 1e-9);
        // Rows 0 and 1 are unknown (the jaw reaches 0.2 cells into row 1, more than the
        // margin), and nothing else.
        let known = known_cells(top);
        for (row, line) in known.iter().enumerate() {
            assert!(line.iter().all(|&k| k == (row >= 2)), "row {row}");
        }
    }

    #[test]
    fn squares_and_slivers_make_no_hypothesis() {
        let (image, _) = jawed_marker();
        let square = quad([[9.5, 19.5], [69.5, 19.5], [69.5, 79.5], [9.5, 79.5]]);
        assert!(extended_quads(&image, &square).is_empty());
        let half = quad([[9.5, 49.5], [69.5, 49.5], [69.5, 79.5], [9.5, 79.5]]);
        assert!(extended_quads(&image, &half).is_empty());
        // A trapezoid: the two neighbours of the short side differ.
        let trapezoid = quad([[9.5, 31.5], [69.5, 42.5], [69.5, 79.5], [9.5, 79.5]]);
        assert!(extended_quads(&image, &trapezoid).is_empty());
        assert!(known_cells(&square).iter().flatten().all(|&k| k));
    }

    #[test]
    fn along_and_depth_round_trips_and_measures_from_the_side() {
        for k in 0..4 {
            let (u, v) = cell_coordinates(k, 1.25, 0.5);
            let (along, depth) = along_and_depth(k, u, v);
            assert!(
                (along - 1.25).abs() < 1e-12 && (depth - 0.5).abs() < 1e-12,
                "side {k}"
            );
        }
        // Side 1 is u = 6, running from corner 1 (u = 6, v = 0) to corner 2 (u = 6, v = 6).
        assert_eq!(along_and_depth(1, 6.0, 2.0), (2.0, 0.0));
    }
}
