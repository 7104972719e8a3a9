//! `cornerSubPix`: OpenCV's gradient-orthogonality corner refinement.
//!
//! For a corner `q` and a point `p` near it, the image gradient `g(p)` at `p` is orthogonal to
//! `p - q` (on an edge the gradient is normal to the edge through `q`; in flat regions it is
//! zero). Minimising `Σ w(p) (g(p)ᵀ (p - q))²` over a window gives the 2 × 2 linear system
//! `(Σ w g gᵀ) q = Σ w g gᵀ p`, solved repeatedly, re-centring the window on the new estimate.
//!
//! This module reproduces OpenCV 4.x's `cv::cornerSubPix` (`modules/imgproc/src/cornersubpix.cpp`)
//! semantics:
//!
//! * window of `(2 half_w + 1) × (2 half_h + 1)` pixels, weights
//!   `exp(-(dx/half_w)²) · exp(-(dy/half_h)²)`, optionally zeroed in a central dead zone;
//! * the window (plus a 1-pixel ring) is resampled bilinearly around the current estimate with
//!   a replicated border (`getRectSubPix`), and gradients are central differences of the
//!   resampled values;
//! * iteration stops after `max_iter` steps (at most 100), when the squared step is at most
//!   `epsilon²`, when the system is singular, or when the next estimate would leave the image
//!   (then the previous estimate is kept);
//! * a result farther than the half window from the start (in x or in y) is rejected and the
//!   start point returned.

use image::GrayImage;
use nalgebra::Point2;

use crate::error::SubpixError;
use crate::interp::rect_sub_pix;

/// OpenCV caps the iteration count of `cornerSubPix` at this value.
pub const MAX_ITERATIONS: u32 = 100;

/// Stop criteria of [`corner_sub_pix`], OpenCV's `TermCriteria(COUNT + EPS, max_iter, epsilon)`.
///
/// * `max_iter`: the maximum number of iterations per corner, at least 1; values above
///   [`MAX_ITERATIONS`] are capped, as OpenCV does. Use [`MAX_ITERATIONS`] for OpenCV's
///   `EPS`-only criteria.
/// * `epsilon`: stop once an iteration moves the corner by at most this many pixels. Use `0.0`
///   for OpenCV's `COUNT`-only criteria.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TermCriteria {
    /// Maximum number of iterations (1..=100; larger values are capped at 100).
    pub max_iter: u32,
    /// Step length in pixels below which the iteration stops (`>= 0`).
    pub epsilon: f64,
}

impl TermCriteria {
    /// Criteria with the given iteration cap and step tolerance (pixels).
    pub const fn new(max_iter: u32, epsilon: f64) -> Self {
        Self { max_iter, epsilon }
    }
}

impl Default for TermCriteria {
    /// `(COUNT + EPS, 30, 0.001)`, the values of OpenCV's calibration tutorial.
    fn default() -> Self {
        Self::new(30, 0.001)
    }
}

/// Why the iteration for one corner stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CornerStatus {
    /// The last step was at most `epsilon`.
    Converged,
    /// `max_iter` iterations ran without meeting `epsilon`.
    MaxIterations,
    /// The gradient matrix was singular (flat window, or a single straight edge).
    Singular,
    /// The next estimate would have left the image; the previous estimate was kept.
    LeftImage,
    /// The estimate moved farther than the half window from the start; the start is returned.
    Rejected,
}

/// The outcome of refining one corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CornerRefinement {
    /// The refined corner (pixels, OpenCV convention); the start point if `status` is
    /// [`CornerStatus::Rejected`].
    pub point: Point2<f64>,
    /// Number of linear solves that updated the estimate.
    pub iterations: u32,
    /// Why the iteration stopped.
    pub status: CornerStatus,
}

/// A configured `cornerSubPix` refiner: the window weights are computed once and reused for
/// every corner and every image.
#[derive(Debug, Clone)]
pub struct CornerSubPix {
    half_w: usize,
    half_h: usize,
    /// Window weights, row-major, `(2 half_h + 1) × (2 half_w + 1)`.
    mask: Vec<f64>,
    max_iter: u32,
    eps_sq: f64,
}

impl CornerSubPix {
    /// Prepares a refiner.
    ///
    /// * `win`: half window `(half_w, half_h)` in pixels, both `>= 1`; the window is
    ///   `(2 half_w + 1) × (2 half_h + 1)` (OpenCV's `winSize`).
    /// * `zero_zone`: half size of the central dead zone whose weights are zeroed
    ///   (OpenCV's `zeroZone`; `None` is OpenCV's `(-1, -1)`). It must be smaller than the
    ///   window: `2 zx + 1 < 2 half_w + 1` and likewise for y.
    /// * `criteria`: stop criteria, see [`TermCriteria`].
    pub fn new(
        win: (u32, u32),
        zero_zone: Option<(u32, u32)>,
        criteria: TermCriteria,
    ) -> Result<Self, SubpixError> {
        let (hw, hh) = win;
        if hw == 0 || hh == 0 || hw > 1000 || hh > 1000 {
            return Err(SubpixError::InvalidParameter {
                name: "win",
                reason: format!("half window must be in 1..=1000, got ({hw}, {hh})"),
            });
        }
        if criteria.max_iter == 0 {
            return Err(SubpixError::InvalidParameter {
                name: "criteria.max_iter",
                reason: "must be at least 1".into(),
            });
        }
        if !(criteria.epsilon >= 0.0 && criteria.epsilon.is_finite()) {
            return Err(SubpixError::InvalidParameter {
                name: "criteria.epsilon",
                reason: format!("must be finite and >= 0, got {}", criteria.epsilon),
            });
        }
        let (hw, hh) = (hw as usize, hh as usize);
        let (ww, wh) = (2 * hw + 1, 2 * hh + 1);
        // Weights as OpenCV computes them, in single precision.
        let mut mask = Vec::with_capacity(ww * wh);
        for i in 0..wh {
            let y = (i as f32 - hh as f32) / hh as f32;
            let vy = (-y * y).exp();
            for j in 0..ww {
                let x = (j as f32 - hw as f32) / hw as f32;
                mask.push(f64::from(vy * (-x * x).exp()));
            }
        }
        if let Some((zx, zy)) = zero_zone {
            let (zx, zy) = (zx as usize, zy as usize);
            if 2 * zx + 1 >= ww || 2 * zy + 1 >= wh {
                return Err(SubpixError::InvalidParameter {
                    name: "zero_zone",
                    reason: format!("({zx}, {zy}) does not fit inside the window"),
                });
            }
            for i in hh - zy..=hh + zy {
                for j in hw - zx..=hw + zx {
                    mask[i * ww + j] = 0.0;
                }
            }
        }
        Ok(Self {
            half_w: hw,
            half_h: hh,
            mask,
            max_iter: criteria.max_iter.min(MAX_ITERATIONS),
            eps_sq: criteria.epsilon * criteria.epsilon,
        })
    }

    /// Checks that the image is large enough for the window (OpenCV: at least
    /// `2 half + 5` pixels in each direction).
    fn check_image(&self, image: &GrayImage) -> Result<(), SubpixError> {
        let (w, h) = image.dimensions();
        let (ww, wh) = (2 * self.half_w + 1, 2 * self.half_h + 1);
        if (w as usize) < ww + 4 || (h as usize) < wh + 4 {
            return Err(SubpixError::ImageTooSmall {
                width: w,
                height: h,
                win_w: ww as u32,
                win_h: wh as u32,
            });
        }
        Ok(())
    }

    /// Refines one corner starting at `start` (pixels, OpenCV convention).
    ///
    /// Errors: [`SubpixError::NonFinite`] / [`SubpixError::OutsideImage`] (index 0) for a bad
    /// start, [`SubpixError::ImageTooSmall`] for an image smaller than the window.
    pub fn refine_point(
        &self,
        image: &GrayImage,
        start: Point2<f64>,
    ) -> Result<CornerRefinement, SubpixError> {
        self.check_image(image)?;
        let mut buf = Vec::new();
        self.refine_point_with(image, start, 0, &mut buf)
    }

    /// Refines every corner in place; stops at the first invalid start point (its index is in
    /// the error) leaving the later corners untouched, like OpenCV.
    pub fn refine(
        &self,
        image: &GrayImage,
        corners: &mut [Point2<f64>],
    ) -> Result<(), SubpixError> {
        self.check_image(image)?;
        let mut buf = Vec::new();
        for (index, c) in corners.iter_mut().enumerate() {
            *c = self.refine_point_with(image, *c, index, &mut buf)?.point;
        }
        Ok(())
    }

    /// One corner's cornerSubPix iterations with the window buffer `buf`. Hot loop (every
    /// corner, every iteration): kept in one function, in the shape of OpenCV's.
    fn refine_point_with(
        &self,
        image: &GrayImage,
        start: Point2<f64>,
        index: usize,
        buf: &mut Vec<f32>,
    ) -> Result<CornerRefinement, SubpixError> {
        if !(start.x.is_finite() && start.y.is_finite()) {
            return Err(SubpixError::NonFinite {
                index,
                x: start.x,
                y: start.y,
            });
        }
        if !contains_rounded(image, start) {
            return Err(SubpixError::OutsideImage {
                index,
                x: start.x,
                y: start.y,
            });
        }
        let (hw, hh) = (self.half_w, self.half_h);
        let (ww, wh) = (2 * hw + 1, 2 * hh + 1);
        let stride = ww + 2;
        let mut current = start;
        let mut iterations = 0;
        let status = loop {
            rect_sub_pix(image, current.x, current.y, ww + 2, wh + 2, buf);
            let (mut a, mut b, mut c, mut bb1, mut bb2) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for i in 0..wh {
                let py = i as f64 - hh as f64;
                let row = (i + 1) * stride;
                let mrow = &self.mask[i * ww..(i + 1) * ww];
                for (j, &m) in mrow.iter().enumerate() {
                    let k = row + j + 1;
                    let gx = f64::from(buf[k + 1] - buf[k - 1]);
                    let gy = f64::from(buf[k + stride] - buf[k - stride]);
                    let px = j as f64 - hw as f64;
                    let gxx = gx * gx * m;
                    let gxy = gx * gy * m;
                    let gyy = gy * gy * m;
                    a += gxx;
                    b += gxy;
                    c += gyy;
                    bb1 += gxx * px + gxy * py;
                    bb2 += gxy * px + gyy * py;
                }
            }
            let det = a * c - b * b;
            if det.abs() <= f64::EPSILON * f64::EPSILON {
                break CornerStatus::Singular;
            }
            let next = Point2::new(
                current.x + (c * bb1 - b * bb2) / det,
                current.y + (a * bb2 - b * bb1) / det,
            );
            let step_sq = (next - current).norm_squared();
            if !(next.x.is_finite() && next.y.is_finite() && contains_rounded(image, next)) {
                break CornerStatus::LeftImage;
            }
            current = next;
            iterations += 1;
            if step_sq <= self.eps_sq {
                break CornerStatus::Converged;
            }
            if iterations >= self.max_iter {
                break CornerStatus::MaxIterations;
            }
        };
        if (current.x - start.x).abs() > hw as f64 || (current.y - start.y).abs() > hh as f64 {
            return Ok(CornerRefinement {
                point: start,
                iterations,
                status: CornerStatus::Rejected,
            });
        }
        Ok(CornerRefinement {
            point: current,
            iterations,
            status,
        })
    }
}

/// OpenCV's `Rect(0, 0, cols, rows).contains(Point2f)`: the point is rounded to the nearest
/// integer (ties to even) and must be a pixel of the image.
fn contains_rounded(image: &GrayImage, p: Point2<f64>) -> bool {
    let (w, h) = image.dimensions();
    let x = p.x.round_ties_even();
    let y = p.y.round_ties_even();
    x >= 0.0 && y >= 0.0 && x < f64::from(w) && y < f64::from(h)
}

/// Refines corner locations in place, the equivalent of OpenCV's `cv::cornerSubPix`.
///
/// * `image`: the 8-bit grayscale image.
/// * `corners`: start points on input, refined points on output (pixels, OpenCV convention:
///   pixel centres at integer coordinates). Each start must be finite and inside the image.
/// * `win`: half window `(half_w, half_h)`; the search window is
///   `(2 half_w + 1) × (2 half_h + 1)` pixels.
/// * `zero_zone`: half size of the dead zone in the window centre, or `None` (OpenCV's
///   `(-1, -1)`).
/// * `criteria`: stop criteria.
///
/// Suited to X-corners (chessboards). For the L-corners of a marker's outer square it is
/// biased by the blurred corner tip; use [`crate::refine_quad`] there.
///
/// ```
/// use image::{GrayImage, Luma};
/// use nalgebra::Point2;
/// use microfid_subpix::{corner_sub_pix, TermCriteria};
///
/// // A 2 x 2 chessboard whose centre corner is at (15.5, 15.5).
/// let img = GrayImage::from_fn(32, 32, |x, y| Luma([if (x < 16) == (y < 16) { 40 } else { 200 }]));
/// let mut corners = [Point2::new(14.0, 17.0)];
/// corner_sub_pix(&img, &mut corners, (5, 5), None, TermCriteria::new(30, 0.001)).unwrap();
/// assert!((corners[0] - Point2::new(15.5, 15.5)).norm() < 0.01);
/// ```
pub fn corner_sub_pix(
    image: &GrayImage,
    corners: &mut [Point2<f64>],
    win: (u32, u32),
    zero_zone: Option<(u32, u32)>,
    criteria: TermCriteria,
) -> Result<(), SubpixError> {
    CornerSubPix::new(win, zero_zone, criteria)?.refine(image, corners)
}
