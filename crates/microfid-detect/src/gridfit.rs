//! The corners of a decoded marker, fitted with every edge of its cell pattern.
//!
//! The edge model of `microfid-subpix` locates the corners from the four outer edges only.
//! Once a marker is decoded its whole pattern is known: every boundary between a bright and a
//! dark cell is an edge too, and all of them are placed by the same homography. Fitting the
//! homography to all of them uses about twice the edge length and averages the texture and
//! illumination errors of the levels over more independent places. [`refine_by_pattern`] does
//! that, for markers whose cells are at least 5 px (smaller ones get the whole-pattern fit of
//! [`crate::markerfit`]).
//!
//! # Model
//!
//! Pixels are in OpenCV's convention (centre of the top-left pixel at (0, 0)), normalised about
//! the marker: `p̂ = (p − c) / s`, `c` the centre of the starting corners and `s` half their
//! mean side (pixels). `G` (3 × 3, `g₃₃ = 1`) maps `p̂` to cell coordinates `(u, v)` (the
//! inverse of the marker's homography). The image line of the cell boundary `u = i` is
//! `lᵢ = g₁ − i·g₃` (rows of `G`), linear in `G`, and the signed distance of a pixel from it is
//! `dᵢ = s · lᵢ·p̃ / ‖(lᵢ₁, lᵢ₂)‖` pixels (positive where `u > i`); likewise `mⱼ = g₂ − j·g₃`
//! for `v = j`. Under an isotropic Gaussian blur σ in the image (optics and pixel integration)
//! the blurred indicator of the wedge `u > k, v > m` is the bivariate normal CDF
//! `Φ₂(d_k/σ, e_m/σ; ρ)`, `ρ` the cosine between the two lines' normals, and by
//! inclusion–exclusion the pixel's bright share is `S = Σ D(k, m)·Φ₂(…)` over the lines
//! around it, `D` the mixed second difference of the cell colours of its 3 × 3 cell
//! neighbourhood (the ground beyond the 6 × 6 cells counts as cells of the ground's colour).
//! This is exact for straight edges meeting at any angle: the product `Φ(d/σ)·Φ(e/σ)` that
//! the edge model uses at its corners is the right-angled case, and on tilted markers it is
//! biased near every junction (at 60° tilt, noise-free, that bias alone gave 0.03–0.05 px
//! corner errors; leaving 2 σ discs around the junctions out instead cost precision).
//! The pixel's value is
//! `I = A + (B − A)·S` with a dark level `A` and a bright level `B`.
//!
//! # Levels
//!
//! Gradients, vignetting and texture make the levels drift over the marker, and one level
//! pair for the whole marker shifts every edge (what the edge model's per-piece levels fix on
//! the outer ring). Every pixel is assigned to its nearest pattern edge (at the starting
//! geometry, so the assignment does not move during the fit), every edge is cut into pieces of
//! about [`PIECE_PX`], and each piece has its own level pair, each linear along the piece
//! (`A = a₀ + a₁t`, `B = b₀ + b₁t`, `t` from −1 to 1). The levels enter linearly and each
//! touches one piece, so the Gauss–Newton normal equations are eliminated piece by piece
//! (Schur complement) and a step costs time linear in the number of pieces. As in the edge
//! model, the local levels are nuisance parameters that cost precision where the levels do
//! not vary, so the fit selects: it also fits one level pair for the whole marker, each level
//! affine in the image (`a₀ + a₁x̂ + a₂ŷ`, which follows a plain illumination gradient), and
//! keeps the pieces only when their residual is lower by more than the extra parameters
//! explain (a χ² test at [`PIECES_SIGMAS`] standard deviations).
//!
//! # Cost
//!
//! The fit samples every pixel within [`BAND_SIGMAS`] σ + [`BAND_PX`] of a pattern edge.
//! Subsampling the band of large markers (the sample lattice supports it) cost more
//! precision than the extra edges win, so markers with more than [`MAX_SAMPLES`] band pixels
//! keep the edge model's corners instead. The per-pixel model (two families of four lines,
//! bivariate normal CDFs near junctions) and 6–10 passes over the samples (levels, then
//! Levenberg–Marquardt damping the geometry only, then the level-model selection) make the fit
//! cost about 30 ms of CPU for a 65 px marker: far more than the rest of the detection, which
//! is why `DetectorConfig::pattern_fit` is off by default.

use image::GrayImage;
use microfid_codec::ImageCells;
use nalgebra::{Matrix3, Point2, SMatrix, SVector, Vector3};

use crate::cells::{CELL_SQUARE, cell_homography};

/// Geometry parameters: `g₁₁, g₁₂, g₁₃, g₂₁, g₂₂, g₂₃, g₃₁, g₃₂` of `G`, then the blur σ.
const NG: usize = 9;
/// Index of σ in the geometry parameters.
const SIGMA: usize = 8;
type GMat = SMatrix<f64, NG, NG>;
type GVec = SVector<f64, NG>;

/// Beyond this many σ from a line its CDF is taken as exactly 0 or 1 (`Φ(−5) ≈ 2.9e-7`).
const Z_CUTOFF: f64 = 5.0;
/// Half-width of the sampled band around every pattern edge: this many blur σ…
pub const BAND_SIGMAS: f64 = 4.0;
/// …plus this many pixels.
pub const BAND_PX: f64 = 1.0;
/// Most pixels one fit samples: markers with more band pixels (about 110 px and larger at
/// blur σ 1.2) are not refit.
pub const MAX_SAMPLES: usize = 10_000;
/// Length of the level pieces along the edges (pixels) when every band pixel is sampled.
pub const PIECE_PX: f64 = 10.0;
/// Fewest samples a level piece should have on average: subsampled markers get pieces long
/// enough for this.
const MIN_PIECE_SAMPLES: f64 = 48.0;
/// Most Levenberg–Marquardt steps tried.
const MAX_STEPS: usize = 8;
/// The fit stops when a step moves no corner by more than this (pixels).
const STEP_TOLERANCE_PX: f64 = 1e-3;
/// The piecewise levels are kept when the residual sum of squares falls by more than
/// `k + PIECES_SIGMAS · √(2k)` noise variances below the one affine pair's, `k` the number of
/// extra level parameters.
pub const PIECES_SIGMAS: f64 = 3.0;
/// Most a fitted corner may move from the starting one, in cells: more means the fit went
/// somewhere else (a neighbour, a wrong pattern), and the starting corners are kept.
pub const MAX_CORNER_MOVE_CELLS: f64 = 0.15;
/// Ridge added to every level block, relative to its largest diagonal entry, so a piece whose
/// pixels do not determine a level leaves it where it is.
const LEVEL_RIDGE: f64 = 1e-9;
/// Smallest blur σ (pixels) the fit may reach: below it the model's derivatives vanish
/// between pixels.
const MIN_SIGMA_PX: f64 = 0.25;

/// Result of [`refine_by_pattern`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridFit {
    /// The refined corners, in the order given (cell coordinates (0,0), (6,0), (6,6), (0,6)).
    pub corners: [Point2<f64>; 4],
    /// The refined homography from cell coordinates to pixels.
    pub homography: Matrix3<f64>,
    /// The fitted effective blur σ, pixels.
    pub blur_sigma: f64,
    /// RMS residual of the kept fit, grey levels.
    pub rms: f64,
    /// Number of level pieces of the kept fit (1: one affine level pair for the marker).
    pub pieces: usize,
    /// Number of pixels sampled.
    pub samples: usize,
}

/// Refines the corners of a decoded marker with every edge of its pattern (module docs).
///
/// `corners`: the starting corners, pixels, for cell coordinates (0,0), (6,0), (6,6), (0,6);
/// `blur_sigma`: the starting blur σ, pixels; `bright[j][i]`: whether cell `(i, j)` (column
/// `i` along `u`, row `j` along `v`) is bright; `ground_bright`: whether the ground around the
/// marker is. `None` when the geometry degenerates, the marker is too close to the image's
/// edge, the fit does not converge, or the result is implausible (a corner moved by more than
/// [`MAX_CORNER_MOVE_CELLS`] of a cell, or the blur left its range): then keep the corners.
#[must_use]
pub fn refine_by_pattern(
    image: &GrayImage,
    corners: &[Point2<f64>; 4],
    blur_sigma: f64,
    bright: &ImageCells<bool>,
    ground_bright: bool,
) -> Option<GridFit> {
    if !(blur_sigma.is_finite() && blur_sigma > MIN_SIGMA_PX) {
        return None;
    }
    let frame = Frame::of(corners)?;
    let mut theta0 = frame.theta_of(&cell_homography(corners).ok()?)?;
    theta0[SIGMA] = blur_sigma;
    let pattern = Pattern::new(bright, ground_bright);
    let layout = Layout::new(&frame, &theta0, &pattern, blur_sigma)?;
    let samples = Samples::collect(image, &frame, &theta0, &layout)?;
    let (kept, n_pieces) = select_levels(&samples, &frame, &pattern, &layout, &theta0)?;
    let homography = frame.homography_of(&kept.theta)?;
    let fitted = corners_of(&homography)?;
    let cell_px = frame.s / 3.0;
    let moved = fitted
        .iter()
        .zip(corners)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    let sigma = kept.theta[SIGMA];
    let plausible = moved < MAX_CORNER_MOVE_CELLS * cell_px
        && sigma > MIN_SIGMA_PX
        && sigma < 3.0 * blur_sigma.max(1.0);
    plausible.then(|| GridFit {
        corners: fitted,
        homography,
        blur_sigma: sigma,
        rms: (kept.rss / samples.len() as f64).sqrt(),
        pieces: n_pieces,
        samples: samples.len(),
    })
}

/// The normalisation of pixel coordinates about the marker: `p̂ = (p − c) / s`.
#[derive(Debug, Clone, Copy)]
struct Frame {
    /// Centre of the starting corners, pixels.
    cx: f64,
    cy: f64,
    /// Half the mean side of the starting corners, pixels.
    s: f64,
}

impl Frame {
    /// The frame of a quad; `None` when it is degenerate.
    fn of(corners: &[Point2<f64>; 4]) -> Option<Self> {
        let cx = corners.iter().map(|p| p.x).sum::<f64>() / 4.0;
        let cy = corners.iter().map(|p| p.y).sum::<f64>() / 4.0;
        let side = (0..4)
            .map(|i| (corners[(i + 1) % 4] - corners[i]).norm())
            .sum::<f64>()
            / 4.0;
        (side.is_finite() && side > 1.0).then_some(Self {
            cx,
            cy,
            s: 0.5 * side,
        })
    }

    /// The parameters (`G` with `g₃₃ = 1`, blur 0) of the cell → pixel homography `h`.
    fn theta_of(&self, h: &Matrix3<f64>) -> Option<GVec> {
        let n = Matrix3::new(
            1.0 / self.s,
            0.0,
            -self.cx / self.s,
            0.0,
            1.0 / self.s,
            -self.cy / self.s,
            0.0,
            0.0,
            1.0,
        );
        let g = (n * h).try_inverse()?;
        let g33 = g[(2, 2)];
        if !(g33.is_finite() && g33.abs() > 1e-12) {
            return None;
        }
        let g = g / g33;
        Some(GVec::from_column_slice(&[
            g[(0, 0)],
            g[(0, 1)],
            g[(0, 2)],
            g[(1, 0)],
            g[(1, 1)],
            g[(1, 2)],
            g[(2, 0)],
            g[(2, 1)],
            0.0,
        ]))
    }

    /// The cell → pixel homography of the parameters `theta`.
    fn homography_of(&self, theta: &GVec) -> Option<Matrix3<f64>> {
        let g = Matrix3::new(
            theta[0], theta[1], theta[2], theta[3], theta[4], theta[5], theta[6], theta[7], 1.0,
        );
        let denorm = Matrix3::new(self.s, 0.0, self.cx, 0.0, self.s, self.cy, 0.0, 0.0, 1.0);
        Some(denorm * g.try_inverse()?)
    }

    /// The normalised coordinates of pixel `(x, y)`.
    fn normalise(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.cx) / self.s, (y - self.cy) / self.s)
    }
}

/// The images of the corners (0,0), (6,0), (6,6), (0,6) through `h`.
fn corners_of(h: &Matrix3<f64>) -> Option<[Point2<f64>; 4]> {
    let mut out = [Point2::origin(); 4];
    for (o, c) in out.iter_mut().zip(&CELL_SQUARE) {
        *o = microfid_pose::dehomogenize(&(h * Vector3::new(c.x, c.y, 1.0)))?;
    }
    Some(out)
}

/// The cell colours on the grid extended by two cells of ground on every side.
#[derive(Debug, Clone, Copy)]
struct Pattern {
    /// `value[j + 2][i + 2]`: 1 for a bright cell `(i, j)`, 0 for a dark one, `i, j ∈ −2..8`.
    value: [[f64; 10]; 10],
}

impl Pattern {
    fn new(bright: &ImageCells<bool>, ground_bright: bool) -> Self {
        let ground = if ground_bright { 1.0 } else { 0.0 };
        let mut value = [[ground; 10]; 10];
        for (j, row) in bright.iter().enumerate() {
            for (i, &b) in row.iter().enumerate() {
                value[j + 2][i + 2] = if b { 1.0 } else { 0.0 };
            }
        }
        Self { value }
    }

    /// The colour of cell `(i, j)` (ground outside the extended grid).
    fn at(&self, i: i32, j: i32) -> f64 {
        let (a, b) = (i + 2, j + 2);
        if (0..10).contains(&a) && (0..10).contains(&b) {
            self.value[b as usize][a as usize]
        } else {
            self.value[0][0]
        }
    }
}

/// Fits the piecewise levels and, unless the χ² test of the module docs keeps them, the one
/// affine level pair; returns the kept fit and its number of level pieces.
fn select_levels(
    samples: &Samples,
    frame: &Frame,
    pattern: &Pattern,
    layout: &Layout,
    theta0: &GVec,
) -> Option<(Fitted, usize)> {
    let pieces = Model::<2> {
        samples,
        frame,
        pattern,
        basis: |s| (s.piece, [1.0, s.t]),
        blocks: layout.pieces,
    };
    let affine = Model::<3> {
        samples,
        frame,
        pattern,
        basis: |s| (0, [1.0, s.x, s.y]),
        blocks: 1,
    };
    let Some(p) = pieces.fit::<4>(theta0) else {
        return Some((affine.fit::<6>(theta0)?, 1));
    };
    if layout.pieces <= 1 {
        return Some((p, layout.pieces));
    }
    // The affine pair's residual at the pieces' geometry bounds its best one from above: if
    // even that is not significantly worse, the pieces are not needed.
    let extra = (4 * layout.pieces).saturating_sub(6) as f64;
    let dof = samples.len().saturating_sub(NG + 4 * layout.pieces).max(1) as f64;
    let threshold = (extra + PIECES_SIGMAS * (2.0 * extra).sqrt()) * p.rss / dof;
    let affine_rss = affine.levels_only_rss::<6>(&p.theta)?;
    if affine_rss - p.rss > threshold {
        return Some((p, layout.pieces));
    }
    Some(match affine.fit::<6>(&p.theta) {
        Some(a) => (a, 1),
        None => (p, layout.pieces),
    })
}

mod layout;
mod model;
mod solve;

use layout::{Layout, Samples};
use solve::{Fitted, Model};

#[cfg(test)]
mod tests;
