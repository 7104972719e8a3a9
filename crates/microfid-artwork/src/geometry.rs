//! The bright (metal) area of a sheet as a rectilinear region, and its outlines.
//!
//! # Approach
//!
//! Every marker cell edge and the sheet edges become lines of one non-uniform grid
//! ([`BrightMap`]): its columns are bounded by the sorted, de-duplicated X coordinates of all
//! cell edges, its rows likewise in Y. Each grid cell is then wholly bright or wholly dark, so
//! the union of touching bright cells is an exact problem on integers, and vertex coordinates
//! are looked up in the breakpoint tables at the very end (for GDSII, after rounding each
//! breakpoint once to database units, so neighbouring polygons share exact coordinates).
//!
//! - **Outlines** ([`BrightMap::outlines`], used for SVG): for each 4-connected bright region,
//!   every boundary loop, traced with the region on the left (outer loops counter-clockwise,
//!   holes clockwise, in the Y-up sheet frame). At a vertex where two bright cells touch only
//!   diagonally the trace turns left, so diagonal neighbours stay separate regions. Filled with
//!   the even-odd (or non-zero) rule, the loops give exactly the bright area.
//! - **Simple polygons** ([`BrightMap::simple_polygons`], used for GDSII, whose BOUNDARY cannot
//!   have holes): a region that has a hole, or touches itself at a vertex, is cut along a whole
//!   grid line of the region through its lowest defect (horizontal or vertical, at either side
//!   of a hole), and the parts are treated again until none is left. Each part then has exactly
//!   one boundary loop: a simple rectilinear polygon without collinear vertices. For small
//!   regions (up to 64 grid cells, i.e. one marker's) every candidate cut is tried three levels
//!   deep and the sequence giving the fewest parts kept; larger regions (the ground of a dark
//!   sheet) take the horizontal cut through the lowest defect, which gives one polygon per row of
//!   markers plus one.

use microfid_codec::{Polarity, encode};

use crate::{ArtworkError, Layout};

/// Relative tolerance (of the cell size) for merging grid breakpoints.
const MERGE_TOL: f64 = 1e-6;

/// A loop of vertices in grid-vertex indices `(ix, iy)`; vertex `(ix, iy)` is at
/// `(xs[ix], ys[iy])`.
pub type IndexLoop = Vec<(usize, usize)>;

/// A polygon outline in the sheet frame (X right, Y up, layout units); the closing edge from
/// the last vertex back to the first is implicit.
pub type Outline = Vec<[f64; 2]>;

/// The sheet as a non-uniform grid of wholly bright or wholly dark cells.
#[derive(Debug, Clone)]
pub struct BrightMap {
    xs: Vec<f64>,
    ys: Vec<f64>,
    bright: Vec<bool>,
}

impl BrightMap {
    /// Builds the map of `layout`: the ground has the colour opposite to the border; each
    /// marker's cells come from the codec.
    ///
    /// # Errors
    ///
    /// [`ArtworkError::InvalidLayout`] if the layout does not validate,
    /// [`ArtworkError::IdOutOfRange`] for an ID the codec refuses.
    pub fn new(layout: &Layout) -> Result<Self, ArtworkError> {
        layout.validate()?;
        let cell = layout.cell_size;
        let eps = cell * MERGE_TOL;
        let [w, h] = layout.sheet_size;
        let breaks = |size: f64, axis: usize| {
            let mut v = vec![0.0, size];
            for m in &layout.markers {
                v.extend((0..=6).map(|k| m.origin[axis] + f64::from(k) * cell));
            }
            v.sort_by(f64::total_cmp);
            v.dedup_by(|b, a| (*b - *a).abs() <= eps);
            v
        };
        let (xs, ys) = (breaks(w, 0), breaks(h, 1));
        let (nx, ny) = (xs.len() - 1, ys.len() - 1);
        let ground = layout.polarity == Polarity::Dark;
        let mut bright = vec![ground; nx * ny];
        for m in &layout.markers {
            let grid = encode(m.id).map_err(|_| ArtworkError::IdOutOfRange { id: m.id.into() })?;
            let [x0, y0] = m.origin;
            let cols = span(&xs, x0, x0 + 6.0 * cell, eps);
            let rows = span(&ys, y0, y0 + 6.0 * cell, eps);
            for cy in rows {
                let j = cell_index((ys[cy] + ys[cy + 1]) / 2.0, y0, cell);
                for cx in cols.clone() {
                    let i = cell_index((xs[cx] + xs[cx + 1]) / 2.0, x0, cell);
                    bright[cy * nx + cx] = layout.polarity.is_bright(grid.get(i, j));
                }
            }
        }
        Ok(Self { xs, ys, bright })
    }

    /// The X breakpoints (cell edges), ascending, in layout units.
    pub fn xs(&self) -> &[f64] {
        &self.xs
    }

    /// The Y breakpoints (cell edges), ascending, in layout units.
    pub fn ys(&self) -> &[f64] {
        &self.ys
    }

    /// Number of grid columns.
    pub fn nx(&self) -> usize {
        self.xs.len() - 1
    }

    /// Number of grid rows.
    pub fn ny(&self) -> usize {
        self.ys.len() - 1
    }

    /// Whether grid cell `(cx, cy)` is bright; `false` outside the grid.
    pub fn is_bright(&self, cx: usize, cy: usize) -> bool {
        cx < self.nx() && cy < self.ny() && self.bright[cy * self.nx() + cx]
    }

    /// Total bright area, in square layout units.
    pub fn bright_area(&self) -> f64 {
        let mut a = 0.0;
        for cy in 0..self.ny() {
            for cx in 0..self.nx() {
                if self.is_bright(cx, cy) {
                    a += (self.xs[cx + 1] - self.xs[cx]) * (self.ys[cy + 1] - self.ys[cy]);
                }
            }
        }
        a
    }

    /// The bright area as regions with holes: one entry per 4-connected region, holding all its
    /// boundary loops in grid-vertex indices (see the module docs).
    pub fn outline_indices(&self) -> Vec<Vec<IndexLoop>> {
        self.regions().iter().map(Piece::loops).collect()
    }

    /// The bright area as hole-free simple polygons in grid-vertex indices, counter-clockwise.
    pub fn simple_polygon_indices(&self) -> Vec<IndexLoop> {
        let mut out: Vec<IndexLoop> = self
            .regions()
            .into_iter()
            .flat_map(simple_parts)
            .flat_map(|p| p.loops())
            .collect();
        // Deterministic order: by lowest-leftmost vertex.
        out.sort_by_key(|l| l.iter().map(|&(x, y)| (y, x)).min());
        out
    }

    /// [`BrightMap::outline_indices`] in layout units.
    pub fn outlines(&self) -> Vec<Vec<Outline>> {
        self.outline_indices()
            .iter()
            .map(|r| r.iter().map(|l| self.to_units(l)).collect())
            .collect()
    }

    /// [`BrightMap::simple_polygon_indices`] in layout units.
    pub fn simple_polygons(&self) -> Vec<Outline> {
        self.simple_polygon_indices()
            .iter()
            .map(|l| self.to_units(l))
            .collect()
    }

    fn to_units(&self, l: &IndexLoop) -> Outline {
        l.iter().map(|&(x, y)| [self.xs[x], self.ys[y]]).collect()
    }

    /// The 4-connected bright regions.
    fn regions(&self) -> Vec<Piece> {
        components(self.nx(), self.ny(), 0, 0, |x, y| self.is_bright(x, y))
    }
}

/// Signed area of a loop (positive when counter-clockwise in a Y-up frame).
pub fn signed_area(outline: &[[f64; 2]]) -> f64 {
    let n = outline.len();
    (0..n)
        .map(|k| {
            let (p, q) = (outline[k], outline[(k + 1) % n]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum::<f64>()
        / 2.0
}

/// The grid-cell indices between breakpoints `a` and `b`.
fn span(breaks: &[f64], a: f64, b: f64, eps: f64) -> std::ops::Range<usize> {
    let lo = breaks.partition_point(|&v| v < a - eps);
    let hi = breaks.partition_point(|&v| v < b - eps);
    lo..hi
}

/// The marker cell (0..=5) containing coordinate `v` of a marker starting at `origin`.
fn cell_index(v: f64, origin: f64, cell: f64) -> usize {
    let k = ((v - origin) / cell).floor();
    if k <= 0.0 { 0 } else { (k as usize).min(5) }
}

/// A 4-connected set of grid cells, stored as a bitmap over its bounding box.
#[derive(Debug, Clone)]
struct Piece {
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
    cells: Vec<bool>,
}

/// Unit steps east, north, west, south; `left(d) = (d + 1) % 4`, `right(d) = (d + 3) % 4`.
const DIRS: [(isize, isize); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];

impl Piece {
    fn get(&self, x: isize, y: isize) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.w
            && (y as usize) < self.h
            && self.cells[y as usize * self.w + x as usize]
    }

    /// Whether the edge leaving vertex `(vx, vy)` in direction `d` is a boundary edge with the
    /// piece on its left.
    fn is_edge(&self, vx: isize, vy: isize, d: usize) -> bool {
        let (left, right) = match d {
            0 => ((vx, vy), (vx, vy - 1)),
            1 => ((vx - 1, vy), (vx, vy)),
            2 => ((vx - 1, vy - 1), (vx - 1, vy)),
            _ => ((vx, vy - 1), (vx - 1, vy - 1)),
        };
        self.get(left.0, left.1) && !self.get(right.0, right.1)
    }

    /// Every boundary loop (outer counter-clockwise, holes clockwise), in global vertex indices.
    fn loops(&self) -> Vec<IndexLoop> {
        let (vw, vh) = (self.w + 1, self.h + 1);
        let mut visited = vec![false; vw * vh * 4];
        let id = |x: isize, y: isize, d: usize| (y as usize * vw + x as usize) * 4 + d;
        let mut loops = Vec::new();
        for sy in 0..vh as isize {
            for sx in 0..vw as isize {
                for sd in 0..4 {
                    if visited[id(sx, sy, sd)] || !self.is_edge(sx, sy, sd) {
                        continue;
                    }
                    let mut verts = Vec::new();
                    let (mut x, mut y, mut d) = (sx, sy, sd);
                    loop {
                        visited[id(x, y, d)] = true;
                        x += DIRS[d].0;
                        y += DIRS[d].1;
                        // Left turn first: at a diagonal touch this keeps the regions apart.
                        let Some(nd) = [(d + 1) % 4, d, (d + 3) % 4]
                            .into_iter()
                            .find(|&e| self.is_edge(x, y, e))
                        else {
                            break; // unreachable for a closed boundary
                        };
                        if nd != d {
                            verts.push((self.x0 + x as usize, self.y0 + y as usize));
                        }
                        d = nd;
                        if (x, y, d) == (sx, sy, sd) {
                            break;
                        }
                    }
                    loops.push(verts);
                }
            }
        }
        loops
    }

    /// The cuts that remove the lowest defect stopping the piece from being a simple polygon
    /// (a diagonal self-touch, or a hole), in local grid-line indices; empty when the piece is
    /// already simple. The first is the horizontal line through the lowest defect.
    fn cuts(&self) -> Vec<Cut> {
        let (w, h) = (self.w as isize, self.h as isize);
        let mut saddle = None;
        'saddle: for vy in 1..h {
            for vx in 1..w {
                let a = self.get(vx - 1, vy - 1);
                let b = self.get(vx, vy - 1);
                let c = self.get(vx - 1, vy);
                let d = self.get(vx, vy);
                if a == d && b == c && a != b {
                    saddle = Some((vx as usize, vy as usize));
                    break 'saddle;
                }
            }
        }
        // Holes: flood the complement 4-connectedly from outside the bounding box; cells of the
        // complement left unreached are holes.
        let (ew, eh) = (self.w + 2, self.h + 2);
        let mut reached = vec![false; ew * eh];
        let free = |x: usize, y: usize| !self.get(x as isize - 1, y as isize - 1);
        flood(ew, eh, (0, 0), &mut reached, free);
        let mut hole = None;
        'hole: for y in 0..self.h {
            for x in 0..self.w {
                if !self.get(x as isize, y as isize) && !reached[(y + 1) * ew + x + 1] {
                    hole = Some((x, y));
                    break 'hole;
                }
            }
        }
        let mut cuts = Vec::new();
        let hole_cuts = |cuts: &mut Vec<Cut>, reached: &mut Vec<bool>, (x, y): (usize, usize)| {
            let before = reached.clone();
            flood(ew, eh, (x + 1, y + 1), reached, free);
            let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
            for yy in 0..eh {
                for xx in 0..ew {
                    if reached[yy * ew + xx] && !before[yy * ew + xx] {
                        x0 = x0.min(xx - 1);
                        x1 = x1.max(xx - 1);
                        y0 = y0.min(yy - 1);
                        y1 = y1.max(yy - 1);
                    }
                }
            }
            cuts.extend([
                Cut::Row(y0),
                Cut::Row(y1 + 1),
                Cut::Col(x0),
                Cut::Col(x1 + 1),
            ]);
        };
        match (saddle, hole) {
            (None, None) => {}
            (Some((vx, vy)), None) => cuts.extend([Cut::Row(vy), Cut::Col(vx)]),
            (Some((vx, vy)), Some(hl)) if vy <= hl.1 => {
                cuts.extend([Cut::Row(vy), Cut::Col(vx)]);
                hole_cuts(&mut cuts, &mut reached, hl);
            }
            (saddle, Some(hl)) => {
                hole_cuts(&mut cuts, &mut reached, hl);
                if let Some((vx, vy)) = saddle {
                    cuts.extend([Cut::Row(vy), Cut::Col(vx)]);
                }
            }
        }
        let mut unique = Vec::with_capacity(cuts.len());
        for c in cuts {
            if !unique.contains(&c) {
                unique.push(c);
            }
        }
        unique
    }

    /// The 4-connected parts on either side of a cut.
    fn split(&self, cut: Cut) -> Vec<Piece> {
        let mut parts = Vec::new();
        for first in [true, false] {
            parts.extend(components(self.w, self.h, self.x0, self.y0, |x, y| {
                let side = match cut {
                    Cut::Row(r) => y < r,
                    Cut::Col(c) => x < c,
                };
                self.get(x as isize, y as isize) && side == first
            }));
        }
        parts
    }

    fn count(&self) -> usize {
        self.cells.iter().filter(|&&c| c).count()
    }
}

/// A cut along a whole grid line of a piece (local index): `Row(y)` separates rows below `y`
/// from the others, `Col(x)` columns left of `x`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cut {
    Row(usize),
    Col(usize),
}

/// Pieces up to this many cells get the best cut sequence found by a search.
const SEARCH_CELLS: usize = 64;
/// Depth of that search (beyond it, the default cut is taken).
const SEARCH_DEPTH: u32 = 3;

/// Cuts `piece` into simple polygons: small pieces (a marker's) by a shallow search for the
/// fewest parts, large ones (a dark sheet's ground) by the default cut.
fn simple_parts(piece: Piece) -> Vec<Piece> {
    let mut out = Vec::new();
    let mut stack = vec![piece];
    while let Some(p) = stack.pop() {
        if p.count() <= SEARCH_CELLS {
            out.extend(search(p, SEARCH_DEPTH));
            continue;
        }
        match p.cuts().first() {
            None => out.push(p),
            Some(&c) => stack.extend(p.split(c)),
        }
    }
    out
}

/// The fewest simple parts found by trying every candidate cut `depth` levels deep.
fn search(p: Piece, depth: u32) -> Vec<Piece> {
    let cuts = p.cuts();
    let options = if depth == 0 {
        &cuts[..cuts.len().min(1)]
    } else {
        &cuts[..]
    };
    let mut best: Option<Vec<Piece>> = None;
    for &c in options {
        let parts: Vec<Piece> = p
            .split(c)
            .into_iter()
            .flat_map(|q| search(q, depth.saturating_sub(1)))
            .collect();
        if best.as_ref().is_none_or(|b| parts.len() < b.len()) {
            best = Some(parts);
        }
    }
    best.unwrap_or_else(|| vec![p])
}

/// 4-connected flood fill over a `w × h` grid from `start` through cells where `free` holds,
/// marking `reached`.
fn flood(
    w: usize,
    h: usize,
    start: (usize, usize),
    reached: &mut [bool],
    free: impl Fn(usize, usize) -> bool,
) {
    if reached[start.1 * w + start.0] || !free(start.0, start.1) {
        return;
    }
    reached[start.1 * w + start.0] = true;
    let mut stack = vec![start];
    while let Some((x, y)) = stack.pop() {
        for (dx, dy) in DIRS {
            let (nx, ny) = (x as isize + dx, y as isize + dy);
            if nx < 0 || ny < 0 || nx >= w as isize || ny >= h as isize {
                continue;
            }
            let (nx, ny) = (nx as usize, ny as usize);
            if !reached[ny * w + nx] && free(nx, ny) {
                reached[ny * w + nx] = true;
                stack.push((nx, ny));
            }
        }
    }
}

/// The 4-connected components of the cells `(x, y)`, `x < w`, `y < h`, for which `inside`
/// holds; `(x0, y0)` is added to the positions of the pieces.
fn components(
    w: usize,
    h: usize,
    x0: usize,
    y0: usize,
    inside: impl Fn(usize, usize) -> bool,
) -> Vec<Piece> {
    let mut seen = vec![false; w * h];
    let mut pieces = Vec::new();
    let mut members = Vec::new();
    for sy in 0..h {
        for sx in 0..w {
            if seen[sy * w + sx] || !inside(sx, sy) {
                continue;
            }
            members.clear();
            seen[sy * w + sx] = true;
            let mut stack = vec![(sx, sy)];
            while let Some((x, y)) = stack.pop() {
                members.push((x, y));
                for (dx, dy) in DIRS {
                    let (nx, ny) = (x as isize + dx, y as isize + dy);
                    if nx < 0 || ny < 0 || nx >= w as isize || ny >= h as isize {
                        continue;
                    }
                    let (nx, ny) = (nx as usize, ny as usize);
                    if !seen[ny * w + nx] && inside(nx, ny) {
                        seen[ny * w + nx] = true;
                        stack.push((nx, ny));
                    }
                }
            }
            let (mut bx0, mut by0, mut bx1, mut by1) = (usize::MAX, usize::MAX, 0, 0);
            for &(x, y) in &members {
                bx0 = bx0.min(x);
                by0 = by0.min(y);
                bx1 = bx1.max(x);
                by1 = by1.max(y);
            }
            let (pw, ph) = (bx1 - bx0 + 1, by1 - by0 + 1);
            let mut cells = vec![false; pw * ph];
            for &(x, y) in &members {
                cells[(y - by0) * pw + (x - bx0)] = true;
            }
            pieces.push(Piece {
                x0: x0 + bx0,
                y0: y0 + by0,
                w: pw,
                h: ph,
                cells,
            });
        }
    }
    pieces
}

#[cfg(test)]
mod tests {
    use super::*;

    fn piece(rows: &[&str]) -> Piece {
        // rows[0] is the top row.
        let h = rows.len();
        let w = rows[0].len();
        let mut cells = vec![false; w * h];
        for (r, line) in rows.iter().enumerate() {
            for (x, ch) in line.chars().enumerate() {
                cells[(h - 1 - r) * w + x] = ch == '#';
            }
        }
        Piece {
            x0: 0,
            y0: 0,
            w,
            h,
            cells,
        }
    }

    fn area(l: &IndexLoop) -> f64 {
        let o: Vec<[f64; 2]> = l.iter().map(|&(x, y)| [x as f64, y as f64]).collect();
        signed_area(&o)
    }

    #[test]
    fn ring_has_outer_and_hole_loops() {
        let p = piece(&["###", "#.#", "###"]);
        let loops = p.loops();
        assert_eq!(loops.len(), 2);
        let areas: Vec<f64> = loops.iter().map(area).collect();
        assert!(areas.contains(&9.0) && areas.contains(&-1.0));
        assert_eq!(
            p.cuts(),
            [Cut::Row(1), Cut::Row(2), Cut::Col(1), Cut::Col(2)]
        );
        // Best split of a ring: two parts (a bar and a U).
        let parts = simple_parts(p);
        assert_eq!(parts.len(), 2);
        assert!(parts.iter().all(|q| q.loops().len() == 1));
    }

    #[test]
    fn diagonal_touch_is_a_defect_and_loops_stay_apart() {
        // A C-shape closed by a diagonal touch at its top right: the saddle is on line 2, and
        // the enclosed cell (a 4-connected hole) on row 1, the lower of the two.
        let p = piece(&["##.", "#.#", "###"]);
        assert_eq!(p.cuts()[0], Cut::Row(1));
        assert!(p.cuts().contains(&Cut::Col(2)));
        let loops = p.loops();
        assert_eq!(loops.len(), 1);
        assert_eq!(area(&loops[0]), 7.0);
        // Cutting along line 2 leaves a U and a bar.
        assert_eq!(simple_parts(p).len(), 2);
    }

    #[test]
    fn l_shape_is_simple() {
        let p = piece(&["#..", "#..", "###"]);
        assert!(p.cuts().is_empty());
        let loops = p.loops();
        assert_eq!(
            loops,
            vec![vec![(3, 0), (3, 1), (1, 1), (1, 3), (0, 3), (0, 0)]]
        );
    }
}
