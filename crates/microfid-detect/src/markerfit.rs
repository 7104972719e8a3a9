//! The corners and blur of a small marker, fitted with its whole cell pattern.
//!
//! The edge model of `microfid-subpix` assumes one grey level inside the border. On a marker
//! whose cells are 2–4 px that is not so: the blurred interior cells reach the border's edges,
//! pull the fitted lines, and the corners come out a few tenths of a pixel off — a tenth of a
//! cell, enough to spoil the reading of [`crate::codebook::match_codeword`]. Once a pattern is
//! hypothesised, [`refine_with_pattern`] fits the four corners and the blur so that the blurred
//! pattern ([`CellPsf`]) explains the pixels best, the two grey levels solved in closed form at
//! every step (variable projection), by Levenberg–Marquardt. The Jacobian is the exact one of
//! the variable-projection residuals: the blurred pattern's derivatives with respect to the
//! pixel's cell coordinates and the blur come analytically from the same exponentials as its
//! value ([`CellPsf::share_with_partials`]); only the homography's dependence on the corners,
//! which involves no pixel, is differenced.

use image::GrayImage;
use microfid_codec::ImageCells;
use microfid_lm::{Damping, LmOptions, NormalEquations, Problem, StepSize, minimize};
use microfid_pose::dehomogenize;
use nalgebra::{Matrix3, Point2, SMatrix, SVector, Vector3};

use crate::cells::{CellPsf, cell_homography};

/// Fitted parameters: the eight corner coordinates and the blur.
const PARAMS: usize = 9;
/// Most Levenberg–Marquardt iterations.
const MAX_ITERATIONS: usize = 8;
/// The fit stops when no corner moves by more than this (pixels).
const STEP_TOLERANCE_PX: f64 = 2e-3;
/// Forward-difference step of the corner coordinates (pixels) for the derivatives of the
/// homography and of the blur in cell units (smooth functions of a few numbers, so the step can
/// be small).
const GEOMETRY_STEP: f64 = 1e-6;

/// Result of [`refine_with_pattern`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatternFit {
    /// The refined corners, in the order given.
    pub corners: [Point2<f64>; 4],
    /// The refined effective blur σ, pixels.
    pub blur_sigma: f64,
    /// RMS residual of the fit, grey levels.
    pub rms: f64,
}

/// Pixels of the fit (fixed at the starting geometry) and their values.
struct Samples {
    xy: Vec<(f64, f64)>,
    values: Vec<f64>,
}

impl Samples {
    /// The pixels of the footprint `psf` in `image` (the marker and a margin); `None` when
    /// the footprint leaves the image or holds too few pixels for the fit.
    fn of(image: &GrayImage, psf: &CellPsf) -> Option<Self> {
        let mut samples = Self {
            xy: Vec::new(),
            values: Vec::new(),
        };
        for ((x, y), _, v) in psf.region(image)?.pixels(image) {
            samples.xy.push((f64::from(x), f64::from(y)));
            samples.values.push(v);
        }
        (samples.values.len() >= 4 * PARAMS).then_some(samples)
    }
}

/// The blurred cell footprint of the parameters `theta` (four corners, then the blur σ).
fn psf_of(theta: &SVector<f64, PARAMS>) -> Option<CellPsf> {
    let corners: [Point2<f64>; 4] =
        std::array::from_fn(|i| Point2::new(theta[2 * i], theta[2 * i + 1]));
    CellPsf::new(&cell_homography(&corners).ok()?, theta[8])
}

/// The model's bright share of every sample for corners + blur `theta`, or `None` where the
/// geometry degenerates.
fn bright_shares(
    samples: &Samples,
    theta: &SVector<f64, PARAMS>,
    bright: &ImageCells<bool>,
    outside_bright: bool,
    out: &mut Vec<f64>,
) -> Option<()> {
    let psf = psf_of(theta)?;
    out.clear();
    for &(x, y) in &samples.xy {
        let (cu, cv) = psf.shares(x, y)?;
        let mut share = if outside_bright {
            1.0 - (cu[6] - cu[0]) * (cv[6] - cv[0])
        } else {
            0.0
        };
        for (j, row) in bright.iter().enumerate() {
            let fy = cv[j + 1] - cv[j];
            for (i, &b) in row.iter().enumerate() {
                if b {
                    share += fy * (cu[i + 1] - cu[i]);
                }
            }
        }
        out.push(share);
    }
    Some(())
}

/// The least-squares levels `y ≈ my + c·(u − mu)` of the values `y` on the shares `u`.
struct Levels {
    /// Mean share.
    mu: f64,
    /// Mean value.
    my: f64,
    /// Contrast (grey levels per unit share).
    c: f64,
    /// `Σ (u − mu)²`.
    suu: f64,
}

impl Levels {
    /// The levels of `values` on `shares`; `None` when the shares do not vary (no contrast to
    /// fit).
    fn fit(values: &[f64], shares: &[f64]) -> Option<Self> {
        let n = values.len() as f64;
        let (mu, my) = (
            shares.iter().sum::<f64>() / n,
            values.iter().sum::<f64>() / n,
        );
        let (mut suu, mut suy) = (0.0, 0.0);
        for (&u, &y) in shares.iter().zip(values) {
            suu += (u - mu) * (u - mu);
            suy += (u - mu) * (y - my);
        }
        if suu.is_nan() || suu <= 1e-12 {
            return None;
        }
        Some(Self {
            mu,
            my,
            c: suy / suu,
            suu,
        })
    }
}

/// Residuals `y − (a + c·u)` with the levels `a`, `c` fitted by least squares, and their sum
/// of squares; `None` when the shares do not vary (no contrast to fit).
fn residuals(values: &[f64], shares: &[f64], out: &mut Vec<f64>) -> Option<f64> {
    let l = Levels::fit(values, shares)?;
    out.clear();
    out.extend(
        shares
            .iter()
            .zip(values)
            .map(|(&u, &y)| y - l.my - l.c * (u - l.mu)),
    );
    Some(out.iter().map(|r| r * r).sum())
}

/// The residuals of [`residuals`] at `theta` (into `res`, with their sum of squares returned)
/// and their Jacobian with respect to `theta` (into `jac`, a row per sample), the levels
/// eliminated exactly: with `r = y − my − c·(s − mu)` and `c = Σ(s − mu)(y − my) / Σ(s − mu)²`,
/// a change `ds` of the shares changes the residuals by `−dc·(s − mu) − c·(ds − mean ds)`.
/// `None` where the geometry degenerates or the shares do not vary.
fn residuals_and_jacobian(
    samples: &Samples,
    theta: &SVector<f64, PARAMS>,
    bright: &ImageCells<bool>,
    outside_bright: bool,
    shares: &mut Vec<f64>,
    res: &mut Vec<f64>,
    jac: &mut [[f64; PARAMS]],
) -> Option<f64> {
    let psf = psf_of(theta)?;
    let (su, sv) = psf.sigmas();
    let hinv = *psf.image_to_cells();
    // Per corner coordinate: the derivative of the image-to-cells homography (differenced:
    // it involves no pixel) and of the blur in cell units; the blur's own column has only the
    // latter (σ_u and σ_v are the image blur times geometry).
    let mut d_hinv = [Matrix3::zeros(); PARAMS];
    let mut d_sigmas = [(su / theta[8], sv / theta[8]); PARAMS];
    for k in 0..8 {
        let mut t = *theta;
        t[k] += GEOMETRY_STEP;
        let moved = psf_of(&t)?;
        let (a, b) = moved.sigmas();
        d_sigmas[k] = ((a - su) / GEOMETRY_STEP, (b - sv) / GEOMETRY_STEP);
        d_hinv[k] = (moved.image_to_cells() - hinv) / GEOMETRY_STEP;
    }
    // The shares and their derivatives, sample by sample. With q = H⁻¹·(x, y, 1) and
    // (u, v) = (q₀, q₁)/q₂, a change dq moves u by (dq₀ − u·dq₂)/q₂ (likewise v); a change of
    // H⁻¹'s scale alone moves nothing, so the two homographies need no common normalisation.
    shares.clear();
    for (&(x, y), row) in samples.xy.iter().zip(jac.iter_mut()) {
        let p = Vector3::new(x, y, 1.0);
        let q = hinv * p;
        let (u, v) = dehomogenize(&q).map(|c| (c.x, c.y))?;
        let (s, [s_u, s_v, s_su, s_sv]) = psf.share_with_partials(u, v, bright, outside_bright);
        shares.push(s);
        let inv_w = 1.0 / q.z;
        for (k, d) in row.iter_mut().enumerate() {
            let dq = d_hinv[k] * p;
            let du = (dq.x - u * dq.z) * inv_w;
            let dv = (dq.y - v * dq.z) * inv_w;
            *d = s_u * du + s_v * dv + s_su * d_sigmas[k].0 + s_sv * d_sigmas[k].1;
        }
    }
    let l = Levels::fit(&samples.values, shares)?;
    let n = samples.values.len() as f64;
    let mut mean_ds = [0.0; PARAMS];
    let mut dc = [0.0; PARAMS];
    for ((row, &s), &y) in jac.iter().zip(shares.iter()).zip(&samples.values) {
        for k in 0..PARAMS {
            mean_ds[k] += row[k] / n;
            // d Σ(s − mu)(y − my) − c · d Σ(s − mu)², divided by Σ(s − mu)² below.
            dc[k] += row[k] * ((y - l.my) - 2.0 * l.c * (s - l.mu));
        }
    }
    for d in &mut dc {
        *d /= l.suu;
    }
    res.clear();
    let mut cost = 0.0;
    for ((row, &s), &y) in jac.iter_mut().zip(shares.iter()).zip(&samples.values) {
        let r = y - l.my - l.c * (s - l.mu);
        res.push(r);
        cost += r * r;
        for k in 0..PARAMS {
            row[k] = -dc[k] * (s - l.mu) - l.c * (row[k] - mean_ds[k]);
        }
    }
    Some(cost)
}

/// `JᵀJ` and `Jᵀr` of the fit's Jacobian rows and residuals.
fn normal_equations(
    jac: &[[f64; PARAMS]],
    res: &[f64],
) -> (SMatrix<f64, PARAMS, PARAMS>, SVector<f64, PARAMS>) {
    let mut jtj = SMatrix::<f64, PARAMS, PARAMS>::zeros();
    let mut jtr = SVector::<f64, PARAMS>::zeros();
    for (row, &r) in jac.iter().zip(res) {
        for a in 0..PARAMS {
            jtr[a] += row[a] * r;
            for b in a..PARAMS {
                jtj[(a, b)] += row[a] * row[b];
            }
        }
    }
    for a in 0..PARAMS {
        for b in 0..a {
            jtj[(a, b)] = jtj[(b, a)];
        }
    }
    (jtj, jtr)
}

/// The fit's Levenberg–Marquardt: Marquardt damping `JᵀJᵢᵢ + λ·max(JᵀJᵢᵢ, 1e-12)`, λ from
/// 1e-3 within [1e-9, 1e8), at most [`MAX_ITERATIONS`] steps, a step that leaves the cost
/// unchanged accepted; it ends when no corner moves by more than [`STEP_TOLERANCE_PX`] (no
/// relative-decrease test).
const PATTERN_LM: LmOptions = LmOptions {
    damping: Damping::Marquardt { floor: 1e-12 },
    lambda_initial: 1e-3,
    lambda_min: 1e-9,
    lambda_max: 1e8,
    max_iterations: MAX_ITERATIONS,
    relative_decrease: None,
    accept_equal: true,
    ..LmOptions::DEFAULT
};

/// The geometry degenerated or the shares stopped varying at the current parameters: the fit
/// fails.
struct Degenerate;

/// The fit of [`refine_with_pattern`] at `theta` (corners, then blur), with its buffers and
/// the candidate of the last trial.
struct PatternProblem<'a> {
    samples: &'a Samples,
    bright: &'a ImageCells<bool>,
    outside_bright: bool,
    theta: SVector<f64, PARAMS>,
    candidate: SVector<f64, PARAMS>,
    shares: Vec<f64>,
    res: Vec<f64>,
    jac: Vec<[f64; PARAMS]>,
}

impl Problem<PARAMS> for PatternProblem<'_> {
    type Error = Degenerate;

    fn normal_equations(&mut self) -> Result<NormalEquations<PARAMS>, Degenerate> {
        let cost = residuals_and_jacobian(
            self.samples,
            &self.theta,
            self.bright,
            self.outside_bright,
            &mut self.shares,
            &mut self.res,
            &mut self.jac,
        )
        .ok_or(Degenerate)?;
        let (jtj, jtr) = normal_equations(&self.jac, &self.res);
        Ok(NormalEquations::new(jtj, jtr, cost))
    }

    fn step_size(&self, step: &SVector<f64, PARAMS>) -> StepSize {
        let moved = (0..8).map(|i| step[i].abs()).fold(0.0, f64::max);
        if moved < STEP_TOLERANCE_PX {
            StepSize::Small
        } else {
            StepSize::Significant
        }
    }

    /// Infinite for an implausible blur (outside 0.2–4 px) or a degenerate geometry.
    fn cost_after(&mut self, step: &SVector<f64, PARAMS>) -> f64 {
        self.candidate = self.theta + step;
        if !(self.candidate[8] > 0.2 && self.candidate[8] < 4.0) {
            return f64::INFINITY;
        }
        bright_shares(
            self.samples,
            &self.candidate,
            self.bright,
            self.outside_bright,
            &mut self.shares,
        )
        .and_then(|()| residuals(&self.samples.values, &self.shares, &mut self.res))
        .unwrap_or(f64::INFINITY)
    }

    fn accept(&mut self, _step: &SVector<f64, PARAMS>, _evaluated: bool) -> Result<(), Degenerate> {
        // Every step is evaluated (none is negligible): the candidate is this step's.
        self.theta = self.candidate;
        Ok(())
    }
}

/// Refines `corners` (candidate order, as for [`crate::cells::sample_cells`]) and the blur
/// `blur_sigma` for the cell pattern `bright` (image order, `true` = bright), with the ground
/// outside the marker bright when `outside_bright`. Uses the pixels of the marker and a margin
/// around it at the starting geometry. `None` when the starting geometry is degenerate, leaves
/// the image, or the fit diverges to an implausible blur.
#[must_use]
pub fn refine_with_pattern(
    image: &GrayImage,
    corners: &[Point2<f64>; 4],
    blur_sigma: f64,
    bright: &ImageCells<bool>,
    outside_bright: bool,
) -> Option<PatternFit> {
    let h = cell_homography(corners).ok()?;
    let psf = CellPsf::new(&h, blur_sigma)?;
    let samples = Samples::of(image, &psf)?;
    let mut theta = SVector::<f64, PARAMS>::zeros();
    for (i, c) in corners.iter().enumerate() {
        theta[2 * i] = c.x;
        theta[2 * i + 1] = c.y;
    }
    theta[8] = blur_sigma;
    let m = samples.values.len();
    let mut problem = PatternProblem {
        samples: &samples,
        bright,
        outside_bright,
        theta,
        candidate: theta,
        shares: Vec::new(),
        res: Vec::new(),
        jac: vec![[0.0; PARAMS]; m],
    };
    let report = minimize(&mut problem, &PATTERN_LM).ok()?;
    Some(finish(&problem.theta, report.cost, m))
}

fn finish(theta: &SVector<f64, PARAMS>, cost: f64, m: usize) -> PatternFit {
    PatternFit {
        corners: std::array::from_fn(|i| Point2::new(theta[2 * i], theta[2 * i + 1])),
        blur_sigma: theta[8],
        rms: (cost / m as f64).sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cells::{classify, sample_cells};
    use microfid_synth::presets::SingleMarker;

    /// The analytic Jacobian of the variable-projection residuals agrees with central
    /// differences of the residuals themselves, on a tilted marker with a bright and a dark
    /// ground.
    #[test]
    fn jacobian_matches_differences_of_the_residuals() {
        let spec = SingleMarker {
            id: 697,
            side_px: 16.0,
            rotation_deg: 23.0,
            tilt_deg: 30.0,
            blur: 1.2,
            noise: 1.0,
            microscope: microfid_synth::presets::Microscope::flat(),
            ..SingleMarker::default()
        };
        let rendered = spec.scene().and_then(|s| s.render()).unwrap();
        let image = rendered.image.to_gray8();
        let truth = rendered.truth.markers[0]
            .corners
            .map(|p| Point2::new(p[0], p[1]));
        let h = cell_homography(&truth).unwrap();
        let pattern = classify(&sample_cells(&image, &h, 3).unwrap()).bright;
        let region = CellPsf::new(&h, 1.3).unwrap().region(&image).unwrap();
        let mut samples = Samples {
            xy: Vec::new(),
            values: Vec::new(),
        };
        for ((x, y), _, v) in region.pixels(&image) {
            samples.xy.push((f64::from(x), f64::from(y)));
            samples.values.push(v);
        }
        let mut theta = SVector::<f64, PARAMS>::zeros();
        for (i, c) in truth.iter().enumerate() {
            theta[2 * i] = c.x + 0.2 * (i as f64 - 1.5);
            theta[2 * i + 1] = c.y - 0.15 * (i as f64 - 1.0);
        }
        theta[8] = 1.1;
        for outside_bright in [false, true] {
            let (mut shares, mut res, mut res2) = (Vec::new(), Vec::new(), Vec::new());
            let mut jac = vec![[0.0; PARAMS]; samples.xy.len()];
            let cost = residuals_and_jacobian(
                &samples,
                &theta,
                &pattern,
                outside_bright,
                &mut shares,
                &mut res,
                &mut jac,
            )
            .unwrap();
            let mut check = Vec::new();
            bright_shares(&samples, &theta, &pattern, outside_bright, &mut check).unwrap();
            assert!((residuals(&samples.values, &check, &mut res2).unwrap() - cost).abs() < 1e-6);
            let step = 1e-5;
            for k in 0..PARAMS {
                let at = |d: f64| {
                    let mut t = theta;
                    t[k] += d;
                    let (mut sh, mut r) = (Vec::new(), Vec::new());
                    bright_shares(&samples, &t, &pattern, outside_bright, &mut sh).unwrap();
                    residuals(&samples.values, &sh, &mut r).unwrap();
                    r
                };
                let (plus, minus) = (at(step), at(-step));
                let scale = jac.iter().map(|row| row[k].abs()).fold(0.0, f64::max);
                for (i, row) in jac.iter().enumerate() {
                    let numeric = (plus[i] - minus[i]) / (2.0 * step);
                    assert!(
                        (row[k] - numeric).abs() <= 1e-4 * scale + 1e-6,
                        "parameter {k}, sample {i}: {} vs {numeric}",
                        row[k]
                    );
                }
            }
        }
    }

    /// A 14 px marker (cells of 2.3 px) blurred by σ 1.3 px, from corners 0.3–0.4 px off:
    /// the fit with the true pattern lands within a few hundredths of a pixel.
    #[test]
    fn recovers_corners_of_a_small_blurred_marker() {
        for (k, id) in [5u16, 697, 1562, 2047].into_iter().enumerate() {
            let spec = SingleMarker {
                id,
                side_px: 14.0,
                rotation_deg: 31.0 * k as f64,
                tilt_deg: 20.0,
                offset_px: [0.3, -0.2],
                blur: 1.3,
                noise: 1.0,
                seed: k as u64,
                microscope: microfid_synth::presets::Microscope::flat(),
                ..SingleMarker::default()
            };
            let rendered = spec.scene().and_then(|s| s.render()).unwrap();
            let truth = rendered.truth.markers[0]
                .corners
                .map(|p| Point2::new(p[0], p[1]));
            let image = rendered.image.to_gray8();
            let sharp = SingleMarker {
                blur: 0.2,
                noise: 0.0,
                ..spec.clone()
            };
            let sharp_img = sharp
                .scene()
                .and_then(|s| s.render())
                .unwrap()
                .image
                .to_gray8();
            let h = cell_homography(&truth).unwrap();
            let pattern = classify(&sample_cells(&sharp_img, &h, 3).unwrap()).bright;
            let offsets = [(0.3, -0.2), (-0.25, 0.3), (0.2, 0.35), (-0.3, -0.25)];
            let start: [Point2<f64>; 4] = std::array::from_fn(|i| {
                truth[i] + nalgebra::Vector2::new(offsets[i].0, offsets[i].1)
            });
            let sigma = (1.3f64 * 1.3 + 1.0 / 12.0).sqrt();
            let fit = refine_with_pattern(&image, &start, 1.0, &pattern, false).unwrap();
            let err = (0..4)
                .map(|i| (fit.corners[i] - truth[i]).norm())
                .fold(0.0, f64::max);
            assert!(
                err < 0.08,
                "id {id}: corner error {err:.3} px, blur {:.3} (true {sigma:.3})",
                fit.blur_sigma
            );
            assert!(
                (fit.blur_sigma - sigma).abs() < 0.1,
                "id {id}: blur {:.3} vs {sigma:.3}",
                fit.blur_sigma
            );
        }
    }
}
