//! Unwarping a candidate to the 6 × 6 grid and reading each cell (paper section 3.3).
//!
//! The paper samples 2 × 2 pixels per cell; here every cell is averaged over its inner area
//! (the central [`INNER_FRACTION`] of the cell on each axis, away from the blurred cell
//! edges) with bilinear samples mapped through the candidate's homography, and the S/D decision
//! uses a per-marker threshold between the two cell classes.

use image::GrayImage;
use microfid_codec::{CELL_COUNT, GRID_SIZE, ImageCells, Polarity, SIDE_CELLS};
use microfid_pose::{PoseError, dehomogenize, homography_from_square};
use microfid_subpix::{NormalGrid, bilinear};
use nalgebra::{Matrix3, Point2, SMatrix, SVector, Vector3};

/// The marker's outer corners in cell units, in the detector's candidate order (clockwise on
/// the image): the homography from these to a candidate's corners maps cell coordinates
/// `(u, v)` (0..=6, `u` along the first edge) to pixels.
pub const CELL_SQUARE: [Point2<f64>; 4] = [
    Point2::new(0.0, 0.0),
    Point2::new(6.0, 0.0),
    Point2::new(6.0, 6.0),
    Point2::new(0.0, 6.0),
];

/// The homography from cell coordinates (`(u, v)`, 0..=6 over the outer square,
/// [`CELL_SQUARE`]) to the pixels of a candidate whose corners are `corners` in the same
/// order ([`homography_from_square`]: the DLT's result in closed form).
///
/// # Errors
/// [`PoseError`] for non-finite, repeated or collinear corners.
pub fn cell_homography(corners: &[Point2<f64>; 4]) -> Result<Matrix3<f64>, PoseError> {
    homography_from_square(SIDE_CELLS, corners)
}

/// Fraction of a cell's side, centred, that is averaged when reading the cell.
pub const INNER_FRACTION: f64 = 0.6;

/// Mean grey level of every cell of a candidate, in image order: `means[row][col]` where `col`
/// runs along the candidate's first edge (corner 0 → corner 1) and `row` along its last edge
/// (corner 0 → corner 3), both 0..GRID_SIZE.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellMeans {
    /// Mean grey level per cell, in grey levels (0..=255).
    pub means: ImageCells<f64>,
}

/// The two-class reading of a candidate's cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellReading {
    /// `true` where the cell is brighter than the marker's threshold, in the layout of
    /// [`CellMeans::means`].
    pub bright: ImageCells<bool>,
    /// The per-marker threshold, in grey levels.
    pub threshold: f64,
    /// Mean of the bright class minus mean of the dark class, in grey levels.
    pub contrast: f64,
    /// Smallest |mean − threshold| over all cells relative to half the contrast, in [0, 1].
    pub confidence: f64,
}

/// Averages every cell over its inner area.
///
/// `h` maps cell coordinates `(u, v, 1)` (0..=6 over the outer square, `u` along the first edge,
/// `v` along the last) to homogeneous image pixels. `samples_per_axis` bilinear samples per
/// cell and axis are taken (≥ 1). Returns `None` when the outer square does not map to finite
/// pixels throughout (a corner at infinity, or the square across the horizon line).
pub fn sample_cells(
    image: &GrayImage,
    h: &Matrix3<f64>,
    samples_per_axis: usize,
) -> Option<CellMeans> {
    let n = samples_per_axis.max(1);
    let map = CellMap::new(h)?;
    let mut means = [[0.0; GRID_SIZE]; GRID_SIZE];
    let step = INNER_FRACTION / n as f64;
    let start = 0.5 - INNER_FRACTION / 2.0 + step / 2.0;
    for (row, means_row) in means.iter_mut().enumerate() {
        for (col, mean) in means_row.iter_mut().enumerate() {
            let mut sum = 0.0;
            for sy in 0..n {
                let v = row as f64 + start + step * sy as f64;
                for sx in 0..n {
                    let u = col as f64 + start + step * sx as f64;
                    let (x, y) = map.apply(u, v);
                    sum += bilinear(image, x, y);
                }
            }
            *mean = sum / (n * n) as f64;
        }
    }
    Some(CellMeans { means })
}

/// A homography from cell coordinates to pixels that is known to be finite over the whole
/// outer square (`0..=6` on both axes), so that points inside it map without a check each.
#[derive(Debug, Clone, Copy)]
struct CellMap {
    h: [[f64; 3]; 3],
}

impl CellMap {
    /// `None` unless every entry is finite and the four outer corners map to finite points
    /// with the homogeneous `w` of one sign: `w` is affine in `(u, v)`, so it then keeps that
    /// sign, away from 0, over the whole square.
    fn new(h: &Matrix3<f64>) -> Option<Self> {
        if !h.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut sign = 0.0;
        for c in &CELL_SQUARE {
            let q = h * Vector3::new(c.x, c.y, 1.0);
            dehomogenize(&q)?;
            if sign * q.z < 0.0 {
                return None;
            }
            sign = q.z;
        }
        let h = std::array::from_fn(|r| std::array::from_fn(|c| h[(r, c)]));
        Some(Self { h })
    }

    /// The pixel of cell coordinates `(u, v)` inside the outer square.
    #[inline]
    fn apply(&self, u: f64, v: f64) -> (f64, f64) {
        let [r0, r1, r2] = &self.h;
        let inv_w = 1.0 / (r2[0] * u + r2[1] * v + r2[2]);
        (
            (r0[0] * u + r0[1] * v + r0[2]) * inv_w,
            (r1[0] * u + r1[1] * v + r1[2]) * inv_w,
        )
    }
}

/// Smallest mean cell (pixels; 18 px candidates) at which a decoded candidate is checked to
/// be a 6 × 6 grid: from 5 px with [`grid_fit_errors`] against 5 × 5, 7 × 7 and 8 × 8, from
/// this floor with [`grid_core_errors`] against the coarser 5 × 5 only (whose cells are then
/// 3.6 px or more). Bordered 5 × 5 grids of 23–30 px read as markers without the latter
/// (`tests/lookalike_grids.rs`, `examples/die_frames.rs`, measured with it disabled).
pub const GRID_CHECK_MIN_CELL_PX: f64 = 3.0;

/// Grid sizes [`grid_fit_errors`] compares: the marker's 6 and its neighbours that are not
/// divisors or multiples of it (a 3 × 3 or 12 × 12 model also explains a 6 × 6 pattern).
pub const GRID_SIZES: [usize; 4] = [5, 6, 7, 8];

/// Samples per marker side for [`grid_fit_errors`] (a multiple of 5 and 6, so that those
/// grids get whole samples; the cells of 7- and 8-grids get 4 or 5 and 3 or 4). 900 samples
/// a candidate (about 30 µs): the check runs on decoded candidates only.
const GRID_CHECK_SAMPLES: usize = 30;

/// How well `n × n` cells of constant grey explain the candidate, for each `n` of
/// [`GRID_SIZES`]: the residual sum of squares of a piecewise-constant fit on a regular
/// `GRID_CHECK_SAMPLES`² lattice of bilinear samples over the outer square (cell coordinates
/// 0..=6 through `h`, as for [`sample_cells`]). A marker is best explained by its own 6 × 6
/// grid; a bordered 5 × 5, 7 × 7 or 8 × 8 structure (test patterns, perforated plates) by its
/// own. `None` as for [`sample_cells`].
pub fn grid_fit_errors(image: &GrayImage, h: &Matrix3<f64>) -> Option<[f64; GRID_SIZES.len()]> {
    grid_fit_errors_visible(image, h, None)
}

/// [`grid_fit_errors`] without the samples an occluder hides, for every grid alike: with
/// `hidden = Some((side, depths))`, those within `depths[c]` cells of candidate side `side`
/// in column `c` along it ([`crate::occluded::along_and_depth`]).
pub fn grid_fit_errors_visible(
    image: &GrayImage,
    h: &Matrix3<f64>,
    hidden: Option<(usize, [f32; 6])>,
) -> Option<[f64; GRID_SIZES.len()]> {
    Some(grid_residuals(image, h, 1.0, hidden)?.map(|(rss, _)| rss))
}

/// As [`grid_fit_errors`], on each grid's cell cores only: the samples within the central
/// `core` fraction (0 to 1) of their cell on both axes, as a mean squared residual per
/// sample used (grey levels²). Blur spreads every boundary over its neighbours, and on small
/// cells the samples near the boundaries dominate the whole-cell residual, whatever the
/// grid; away from them the right grid's cells are flat and a wrong grid's cores still
/// straddle the pattern's real boundaries. `None` as for [`sample_cells`].
pub fn grid_core_errors(
    image: &GrayImage,
    h: &Matrix3<f64>,
    core: f64,
) -> Option<[f64; GRID_SIZES.len()]> {
    Some(grid_residuals(image, h, core, None)?.map(|(rss, count)| {
        if count > 0 {
            rss / f64::from(count)
        } else {
            f64::INFINITY
        }
    }))
}

/// The piecewise-constant fits of [`grid_fit_errors`] over the samples within the central
/// `core` fraction of their cell and not `hidden` ([`grid_fit_errors_visible`]): per grid
/// size, the residual sum of squares and the number of samples used.
fn grid_residuals(
    image: &GrayImage,
    h: &Matrix3<f64>,
    core: f64,
    hidden: Option<(usize, [f32; 6])>,
) -> Option<[(f64, u32); GRID_SIZES.len()]> {
    let m = GRID_CHECK_SAMPLES;
    // Per grid size: Σv and Σv² and the count of every cell.
    let mut sums: [Vec<(f64, f64, u32)>; GRID_SIZES.len()] =
        std::array::from_fn(|g| vec![(0.0, 0.0, 0); GRID_SIZES[g] * GRID_SIZES[g]]);
    // The cell column (and row) of every sample index per grid size, or `None` outside the
    // cell's core: no division per sample.
    let half = 0.5 * core.clamp(0.0, 1.0);
    let cell_of: [[Option<usize>; GRID_CHECK_SAMPLES]; GRID_SIZES.len()] =
        std::array::from_fn(|g| {
            std::array::from_fn(|i| {
                let n = GRID_SIZES[g];
                let at = (i as f64 + 0.5) * n as f64 / m as f64;
                let cell = i * n / m;
                ((at - cell as f64 - 0.5).abs() <= half + 1e-9).then_some(cell)
            })
        });
    let map = CellMap::new(h)?;
    for j in 0..m {
        let v = 6.0 * (j as f64 + 0.5) / m as f64;
        for i in 0..m {
            let u = 6.0 * (i as f64 + 0.5) / m as f64;
            if let Some((side, depths)) = hidden {
                let (along, depth) = crate::occluded::along_and_depth(side, u, v);
                let column = (along.max(0.0) as usize).min(GRID_SIZE - 1);
                if depth < f64::from(depths[column]) {
                    continue;
                }
            }
            let (x, y) = map.apply(u, v);
            let value = bilinear(image, x, y);
            for (g, &n) in GRID_SIZES.iter().enumerate() {
                let (Some(row), Some(col)) = (cell_of[g][j], cell_of[g][i]) else {
                    continue;
                };
                let s = &mut sums[g][row * n + col];
                s.0 += value;
                s.1 += value * value;
                s.2 += 1;
            }
        }
    }
    Some(std::array::from_fn(|g| {
        sums[g]
            .iter()
            .filter(|s| s.2 > 0)
            .fold((0.0, 0), |(rss, used), &(sum, sq, count)| {
                (rss + sq - sum * sum / f64::from(count), used + count)
            })
    }))
}

/// Splits the 36 cell means into a bright and a dark class with Otsu's criterion (the split of
/// the sorted values that maximises the between-class variance) and places the threshold midway
/// between the class means.
pub fn classify(cells: &CellMeans) -> CellReading {
    classify_known(cells, &[[true; GRID_SIZE]; GRID_SIZE])
}

/// [`classify`] over the cells that are `known` only (those not hidden by an occluder): the
/// classes, the threshold and the confidence come from them; an unknown cell is labelled by the
/// threshold all the same. With fewer than two known cells the contrast and the confidence are
/// 0.
pub fn classify_known(cells: &CellMeans, known: &ImageCells<bool>) -> CellReading {
    let mut values = [0.0f64; CELL_COUNT];
    let mut n = 0;
    for (v, _) in cells
        .means
        .iter()
        .flatten()
        .zip(known.iter().flatten())
        .filter(|(_, k)| **k)
    {
        values[n] = *v;
        n += 1;
    }
    let values = &mut values[..n];
    values.sort_unstable_by(f64::total_cmp);
    let total: f64 = values.iter().sum();
    let mut best = (f64::NEG_INFINITY, n / 2);
    let mut low_sum = 0.0;
    for split in 1..n {
        low_sum += values[split - 1];
        let n_low = split as f64;
        let n_high = (n - split) as f64;
        let m_low = low_sum / n_low;
        let m_high = (total - low_sum) / n_high;
        let between = n_low * n_high * (m_high - m_low) * (m_high - m_low);
        if between > best.0 {
            best = (between, split);
        }
    }
    let split = best.1;
    let (m_low, m_high) = if n < 2 {
        let m = values.first().copied().unwrap_or(0.0);
        (m, m)
    } else {
        (
            values[..split].iter().sum::<f64>() / split as f64,
            values[split..].iter().sum::<f64>() / (n - split) as f64,
        )
    };
    let threshold = 0.5 * (m_low + m_high);
    let contrast = m_high - m_low;
    let half = (0.5 * contrast).max(1e-9);
    let mut bright = [[false; GRID_SIZE]; GRID_SIZE];
    let mut confidence = if n < 2 { 0.0 } else { 1.0f64 };
    for (row, bright_row) in bright.iter_mut().enumerate() {
        for (col, b) in bright_row.iter_mut().enumerate() {
            let v = cells.means[row][col];
            *b = v > threshold;
            if known[row][col] {
                confidence = confidence.min((v - threshold).abs() / half);
            }
        }
    }
    CellReading {
        bright,
        threshold,
        contrast,
        confidence: confidence.clamp(0.0, 1.0),
    }
}

/// Re-reads the cells with a model of the blur's cross-talk between neighbouring cells.
///
/// On small markers (2–3 px cells) blur pulls an isolated cell's mean well towards its
/// neighbours' colour, so one threshold for all cells (as in [`classify`]) misreads isolated
/// cells. This fits, by least squares over the 36 cells, the linear model
/// `mean = a + b·own + c·(bright 4-neighbours) + d·(bright diagonal neighbours)` to the current
/// labels (cells outside the marker are ground, the colour opposite to the border of
/// `polarity`), then relabels every cell to whichever colour the model
/// predicts closer given its neighbours' labels, and repeats until nothing changes (at most
/// four rounds). Starts from `first` (usually [`classify`]'s reading) and returns it unchanged
/// when the fit is degenerate (the own-colour weight `b` must dominate the neighbours').
///
/// The returned confidence is the smallest margin over the cells: how much closer the chosen
/// colour's prediction is than the other's, relative to `b`, in [0, 1].
pub fn equalize(cells: &CellMeans, first: &CellReading, polarity: Polarity) -> CellReading {
    let ground = polarity.is_bright(false);
    let mut labels = first.bright;
    let neighbours =
        |labels: &ImageCells<bool>, r: usize, c: usize| bright_neighbours(labels, ground, r, c);
    let mut fit = None;
    for _ in 0..4 {
        let Some(coef) = neighbour_model(cells, &labels, ground) else {
            return *first;
        };
        fit = Some(coef);
        let mut next = labels;
        for (r, next_row) in next.iter_mut().enumerate() {
            for (c, n) in next_row.iter_mut().enumerate() {
                let (n4, n8) = neighbours(&labels, r, c);
                let dark = coef[0] + coef[2] * n4 + coef[3] * n8;
                let m = cells.means[r][c];
                *n = (m - dark - coef[1]).abs() < (m - dark).abs();
            }
        }
        if next == labels {
            break;
        }
        labels = next;
    }
    let Some(coef) = fit else {
        return *first;
    };
    let mut confidence = 1.0f64;
    for (r, row) in labels.iter().enumerate() {
        for (c, &b) in row.iter().enumerate() {
            let (n4, n8) = neighbours(&labels, r, c);
            let dark = coef[0] + coef[2] * n4 + coef[3] * n8;
            let m = cells.means[r][c];
            let (own, other) = if b {
                ((m - dark - coef[1]).abs(), (m - dark).abs())
            } else {
                ((m - dark).abs(), (m - dark - coef[1]).abs())
            };
            confidence = confidence.min((other - own) / coef[1]);
        }
    }
    CellReading {
        bright: labels,
        threshold: first.threshold,
        contrast: first.contrast,
        confidence: confidence.clamp(0.0, 1.0),
    }
}

/// The bright 4-neighbours and diagonal neighbours of cell `(r, c)` under `labels`, cells
/// outside the marker counted as `ground`.
fn bright_neighbours(labels: &ImageCells<bool>, ground: bool, r: usize, c: usize) -> (f64, f64) {
    let label_at = |r: i32, c: i32| -> bool {
        if (0..GRID_SIZE as i32).contains(&r) && (0..GRID_SIZE as i32).contains(&c) {
            labels[r as usize][c as usize]
        } else {
            ground
        }
    };
    let (r, c) = (r as i32, c as i32);
    let n4 = [(r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)]
        .iter()
        .filter(|&&(y, x)| label_at(y, x))
        .count();
    let n8 = [
        (r - 1, c - 1),
        (r - 1, c + 1),
        (r + 1, c - 1),
        (r + 1, c + 1),
    ]
    .iter()
    .filter(|&&(y, x)| label_at(y, x))
    .count();
    (n4 as f64, n8 as f64)
}

/// The least-squares fit of [`equalize`]'s model `(a, b, c, d)` to the cell means under
/// `labels`; `None` when it is degenerate or unphysical (the cell's own colour must outweigh
/// all its neighbours together).
fn neighbour_model(
    cells: &CellMeans,
    labels: &ImageCells<bool>,
    ground: bool,
) -> Option<nalgebra::Vector4<f64>> {
    let mut ata = nalgebra::Matrix4::<f64>::zeros();
    let mut atb = nalgebra::Vector4::<f64>::zeros();
    for r in 0..GRID_SIZE {
        for c in 0..GRID_SIZE {
            let (n4, n8) = bright_neighbours(labels, ground, r, c);
            let x = nalgebra::Vector4::new(1.0, f64::from(u8::from(labels[r][c])), n4, n8);
            ata += x * x.transpose();
            atb += x * cells.means[r][c];
        }
    }
    let coef = ata.lu().solve(&atb)?;
    (coef[1] > 0.0 && coef[1] > 4.0 * coef[2].abs() + 4.0 * coef[3].abs() - coef[1]).then_some(coef)
}

/// Unknowns of [`fit_cells`]: the ground level and the 36 cells.
pub const FIT_UNKNOWNS: usize = 37;

/// Reads the cells by fitting the blurred 6 × 6 pattern to the pixels: a deconvolution of the
/// marker through the blur that the corner refinement measured.
///
/// On small markers (cells of 2–4 px) the blur mixes every cell with its neighbours, and
/// sampling cell centres ([`sample_cells`]) reads isolated cells wrong. Here every pixel of
/// the marker and of a margin of ground around it is modelled as
/// `I(p) = g · K_out(p) + Σ c_ij · K_ij(p)`, where `K_ij(p)` is the blurred indicator of cell
/// `(i, j)` (a product of two normal-CDF differences in cell coordinates, the image blur
/// `blur_sigma_px` mapped through the homography's local scale at the marker's centre),
/// `K_out` that of the ground outside, `c_ij` the cell's unblurred grey level and `g` the
/// ground's. The 37 levels are solved by linear least squares; the cells' levels come back as
/// [`CellMeans`] (in grey levels, comparable with [`sample_cells`]'s, but free of the blur), for
/// [`classify`].
///
/// `h` maps cell coordinates `(u, v, 1)` (0..=6) to image pixels, as in [`sample_cells`].
/// `blur_sigma_px` is the effective blur (optics and pixel integration, as fitted by the edge
/// model), pixels. Returns `None` when the homography is degenerate, the marker leaves the
/// image, the blur is not positive, or the system is singular.
///
/// The separable PSF ignores the shear a strong tilt gives it in cell coordinates; its cost
/// grows with the marker's area (about 20 µs for a 14 px marker). The detector does not
/// threshold these levels: it reads small cells with [`crate::codebook::match_codeword`] on
/// the same normal equations ([`CellSystem`]), which scores only valid patterns and makes
/// fewer mistakes than deconvolving and thresholding cell by cell.
pub fn fit_cells(image: &GrayImage, h: &Matrix3<f64>, blur_sigma_px: f64) -> Option<CellMeans> {
    CellSystem::build(image, h, blur_sigma_px)?.solve()
}

/// The blurred footprint of the 6 × 6 cells on the image, as [`fit_cells`] models it.
///
/// `h` maps cell coordinates `(u, v, 1)` to image pixels. The image blur `σ` (pixels) becomes
/// `σ_u`, `σ_v` in cell units through the homography's local scale at the marker's centre, and
/// the share of pixel `p`'s blurred response from column `i` of cells is
/// `Φ((i + 1 − u)/σ_u) − Φ((i − u)/σ_u)` (likewise for rows), with `(u, v)` the cell
/// coordinates of `p`: a separable Gaussian PSF in cell coordinates, which ignores the shear
/// a strong tilt gives it.
#[derive(Debug, Clone, Copy)]
pub struct CellPsf {
    h: Matrix3<f64>,
    hinv: Matrix3<f64>,
    sigma_u: f64,
    sigma_v: f64,
    /// The boundaries' responses along u and v (σ_u and σ_v).
    grid_u: NormalGrid,
    grid_v: NormalGrid,
}

/// The pixels of a marker and of a margin of ground around it (see [`CellPsf::region`]).
#[derive(Debug, Clone, Copy)]
pub struct CellRegion {
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
    lo: f64,
    hi: f64,
    hinv: Matrix3<f64>,
}

impl CellRegion {
    /// Every pixel of the region, row by row, as `((x, y), (u, v), value)`: its position,
    /// its cell coordinates (those of [`CellPsf::to_cells`]) and its grey level.
    pub fn pixels<'a>(
        &'a self,
        image: &'a GrayImage,
    ) -> impl Iterator<Item = ((u32, u32), (f64, f64), f64)> + 'a {
        let raw = image.as_raw();
        let stride = image.width() as usize;
        (self.y0..=self.y1)
            .flat_map(move |y| (self.x0..=self.x1).map(move |x| (x, y)))
            .filter_map(move |(x, y)| {
                let w = dehomogenize(&(self.hinv * Vector3::new(f64::from(x), f64::from(y), 1.0)))?;
                let (u, v) = (w.x, w.y);
                (u >= self.lo && u <= self.hi && v >= self.lo && v <= self.hi).then(|| {
                    let value = f64::from(raw[y as usize * stride + x as usize]);
                    ((x, y), (u, v), value)
                })
            })
    }
}

impl CellPsf {
    /// The footprint through `h` under an image blur of `blur_sigma_px` pixels; `None` for a
    /// degenerate homography or a blur that is not positive.
    #[must_use]
    pub fn new(h: &Matrix3<f64>, blur_sigma_px: f64) -> Option<Self> {
        if !(blur_sigma_px.is_finite() && blur_sigma_px > 0.0) {
            return None;
        }
        let hinv = h.try_inverse()?;
        let mut psf = Self {
            h: *h,
            hinv,
            sigma_u: 1.0,
            sigma_v: 1.0,
            grid_u: NormalGrid::new(1.0)?,
            grid_v: NormalGrid::new(1.0)?,
        };
        // Blur in cell units along u and v: the image blur times the length of the gradient of
        // u (resp. v) with respect to the pixel position, at the centre.
        let (cx, cy) = psf.to_image(3.0, 3.0)?;
        let (ux0, vx0) = psf.to_cells(cx - 0.5, cy)?;
        let (ux1, vx1) = psf.to_cells(cx + 0.5, cy)?;
        let (uy0, vy0) = psf.to_cells(cx, cy - 0.5)?;
        let (uy1, vy1) = psf.to_cells(cx, cy + 0.5)?;
        psf.sigma_u = blur_sigma_px * (ux1 - ux0).hypot(uy1 - uy0);
        psf.sigma_v = blur_sigma_px * (vx1 - vx0).hypot(vy1 - vy0);
        if !(psf.sigma_u > 1e-6 && psf.sigma_v > 1e-6) {
            return None;
        }
        psf.grid_u = NormalGrid::new(psf.sigma_u)?;
        psf.grid_v = NormalGrid::new(psf.sigma_v)?;
        Some(psf)
    }

    /// Cell coordinates of image point `(x, y)`.
    #[must_use]
    pub fn to_cells(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        dehomogenize(&(self.hinv * Vector3::new(x, y, 1.0))).map(|w| (w.x, w.y))
    }

    /// The homography from image pixels to cell coordinates (homogeneous, not normalised):
    /// the inverse of the one given to [`CellPsf::new`].
    #[must_use]
    pub fn image_to_cells(&self) -> &Matrix3<f64> {
        &self.hinv
    }

    /// Image point of cell coordinates `(u, v)`.
    #[must_use]
    pub fn to_image(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        dehomogenize(&(self.h * Vector3::new(u, v, 1.0))).map(|p| (p.x, p.y))
    }

    /// The marker plus a ground margin (far enough for the border's blur to fade, between half
    /// a cell and a cell), or `None` if any of it leaves `image`.
    #[must_use]
    pub fn region(&self, image: &GrayImage) -> Option<CellRegion> {
        let margin = (3.0 * self.sigma_u.max(self.sigma_v)).clamp(0.5, 1.0);
        let (lo, hi) = (-margin, 6.0 + margin);
        let (w, h) = image.dimensions();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for (u, v) in [(lo, lo), (hi, lo), (hi, hi), (lo, hi)] {
            let (x, y) = self.to_image(u, v)?;
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        if !(x0 >= 0.0 && y0 >= 0.0 && x1 <= f64::from(w) - 1.0 && y1 <= f64::from(h) - 1.0) {
            return None;
        }
        Some(CellRegion {
            x0: x0.ceil() as u32,
            y0: y0.ceil() as u32,
            x1: x1.floor() as u32,
            y1: y1.floor() as u32,
            lo,
            hi,
            hinv: self.hinv,
        })
    }

    /// The shares `(cu, cv)` of pixel `(x, y)`: `cu[k] = Φ((k − u)/σ_u)` for the 7 cell
    /// boundaries `k = 0..=6`, likewise `cv`; cell `(row j, col i)` contributes
    /// `(cu[i + 1] − cu[i]) · (cv[j + 1] − cv[j])` and the ground `1 − (cu[6] − cu[0]) ·
    /// (cv[6] − cv[0])`.
    #[must_use]
    pub fn shares(&self, x: f64, y: f64) -> Option<([f64; 7], [f64; 7])> {
        let (u, v) = self.to_cells(x, y)?;
        Some(self.shares_at_cells(u, v))
    }

    /// The blur in cell units along u and v, `(σ_u, σ_v)`.
    #[must_use]
    pub fn sigmas(&self) -> (f64, f64) {
        (self.sigma_u, self.sigma_v)
    }

    /// The bright share of the point at cell coordinates `(u, v)` for the cell pattern `bright`
    /// (image order, `true` = bright; the ground bright when `outside_bright`) and its partial
    /// derivatives with respect to `u`, `v`, `σ_u` and `σ_v`, in that order: the value
    /// [`CellPsf::shares_at_cells`] gives and what a fit of the geometry needs, from the same
    /// 14 exponentials.
    #[must_use]
    pub fn share_with_partials(
        &self,
        u: f64,
        v: f64,
        bright: &ImageCells<bool>,
        outside_bright: bool,
    ) -> (f64, [f64; 4]) {
        // Φ at each boundary k and its derivatives: dΦ/du = −φ/σ_u, dΦ/dσ_u = −φ·z/σ_u.
        let axis = |t: f64, sigma: f64, grid: &NormalGrid| {
            let (pdf, cdf) = grid.eval::<7>(t);
            let mut d_t = [0.0; 7];
            let mut d_sigma = [0.0; 7];
            for k in 0..7 {
                let z = (k as f64 - t) / sigma;
                d_t[k] = -pdf[k] / sigma;
                d_sigma[k] = -pdf[k] * z / sigma;
            }
            (cdf, d_t, d_sigma)
        };
        let (cu, du, dsu) = axis(u, self.sigma_u, &self.grid_u);
        let (cv, dv, dsv) = axis(v, self.sigma_v, &self.grid_v);
        let (mut s, mut s_u, mut s_v, mut s_su, mut s_sv) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (j, row) in bright.iter().enumerate() {
            // The row's bright width along u and its derivatives.
            let (mut a, mut a_u, mut a_su) = (0.0, 0.0, 0.0);
            for (i, &b) in row.iter().enumerate() {
                if b {
                    a += cu[i + 1] - cu[i];
                    a_u += du[i + 1] - du[i];
                    a_su += dsu[i + 1] - dsu[i];
                }
            }
            let fy = cv[j + 1] - cv[j];
            s += fy * a;
            s_u += fy * a_u;
            s_su += fy * a_su;
            s_v += (dv[j + 1] - dv[j]) * a;
            s_sv += (dsv[j + 1] - dsv[j]) * a;
        }
        if outside_bright {
            // The ground's share: 1 − (cu₆ − cu₀)(cv₆ − cv₀).
            let (wu, wv) = (cu[6] - cu[0], cv[6] - cv[0]);
            s += 1.0 - wu * wv;
            s_u -= (du[6] - du[0]) * wv;
            s_su -= (dsu[6] - dsu[0]) * wv;
            s_v -= wu * (dv[6] - dv[0]);
            s_sv -= wu * (dsv[6] - dsv[0]);
        }
        (s, [s_u, s_v, s_su, s_sv])
    }

    /// [`CellPsf::shares`] of the point at cell coordinates `(u, v)`.
    #[must_use]
    pub fn shares_at_cells(&self, u: f64, v: f64) -> ([f64; 7], [f64; 7]) {
        (self.grid_u.eval::<7>(u).1, self.grid_v.eval::<7>(v).1)
    }
}

/// The normal equations of [`fit_cells`]'s linear model, kept so that other readings of the
/// same pixels ([`crate::codebook::match_codeword`]) need not rebuild them.
///
/// Unknown 0 is the ground level, unknown `1 + 6·row + col` the level of cell `(row, col)` in
/// the layout of [`CellMeans::means`]. Every pixel's 37 coefficients sum to 1 (the ground's
/// indicator is one minus the marker's), so `ata · 1` holds each unknown's total weight.
#[derive(Debug, Clone)]
pub struct CellSystem {
    /// `AᵀA` (37 × 37, symmetric).
    pub ata: SMatrix<f64, FIT_UNKNOWNS, FIT_UNKNOWNS>,
    /// `Aᵀy`.
    pub atb: SVector<f64, FIT_UNKNOWNS>,
    /// `yᵀy`, the sum of the squared pixel values.
    pub yy: f64,
    /// `Σ y`, the sum of the pixel values.
    pub y_sum: f64,
    /// Number of pixels in the fit.
    pub pixels: usize,
}

impl CellSystem {
    /// Accumulates the model over the pixels of the marker and a ground margin (see
    /// [`fit_cells`] for the model and when this returns `None`).
    #[must_use]
    pub fn build(image: &GrayImage, h: &Matrix3<f64>, blur_sigma_px: f64) -> Option<Self> {
        let psf = CellPsf::new(h, blur_sigma_px)?;
        let region = psf.region(image)?;
        let mut ata = SMatrix::<f64, FIT_UNKNOWNS, FIT_UNKNOWNS>::zeros();
        let mut atb = SVector::<f64, FIT_UNKNOWNS>::zeros();
        let mut pixels = 0usize;
        let (mut yy, mut y_sum) = (0.0, 0.0);
        for (_, (u, v), value) in region.pixels(image) {
            let (cu, cv) = psf.shares_at_cells(u, v);
            let mut idx = [0usize; FIT_UNKNOWNS];
            let mut val = [0.0f64; FIT_UNKNOWNS];
            idx[0] = 0;
            val[0] = 1.0 - (cu[6] - cu[0]) * (cv[6] - cv[0]);
            let mut n = 1;
            for j in 0..GRID_SIZE {
                let fy = cv[j + 1] - cv[j];
                if fy < 1e-7 {
                    continue;
                }
                for i in 0..GRID_SIZE {
                    let k = fy * (cu[i + 1] - cu[i]);
                    if k >= 1e-7 {
                        idx[n] = 1 + 6 * j + i;
                        val[n] = k;
                        n += 1;
                    }
                }
            }
            yy += value * value;
            y_sum += value;
            for a in 0..n {
                atb[idx[a]] += val[a] * value;
                for b in a..n {
                    ata[(idx[a], idx[b])] += val[a] * val[b];
                }
            }
            pixels += 1;
        }
        if pixels < 2 * FIT_UNKNOWNS {
            return None;
        }
        // Indices increase within a pixel's list: mirror the upper triangle.
        for r in 0..FIT_UNKNOWNS {
            for c in 0..r {
                ata[(r, c)] = ata[(c, r)];
            }
        }
        Some(Self {
            ata,
            atb,
            yy,
            y_sum,
            pixels,
        })
    }

    /// The 37 least-squares levels (ground first, then the cells; see [`CellSystem`]), with
    /// the same ridge as [`CellSystem::solve`].
    #[must_use]
    pub fn solve_levels(&self) -> Option<SVector<f64, FIT_UNKNOWNS>> {
        let mut ata = self.ata;
        let ridge = 1e-9 * ata.trace() / FIT_UNKNOWNS as f64;
        for r in 0..FIT_UNKNOWNS {
            ata[(r, r)] += ridge;
        }
        Some(ata.cholesky()?.solve(&self.atb))
    }

    /// The least-squares cell levels: a whisper of ridge keeps cells that no pixel saw well (none,
    /// for a marker inside the image) finite. `None` if the system is singular.
    #[must_use]
    pub fn solve(&self) -> Option<CellMeans> {
        let levels = self.solve_levels()?;
        let mut means = [[0.0; GRID_SIZE]; GRID_SIZE];
        for (j, row) in means.iter_mut().enumerate() {
            for (i, m) in row.iter_mut().enumerate() {
                *m = levels[1 + 6 * j + i];
            }
        }
        means
            .iter()
            .flatten()
            .all(|m| m.is_finite())
            .then_some(CellMeans { means })
    }
}

/// How clearly the ground just outside a candidate differs from its border: the smallest of
/// the four steps of [`ground_contrast_per_edge`]. About 1 for a real marker on its ground,
/// ≤ 0 where an "edge" has the border's colour on both sides. `None` when a sample maps to
/// infinity.
pub fn ground_contrast(
    image: &GrayImage,
    h: &Matrix3<f64>,
    cells: &CellMeans,
    reading: &CellReading,
    polarity: Polarity,
) -> Option<f64> {
    ground_contrast_per_edge(image, h, cells, reading, polarity)
        .map(|steps| steps.into_iter().fold(f64::INFINITY, f64::min))
}

/// How clearly the ground just outside a candidate differs from its border, edge by edge.
///
/// For each of the four edges (edge `k` from corner `k` to corner `k + 1` of the candidate
/// frame: `v = 0`, `u = 6`, `v = 6`, `u = 0`), averages a band outside the outer square (from
/// 0.15 to 0.5 cell off the edge, over the middle 4 cells of its length) and compares it with
/// the mean of the border cells along that edge: the step in the direction `polarity`
/// predicts (border brighter than the ground for [`Polarity::Bright`]), divided by the
/// reading's contrast. `None` when a sample maps to infinity.
pub fn ground_contrast_per_edge(
    image: &GrayImage,
    h: &Matrix3<f64>,
    cells: &CellMeans,
    reading: &CellReading,
    polarity: Polarity,
) -> Option<[f64; 4]> {
    const N: usize = 12;
    let sign = if polarity == Polarity::Bright {
        1.0
    } else {
        -1.0
    };
    let contrast = reading.contrast.max(1e-9);
    let mut steps = [0.0; 4];
    for (edge, step) in steps.iter_mut().enumerate() {
        let mut ground = 0.0;
        let mut border = 0.0;
        for k in 0..N {
            let along = 1.0 + 4.0 * (k as f64 + 0.5) / N as f64;
            for off in [0.15, 0.325, 0.5] {
                let (u, v) = match edge {
                    0 => (along, -off),
                    1 => (6.0 + off, along),
                    2 => (along, 6.0 + off),
                    _ => (-off, along),
                };
                let p = dehomogenize(&(h * Vector3::new(u, v, 1.0)))?;
                ground += bilinear(image, p.x, p.y);
            }
        }
        ground /= (3 * N) as f64;
        for i in 1..5 {
            border += match edge {
                0 => cells.means[0][i],
                1 => cells.means[i][5],
                2 => cells.means[5][i],
                _ => cells.means[i][0],
            };
        }
        border /= 4.0;
        *step = sign * (border - ground) / contrast;
    }
    Some(steps)
}

/// How many bilinear samples per cell axis suit a cell of `cell_px` pixels: about one per pixel
/// of the inner area, between 2 and 6.
pub fn samples_for_cell(cell_px: f64) -> usize {
    let n = (cell_px * INNER_FRACTION).round();
    if n.is_finite() {
        (n as usize).clamp(2, 6)
    } else {
        2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_and_classifies_a_checker_of_cells() {
        // 6 × 6 cells of 10 px: bright where (row + col) is even.
        let img = GrayImage::from_fn(60, 60, |x, y| {
            if ((x / 10) + (y / 10)) % 2 == 0 {
                image::Luma([200])
            } else {
                image::Luma([40])
            }
        });
        // Cell (u, v) -> pixel: the outer square spans pixel edges -0.5 .. 59.5.
        let h = Matrix3::new(10.0, 0.0, -0.5, 0.0, 10.0, -0.5, 0.0, 0.0, 1.0);
        let cells = sample_cells(&img, &h, 4).unwrap();
        let reading = classify(&cells);
        for row in 0..GRID_SIZE {
            for col in 0..GRID_SIZE {
                assert_eq!(reading.bright[row][col], (row + col) % 2 == 0);
            }
        }
        assert!((reading.contrast - 160.0).abs() < 1e-9);
        assert!((reading.confidence - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_square_across_the_horizon_or_at_infinity_is_not_sampled() {
        let img = GrayImage::from_pixel(60, 60, image::Luma([100]));
        // w = 1 − u/3 vanishes at u = 3, inside the square.
        let across = Matrix3::new(10.0, 0.0, 0.0, 0.0, 10.0, 0.0, -1.0 / 3.0, 0.0, 1.0);
        assert!(sample_cells(&img, &across, 2).is_none());
        assert!(grid_fit_errors(&img, &across).is_none());
        // w = 1 − u/6 vanishes at the corner u = 6.
        let corner = Matrix3::new(10.0, 0.0, 0.0, 0.0, 10.0, 0.0, -1.0 / 6.0, 0.0, 1.0);
        assert!(sample_cells(&img, &corner, 1).is_none());
        let nan = Matrix3::new(f64::NAN, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 1.0);
        assert!(sample_cells(&img, &nan, 1).is_none());
        // w = 1 − u/12 stays positive: sampled.
        let tilted = Matrix3::new(5.0, 0.0, 0.0, 0.0, 5.0, 0.0, -1.0 / 12.0, 0.0, 1.0);
        assert!(sample_cells(&img, &tilted, 2).is_some());
    }

    /// Cell means of a blurred marker: each cell's mean is its own colour plus a share of its
    /// neighbours' (ground outside the marker is dark).
    fn blurred(bright: &ImageCells<bool>) -> CellMeans {
        let at = |r: i32, c: i32| -> f64 {
            if (0..GRID_SIZE as i32).contains(&r)
                && (0..GRID_SIZE as i32).contains(&c)
                && bright[r as usize][c as usize]
            {
                1.0
            } else {
                0.0
            }
        };
        let mut means = [[0.0; GRID_SIZE]; GRID_SIZE];
        for (r, row) in means.iter_mut().enumerate() {
            for (c, m) in row.iter_mut().enumerate() {
                let (r, c) = (r as i32, c as i32);
                let n4 = at(r - 1, c) + at(r + 1, c) + at(r, c - 1) + at(r, c + 1);
                let n8 = at(r - 1, c - 1) + at(r - 1, c + 1) + at(r + 1, c - 1) + at(r + 1, c + 1);
                *m = 60.0 + 70.0 * at(r, c) + 14.0 * n4 + 4.0 * n8;
            }
        }
        CellMeans { means }
    }

    /// Renders marker `id` at 14 px (blur `blur`, no noise) and returns the image with the
    /// homography from cell coordinates through the true corners.
    fn small_marker(id: u16, rotation_deg: f64, blur: f64) -> (GrayImage, Matrix3<f64>) {
        use microfid_synth::presets::SingleMarker;
        let spec = SingleMarker {
            id,
            side_px: 14.0,
            rotation_deg,
            offset_px: [0.3, -0.2],
            blur,
            microscope: microfid_synth::presets::Microscope::flat(),
            ..SingleMarker::default()
        };
        let rendered = spec.scene().and_then(|s| s.render()).unwrap();
        let c = rendered.truth.markers[0].corners;
        let to = c.map(|p| nalgebra::Point2::new(p[0], p[1]));
        let from = [(0.0, 0.0), (6.0, 0.0), (6.0, 6.0), (0.0, 6.0)]
            .map(|(u, v)| nalgebra::Point2::new(u, v));
        let h = microfid_pose::homography_dlt(&from, &to).unwrap();
        (rendered.image.to_gray8(), h)
    }

    /// On 14 px markers blurred by σ 1.3 px (cells of 2.3 px) the deconvolved reading
    /// recovers the pattern that a sharp rendering shows, where sampling the cell centres
    /// does not.
    #[test]
    fn fit_cells_reads_small_blurred_markers() {
        let (mut fitted_right, mut sampled_right) = (0, 0);
        let ids = [
            5u16, 178, 351, 524, 697, 870, 1043, 1216, 1389, 1562, 1735, 1908,
        ];
        for (k, &id) in ids.iter().enumerate() {
            let rotation = 23.0 * k as f64;
            let (sharp, h) = small_marker(id, rotation, 0.2);
            let truth = classify(&sample_cells(&sharp, &h, 3).unwrap()).bright;
            let (blurred, h) = small_marker(id, rotation, 1.3);
            // The effective blur: optics plus pixel integration.
            let sigma = (1.3f64 * 1.3 + 1.0 / 12.0).sqrt();
            let fitted = classify(&fit_cells(&blurred, &h, sigma).unwrap());
            fitted_right += usize::from(fitted.bright == truth);
            let sampled = classify(&sample_cells(&blurred, &h, 3).unwrap());
            sampled_right += usize::from(sampled.bright == truth);
        }
        assert_eq!(
            fitted_right,
            ids.len(),
            "fitted {fitted_right}, sampled {sampled_right}"
        );
        assert!(
            sampled_right < ids.len(),
            "the test is too easy: sampling reads them all"
        );
    }

    #[test]
    fn fit_cells_rejects_bad_input() {
        let (img, h) = small_marker(20, 0.0, 1.0);
        assert!(fit_cells(&img, &h, 0.0).is_none());
        assert!(fit_cells(&img, &h, f64::NAN).is_none());
        assert!(fit_cells(&img, &Matrix3::zeros(), 1.0).is_none());
        // A marker reaching outside the image.
        let shifted = Matrix3::new(1.0, 0.0, -10_000.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0) * h;
        assert!(fit_cells(&img, &shifted, 1.0).is_none());
    }

    #[test]
    fn equalize_reads_cells_that_one_threshold_misreads() {
        let mut misread_by_otsu = 0;
        for id in [0u16, 2, 20, 77, 1000, 1365, 2047] {
            let truth = microfid_codec::encode(id).unwrap().to_array();
            let cells = blurred(&truth);
            let first = classify(&cells);
            misread_by_otsu += usize::from(first.bright != truth);
            let eq = equalize(&cells, &first, Polarity::Bright);
            assert_eq!(eq.bright, truth, "id {id}");
            assert!(eq.confidence > 0.9, "id {id}: confidence {}", eq.confidence);
        }
        // The model is strong enough that a single threshold fails on some of these.
        assert!(misread_by_otsu > 0);
    }
}
