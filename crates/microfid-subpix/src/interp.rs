//! Bilinear sampling of a grayscale image with a replicated border.
//!
//! Coordinates follow OpenCV: the centre of pixel `(i, j)` (column `i`, row `j`) is at
//! `(i, j)`. Outside `[0, width - 1] × [0, height - 1]` the nearest border pixel is repeated,
//! which is what OpenCV's `getRectSubPix` does.

use image::GrayImage;

/// Bilinearly interpolated intensity at `(x, y)` (pixels, OpenCV convention), with the border
/// replicated outside the image. Returns grey levels in `0.0..=255.0`.
///
/// `x` and `y` must be finite; the caller checks that (non-finite inputs are rejected with
/// typed errors before any sampling).
#[inline(always)]
pub fn bilinear(image: &GrayImage, x: f64, y: f64) -> f64 {
    let (w, h) = image.dimensions();
    let fx = floor(x);
    let fy = floor(y);
    // Inside the image the four neighbours are one slice of a row and a half: one bounds
    // check instead of four clamps and four checks.
    if fx >= 0.0 && fy >= 0.0 && fx < f64::from(w) - 1.0 && fy < f64::from(h) - 1.0 {
        let stride = w as usize;
        let i = fy as usize * stride + fx as usize;
        if let Some(q) = image.as_raw().get(i..i + stride + 2) {
            let (a, b) = (x - fx, y - fy);
            let (p00, p10) = (f64::from(q[0]), f64::from(q[1]));
            let (p01, p11) = (f64::from(q[stride]), f64::from(q[stride + 1]));
            let top = p00 + a * (p10 - p00);
            let bottom = p01 + a * (p11 - p01);
            return top + b * (bottom - top);
        }
    }
    bilinear_clamped(image, x, y)
}

/// [`bilinear`] near and beyond the image's edge: every neighbour clamped to the image.
#[cold]
#[inline(never)]
fn bilinear_clamped(image: &GrayImage, x: f64, y: f64) -> f64 {
    let (w, h) = image.dimensions();
    let data = image.as_raw();
    let fx = floor(x);
    let fy = floor(y);
    let a = x - fx;
    let b = y - fy;
    let x0 = clamp_index(fx, w);
    let x1 = clamp_index(fx + 1.0, w);
    let y0 = clamp_index(fy, h);
    let y1 = clamp_index(fy + 1.0, h);
    let stride = w as usize;
    let p = |xi: usize, yi: usize| f64::from(data[yi * stride + xi]);
    let top = p(x0, y0) + a * (p(x1, y0) - p(x0, y0));
    let bottom = p(x0, y1) + a * (p(x1, y1) - p(x0, y1));
    top + b * (bottom - top)
}

/// `v.floor()` without the libm call that `f64::floor` is on baseline x86-64 (no SSE4.1):
/// truncation, then one step down for negative non-integers. Exact for `|v| < 2⁶³`; NaN gives
/// 0 (the saturating cast), which the border clamp then treats as the first pixel.
#[inline(always)]
pub(crate) fn floor(v: f64) -> f64 {
    let t = v as i64 as f64;
    if t > v { t - 1.0 } else { t }
}

/// Clamps an integral-valued coordinate to a valid index `0..len` (replicated border).
#[inline]
fn clamp_index(v: f64, len: u32) -> usize {
    let max = f64::from(len.saturating_sub(1));
    // `v` is integral; the clamp keeps the cast in range (NaN maps to 0).
    v.clamp(0.0, max) as usize
}

/// Extracts a `cols × rows` patch of bilinearly interpolated values centred at `(cx, cy)`,
/// the equivalent of OpenCV's `getRectSubPix` with a floating-point destination.
///
/// Patch element `(j, i)` (column `j`, row `i`, stored row-major in `out`) is the image at
/// `(cx - (cols - 1) / 2 + j, cy - (rows - 1) / 2 + i)`. All elements share the same
/// fractional offset, so the four interpolation weights are computed once. The border is
/// replicated. `out` is resized to `cols * rows`.
pub fn rect_sub_pix(
    image: &GrayImage,
    cx: f64,
    cy: f64,
    cols: usize,
    rows: usize,
    out: &mut Vec<f32>,
) {
    out.clear();
    out.resize(cols * rows, 0.0);
    let (w, h) = image.dimensions();
    let data = image.as_raw();
    let stride = w as usize;
    let x_org = cx - (cols as f64 - 1.0) * 0.5;
    let y_org = cy - (rows as f64 - 1.0) * 0.5;
    let fx = x_org.floor();
    let fy = y_org.floor();
    let a = (x_org - fx) as f32;
    let b = (y_org - fy) as f32;
    let w11 = (1.0 - a) * (1.0 - b);
    let w12 = a * (1.0 - b);
    let w21 = (1.0 - a) * b;
    let w22 = a * b;
    let inside = fx >= 0.0
        && fy >= 0.0
        && fx + (cols as f64) < f64::from(w)
        && fy + (rows as f64) < f64::from(h);
    if inside {
        // Fast path: every source pixel, including the +1 neighbours, is in the image.
        let x0 = fx as usize;
        let y0 = fy as usize;
        for (i, row_out) in out.chunks_exact_mut(cols).enumerate() {
            let r0 = &data[(y0 + i) * stride + x0..][..=cols];
            let r1 = &data[(y0 + i + 1) * stride + x0..][..=cols];
            for (j, o) in row_out.iter_mut().enumerate() {
                *o = f32::from(r0[j]) * w11
                    + f32::from(r0[j + 1]) * w12
                    + f32::from(r1[j]) * w21
                    + f32::from(r1[j + 1]) * w22;
            }
        }
        return;
    }
    let col_idx: Vec<(usize, usize)> = (0..cols)
        .map(|j| {
            let x = fx + j as f64;
            (clamp_index(x, w), clamp_index(x + 1.0, w))
        })
        .collect();
    for (i, row_out) in out.chunks_exact_mut(cols).enumerate() {
        let y = fy + i as f64;
        let r0 = clamp_index(y, h) * stride;
        let r1 = clamp_index(y + 1.0, h) * stride;
        for (o, &(c0, c1)) in row_out.iter_mut().zip(&col_idx) {
            *o = f32::from(data[r0 + c0]) * w11
                + f32::from(data[r0 + c1]) * w12
                + f32::from(data[r1 + c0]) * w21
                + f32::from(data[r1 + c1]) * w22;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_matches_std() {
        for v in [
            -3.5,
            -3.0,
            -2.999,
            -0.5,
            -0.0,
            0.0,
            0.25,
            1.0,
            1.999_999,
            2.5,
            1e9 + 0.5,
            -1e12 - 0.25,
        ] {
            assert_eq!(floor(v), v.floor(), "{v}");
        }
    }

    fn ramp() -> GrayImage {
        GrayImage::from_fn(8, 6, |x, y| image::Luma([(10 * x + 3 * y) as u8]))
    }

    #[test]
    fn bilinear_is_exact_on_a_linear_ramp_inside() {
        let img = ramp();
        for &(x, y) in &[(0.0, 0.0), (2.25, 3.5), (6.9, 4.99), (1.0, 1.0)] {
            let v = bilinear(&img, x, y);
            assert!((v - (10.0 * x + 3.0 * y)).abs() < 1e-9, "{x},{y}: {v}");
        }
    }

    #[test]
    fn the_interior_path_agrees_with_the_clamped_one_up_to_the_edges() {
        let img = GrayImage::from_fn(7, 5, |x, y| image::Luma([((x * 37 + y * 91) % 251) as u8]));
        for j in -8..=48 {
            for i in -8..=64 {
                let (x, y) = (f64::from(i) * 0.125, f64::from(j) * 0.125);
                assert_eq!(
                    bilinear(&img, x, y),
                    bilinear_clamped(&img, x, y),
                    "{x},{y}"
                );
            }
        }
    }

    #[test]
    fn bilinear_replicates_the_border() {
        let img = ramp();
        assert!((bilinear(&img, -3.0, 2.0) - 6.0).abs() < 1e-9);
        assert!((bilinear(&img, 10.0, 7.5) - (70.0 + 15.0)).abs() < 1e-9);
    }

    #[test]
    fn rect_sub_pix_matches_pointwise_bilinear_inside_and_at_the_border() {
        let img = ramp();
        let mut out = Vec::new();
        for &(cx, cy) in &[(3.3, 2.7), (0.2, 0.4), (7.0, 5.0), (6.6, 1.1)] {
            rect_sub_pix(&img, cx, cy, 5, 3, &mut out);
            for i in 0..3 {
                for j in 0..5 {
                    let x = cx - 2.0 + j as f64;
                    let y = cy - 1.0 + i as f64;
                    let want = bilinear(&img, x, y);
                    let got = f64::from(out[i * 5 + j]);
                    assert!(
                        (got - want).abs() < 1e-3,
                        "({cx},{cy}) [{i},{j}] {got} vs {want}"
                    );
                }
            }
        }
    }
}
