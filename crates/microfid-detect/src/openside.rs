//! Placing a marker's side that a touching structure hides.
//!
//! A gold pad flush against a gold marker (a trench along a dark one) has the border's colour:
//! the marker's outer edge is not there to be seen along that side, and a trace covering most
//! of it leaves too little to fix the edge's direction. The side is still where the pattern
//! says: one cell outside the **inner** edge of the border, the boundary between the border
//! cells and the interior cells of the other colour along it (at least one of the two interior
//! corner cells next to every side is of the other colour, `marker-spec.md`), and two cells
//! outside the boundaries between that row of interior cells and the next row in, where their
//! colours differ. [`place_open_side`] locates those boundaries on short profiles and slides
//! the side's two corners along their neighbouring edges until the homography through the four
//! corners puts each boundary's line through its points.

use image::GrayImage;
use microfid_codec::{GRID_SIZE, ImageCells};
use microfid_subpix::{bilinear, locate_step};
use nalgebra::{Point2, Vector2};

use crate::Polarity;
use crate::cells::cell_homography;
use microfid_pose::apply_homography;

/// Positions along each interior cell (fractions of the cell) where the inner edge is
/// profiled: away from the cell's corners, which the neighbouring cells blur.
const ALONG: [f64; 5] = [0.2, 0.35, 0.5, 0.65, 0.8];
/// Profile half length, in cells across the inner edge: inside the interior cell and the
/// border cell.
const HALF_CELLS: f64 = 0.42;
/// Profile sampling step, pixels.
const STEP_PX: f64 = 0.25;
/// Weakest derivative peak (grey levels per pixel) of a usable profile.
const MIN_GRADIENT: f64 = 2.0;
/// Largest RMS distance (pixels) of the inner-edge points from the placed inner line; a
/// worse fit means the points are not one straight edge, and the side is not placed.
const MAX_RMS_PX: f64 = 0.35;
/// Shortest stretch of the side (cells) over which boundary points must be found: the side's
/// direction comes from them, and a short baseline extrapolates its error to the far corner
/// (two adjacent cells gave corners 1–2 px off on rendered 60 px markers).
const MIN_SPAN_CELLS: f64 = 2.4;
/// Rounds of measuring and sliding, and the corner movement (pixels) under which a round ends
/// them.
const ROUNDS: usize = 4;
const SETTLED_PX: f64 = 0.02;
/// Largest slide of a corner along its neighbouring edge, in cells of the side.
const MAX_SLIDE_CELLS: f64 = 0.5;

/// The corners (candidate frame: corner `i` is `CELL_SQUARE[i]`) with the two on `side`
/// (from corner `side` to corner `side + 1`) moved along their neighbouring edges so that
/// the cell boundaries one and two cells in from `side` (the inner edge of the border, and
/// the next boundary in where the cells differ) pass through the points located on them
/// (measured again through the moved corners, up to four times).
///
/// `bright` is the decoded reading in the candidate frame (`[row][col]`, row along `v`),
/// `polarity` the border's colour. `None` when fewer than four points over at least
/// 2.4 cells are found, when they do not lie on one line within 0.35 px RMS, or when a corner
/// would move by more than half a cell.
pub fn place_open_side(
    image: &GrayImage,
    corners: &[Point2<f64>; 4],
    side: usize,
    bright: &ImageCells<bool>,
    polarity: Polarity,
) -> Option<[Point2<f64>; 4]> {
    let geometry = SideGeometry::of(side)?;
    let cell = 0.5
        * ((corners[side] - corners[(side + 3) % 4]).norm()
            + (corners[(side + 1) % 4] - corners[(side + 2) % 4]).norm())
        / 6.0;
    // The profiles are placed through the current corners, which may start half a cell off:
    // measured again from each placement until it settles.
    let mut placed = *corners;
    for _ in 0..ROUNDS {
        let next = place_once(image, &placed, &geometry, bright, polarity)?;
        let moved = [side, (side + 1) % 4]
            .iter()
            .map(|&k| (next[k] - placed[k]).norm())
            .fold(0.0, f64::max);
        placed = next;
        if moved < SETTLED_PX {
            break;
        }
    }
    let moved = [side, (side + 1) % 4]
        .iter()
        .map(|&k| (placed[k] - corners[k]).norm())
        .fold(0.0, f64::max);
    (moved <= MAX_SLIDE_CELLS * cell).then_some(placed)
}

/// One placement: the boundary points through the current `corners` (with their depth, 1 or
/// 2 cells in from the side), and the corners slid to fit them.
fn place_once(
    image: &GrayImage,
    corners: &[Point2<f64>; 4],
    geometry: &SideGeometry,
    bright: &ImageCells<bool>,
    polarity: Polarity,
) -> Option<[Point2<f64>; 4]> {
    let h = cell_homography(corners).ok()?;
    let border_bright = polarity.is_bright(true);
    let mut points = Vec::new();
    let mut span = (f64::INFINITY, f64::NEG_INFINITY);
    let mut prof = Vec::new();
    let mut deriv = Vec::new();
    for i in 1..GRID_SIZE - 1 {
        // Depth 1: the border against the interior cell next to it; depth 2: that cell
        // against the next one in. An edge where the two differ, rising outwards when the
        // outer one is bright.
        let (r1, c1) = geometry.cell(1, i);
        let (r2, c2) = geometry.cell(2, i);
        let pairs = [
            (1, border_bright, bright[r1][c1]),
            (2, bright[r1][c1], bright[r2][c2]),
        ];
        for (depth, outer, inner) in pairs {
            if outer == inner {
                continue;
            }
            let sign = if outer { 1.0 } else { -1.0 };
            for t in ALONG {
                let q = geometry.line_point(depth, i as f64 + t);
                let (a, b) = (
                    apply_homography(&h, &(q - geometry.outward * HALF_CELLS)).ok()?,
                    apply_homography(&h, &(q + geometry.outward * HALF_CELLS)).ok()?,
                );
                let len = (b - a).norm();
                let n = (len / STEP_PX).floor() as usize + 1;
                if n < 5 {
                    continue;
                }
                let dir = (b - a) / len;
                prof.clear();
                prof.extend((0..n).map(|j| {
                    let p = a + dir * (j as f64 * STEP_PX);
                    bilinear(image, p.x, p.y)
                }));
                deriv.clear();
                deriv.resize(n, 0.0);
                if let Some((at, _)) =
                    locate_step(&prof, sign, STEP_PX, 0.2, MIN_GRADIENT, &mut deriv)
                {
                    points.push((a + dir * at, depth));
                    let s = i as f64 + t;
                    span = (span.0.min(s), span.1.max(s));
                }
            }
        }
    }
    if points.len() < 4 || span.1 - span.0 < MIN_SPAN_CELLS {
        return None;
    }
    slide_corners(corners, geometry, &points)
}

/// Gauss–Newton over the two corners' slides (pixels along their neighbouring edges): the
/// residuals are the distances of `points` from the image of their boundary's line.
fn slide_corners(
    corners: &[Point2<f64>; 4],
    geometry: &SideGeometry,
    points: &[(Point2<f64>, usize)],
) -> Option<[Point2<f64>; 4]> {
    let side = geometry.side;
    let (k0, k1) = (side, (side + 1) % 4);
    // Corner k0 slides along the edge from corner k0 − 1, corner k1 along the edge from k1 + 1.
    let unit = |v: Vector2<f64>| (v.norm() > 1e-9).then(|| v / v.norm());
    let d0 = unit(corners[k0] - corners[(side + 3) % 4])?;
    let d1 = unit(corners[k1] - corners[(side + 2) % 4])?;
    let at = |s: [f64; 2]| {
        let mut c = *corners;
        c[k0] += d0 * s[0];
        c[k1] += d1 * s[1];
        c
    };
    let residuals = |s: [f64; 2]| -> Option<Vec<f64>> {
        let c = at(s);
        let h = cell_homography(&c).ok()?;
        let mut lines = [(Point2::origin(), Vector2::zeros()); 2];
        for (depth, line) in lines.iter_mut().enumerate() {
            let (p, q) = (
                apply_homography(&h, &geometry.line_point(depth + 1, 0.0)).ok()?,
                apply_homography(&h, &geometry.line_point(depth + 1, 6.0)).ok()?,
            );
            let dir = (q - p).normalize();
            *line = (p, Vector2::new(-dir.y, dir.x));
        }
        Some(
            points
                .iter()
                .map(|&(x, depth)| {
                    let (p, normal) = lines[depth - 1];
                    normal.dot(&(x - p))
                })
                .collect(),
        )
    };
    let mut s = [0.0, 0.0];
    let mut r = residuals(s)?;
    for _ in 0..8 {
        const D: f64 = 1e-3;
        let rx = residuals([s[0] + D, s[1]])?;
        let ry = residuals([s[0], s[1] + D])?;
        let (mut a, mut b, mut c, mut g0, mut g1) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for ((&r0, &x), &y) in r.iter().zip(&rx).zip(&ry) {
            let (jx, jy) = ((x - r0) / D, (y - r0) / D);
            a += jx * jx;
            b += jx * jy;
            c += jy * jy;
            g0 += jx * r0;
            g1 += jy * r0;
        }
        let det = a * c - b * b;
        if det.abs() < 1e-12 {
            return None;
        }
        let step = [(-c * g0 + b * g1) / det, (b * g0 - a * g1) / det];
        s = [s[0] + step[0], s[1] + step[1]];
        r = residuals(s)?;
        if step[0].abs().max(step[1].abs()) < 1e-4 {
            break;
        }
    }
    let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt();
    (rms <= MAX_RMS_PX).then(|| at(s))
}

/// One side of the candidate frame (cell units `(u, v)`, corner `i` at `CELL_SQUARE[i]`): the
/// cell boundaries parallel to it, the interior cells along it and which way is out.
struct SideGeometry {
    /// Point of the inner edge at `along = 0` and its direction (the side's own direction).
    origin: Point2<f64>,
    dir: Vector2<f64>,
    /// Unit vector from the inner edge towards the side.
    outward: Vector2<f64>,
    side: usize,
}

impl SideGeometry {
    fn of(side: usize) -> Option<Self> {
        let (origin, dir, outward) = match side {
            0 => ((0.0, 1.0), (1.0, 0.0), (0.0, -1.0)),
            1 => ((5.0, 0.0), (0.0, 1.0), (1.0, 0.0)),
            2 => ((0.0, 5.0), (1.0, 0.0), (0.0, 1.0)),
            3 => ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0)),
            _ => return None,
        };
        Some(Self {
            origin: Point2::new(origin.0, origin.1),
            dir: Vector2::new(dir.0, dir.1),
            outward: Vector2::new(outward.0, outward.1),
            side,
        })
    }

    /// The point at `along` cells (0–6, along `u` or `v`) of the cell boundary `depth` cells
    /// in from the side (1: the inner edge of the border).
    fn line_point(&self, depth: usize, along: f64) -> Point2<f64> {
        self.origin - self.outward * (depth as f64 - 1.0) + self.dir * along
    }

    /// `[row][col]` of the `i`-th interior cell (1–4) along the side, in the row `depth`
    /// (1 or 2) cells in from the border.
    fn cell(&self, depth: usize, i: usize) -> (usize, usize) {
        match self.side {
            0 => (depth, i),
            1 => (i, 5 - depth),
            2 => (5 - depth, i),
            _ => (i, depth),
        }
    }
}
