//! A robust estimate of a frame's additive noise.
//!
//! The detector smooths before thresholding only when the noise calls for it
//! (`Smoothing::Auto` in `microfid-detect`), so it needs the noise σ of a frame cheaply and
//! without being fooled by the frame's edges and texture.

use image::GrayImage;

/// About this many pixels are sampled (whole rows, evenly spaced): enough for the median to
/// settle to a few per cent, few enough to cost well under a tenth of a millisecond.
const SAMPLE_PIXELS: usize = 1 << 16;

/// `√6`: the standard deviation of `p(x−1) − 2p(x) + p(x+1)` over that of independent
/// pixel noise.
const SECOND_DIFFERENCE_GAIN: f64 = 2.449_489_742_783_178;

/// Median absolute deviation to σ for a normal distribution (1 / Φ⁻¹(3/4)).
const MAD_TO_SIGMA: f64 = 1.482_602_218_505_602;

/// Estimated standard deviation of independent, additive pixel noise, grey levels.
///
/// The median absolute horizontal second difference `|p(x−1) − 2p(x) + p(x+1)|` over evenly
/// spaced rows (about 65 000 pixels), scaled for Gaussian noise: the second difference
/// cancels smooth shading, and the median ignores the minority of pixels on edges and
/// texture. The median is interpolated within its integer bin, so the estimate is not
/// quantised to the ≈ 0.6 grey-level steps of the raw integer median. Noise that is
/// correlated between neighbouring pixels (a camera's own filtering, demosaicing) reads low.
/// `None` for images narrower than 3 pixels.
///
/// On a shaded frame crossed by sharp squares it reads Gaussian noise of σ 2, 4 and 8 within
/// 10 % (unit test); on the detection bench's rendered frames (textured, σ 2) 2.03–2.06 and on
/// its small-marker frame (σ 8, textured) 7.93 (`stage_times` example of `microfid-benches`).
///
/// ```
/// use image::GrayImage;
/// use microfid_threshold::noise_sigma;
///
/// // A flat frame: every difference is 0, and the interpolated median reads a quarter of a
/// // grey level's bin — well under the quantisation noise of a real camera (≈ 0.29).
/// let flat = GrayImage::from_pixel(64, 64, image::Luma([128]));
/// let sigma = noise_sigma(&flat).expect("wide enough");
/// assert!(sigma < 0.2, "{sigma}");
/// ```
#[must_use]
pub fn noise_sigma(image: &GrayImage) -> Option<f64> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    if w < 3 || h == 0 {
        return None;
    }
    let step = ((w * h) / SAMPLE_PIXELS).max(1);
    let raw = image.as_raw();
    // Histogram of |second difference|, 0..=4 · 255.
    let mut hist = [0u32; 4 * 255 + 1];
    let mut n = 0u64;
    for row in raw.chunks_exact(w).step_by(step) {
        for t in row.windows(3) {
            let d = i32::from(t[0]) - 2 * i32::from(t[1]) + i32::from(t[2]);
            hist[d.unsigned_abs() as usize] += 1;
        }
        n += (w - 2) as u64;
    }
    let half = n as f64 / 2.0;
    let mut below = 0.0;
    for (value, &count) in hist.iter().enumerate() {
        let count = f64::from(count);
        if count > 0.0 && below + count >= half {
            // The integers in bin `value` spread uniformly over [value − ½, value + ½]
            // (bin 0 over [0, ½]: a |difference| is never negative).
            let (lo, width) = if value == 0 {
                (0.0, 0.5)
            } else {
                (value as f64 - 0.5, 1.0)
            };
            let median = lo + width * (half - below) / count;
            return Some(MAD_TO_SIGMA * median / SECOND_DIFFERENCE_GAIN);
        }
        below += count;
    }
    Some(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;
    use rand_distr::{Distribution, Normal};

    /// Additive Gaussian noise on a ramp crossed by bright squares.
    fn noisy_frame(sigma: f64, seed: u64) -> GrayImage {
        let mut rng = StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma).expect("finite σ");
        GrayImage::from_fn(400, 300, |x, y| {
            let squares = (x / 40 + y / 40) % 3 == 0;
            let base = 60.0 + 0.2 * f64::from(x) + if squares { 80.0 } else { 0.0 };
            let v: f64 = base + noise.sample(&mut rng);
            image::Luma([v.round().clamp(0.0, 255.0) as u8])
        })
    }

    #[test]
    fn reads_gaussian_noise_within_ten_percent() {
        for (k, sigma) in [2.0, 4.0, 8.0].into_iter().enumerate() {
            let est = noise_sigma(&noisy_frame(sigma, k as u64)).unwrap();
            assert!(
                (est / sigma - 1.0).abs() < 0.1,
                "σ {sigma}: estimated {est:.3}"
            );
        }
    }

    #[test]
    fn edges_and_shading_alone_read_as_almost_no_noise() {
        assert!(noise_sigma(&noisy_frame(0.0, 9)).unwrap() < 0.5);
    }

    /// Two equal halves: the median falls on the boundary between two occupied bins with
    /// empty ones between (no 0 / 0).
    #[test]
    fn median_on_a_bin_boundary_is_finite() {
        // Rows alternate 0, 0, 0, … (difference 0) and 0, 10, 0, 10, … (differences ±20).
        let img = GrayImage::from_fn(6, 2, |x, y| {
            image::Luma([if y == 1 && x % 2 == 1 { 10 } else { 0 }])
        });
        let sigma = noise_sigma(&img).unwrap();
        assert!(sigma.is_finite() && sigma >= 0.0, "{sigma}");
    }

    #[test]
    fn too_narrow_images_give_none() {
        assert_eq!(noise_sigma(&GrayImage::new(2, 10)), None);
        assert_eq!(noise_sigma(&GrayImage::new(10, 0)), None);
    }
}
