//! Optics and sensor: illumination gain, Gaussian point-spread blur, shot and read noise, and
//! quantisation to 8-bit or 16-bit images.

use image::{GrayImage, ImageBuffer, Luma};
use rand::{Rng, SeedableRng, rngs::StdRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;

use crate::scene::{Illumination, Sensor};

/// A floating-point grey image in 8-bit units (0 = black, 255 = white; values may exceed that
/// range before quantisation), row-major, pixel `(x, y)` at `data[y · width + x]`.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Pixel values, row-major.
    pub data: Vec<f64>,
}

impl FloatImage {
    /// The value at pixel `(x, y)`; `None` outside the image.
    pub fn get(&self, x: u32, y: u32) -> Option<f64> {
        if x < self.width && y < self.height {
            self.data
                .get(y as usize * self.width as usize + x as usize)
                .copied()
        } else {
            None
        }
    }

    /// Quantises to 8 bits: `round(clamp(v, 0, 255))`.
    pub fn to_gray8(&self) -> GrayImage {
        let buf = self
            .data
            .iter()
            .map(|&v| v.clamp(0.0, 255.0).round() as u8)
            .collect();
        // The buffer has exactly width × height elements.
        GrayImage::from_raw(self.width, self.height, buf)
            .unwrap_or_else(|| GrayImage::new(self.width, self.height))
    }

    /// Quantises to 16 bits with 8-bit level `v` mapped to `round(clamp(257 v, 0, 65535))`,
    /// so 255 is full scale and the fractional grey levels survive.
    pub fn to_gray16(&self) -> ImageBuffer<Luma<u16>, Vec<u16>> {
        let buf = self
            .data
            .iter()
            .map(|&v| (v * 257.0).clamp(0.0, 65535.0).round() as u16)
            .collect();
        ImageBuffer::from_raw(self.width, self.height, buf)
            .unwrap_or_else(|| ImageBuffer::new(self.width, self.height))
    }
}

/// Multiplies by the illumination gain (see [`Illumination`]).
pub(crate) fn illuminate(data: &mut [f64], width: usize, height: usize, ill: &Illumination) {
    if ill.gradient == [0.0, 0.0] && ill.vignetting == 0.0 {
        return;
    }
    let (xc, yc) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    let r2max = (xc * xc + yc * yc).max(1e-12);
    data.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let dy = y as f64 - yc;
        for (x, v) in row.iter_mut().enumerate() {
            let dx = x as f64 - xc;
            let lin =
                1.0 + ill.gradient[0] * dx / width as f64 + ill.gradient[1] * dy / height as f64;
            let vig = 1.0 - ill.vignetting * (dx * dx + dy * dy) / r2max;
            *v *= lin * vig;
        }
    });
}

/// Normalised 1-D Gaussian kernel of standard deviation `sigma`, radius `ceil(4 sigma)`.
fn kernel(sigma: f64) -> Vec<f64> {
    let radius = (4.0 * sigma).ceil().max(1.0) as i64;
    let mut k: Vec<f64> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k
}

/// Separable Gaussian blur with replicated borders; `sigma` in pixels (no-op for 0).
pub(crate) fn blur(data: &mut [f64], width: usize, height: usize, sigma: f64) {
    if sigma <= 0.0 || width == 0 || height == 0 {
        return;
    }
    let k = kernel(sigma);
    let r = (k.len() / 2) as i64;
    let clampi = |i: i64, n: usize| i.clamp(0, n as i64 - 1) as usize;
    let mut tmp = vec![0.0; data.len()];
    tmp.par_chunks_mut(width)
        .zip(data.par_chunks(width))
        .for_each(|(out, row)| {
            for (x, o) in out.iter_mut().enumerate() {
                *o = k
                    .iter()
                    .enumerate()
                    .map(|(j, w)| w * row[clampi(x as i64 + j as i64 - r, width)])
                    .sum();
            }
        });
    data.par_chunks_mut(width).enumerate().for_each(|(y, out)| {
        for (j, w) in k.iter().enumerate() {
            let src = clampi(y as i64 + j as i64 - r, height);
            let row = &tmp[src * width..(src + 1) * width];
            if j == 0 {
                out.iter_mut().zip(row).for_each(|(o, s)| *o = w * s);
            } else {
                out.iter_mut().zip(row).for_each(|(o, s)| *o += w * s);
            }
        }
    });
}

/// Most blur levels [`blur_varying`] renders between the smallest and the largest σ.
const MAX_BLUR_LEVELS: usize = 24;
/// Spacing of those levels relative to the largest σ (at most 4 % apart, so the
/// interpolated PSF is within a fraction of a percent of a Gaussian of the local σ).
const BLUR_LEVEL_STEP: f64 = 0.04;

/// Gaussian blur whose σ varies linearly across the frame (see
/// [`Optics::blur_gradient`](crate::Optics::blur_gradient)): the frame is blurred at evenly
/// spaced σ levels and every pixel interpolates linearly between the two levels around its own
/// σ (a symmetric PSF, so edges do not move). With a zero gradient this is [`blur`].
pub(crate) fn blur_varying(
    data: &mut [f64],
    width: usize,
    height: usize,
    sigma: f64,
    gradient: [f64; 2],
) {
    if gradient == [0.0, 0.0] || sigma <= 0.0 || width == 0 || height == 0 {
        blur(data, width, height, sigma);
        return;
    }
    let (xc, yc) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    let local = |x: usize, y: usize| {
        let rel = 1.0
            + gradient[0] * (x as f64 - xc) / width as f64
            + gradient[1] * (y as f64 - yc) / height as f64;
        (sigma * rel).max(0.0)
    };
    let corners = [
        (0, 0),
        (width - 1, 0),
        (0, height - 1),
        (width - 1, height - 1),
    ];
    let (lo, hi) = corners
        .iter()
        .map(|&(x, y)| local(x, y))
        .fold((f64::INFINITY, 0.0_f64), |(a, b), s| (a.min(s), b.max(s)));
    if hi - lo <= 1e-9 * hi || hi.is_nan() || lo.is_nan() {
        blur(data, width, height, sigma);
        return;
    }
    let steps =
        (((hi - lo) / (BLUR_LEVEL_STEP * hi)).ceil() as usize).clamp(1, MAX_BLUR_LEVELS - 1);
    let level = |k: usize| lo + (hi - lo) * k as f64 / steps as f64;
    let source = data.to_vec();
    let mut blurred = vec![0.0; data.len()];
    data.iter_mut().for_each(|v| *v = 0.0);
    for k in 0..=steps {
        blurred.copy_from_slice(&source);
        blur(&mut blurred, width, height, level(k));
        data.par_chunks_mut(width)
            .zip(blurred.par_chunks(width))
            .enumerate()
            .for_each(|(y, (out, row))| {
                for (x, (o, b)) in out.iter_mut().zip(row).enumerate() {
                    // Position of this pixel's σ on the level scale; its weight for level k is
                    // the linear-interpolation hat around k.
                    let pos = (local(x, y) - lo) / (hi - lo) * steps as f64;
                    let w = (1.0 - (pos - k as f64).abs()).max(0.0);
                    if w > 0.0 {
                        *o += w * b;
                    }
                }
            });
    }
}

/// SplitMix64 step, to derive independent per-row seeds.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Adds shot and read noise. Each row has its own generator seeded from `(seed, row)`, so the
/// result does not depend on the number of threads.
pub(crate) fn add_noise(data: &mut [f64], width: usize, sensor: &Sensor) {
    if sensor.read_noise == 0.0 && sensor.shot_gain == 0.0 {
        return;
    }
    data.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let mut rng = StdRng::seed_from_u64(mix(sensor.seed ^ mix(y as u64)));
        for v in row.iter_mut() {
            let var = sensor.read_noise * sensor.read_noise + sensor.shot_gain * v.max(0.0);
            let z: f64 = rng.sample(StandardNormal);
            *v += var.sqrt() * z;
        }
    });
}
