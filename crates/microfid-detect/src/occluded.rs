//! Markers partly hidden by an occluder: a probe tip or a gripper jaw out of focus above the die.
//!
//! Under bright-field light an occluder is dark, darker than the silicon, so on the threshold
//! mask of a gold marker it joins the ground: a jaw over one side leaves the visible rest of the
//! marker as a rectangle, a quad candidate whose cells, read through its corners, make no
//! marker. [`extended_quads`] turns such a candidate back into the square it was cut from: the
//! side the jaw covers is moved out along its two neighbours until they are as long as the side
//! opposite it, and the cells it moved over are unknown ([`Quad::hidden_cells`]). The reading
//! then treats them as erasures (`microfid_codec::decode_with_erasures`): the marker is
//! reported only when the visible cells fit no other, and its two corners on the hidden side
//! are extrapolated, not fitted.

use image::GrayImage;
use microfid_codec::{GRID_SIZE, ImageCells};
use microfid_pose::apply_homography;
use microfid_subpix::bilinear;
use nalgebra::Point2;

use crate::Polarity;
use crate::cells::{CellMeans, CellReading, cell_homography};
use crate::quad::Quad;

/// Smallest cell (pixels; 30 px markers) of a square tried for a hidden marker: from there the
/// detector checks that the visible part is a 6 × 6 grid and not a 5 × 5, 7 × 7 or 8 × 8 one
/// (an 8 × 8 lookalike grid of 23 px beside a dark structure was read as a hidden marker
/// without it, `examples/die_frames.rs` frame 5).
pub const MIN_CELL_PX: f64 = 5.0;
/// How far beyond the ground level, away from the border's, the strip of an extended quad
/// must lie (share of the marker's contrast; [`occluder_in_strip`]). A rendered jaw lies at
/// about half the contrast beyond it.
const MIN_OCCLUDER_STEP: f64 = 0.25;
/// Samples along the strip of [`strip_level`].
const STRIP_SAMPLES: usize = 16;
/// Most squares tried per frame (a frame of rectangles has thousands of candidates).
pub const MAX_HYPOTHESES: usize = 64;

/// A side is taken for cut by an occluder when both of its neighbouring sides are this share
/// of the side opposite it or more (the occluder hides at most 40 % of the square) …
const MIN_VISIBLE_SHARE: f64 = 0.6;
/// … and this share or less: a square seen at up to 18° of tilt has neighbouring sides within
/// 95 % of each other, and is no hypothesis.
const MAX_VISIBLE_SHARE: f64 = 0.95;
/// The two neighbouring sides agree to this share of the opposite side (a jaw's edge runs
/// along the side it covers) …
const MAX_SHARE_DIFFERENCE: f64 = 0.08;
/// … and the cut side is as long as the opposite one within this share.
const MAX_LENGTH_MISMATCH: f64 = 0.12;
/// A cell is unknown when the occluder reaches this far into it (cells): the cell reading
/// averages the central 60 % of each cell, and the extrapolated side is uncertain by a few
/// hundredths of a cell.
const HIDDEN_CELL_MARGIN: f64 = 0.15;

/// The squares that `quad` (a candidate that read as nothing) may be the visible part of: for
/// each side whose two neighbours are 60–95 % of the side opposite it (and agree within 8 %),
/// `quad` with that side as [`Quad::open_side`] and [`Quad::hidden_cells`] saying how far the
/// occluder reaches in from it, in cells. The corners stay the traced ones (the occluder's edge
/// is a real edge to refine); [`square_of`] gives the square, whose perimeter the quad carries.
/// A rectangle gives two (the occluder on either end).
pub fn extended_quads(quad: &Quad) -> Vec<Quad> {
    let c = quad.corners;
    let mut out = Vec::new();
    for k in 0..4 {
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
        let perimeter = (0..4)
            .map(|i| (square[(i + 1) % 4] - square[i]).norm())
            .sum();
        out.push(Quad {
            corners: c,
            perimeter,
            open_side: Some(k as u8),
            hidden_cells: GRID_SIZE as f64 * (1.0 - 0.5 * (ra + rb)),
        });
    }
    out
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

/// The marker square of a candidate: for one an occluder may hide ([`extended_quads`]), its
/// corners with the open side moved out to make the square ([`squared_up`]); otherwise its
/// corners.
pub fn square_of(quad: &Quad) -> [Point2<f64>; 4] {
    match quad.open_side.filter(|_| quad.hidden_cells > 0.0) {
        Some(k) => squared_up(&quad.corners, usize::from(k)),
        None => quad.corners,
    }
}

/// The mean grey level (bilinear samples, grey levels) along the middle of the strip that an
/// extended quad ([`extended_quads`]) was extended over: [`Quad::hidden_cells`] deep from its
/// open side, from 10 % to 90 % along it. `None` for a quad that was not extended or a strip
/// outside the image. An occluder there is darker than the ground; ground there (the
/// rectangle was no marker) is not.
pub fn strip_level(image: &GrayImage, quad: &Quad) -> Option<f64> {
    let side = quad.open_side.filter(|_| quad.hidden_cells > 0.0)?;
    let h = cell_homography(&square_of(quad)).ok()?;
    let (w, hgt) = image.dimensions();
    let across = 0.5 * quad.hidden_cells;
    let six = GRID_SIZE as f64;
    let mut sum = 0.0;
    for i in 0..STRIP_SAMPLES {
        let along = six * (0.1 + 0.8 * (i as f64 + 0.5) / STRIP_SAMPLES as f64);
        // Candidate frame (u, v): side 0 is v = 0, side 1 u = 6, side 2 v = 6, side 3 u = 0.
        let (u, v) = match side % 4 {
            0 => (along, across),
            1 => (six - across, along),
            2 => (along, six - across),
            _ => (across, along),
        };
        let m = apply_homography(&h, &Point2::new(u, v)).ok()?;
        if m.x < 0.0 || m.y < 0.0 || m.x > f64::from(w) - 1.0 || m.y > f64::from(hgt) - 1.0 {
            return None;
        }
        sum += bilinear(image, m.x, m.y);
    }
    Some(sum / STRIP_SAMPLES as f64)
}

/// Whether the strip an extended quad was extended over ([`strip_level`]) lies beyond the
/// marker's ground level, away from its border's, by at least [`MIN_OCCLUDER_STEP`] of their
/// contrast: an occluder is there, not ground. The levels are the means of the visible cells
/// (`known`) of either colour in `reading` (`polarity` says which colour the border is).
pub fn occluder_in_strip(
    image: &GrayImage,
    quad: &Quad,
    cells: &CellMeans,
    reading: &CellReading,
    known: &ImageCells<bool>,
    polarity: Polarity,
) -> bool {
    let Some(strip) = strip_level(image, quad) else {
        return false;
    };
    let border_bright = polarity.is_bright(true);
    let (mut s, mut d) = ((0.0, 0u32), (0.0, 0u32));
    for ((m, b), k) in cells
        .means
        .iter()
        .flatten()
        .zip(reading.bright.iter().flatten())
        .zip(known.iter().flatten())
    {
        if !k {
            continue;
        }
        let class = if *b == border_bright { &mut s } else { &mut d };
        class.0 += m;
        class.1 += 1;
    }
    if s.1 == 0 || d.1 == 0 {
        return false;
    }
    let (s, d) = (s.0 / f64::from(s.1), d.0 / f64::from(d.1));
    (strip - d) * (d - s).signum() >= MIN_OCCLUDER_STEP * (s - d).abs()
}

/// Which cells of `quad` can be read (in the candidate frame, `[row][col]`): all of them but
/// those the occluder of an extended quad ([`extended_quads`]) reaches into by more than
/// [`HIDDEN_CELL_MARGIN`] from its open side.
pub fn known_cells(quad: &Quad) -> ImageCells<bool> {
    let mut known = [[true; GRID_SIZE]; GRID_SIZE];
    let Some(side) = quad.open_side.filter(|_| quad.hidden_cells > 0.0) else {
        return known;
    };
    let last = GRID_SIZE - 1;
    for (row, line) in known.iter_mut().enumerate() {
        for (col, k) in line.iter_mut().enumerate() {
            // Cells between the cell and the open side (candidate frame: side 0 is row 0,
            // side 1 column 5, side 2 row 5, side 3 column 0).
            let depth = match side % 4 {
                0 => row,
                1 => last - col,
                2 => last - row,
                _ => col,
            };
            *k = (depth as f64) >= quad.hidden_cells - HIDDEN_CELL_MARGIN;
        }
    }
    known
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
            hidden_cells: 0.0,
        }
    }

    #[test]
    fn a_rectangle_extends_to_the_square_on_either_end() {
        // 60 px wide, 48 px high: a jaw over the top or the bottom fifth.
        let r = quad([[10.0, 20.0], [70.0, 20.0], [70.0, 68.0], [10.0, 68.0]]);
        let ext = extended_quads(&r);
        assert_eq!(ext.len(), 2);
        for e in &ext {
            let side = usize::from(e.open_side.unwrap());
            assert!(side == 0 || side == 2);
            assert!((e.hidden_cells - 1.2).abs() < 1e-9);
            assert_eq!(e.corners, r.corners);
            let square = square_of(e);
            let height = (square[3] - square[0]).norm();
            assert!((height - 60.0).abs() < 1e-9, "height {height}");
            assert!((e.perimeter - 240.0).abs() < 1e-9);
        }
        // Rows 0 and 1 are unknown for the top side (the jaw reaches 0.2 cells into row 1,
        // more than the margin), and nothing else.
        let top = ext.iter().find(|e| e.open_side == Some(0)).unwrap();
        let known = known_cells(top);
        for (row, line) in known.iter().enumerate() {
            assert!(line.iter().all(|&k| k == (row >= 2)), "row {row}");
        }
    }

    #[test]
    fn squares_and_slivers_make_no_hypothesis() {
        let square = quad([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]]);
        assert!(extended_quads(&square).is_empty());
        let half = quad([[0.0, 0.0], [40.0, 0.0], [40.0, 20.0], [0.0, 20.0]]);
        assert!(extended_quads(&half).is_empty());
        // A trapezoid: the two neighbours of the short side differ.
        let trapezoid = quad([[0.0, 0.0], [40.0, 0.0], [40.0, 36.0], [0.0, 30.0]]);
        assert!(extended_quads(&trapezoid).is_empty());
        assert!(known_cells(&square).iter().flatten().all(|&k| k));
    }
}
