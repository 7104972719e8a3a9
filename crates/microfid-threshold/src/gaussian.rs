//! Separable Gaussian smoothing with OpenCV's semantics.
//!
//! * [`GaussianBlur`] / [`gaussian_blur`]: `cv::GaussianBlur` on 8-bit images, which OpenCV
//!   computes bit-exactly in fixed point: 8-bit-fraction kernels
//!   ([`crate::gaussian_kernel_fixed8`]), a horizontal pass into 16-bit values (8 fractional
//!   bits), a vertical pass into 32-bit values (16 fractional bits), then rounding half up.
//!   Reproduced exactly.
//! * [`GaussianMeanF32`] (crate-internal): the `CV_32F` path `adaptiveThreshold` uses for
//!   `ADAPTIVE_THRESH_GAUSSIAN_C` — `f32` kernel, horizontal pass summing taps left to right,
//!   vertical pass summing symmetric pairs `k[j] * (up + down)` outwards from the centre, then
//!   `cvRound` to 8 bits. OpenCV may fuse multiply-adds (FMA) on some CPUs, so a few pixels can
//!   round differently; see the parity tests.
//!
//! Both use the replicated border, and a 1-row (1-column) image uses a kernel height (width)
//! of 1 like OpenCV. Cost per pixel grows linearly with the kernel size (separable: `2 k`
//! multiply-adds per pixel).

use image::GrayImage;

use crate::ThresholdError;
use crate::error::{check_not_empty, check_same_size};
use crate::kernel::{check_ksize, gaussian_kernel_f32, gaussian_kernel_fixed8, ksize_for_sigma_u8};
use crate::par::{BAND_ROWS, band_count_with, clamp_index, for_each_band, resize_scratch};

/// Writes `src` extended by `r` replicated pixels on both sides into `pad`.
#[inline]
fn pad_row<T: Copy>(src: &[u8], r: usize, pad: &mut [T], conv: impl Fn(u8) -> T) {
    let w = src.len();
    let first = conv(src[0]);
    let last = conv(src[w - 1]);
    for p in &mut pad[..r] {
        *p = first;
    }
    for (p, &s) in pad[r..r + w].iter_mut().zip(src) {
        *p = conv(s);
    }
    for p in &mut pad[r + w..] {
        *p = last;
    }
}

/// The 1-D kernels actually applied to an image of `w × h` (OpenCV's 1-row / 1-column rule:
/// a single row or column is filtered with the identity kernel `one` in that direction).
fn kernels_for<'a, T>(k: &'a [T], one: &'a [T], w: u32, h: u32) -> (&'a [T], &'a [T]) {
    (if w == 1 { one } else { k }, if h == 1 { one } else { k })
}

/// Scratch and kernels of the `f32` Gaussian local mean (OpenCV's `CV_32F` `GaussianBlur`
/// followed by `convertTo(CV_8U)`).
#[derive(Debug, Clone, Default)]
pub(crate) struct GaussianMeanF32 {
    kernel: Vec<f32>,
    /// Horizontally filtered rows (`f32` per pixel).
    rows: Vec<f32>,
    /// Per-band padded source row (horizontal pass).
    pad: Vec<f32>,
    /// Per-band accumulator row (vertical pass).
    acc: Vec<f32>,
}

impl GaussianMeanF32 {
    /// Addresses and capacities of the scratch buffers (to test that they are reused).
    #[cfg(test)]
    pub(crate) fn scratch_fingerprint(&self) -> Vec<(usize, usize)> {
        vec![
            (self.rows.as_ptr() as usize, self.rows.capacity()),
            (self.pad.as_ptr() as usize, self.pad.capacity()),
            (self.acc.as_ptr() as usize, self.acc.capacity()),
        ]
    }

    /// For block size `ksize` (odd) with OpenCV's sigma = 0 rule.
    pub(crate) fn new(ksize: u32) -> Result<Self, ThresholdError> {
        Ok(Self {
            kernel: gaussian_kernel_f32(ksize, 0.0)?,
            ..Self::default()
        })
    }

    /// Computes the 8-bit Gaussian local mean of `src` into `out` (`width` per row) and then
    /// calls `finish(y, row)` on every finished row (which may transform it in place).
    pub(crate) fn run<F>(&mut self, src: &GrayImage, out: &mut [u8], parallel: bool, finish: F)
    where
        F: Fn(usize, &mut [u8]) + Sync + Send,
    {
        let (w, h) = (src.width() as usize, src.height() as usize);
        let (kx, ky) = kernels_for(&self.kernel, &[1.0], src.width(), src.height());
        let rx = kx.len() / 2;
        let ry = ky.len() / 2;
        let src_raw: &[u8] = src.as_raw();
        let bands = band_count_with(h, BAND_ROWS);

        resize_scratch(&mut self.rows, w * h);
        let pad_len = w + 2 * rx;
        resize_scratch(&mut self.pad, bands * pad_len);
        for_each_band(
            &mut self.rows,
            w,
            BAND_ROWS,
            &mut self.pad,
            pad_len,
            parallel,
            |y0, band, pad| {
                for (dy, out_row) in band.chunks_mut(w).enumerate() {
                    let y = y0 + dy;
                    pad_row(&src_raw[y * w..(y + 1) * w], rx, pad, f32::from);
                    // Left-to-right accumulation per pixel: s = k0*p0; s += k1*p1; ...
                    let k0 = kx[0];
                    for (o, &p) in out_row.iter_mut().zip(&pad[..w]) {
                        *o = k0 * p;
                    }
                    for (i, &k) in kx.iter().enumerate().skip(1) {
                        for (o, &p) in out_row.iter_mut().zip(&pad[i..i + w]) {
                            *o += k * p;
                        }
                    }
                }
            },
        );

        // Vertical pass: centre first, then symmetric pairs outwards; round to 8 bits.
        resize_scratch(&mut self.acc, bands * w);
        let rows: &[f32] = &self.rows;
        for_each_band(
            out,
            w,
            BAND_ROWS,
            &mut self.acc,
            w,
            parallel,
            |y0, band, acc| {
                for (dy, out_row) in band.chunks_mut(w).enumerate() {
                    let y = y0 + dy;
                    let centre = &rows[y * w..(y + 1) * w];
                    let kc = ky[ry];
                    for (a, &v) in acc.iter_mut().zip(centre) {
                        *a = kc * v;
                    }
                    for j in 1..=ry {
                        let up = clamp_index(y as isize - j as isize, h);
                        let down = clamp_index(y as isize + j as isize, h);
                        let k = ky[ry + j];
                        let up_row = &rows[up * w..(up + 1) * w];
                        let down_row = &rows[down * w..(down + 1) * w];
                        for ((a, &d), &u) in acc.iter_mut().zip(down_row).zip(up_row) {
                            *a += k * (d + u);
                        }
                    }
                    // `convertTo(CV_8U)`: round half to even, saturate.
                    for (o, &a) in out_row.iter_mut().zip(acc.iter()) {
                        *o = a.round_ties_even().clamp(0.0, 255.0) as u8;
                    }
                    finish(y, out_row);
                }
            },
        );
    }
}

/// A reusable 8-bit Gaussian blur, bit-exact with `cv::GaussianBlur(src, dst, Size(k, k),
/// sigma, sigma, BORDER_REPLICATE)` on `CV_8UC1` images.
///
/// Owns its scratch buffers: after the first frame of a given size,
/// [`GaussianBlur::apply_into`] does not allocate.
#[derive(Debug, Clone)]
pub struct GaussianBlur {
    ksize: u32,
    sigma: f64,
    kernel: Vec<u16>,
    parallel: bool,
    rows: Vec<u16>,
    pad: Vec<u16>,
    acc: Vec<u32>,
}

impl GaussianBlur {
    /// A square Gaussian of odd size `ksize` and standard deviation `sigma` (pixels).
    ///
    /// OpenCV's rules: `ksize == 0` derives the size from sigma (`round(6 sigma + 1) | 1`);
    /// `sigma <= 0` derives sigma from the size (`0.3 ((ksize - 1) / 2 - 1) + 0.8`, with
    /// OpenCV's fixed tables for sizes up to 9).
    ///
    /// # Errors
    /// [`ThresholdError::InvalidKernelSize`] (even size), [`ThresholdError::NoKernelSize`]
    /// (both zero), [`ThresholdError::InvalidSigma`] (NaN/infinite),
    /// [`ThresholdError::KernelTooLarge`].
    pub fn new(ksize: u32, sigma: f64) -> Result<Self, ThresholdError> {
        if !sigma.is_finite() {
            return Err(ThresholdError::InvalidSigma(sigma));
        }
        let ksize = if ksize == 0 {
            ksize_for_sigma_u8(sigma)?
        } else {
            check_ksize(ksize)?;
            ksize
        };
        let sigma = sigma.max(0.0);
        Ok(Self {
            ksize,
            sigma,
            kernel: gaussian_kernel_fixed8(ksize, sigma)?,
            parallel: true,
            rows: Vec::new(),
            pad: Vec::new(),
            acc: Vec::new(),
        })
    }

    /// The kernel size used (pixels, odd).
    pub fn ksize(&self) -> u32 {
        self.ksize
    }

    /// The sigma given (pixels; 0 means "derived from the size").
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Enables or disables rayon band parallelism (default on; no effect without the
    /// `rayon` feature). Results are identical either way.
    pub fn with_parallel(mut self, parallel: bool) -> Self {
        self.parallel = parallel;
        self
    }

    /// Blurs `src` into `dst` (same dimensions).
    ///
    /// # Errors
    /// [`ThresholdError::EmptyImage`], [`ThresholdError::SizeMismatch`].
    pub fn apply_into(
        &mut self,
        src: &GrayImage,
        dst: &mut GrayImage,
    ) -> Result<(), ThresholdError> {
        check_not_empty(src.width(), src.height())?;
        check_same_size(src.dimensions(), dst.dimensions())?;
        let (w, h) = (src.width() as usize, src.height() as usize);
        let (kx, ky) = kernels_for(&self.kernel, &[256], src.width(), src.height());
        let (rx, ry) = (kx.len() / 2, ky.len() / 2);
        let src_raw: &[u8] = src.as_raw();
        let bands = band_count_with(h, BAND_ROWS);

        // Horizontal: 8.8 fixed point (u16, exact: the kernel sums to 256).
        resize_scratch(&mut self.rows, w * h);
        let pad_len = w + 2 * rx;
        resize_scratch(&mut self.pad, bands * pad_len);
        for_each_band(
            &mut self.rows,
            w,
            BAND_ROWS,
            &mut self.pad,
            pad_len,
            self.parallel,
            |y0, band, pad| {
                for (dy, out_row) in band.chunks_mut(w).enumerate() {
                    let y = y0 + dy;
                    pad_row(&src_raw[y * w..(y + 1) * w], rx, pad, u16::from);
                    // Partial sums never exceed the total (<= 255 * 256), so u16 is exact.
                    out_row.fill(0);
                    for (i, &k) in kx.iter().enumerate() {
                        for (o, &p) in out_row.iter_mut().zip(&pad[i..i + w]) {
                            *o += k * p;
                        }
                    }
                }
            },
        );

        // Vertical: 16.16 fixed point, then round half up to 8 bits.
        resize_scratch(&mut self.acc, bands * w);
        let rows: &[u16] = &self.rows;
        let out: &mut [u8] = dst;
        for_each_band(
            out,
            w,
            BAND_ROWS,
            &mut self.acc,
            w,
            self.parallel,
            |y0, band, acc| {
                for (dy, out_row) in band.chunks_mut(w).enumerate() {
                    let y = y0 + dy;
                    acc.fill(0);
                    for (j, &k) in ky.iter().enumerate() {
                        let yy = clamp_index(y as isize + j as isize - ry as isize, h);
                        for (a, &v) in acc.iter_mut().zip(&rows[yy * w..(yy + 1) * w]) {
                            *a += u32::from(k) * u32::from(v);
                        }
                    }
                    for (o, &a) in out_row.iter_mut().zip(acc.iter()) {
                        *o = ((a + (1 << 15)) >> 16).min(255) as u8;
                    }
                }
            },
        );
        Ok(())
    }

    /// Blurs `src` into a new image.
    ///
    /// # Errors
    /// [`ThresholdError::EmptyImage`].
    pub fn apply(&mut self, src: &GrayImage) -> Result<GrayImage, ThresholdError> {
        let mut dst = GrayImage::new(src.width(), src.height());
        self.apply_into(src, &mut dst)?;
        Ok(dst)
    }
}

/// Gaussian blur of an 8-bit image, bit-exact with `cv::GaussianBlur` (see [`GaussianBlur`]).
///
/// # Errors
/// As [`GaussianBlur::new`] and [`GaussianBlur::apply`].
pub fn gaussian_blur(src: &GrayImage, ksize: u32, sigma: f64) -> Result<GrayImage, ThresholdError> {
    GaussianBlur::new(ksize, sigma)?.apply(src)
}

/// [`gaussian_blur`] into a caller-provided image of the same size (allocates only scratch).
///
/// # Errors
/// As [`GaussianBlur::new`] and [`GaussianBlur::apply_into`].
pub fn gaussian_blur_into(
    src: &GrayImage,
    ksize: u32,
    sigma: f64,
    dst: &mut GrayImage,
) -> Result<(), ThresholdError> {
    GaussianBlur::new(ksize, sigma)?.apply_into(src, dst)
}
