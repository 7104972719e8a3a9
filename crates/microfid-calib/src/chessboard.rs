//! Chessboard detection: saddle-point corner candidates, grid growing, validation, ordering,
//! subpixel refinement with `cornerSubPix`.
//!
//! # Method
//!
//! 1. **Candidates.** The image is smoothed with a Gaussian of scale `σ` and the saddle
//!    response `R = I_xy² − I_xx I_yy` (negative Hessian determinant) is computed; an X-corner
//!    is a strong saddle, an edge gives ~0 and a blob a negative value. Local maxima above a
//!    fraction of the strongest response are candidates.
//! 2. **Circle test.** Intensities on a circle around each candidate must alternate
//!    bright/dark/bright/dark exactly once each with enough contrast, and opposite transitions
//!    must be (nearly) diametrically opposite (the two board lines through the corner). The
//!    transitions give the corner's two edge directions.
//! 3. **Neighbours.** Two candidates are linked when each lies along an edge direction of the
//!    other (the nearest such) and the segment between them separates a dark from a bright
//!    square.
//! 4. **Grid growing.** From a seed, grid coordinates are propagated breadth-first along the
//!    links; any contradiction (a corner reached with two coordinates, two corners at one
//!    coordinate) rejects the seed.
//! 5. **Validation.** The labelled grid must be exactly `cols × rows` (either way round), every
//!    cell a convex quadrilateral of the same orientation, and spacing along every row and
//!    column must vary smoothly (perspective and distortion change it slowly). Anything else
//!    is "not found" — never a wrong grid.
//! 6. **Ordering.** Corners are returned row by row, `cols` per row. The row direction `u`
//!    and the next-row direction `v` satisfy `u × v > 0` in image coordinates (x right, y
//!    down; i.e. the board is seen from the front with OpenCV's object frame). Among the
//!    orderings allowed by that, the one whose first cell (corners 0, 1, cols, cols + 1) is a
//!    **dark** square is chosen — OpenCV's result for boards whose colouring is not symmetric
//!    (`cols ≠ rows` and `cols + rows` odd, e.g. 9 × 6). When colouring cannot decide
//!    (symmetric boards), the ordering whose first corner has the smallest `x + y` (closest to
//!    the image's top-left) is chosen among those left.
//! 7. **Refinement** with [`microfid_subpix::corner_sub_pix`] (OpenCV's `cornerSubPix`), half
//!    window `min(11, (spacing − 1)/2)` pixels by default, started from a first pass with a
//!    half window of 5 px. A corner that the full window moves more than 0.5 px away from the
//!    5-px result has **drifted**: the window reached structure that is not this corner (on
//!    steeply tilted boards, the board's outer edge beyond a foreshortened or truncated outer
//!    square) and the estimate slid along an edge line. Such a corner gets the largest smaller
//!    window whose result stays within 0.5 px of the 5-px one (or the 5-px result). OpenCV's
//!    `cornerSubPix` with an 11-px half window drifts by up to 6.6 px on `left02.jpg` of its
//!    own sample set this way; see `docs/calibration.md`. Where no corner drifts, the result is
//!    `cornerSubPix`'s fixed point with the full window, as OpenCV's.
//!
//! Several smoothing scales are tried (small first) so that both sharp and blurred boards, and
//! small and large squares, are found.

use std::collections::HashMap;

use image::GrayImage;
use microfid_subpix::{TermCriteria, corner_sub_pix};
use nalgebra::{Point2, Point3, Vector2};

use crate::error::CalibError;

/// A chessboard target: `cols × rows` inner corners, `square` the side of one square in the
/// user's length unit (the unit of the object points, hence of `tvec`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChessboardSpec {
    /// Inner corners per row (along the board's x axis).
    pub cols: usize,
    /// Inner corners per column (along the board's y axis).
    pub rows: usize,
    /// Square side, object units.
    pub square: f64,
}

impl ChessboardSpec {
    /// Checks the sizes (`cols, rows >= 2`, `square > 0` finite).
    pub fn new(cols: usize, rows: usize, square: f64) -> Result<Self, CalibError> {
        if cols < 2 || rows < 2 || cols.saturating_mul(rows) > 100_000 {
            return Err(CalibError::InvalidParameter(format!(
                "a chessboard has at least 2 x 2 and at most 100000 inner corners, got \
                 {cols} x {rows}"
            )));
        }
        if !(square.is_finite() && square > 0.0) {
            return Err(CalibError::InvalidParameter(format!(
                "square size {square}"
            )));
        }
        Ok(Self { cols, rows, square })
    }

    /// Object points in detection order: row by row, `(c·square, r·square, 0)`.
    pub fn object_points(&self) -> Vec<Point3<f64>> {
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (c, r)))
            .map(|(c, r)| Point3::new(c as f64 * self.square, r as f64 * self.square, 0.0))
            .collect()
    }
}

/// Options of [`find_chessboard`].
#[derive(Debug, Clone, PartialEq)]
pub struct ChessboardConfig {
    /// Smoothing scales `σ` (pixels) tried in order until the board is found.
    pub scales: Vec<f64>,
    /// Minimum grey-level difference between dark and bright squares around a corner.
    pub min_contrast: f64,
    /// `cornerSubPix` half window; `None` = `min(11, (spacing − 1) / 2)`; `Some(0)` skips the
    /// refinement (integer-pixel saddle maxima are returned).
    pub subpix_half_window: Option<u32>,
    /// `cornerSubPix` stop criteria.
    pub subpix_criteria: TermCriteria,
}

impl Default for ChessboardConfig {
    fn default() -> Self {
        Self {
            scales: vec![1.0, 1.5, 2.5, 4.0],
            min_contrast: 12.0,
            subpix_half_window: None,
            subpix_criteria: TermCriteria::new(100, 1e-6),
        }
    }
}

/// Finds the `cols × rows` inner corners of a chessboard, ordered as in the module docs and
/// refined to subpixel precision (pixels, OpenCV convention).
///
/// Returns [`CalibError::BoardNotFound`] when no complete, valid grid is found (a partial or
/// ambiguous board is never returned), [`CalibError::InvalidParameter`] for bad options.
pub fn find_chessboard(
    image: &GrayImage,
    spec: &ChessboardSpec,
    config: &ChessboardConfig,
) -> Result<Vec<Point2<f64>>, CalibError> {
    if config.scales.is_empty() || config.scales.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(CalibError::InvalidParameter(format!(
            "scales {:?}",
            config.scales
        )));
    }
    let (w, h) = image.dimensions();
    if w < 8 || h < 8 {
        return Err(CalibError::BoardNotFound(format!(
            "image too small ({w} x {h})"
        )));
    }
    let base = FloatImage::from_gray(image).blurred(0.7);
    let mut last = String::from("no corner candidates");
    for &sigma in &config.scales {
        match detect_at_scale(&base, spec, config, sigma) {
            Ok(grid) => {
                let mut corners = grid;
                refine(image, &mut corners, spec, config)?;
                validate_grid(&corners, spec.cols, spec.rows)
                    .map_err(|e| CalibError::BoardNotFound(format!("after refinement: {e}")))?;
                return Ok(corners);
            }
            Err(e) => {
                if std::env::var_os("MICROFID_CB_DEBUG").is_some() {
                    eprintln!("σ = {sigma}: {e}");
                }
                last = format!("σ = {sigma}: {e}");
            }
        }
    }
    Err(CalibError::BoardNotFound(last))
}

/// A single-channel f32 image.
#[derive(Debug, Clone)]
struct FloatImage {
    w: usize,
    h: usize,
    data: Vec<f32>,
}

impl FloatImage {
    fn from_gray(g: &GrayImage) -> Self {
        let (w, h) = (g.width() as usize, g.height() as usize);
        Self {
            w,
            h,
            data: g.as_raw().iter().map(|&v| f32::from(v)).collect(),
        }
    }

    #[inline]
    fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.w + x]
    }

    /// Separable Gaussian blur with replicated borders.
    fn blurred(&self, sigma: f64) -> Self {
        let r = (3.0 * sigma).ceil().max(1.0) as isize;
        let kernel: Vec<f32> = (-r..=r)
            .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
            .collect();
        let sum: f32 = kernel.iter().sum();
        let kernel: Vec<f32> = kernel.iter().map(|k| k / sum).collect();
        let (w, h) = (self.w as isize, self.h as isize);
        let mut tmp = vec![0f32; self.data.len()];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for (k, kv) in kernel.iter().enumerate() {
                    let xx = (x + k as isize - r).clamp(0, w - 1);
                    acc += kv * self.data[(y * w + xx) as usize];
                }
                tmp[(y * w + x) as usize] = acc;
            }
        }
        let mut out = vec![0f32; self.data.len()];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for (k, kv) in kernel.iter().enumerate() {
                    let yy = (y + k as isize - r).clamp(0, h - 1);
                    acc += kv * tmp[(yy * w + x) as usize];
                }
                out[(y * w + x) as usize] = acc;
            }
        }
        Self {
            w: self.w,
            h: self.h,
            data: out,
        }
    }

    /// Bilinear sample (clamped to the image).
    fn sample(&self, x: f64, y: f64) -> f64 {
        let x = x.clamp(0.0, (self.w - 1) as f64);
        let y = y.clamp(0.0, (self.h - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let a = f64::from(self.at(x0, y0)) * (1.0 - fx) + f64::from(self.at(x1, y0)) * fx;
        let b = f64::from(self.at(x0, y1)) * (1.0 - fx) + f64::from(self.at(x1, y1)) * fx;
        a * (1.0 - fy) + b * fy
    }
}

/// A corner candidate that passed the circle test.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    p: Point2<f64>,
    /// The two edge directions (unit vectors, defined up to sign).
    dirs: [Vector2<f64>; 2],
    contrast: f64,
    response: f64,
}

fn detect_at_scale(
    base: &FloatImage,
    spec: &ChessboardSpec,
    config: &ChessboardConfig,
    sigma: f64,
) -> Result<Vec<Point2<f64>>, String> {
    let smooth = base.blurred(sigma);
    let peaks = saddle_peaks(&smooth, sigma);
    let radius = (3.0 * sigma + 2.0).max(4.0);
    let mut cands: Vec<Candidate> = peaks
        .iter()
        .filter_map(|&(p, resp)| {
            circle_test(base, p, radius, config.min_contrast).map(|(dirs, contrast)| Candidate {
                p,
                dirs,
                contrast,
                response: resp,
            })
        })
        .collect();
    let needed = spec.cols * spec.rows;
    if cands.len() < needed {
        return Err(format!(
            "{} corner candidates, {needed} needed",
            cands.len()
        ));
    }
    cands.sort_by(|a, b| b.response.total_cmp(&a.response));
    // One candidate per corner: drop weaker candidates within `radius` of a stronger one.
    let mut kept: Vec<Candidate> = Vec::with_capacity(cands.len());
    for c in cands {
        if kept.iter().all(|k| (k.p - c.p).norm() >= radius) {
            kept.push(c);
        }
    }
    let mut cands = kept;
    cands.truncate(needed * 8 + 200);
    let links = link_neighbours(base, &cands, 2.0 * radius);
    if std::env::var_os("MICROFID_CB_DEBUG").is_some() {
        let nl: usize = links.iter().map(|l| l.iter().flatten().count()).sum();
        eprintln!(
            "σ = {sigma}: {} peaks, {} candidates, {nl} links",
            peaks.len(),
            cands.len()
        );
    }
    let mut tried = vec![false; cands.len()];
    let mut last = String::from("no grid");
    // Seeds: strongest corners first, each connected component tried once.
    for seed in 0..cands.len() {
        if tried[seed] || links[seed].iter().all(Option::is_none) {
            continue;
        }
        match grow_grid(&cands, &links, seed) {
            Ok(labelled) => {
                for &(idx, _) in &labelled {
                    tried[idx] = true;
                }
                match extract_board(&cands, &labelled, spec, base) {
                    Ok(corners) => return Ok(corners),
                    Err(e) => {
                        if std::env::var_os("MICROFID_CB_DEBUG").is_some() && labelled.len() > 10 {
                            eprintln!("  seed {seed}: {e}");
                        }
                        last = e;
                    }
                }
            }
            Err(e) => {
                if std::env::var_os("MICROFID_CB_DEBUG").is_some() {
                    eprintln!("  seed {seed}: {e}");
                }
                tried[seed] = true;
                last = e;
            }
        }
    }
    Err(last)
}

/// Local maxima of the saddle response above 1 % of the strongest, `(position, response)`.
fn saddle_peaks(img: &FloatImage, sigma: f64) -> Vec<(Point2<f64>, f64)> {
    let (w, h) = (img.w, img.h);
    let mut resp = vec![0f32; w * h];
    let norm = (sigma * sigma) as f32;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let c = img.at(x, y);
            let ixx = img.at(x + 1, y) - 2.0 * c + img.at(x - 1, y);
            let iyy = img.at(x, y + 1) - 2.0 * c + img.at(x, y - 1);
            let ixy = 0.25
                * (img.at(x + 1, y + 1) - img.at(x - 1, y + 1) - img.at(x + 1, y - 1)
                    + img.at(x - 1, y - 1));
            resp[y * w + x] = (ixy * ixy - ixx * iyy).max(0.0) * norm * norm;
        }
    }
    let max = resp.iter().copied().fold(0f32, f32::max);
    if max <= 0.0 {
        return Vec::new();
    }
    let thresh = 0.01 * max;
    let r = (sigma.round() as usize).max(2);
    let mut out = Vec::new();
    for y in r..h.saturating_sub(r) {
        for x in r..w.saturating_sub(r) {
            let v = resp[y * w + x];
            if v < thresh {
                continue;
            }
            let mut is_max = true;
            'win: for yy in y - r..=y + r {
                for xx in x - r..=x + r {
                    let u = resp[yy * w + xx];
                    if u > v || (u == v && (yy * w + xx) < (y * w + x)) {
                        is_max = false;
                        break 'win;
                    }
                }
            }
            if is_max {
                out.push((Point2::new(x as f64, y as f64), f64::from(v)));
            }
        }
    }
    out
}

/// The fractional sample indices on a closed ring of samples where `sign` (`vals > mid`)
/// changes, linearly interpolated.
fn transitions(vals: &[f64], sign: &[bool], mid: f64) -> Vec<f64> {
    let n = vals.len();
    let mut trans = Vec::new();
    for k in 0..n {
        let k1 = (k + 1) % n;
        if sign[k] != sign[k1] {
            let (a, b) = (vals[k] - mid, vals[k1] - mid);
            let t = if (a - b).abs() > 1e-12 {
                a / (a - b)
            } else {
                0.5
            };
            trans.push(k as f64 + t);
        }
    }
    trans
}

/// The circle test of the module docs: `(edge directions, contrast)` or `None`.
fn circle_test(
    img: &FloatImage,
    p: Point2<f64>,
    radius: f64,
    min_contrast: f64,
) -> Option<([Vector2<f64>; 2], f64)> {
    const N: usize = 48;
    if p.x < radius
        || p.y < radius
        || p.x > (img.w - 1) as f64 - radius
        || p.y > (img.h - 1) as f64 - radius
    {
        return None;
    }
    let angle = |k: usize| k as f64 * std::f64::consts::TAU / N as f64;
    let vals: Vec<f64> = (0..N)
        .map(|k| img.sample(p.x + radius * angle(k).cos(), p.y + radius * angle(k).sin()))
        .collect();
    let mut sorted = vals.clone();
    sorted.sort_by(f64::total_cmp);
    let mid = 0.5 * (sorted[N / 4] + sorted[3 * N / 4]);
    let sign: Vec<bool> = vals.iter().map(|&v| v > mid).collect();
    let trans = transitions(&vals, &sign, mid);
    if trans.len() != 4 {
        return None;
    }
    // Each arc must be at least 1/12 of the circle; mean levels give the contrast.
    let arc_min = N as f64 / 12.0;
    for i in 0..4 {
        let a = trans[i];
        let b = trans[(i + 1) % 4] + if i == 3 { N as f64 } else { 0.0 };
        if b - a < arc_min {
            return None;
        }
    }
    let (mut hi, mut nh, mut lo, mut nl) = (0.0, 0, 0.0, 0);
    for (v, s) in vals.iter().zip(&sign) {
        if *s {
            hi += v;
            nh += 1;
        } else {
            lo += v;
            nl += 1;
        }
    }
    let contrast = hi / f64::from(nh.max(1)) - lo / f64::from(nl.max(1));
    if contrast < min_contrast {
        return None;
    }
    let to_angle = |t: f64| t * std::f64::consts::TAU / N as f64;
    let mut dirs = [Vector2::zeros(); 2];
    for (d, pair) in dirs.iter_mut().zip([(0, 2), (1, 3)]) {
        let (a0, a1) = (to_angle(trans[pair.0]), to_angle(trans[pair.1]));
        let diff = (a1 - a0 - std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
        let diff = diff.min(std::f64::consts::TAU - diff);
        if diff > 0.45 {
            return None;
        }
        // Mean direction of a0 and a1 + π (both point along the same line).
        let v = Vector2::new(a0.cos() - a1.cos(), a0.sin() - a1.sin());
        *d = v.normalize();
    }
    let cos = dirs[0].dot(&dirs[1]).abs();
    if cos > 0.94 {
        return None;
    }
    Some((dirs, contrast))
}

/// For each candidate, the neighbour along `+d0, −d0, +d1, −d1` (its own edge directions).
fn link_neighbours(img: &FloatImage, c: &[Candidate], min_dist: f64) -> Vec<[Option<usize>; 4]> {
    let n = c.len();
    let cos_tol = 0.93_f64; // ~21°
    let mut best: Vec<[Option<(usize, f64)>; 4]> = vec![[None; 4]; n];
    for i in 0..n {
        for j in 0..n {
            if i == j {
                continue;
            }
            let d = c[j].p - c[i].p;
            let dist = d.norm();
            if dist < min_dist.clamp(3.0, 6.0) {
                continue;
            }
            let u = d / dist;
            // j must have an edge direction along the link too.
            if !c[j].dirs.iter().any(|e| e.dot(&u).abs() > cos_tol) {
                continue;
            }
            for (k, slot) in best[i].iter_mut().enumerate() {
                let e = c[i].dirs[k / 2] * if k % 2 == 0 { 1.0 } else { -1.0 };
                if e.dot(&u) > cos_tol && slot.is_none_or(|(_, bd)| dist < bd) {
                    *slot = Some((j, dist));
                }
            }
        }
    }
    // Keep mutual links whose segment lies on a dark/bright edge.
    let mut links = vec![[None; 4]; n];
    for i in 0..n {
        for k in 0..4 {
            let Some((j, dist)) = best[i][k] else {
                continue;
            };
            let back = best[j].iter().any(|s| s.is_some_and(|(b, _)| b == i));
            if !back {
                continue;
            }
            let m = Point2::from((c[i].p.coords + c[j].p.coords) * 0.5);
            let u = (c[j].p - c[i].p) / dist;
            let nrm = Vector2::new(-u.y, u.x) * (0.25 * dist);
            let a = img.sample(m.x + nrm.x, m.y + nrm.y);
            let b = img.sample(m.x - nrm.x, m.y - nrm.y);
            let need = 0.5 * c[i].contrast.min(c[j].contrast);
            if (a - b).abs() >= need {
                links[i][k] = Some(j);
            }
        }
    }
    links
}

/// Candidate indices with their grid coordinates `(i, j)`.
type Labelled = Vec<(usize, (i64, i64))>;

/// Breadth-first labelling from `seed`: `(candidate index, (i, j))` for every reached corner.
fn grow_grid(
    c: &[Candidate],
    links: &[[Option<usize>; 4]],
    seed: usize,
) -> Result<Labelled, String> {
    use std::collections::{HashMap, VecDeque};
    let mut coord: HashMap<usize, (i64, i64)> = HashMap::new();
    let mut at: HashMap<(i64, i64), usize> = HashMap::new();
    // Per corner: signed axes (a, b) in image space.
    let mut axes: HashMap<usize, (Vector2<f64>, Vector2<f64>)> = HashMap::new();
    coord.insert(seed, (0, 0));
    at.insert((0, 0), seed);
    axes.insert(seed, (c[seed].dirs[0], c[seed].dirs[1]));
    let mut queue = VecDeque::from([seed]);
    while let Some(i) = queue.pop_front() {
        let (a, b) = axes[&i];
        let (ci, cj) = coord[&i];
        for &j in links[i].iter().flatten() {
            let u = (c[j].p - c[i].p).normalize();
            let (da, db) = (u.dot(&a), u.dot(&b));
            let step = if da.abs() >= db.abs() {
                (da.signum() as i64, 0)
            } else {
                (0, db.signum() as i64)
            };
            let target = (ci + step.0, cj + step.1);
            // The neighbour's axes, matched to ours by direction.
            let (e0, e1) = (c[j].dirs[0], c[j].dirs[1]);
            let (na, nb) = if e0.dot(&a).abs() >= e1.dot(&a).abs() {
                (e0, e1)
            } else {
                (e1, e0)
            };
            let na = if na.dot(&a) < 0.0 { -na } else { na };
            let nb = if nb.dot(&b) < 0.0 { -nb } else { nb };
            // Contradicting links are ignored; the grid checks reject what they could spoil.
            match coord.get(&j) {
                Some(_) => {}
                None => {
                    if at.contains_key(&target) {
                        continue;
                    }
                    coord.insert(j, target);
                    at.insert(target, j);
                    axes.insert(j, (na, nb));
                    queue.push_back(j);
                }
            }
        }
    }
    Ok(coord.into_iter().collect())
}

/// From a labelled component, the ordered `cols × rows` corners (module docs), or why not.
fn extract_board(
    c: &[Candidate],
    labelled: &[(usize, (i64, i64))],
    spec: &ChessboardSpec,
    img: &FloatImage,
) -> Result<Vec<Point2<f64>>, String> {
    let (cols, rows) = (spec.cols, spec.rows);
    let map: HashMap<(i64, i64), Point2<f64>> =
        labelled.iter().map(|&(idx, k)| (k, c[idx].p)).collect();
    let (i0, j0, ni, nj) = best_window(&map, labelled, cols, rows)?;
    let mut grid: Vec<Option<Point2<f64>>> = (0..nj as i64)
        .flat_map(|dj| (0..ni as i64).map(move |di| (i0 + di, j0 + dj)))
        .map(|k| map.get(&k).copied())
        .collect();
    fill_gaps(&mut grid, ni, nj)?;
    let grid: Vec<Point2<f64>> = grid
        .into_iter()
        .map(|p| p.unwrap_or_else(Point2::origin))
        .collect();
    let options = orderings(&grid, ni, nj, cols, rows);
    validate_grid(&grid, ni, nj)?;
    pick_ordering(options, img, cols)
}

/// The placement `(i0, j0, ni, nj)` of a cols × rows (or rows × cols) window over the labelled
/// corners with the most corners present, at most 10 % missing; exactly one must be best.
fn best_window(
    map: &HashMap<(i64, i64), Point2<f64>>,
    labelled: &[(usize, (i64, i64))],
    cols: usize,
    rows: usize,
) -> Result<(i64, i64, usize, usize), String> {
    let (imin, imax) = labelled
        .iter()
        .fold((i64::MAX, i64::MIN), |a, (_, (i, _))| {
            (a.0.min(*i), a.1.max(*i))
        });
    let (jmin, jmax) = labelled
        .iter()
        .fold((i64::MAX, i64::MIN), |a, (_, (_, j))| {
            (a.0.min(*j), a.1.max(*j))
        });
    let span = ((imax - imin + 1) as usize, (jmax - jmin + 1) as usize);
    let wrong_size = || {
        format!(
            "grid of {} corners spanning {} x {}, expected {cols} x {rows}",
            labelled.len(),
            span.0,
            span.1
        )
    };
    if labelled.len() < (cols * rows * 9) / 10 {
        return Err(wrong_size());
    }
    let mut best: Option<(usize, i64, i64, usize, usize)> = None;
    let mut ties = 0;
    for (ni, nj) in [(cols, rows), (rows, cols)] {
        if ni as i64 > imax - imin + 1 || nj as i64 > jmax - jmin + 1 {
            continue;
        }
        for i0 in imin..=imax - ni as i64 + 1 {
            for j0 in jmin..=jmax - nj as i64 + 1 {
                let present = (0..nj as i64)
                    .flat_map(|dj| (0..ni as i64).map(move |di| (i0 + di, j0 + dj)))
                    .filter(|k| map.contains_key(k))
                    .count();
                if present * 10 < ni * nj * 9 {
                    continue;
                }
                match best {
                    Some((bp, ..)) if bp > present => {}
                    Some((bp, ..)) if bp == present => ties += 1,
                    _ => {
                        best = Some((present, i0, j0, ni, nj));
                        ties = 0;
                    }
                }
            }
        }
    }
    let Some((_, i0, j0, ni, nj)) = best else {
        return Err(wrong_size());
    };
    if ties > 0 {
        return Err("ambiguous grid (more corners than the board has)".into());
    }
    Ok((i0, j0, ni, nj))
}

/// The orderings of an `ni × nj` grid that give `cols` corners per row, counter-clockwise
/// seen face-on: (transpose, flip rows, flip columns).
fn orderings(
    grid: &[Point2<f64>],
    ni: usize,
    nj: usize,
    cols: usize,
    rows: usize,
) -> Vec<Vec<Point2<f64>>> {
    let g = |i: usize, j: usize| grid[j * ni + i];
    let mut options: Vec<Vec<Point2<f64>>> = Vec::new();
    for transpose in [false, true] {
        let (ri, rj) = if transpose { (nj, ni) } else { (ni, nj) };
        if ri != cols || rj != rows {
            continue;
        }
        for flip_c in [false, true] {
            for flip_r in [false, true] {
                let mut pts = Vec::with_capacity(cols * rows);
                for r in 0..rows {
                    for cc in 0..cols {
                        let a = if flip_c { cols - 1 - cc } else { cc };
                        let b = if flip_r { rows - 1 - r } else { r };
                        pts.push(if transpose { g(b, a) } else { g(a, b) });
                    }
                }
                let u = pts[1] - pts[0];
                let v = pts[cols] - pts[0];
                if u.x * v.y - u.y * v.x > 0.0 {
                    options.push(pts);
                }
            }
        }
    }
    options
}

/// OpenCV's choice among the orderings: the first cell dark wins; then the smallest x + y of
/// the first corner.
fn pick_ordering(
    options: Vec<Vec<Point2<f64>>>,
    img: &FloatImage,
    cols: usize,
) -> Result<Vec<Point2<f64>>, String> {
    let first_cell_dark = |pts: &[Point2<f64>]| {
        let centre = |k0: usize| {
            let q = [pts[k0], pts[k0 + 1], pts[k0 + cols], pts[k0 + cols + 1]];
            let m = q.iter().fold(Vector2::zeros(), |a, p| a + p.coords) / 4.0;
            img.sample(m.x, m.y)
        };
        centre(0) < centre(1)
    };
    let (dark, light): (Vec<_>, Vec<_>) = options.into_iter().partition(|o| first_cell_dark(o));
    let pool = if dark.is_empty() { light } else { dark };
    pool.into_iter()
        .min_by(|a, b| (a[0].x + a[0].y).total_cmp(&(b[0].x + b[0].y)))
        .ok_or_else(|| "no ordering".to_string())
}

/// Predicts missing grid corners from their neighbours (linear extrapolation along rows and
/// columns, averaged); `cornerSubPix` and the grid checks then decide.
fn fill_gaps(grid: &mut [Option<Point2<f64>>], ni: usize, nj: usize) -> Result<(), String> {
    for _ in 0..3 {
        let mut missing = false;
        let snapshot = grid.to_vec();
        let at = |i: i64, j: i64| -> Option<Point2<f64>> {
            if i < 0 || j < 0 || i >= ni as i64 || j >= nj as i64 {
                None
            } else {
                snapshot[j as usize * ni + i as usize]
            }
        };
        for j in 0..nj as i64 {
            for i in 0..ni as i64 {
                if at(i, j).is_some() {
                    continue;
                }
                let mut preds = Vec::new();
                for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    if let (Some(a), Some(b)) = (at(i + di, j + dj), at(i + 2 * di, j + 2 * dj)) {
                        preds.push(a + (a - b));
                    }
                    if let (Some(a), Some(b)) = (at(i + di, j + dj), at(i - di, j - dj)) {
                        preds.push(Point2::from((a.coords + b.coords) * 0.5));
                    }
                }
                if preds.is_empty() {
                    missing = true;
                    continue;
                }
                let m = preds.iter().fold(Vector2::zeros(), |acc, p| acc + p.coords)
                    / preds.len() as f64;
                grid[j as usize * ni + i as usize] = Some(Point2::from(m));
            }
        }
        if !missing {
            return Ok(());
        }
    }
    Err("cannot fill the missing corners".into())
}

/// Geometric validation of an `ni × nj` grid stored row by row (`ni` per row).
fn validate_grid(grid: &[Point2<f64>], ni: usize, nj: usize) -> Result<(), String> {
    if grid.len() != ni * nj || grid.iter().any(|p| !(p.x.is_finite() && p.y.is_finite())) {
        return Err("bad grid".into());
    }
    let g = |i: usize, j: usize| grid[j * ni + i];
    // Cells: convex, all of the same orientation.
    let mut sign = 0.0;
    for j in 0..nj - 1 {
        for i in 0..ni - 1 {
            let q = [g(i, j), g(i + 1, j), g(i + 1, j + 1), g(i, j + 1)];
            for k in 0..4 {
                let (a, b, cc) = (q[k], q[(k + 1) % 4], q[(k + 2) % 4]);
                let cross = (b - a).perp(&(cc - b));
                if cross == 0.0 {
                    return Err("degenerate cell".into());
                }
                if sign == 0.0 {
                    sign = cross.signum();
                } else if cross.signum() != sign {
                    return Err(format!(
                        "cell ({i}, {j}) is not convex or flips orientation"
                    ));
                }
            }
        }
    }
    // Smooth spacing along rows and columns.
    let check_line = |pts: &[Point2<f64>]| -> Result<(), String> {
        for k in 1..pts.len().saturating_sub(1) {
            let (d0, d1) = (pts[k] - pts[k - 1], pts[k + 1] - pts[k]);
            let (l0, l1) = (d0.norm(), d1.norm());
            let ratio = l1 / l0.max(1e-12);
            if !(0.6..=1.0 / 0.6).contains(&ratio) {
                return Err(format!("irregular spacing ({l0:.1} then {l1:.1} px)"));
            }
            if d0.dot(&d1) < 0.9 * l0 * l1 {
                return Err("grid line bends too sharply".into());
            }
        }
        Ok(())
    };
    for j in 0..nj {
        let row: Vec<Point2<f64>> = (0..ni).map(|i| g(i, j)).collect();
        check_line(&row)?;
    }
    for i in 0..ni {
        let col: Vec<Point2<f64>> = (0..nj).map(|j| g(i, j)).collect();
        check_line(&col)?;
    }
    Ok(())
}

/// `cornerSubPix` on the ordered grid (module docs, step 7).
fn refine(
    image: &GrayImage,
    corners: &mut [Point2<f64>],
    spec: &ChessboardSpec,
    config: &ChessboardConfig,
) -> Result<(), CalibError> {
    let half = match config.subpix_half_window {
        Some(0) => return Ok(()),
        Some(h) => h,
        None => {
            let mut min_spacing = f64::INFINITY;
            for r in 0..spec.rows {
                for cc in 0..spec.cols {
                    let p = corners[r * spec.cols + cc];
                    if cc + 1 < spec.cols {
                        min_spacing = min_spacing.min((corners[r * spec.cols + cc + 1] - p).norm());
                    }
                    if r + 1 < spec.rows {
                        min_spacing =
                            min_spacing.min((corners[(r + 1) * spec.cols + cc] - p).norm());
                    }
                }
            }
            (((min_spacing - 1.0) / 2.0).floor().clamp(2.0, 11.0)) as u32
        }
    };
    let sub_pix = |pts: &mut [Point2<f64>], h: u32| {
        corner_sub_pix(image, pts, (h, h), None, config.subpix_criteria)
            .map_err(|e| CalibError::InvalidParameter(format!("cornerSubPix: {e}")))
    };
    if half <= DRIFT_CHECK_HALF_WINDOW {
        return sub_pix(corners, half);
    }
    // Pass 1: a small window from the detector's estimate (robust: it sees only this corner).
    sub_pix(corners, DRIFT_CHECK_HALF_WINDOW)?;
    let small = corners.to_vec();
    // Pass 2: the full window from there (the same fixed point OpenCV's cornerSubPix reaches
    // from a good start).
    sub_pix(corners, half)?;
    // Pass 3: where the full window moved the corner away from the small-window result, the
    // window reaches other structure (typically the board's outer edge beyond a foreshortened
    // or truncated outer square) and the estimate has drifted along an edge: use the largest
    // smaller window that stays consistent.
    for (p, s0) in corners.iter_mut().zip(&small) {
        if (*p - s0).norm() <= DRIFT_TOLERANCE_PX {
            continue;
        }
        *p = *s0;
        for h in (DRIFT_CHECK_HALF_WINDOW + 1..half).rev() {
            let mut q = [*s0];
            sub_pix(&mut q, h)?;
            if (q[0] - s0).norm() <= DRIFT_TOLERANCE_PX {
                *p = q[0];
                break;
            }
        }
    }
    Ok(())
}

/// Half window of the first, drift-free refinement pass (and of the consistency check).
const DRIFT_CHECK_HALF_WINDOW: u32 = 5;

/// A full-window refinement farther than this (pixels) from the small-window one has drifted.
const DRIFT_TOLERANCE_PX: f64 = 0.5;

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    /// A synthetic board: square `s` px, inner corner (0, 0) at `origin`, rotated by `angle`,
    /// anti-aliased by 8 × 8 supersampling.
    fn board(cols: usize, rows: usize, s: f64, origin: (f64, f64), angle: f64) -> GrayImage {
        let (ca, sa) = (angle.cos(), angle.sin());
        GrayImage::from_fn(320, 240, |x, y| {
            let mut acc = 0.0f64;
            for sy in 0..8 {
                for sx in 0..8 {
                    let px = f64::from(x) + (f64::from(sx) + 0.5) / 8.0 - 0.5 - origin.0;
                    let py = f64::from(y) + (f64::from(sy) + 0.5) / 8.0 - 0.5 - origin.1;
                    let (u, v) = ((ca * px + sa * py) / s, (-sa * px + ca * py) / s);
                    let inside = u > -1.0 && v > -1.0 && u < cols as f64 && v < rows as f64;
                    let dark = inside && ((u.floor() as i64 + v.floor() as i64).rem_euclid(2) == 0);
                    acc += if dark { 30.0 } else { 220.0 };
                }
            }
            Luma([(acc / 64.0).round() as u8])
        })
    }

    /// Expected corner `n` of the rotated test board (row by row, 7 per row, 22 px squares).
    fn rotated_truth(o: (f64, f64), angle: f64, n: usize) -> Point2<f64> {
        let (ca, sa) = (angle.cos(), angle.sin());
        let (c, r) = ((n % 7) as f64 * 22.0, (n / 7) as f64 * 22.0);
        Point2::new(o.0 + ca * c - sa * r, o.1 + sa * c + ca * r)
    }

    /// The detector finds the board, orders it (first cell dark, whatever the rotation) and its
    /// corners are `cornerSubPix`'s fixed point.
    ///
    /// The rendering is box-filtered but otherwise sharp (no optical blur): on such 1-px edge
    /// ramps `cornerSubPix` itself, ours as OpenCV's, is biased by up to ~0.075 px depending on
    /// the subpixel phase of the corner (OpenCV 4.12's `cornerSubPix` started at the exact
    /// corners of this very image lands 0.052 px from corner 3 at angle 0.1 and up to 0.064 px
    /// from the truth over the four angles). So the corners are compared with `cornerSubPix`
    /// started at the truth (≤ 0.01 px: the detector found the right fixed point), and with the
    /// truth itself at 0.1 px (identity and ordering: a wrong corner is 22 px away).
    #[test]
    fn finds_and_orders_a_rotated_board() {
        let spec = ChessboardSpec::new(7, 4, 1.0).unwrap();
        for (k, angle) in [0.1f64, 1.7, 3.3, -1.4].iter().enumerate() {
            let (ca, sa) = (angle.cos(), angle.sin());
            // Board centre (3, 1.5 squares from corner 0) at the image centre.
            let o = (
                160.0 - (ca * 66.0 - sa * 33.0),
                120.0 - (sa * 66.0 + ca * 33.0),
            );
            let img = board(7, 4, 22.0, o, *angle);
            let corners = find_chessboard(&img, &spec, &ChessboardConfig::default()).unwrap();
            assert_eq!(corners.len(), 28);
            let truth: Vec<Point2<f64>> = (0..28).map(|n| rotated_truth(o, *angle, n)).collect();
            let mut from_truth = truth.clone();
            // The default half window for 22-px squares: (22 − 1) / 2 = 10.
            corner_sub_pix(
                &img,
                &mut from_truth,
                (10, 10),
                None,
                TermCriteria::new(100, 1e-6),
            )
            .unwrap();
            // Corner (c, r) is at origin + R (c s, r s); the first cell is dark by construction
            // at corner (0, 0) of the board's own frame.
            for (n, p) in corners.iter().enumerate() {
                let (e, f) = (truth[n], from_truth[n]);
                assert!(
                    (p - f).norm() < 0.01,
                    "angle #{k}: corner {n} at {p}, cornerSubPix from the truth gives {f}"
                );
                assert!(
                    (p - e).norm() < 0.1,
                    "angle #{k}: corner {n} at {p} expected {e}"
                );
            }
        }
    }

    /// A symmetric board (`cols + rows` even: the 180° rotation maps the colouring onto
    /// itself) follows the stated rule: of the two orderings left by handedness and the dark
    /// first cell, the one whose first corner is nearest the image's top-left (smallest x + y).
    #[test]
    fn symmetric_board_starts_nearest_the_top_left() {
        let (cols, rows, s) = (6usize, 4usize, 22.0);
        let spec = ChessboardSpec::new(cols, rows, 1.0).unwrap();
        for angle in [0.3f64, 1.2, 2.0, 2.9, -0.6, -2.4] {
            let (ca, sa) = (angle.cos(), angle.sin());
            let (hx, hy) = (0.5 * (cols - 1) as f64 * s, 0.5 * (rows - 1) as f64 * s);
            let o = (160.0 - (ca * hx - sa * hy), 120.0 - (sa * hx + ca * hy));
            let img = board(cols, rows, s, o, angle);
            let corners = find_chessboard(&img, &spec, &ChessboardConfig::default()).unwrap();
            let at = |c: f64, r: f64| {
                Point2::new(o.0 + ca * c * s - sa * r * s, o.1 + sa * c * s + ca * r * s)
            };
            // The two candidates: board corner (0, 0) or its 180° image (cols − 1, rows − 1).
            let (a, b) = (at(0.0, 0.0), at((cols - 1) as f64, (rows - 1) as f64));
            let expected = if a.x + a.y <= b.x + b.y { a } else { b };
            assert!(
                (corners[0] - expected).norm() < 0.1,
                "angle {angle}: first corner {} expected {expected}",
                corners[0]
            );
            // And the whole grid is that ordering (row by row from there).
            let last = if expected == a { b } else { a };
            assert!(
                (corners[cols * rows - 1] - last).norm() < 0.1,
                "angle {angle}"
            );
        }
    }

    /// A steeply foreshortened board whose outer squares are truncated (as in OpenCV's
    /// `left02.jpg`): a full `cornerSubPix` window on an edge corner reaches the board's outer
    /// boundary and slides along the edge; the drift check keeps the corner.
    #[test]
    fn refinement_does_not_drift_to_the_board_edge() {
        let (cols, rows, s) = (7usize, 4usize, 24.0);
        let o = (60.0, 60.0);
        // Outer squares visible only 0.3 square beyond the edge corners, then a 0.15-square
        // white margin, then dark background.
        let img = GrayImage::from_fn(320, 240, |x, y| {
            let mut acc = 0.0f64;
            for sy in 0..8 {
                for sx in 0..8 {
                    let u = (f64::from(x) + (f64::from(sx) + 0.5) / 8.0 - 0.5 - o.0) / s;
                    let v = (f64::from(y) + (f64::from(sy) + 0.5) / 8.0 - 0.5 - o.1) / s;
                    let board =
                        u > -0.3 && v > -0.3 && u < cols as f64 - 0.7 && v < rows as f64 - 0.7;
                    let margin =
                        u > -0.45 && v > -0.45 && u < cols as f64 - 0.55 && v < rows as f64 - 0.55;
                    let dark = if board {
                        (u.floor() as i64 + v.floor() as i64).rem_euclid(2) == 0
                    } else {
                        !margin
                    };
                    acc += if dark { 30.0 } else { 220.0 };
                }
            }
            Luma([(acc / 64.0).round() as u8])
        });
        let img = image::imageops::blur(&img, 1.0);
        let spec = ChessboardSpec::new(cols, rows, 1.0).unwrap();
        let config = ChessboardConfig {
            subpix_half_window: Some(11),
            ..Default::default()
        };
        let corners = find_chessboard(&img, &spec, &config).unwrap();
        let truth =
            |n: usize| Point2::new(o.0 + (n % cols) as f64 * s, o.1 + (n / cols) as f64 * s);
        // Plain cornerSubPix with the same window from the truth drifts on some edge corner
        // (otherwise this test would not exercise the check).
        let mut plain: Vec<Point2<f64>> = (0..cols * rows).map(truth).collect();
        corner_sub_pix(
            &img,
            &mut plain,
            (11, 11),
            None,
            TermCriteria::new(100, 1e-6),
        )
        .unwrap();
        let plain_worst = (0..cols * rows)
            .map(|n| (plain[n] - truth(n)).norm())
            .fold(0.0, f64::max);
        assert!(plain_worst > 1.0, "plain cornerSubPix drift {plain_worst}");
        for (n, p) in corners.iter().enumerate() {
            assert!(
                (p - truth(n)).norm() < 0.2,
                "corner {n} at {p}, truth {} (plain cornerSubPix: {})",
                truth(n),
                plain[n]
            );
        }
    }

    #[test]
    fn wrong_size_or_blank_is_not_found() {
        let img = board(7, 4, 22.0, (160.0, 120.0), 0.2);
        let spec = ChessboardSpec::new(6, 4, 1.0).unwrap();
        assert!(matches!(
            find_chessboard(&img, &spec, &ChessboardConfig::default()),
            Err(CalibError::BoardNotFound(_))
        ));
        let blank = GrayImage::from_pixel(320, 240, Luma([128]));
        let spec = ChessboardSpec::new(7, 4, 1.0).unwrap();
        assert!(matches!(
            find_chessboard(&blank, &spec, &ChessboardConfig::default()),
            Err(CalibError::BoardNotFound(_))
        ));
    }
}
