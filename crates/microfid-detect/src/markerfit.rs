//! The corners and blur of a small marker, fitted with its whole cell pattern.
//!
//! The edge model of `microfid-subpix` assumes one grey level inside the border. On a marker
//! whose cells are 2–4 px that is not so: the blurred interior cells reach the border's edges,
//! pull the fitted lines, and the corners come out a few tenths of a pixel off — a tenth of a
//! cell, enough to spoil the reading of [`crate::codebook::match_codeword`]. Once a pattern is
//! hypothesised, [`refine_with_pattern`] fits the four corners and the blur so that the blurred
//! pattern ([`CellPsf`]) explains the pixels best, the two grey levels solved in closed form at
//! every step (variable projection), by Levenberg–Marquardt with a forward-difference Jacobian.

use image::GrayImage;
use microfid_pose::homography_dlt;
use nalgebra::{Point2, SMatrix, SVector};

use crate::cells::{CELL_SQUARE, CellPsf};

/// Fitted parameters: the eight corner coordinates and the blur.
const PARAMS: usize = 9;
/// Most Levenberg–Marquardt iterations.
const MAX_ITERATIONS: usize = 8;
/// The fit stops when no corner moves by more than this (pixels).
const STEP_TOLERANCE_PX: f64 = 2e-3;
/// Forward-difference step of every parameter (pixels).
const DIFF_STEP: f64 = 1e-4;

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

/// The model's bright share of every sample for corners + blur `theta`, or `None` where the
/// geometry degenerates.
fn bright_shares(
    samples: &Samples,
    theta: &SVector<f64, PARAMS>,
    bright: &[[bool; 6]; 6],
    outside_bright: bool,
    out: &mut Vec<f64>,
) -> Option<()> {
    let corners: [Point2<f64>; 4] =
        std::array::from_fn(|i| Point2::new(theta[2 * i], theta[2 * i + 1]));
    let h = homography_dlt(&CELL_SQUARE, &corners).ok()?;
    let psf = CellPsf::new(&h, theta[8])?;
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

/// Residuals `y − (a + c·u)` with the levels `a`, `c` fitted by least squares; `None` when the
/// shares do not vary (no contrast to fit).
fn residuals(values: &[f64], shares: &[f64], out: &mut Vec<f64>) -> Option<f64> {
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
    let c = suy / suu;
    out.clear();
    out.extend(
        shares
            .iter()
            .zip(values)
            .map(|(&u, &y)| y - my - c * (u - mu)),
    );
    Some(out.iter().map(|r| r * r).sum())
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
    bright: &[[bool; 6]; 6],
    outside_bright: bool,
) -> Option<PatternFit> {
    let h = homography_dlt(&CELL_SQUARE, corners).ok()?;
    let psf = CellPsf::new(&h, blur_sigma)?;
    let region = psf.region(image)?;
    let mut samples = Samples {
        xy: Vec::new(),
        values: Vec::new(),
    };
    for ((x, y), _, v) in region.pixels(image) {
        samples.xy.push((f64::from(x), f64::from(y)));
        samples.values.push(v);
    }
    if samples.values.len() < 4 * PARAMS {
        return None;
    }
    let mut theta = SVector::<f64, PARAMS>::zeros();
    for (i, c) in corners.iter().enumerate() {
        theta[2 * i] = c.x;
        theta[2 * i + 1] = c.y;
    }
    theta[8] = blur_sigma;
    let (mut shares, mut res, mut res_step) = (Vec::new(), Vec::new(), Vec::new());
    let cost_at = |theta: &SVector<f64, PARAMS>, shares: &mut Vec<f64>, res: &mut Vec<f64>| {
        bright_shares(&samples, theta, bright, outside_bright, shares)?;
        residuals(&samples.values, shares, res)
    };
    let mut cost = cost_at(&theta, &mut shares, &mut res)?;
    let mut lambda = 1e-3;
    let m = samples.values.len();
    let mut jac = vec![[0.0; PARAMS]; m];
    for _ in 0..MAX_ITERATIONS {
        for k in 0..PARAMS {
            let mut t = theta;
            t[k] += DIFF_STEP;
            cost_at(&t, &mut shares, &mut res_step)?;
            for (row, (&a, &b)) in jac.iter_mut().zip(res_step.iter().zip(&res)) {
                row[k] = (a - b) / DIFF_STEP;
            }
        }
        let mut jtj = SMatrix::<f64, PARAMS, PARAMS>::zeros();
        let mut jtr = SVector::<f64, PARAMS>::zeros();
        for (row, &r) in jac.iter().zip(&res) {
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
        let mut accepted = false;
        while lambda < 1e8 {
            let mut a = jtj;
            for d in 0..PARAMS {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let Some(delta) = a.cholesky().map(|c| -c.solve(&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let cand = theta + delta;
            if !(cand[8] > 0.2 && cand[8] < 4.0) {
                lambda *= 10.0;
                continue;
            }
            match cost_at(&cand, &mut shares, &mut res_step) {
                Some(c) if c <= cost => {
                    let moved = (0..8).map(|i| delta[i].abs()).fold(0.0, f64::max);
                    theta = cand;
                    cost = c;
                    std::mem::swap(&mut res, &mut res_step);
                    lambda = (lambda * 0.1).max(1e-9);
                    accepted = true;
                    if moved < STEP_TOLERANCE_PX {
                        return Some(finish(&theta, cost, m));
                    }
                    break;
                }
                _ => lambda *= 10.0,
            }
        }
        if !accepted {
            break;
        }
    }
    Some(finish(&theta, cost, m))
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
            let h = homography_dlt(&CELL_SQUARE, &truth).unwrap();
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
