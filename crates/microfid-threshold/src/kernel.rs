//! Gaussian kernels with OpenCV's `getGaussianKernel` semantics.

use crate::{MAX_KERNEL_SIZE, ThresholdError};

/// OpenCV's fixed 1-D Gaussian tables, used when `sigma <= 0` and the size is 1, 3, 5, 7 or 9
/// (binomial-like kernels with dyadic weights; exact in `f32`).
const SMALL_TABLES: [&[f64]; 5] = [
    &[1.0],
    &[0.25, 0.5, 0.25],
    &[0.0625, 0.25, 0.375, 0.25, 0.0625],
    &[
        0.03125, 0.109375, 0.21875, 0.28125, 0.21875, 0.109375, 0.03125,
    ],
    &[
        4.0 / 256.0,
        13.0 / 256.0,
        30.0 / 256.0,
        51.0 / 256.0,
        60.0 / 256.0,
        51.0 / 256.0,
        30.0 / 256.0,
        13.0 / 256.0,
        4.0 / 256.0,
    ],
];

/// The sigma OpenCV derives from a kernel size when `sigma <= 0`:
/// `0.3 * ((ksize - 1) / 2 - 1) + 0.8`, evaluated as the fused `ksize * 0.15 + 0.35` like
/// OpenCV's soft-float code.
pub fn sigma_for_ksize(ksize: u32) -> f64 {
    f64::from(ksize).mul_add(0.15, 0.35)
}

/// The kernel size OpenCV's `GaussianBlur` derives for 8-bit images when `ksize == 0`:
/// `round(sigma * 6 + 1) | 1` (round half to even, like `cvRound`).
///
/// # Errors
/// [`ThresholdError::NoKernelSize`] if `sigma <= 0`, [`ThresholdError::InvalidSigma`] if it is
/// not finite, [`ThresholdError::KernelTooLarge`] if the size exceeds [`MAX_KERNEL_SIZE`].
pub fn ksize_for_sigma_u8(sigma: f64) -> Result<u32, ThresholdError> {
    if !sigma.is_finite() {
        return Err(ThresholdError::InvalidSigma(sigma));
    }
    if sigma <= 0.0 {
        return Err(ThresholdError::NoKernelSize(sigma));
    }
    let k = (sigma * 6.0 + 1.0).round_ties_even();
    if k > f64::from(MAX_KERNEL_SIZE) {
        return Err(ThresholdError::KernelTooLarge {
            size: u32::MAX,
            max: MAX_KERNEL_SIZE,
        });
    }
    let k = (k as u32) | 1;
    if k > MAX_KERNEL_SIZE {
        return Err(ThresholdError::KernelTooLarge {
            size: k,
            max: MAX_KERNEL_SIZE,
        });
    }
    Ok(k)
}

/// Validates an odd kernel size `1..=MAX_KERNEL_SIZE`.
pub(crate) fn check_ksize(ksize: u32) -> Result<(), ThresholdError> {
    if ksize == 0 || ksize.is_multiple_of(2) {
        return Err(ThresholdError::InvalidKernelSize(ksize));
    }
    if ksize > MAX_KERNEL_SIZE {
        return Err(ThresholdError::KernelTooLarge {
            size: ksize,
            max: MAX_KERNEL_SIZE,
        });
    }
    Ok(())
}

/// The normalised 1-D Gaussian kernel of OpenCV's `getGaussianKernel(ksize, sigma, CV_64F)`.
///
/// `sigma <= 0` derives sigma from the size ([`sigma_for_ksize`]); for sizes 1, 3, 5, 7 and
/// 9 OpenCV then uses fixed tables (e.g. `[0.25, 0.5, 0.25]`), reproduced here. Otherwise
/// `k[i] ∝ exp(-(i - (ksize-1)/2)² / (2 sigma²))`, normalised by the same sequence of `f64`
/// operations as OpenCV. OpenCV evaluates `exp` with its own soft-float polynomial, so the
/// last bits of a weight may differ from this function (the parity test bounds the relative
/// difference by 1e-14); the `f32` casts used for filtering agree in practice.
///
/// Index 0 is the leftmost (topmost) tap.
///
/// # Errors
/// [`ThresholdError::InvalidKernelSize`] for an even or zero size,
/// [`ThresholdError::KernelTooLarge`], [`ThresholdError::InvalidSigma`] for NaN/infinite sigma.
pub fn gaussian_kernel(ksize: u32, sigma: f64) -> Result<Vec<f64>, ThresholdError> {
    check_ksize(ksize)?;
    if !sigma.is_finite() {
        return Err(ThresholdError::InvalidSigma(sigma));
    }
    if sigma <= 0.0 && ksize <= 9 {
        return Ok(SMALL_TABLES[(ksize / 2) as usize].to_vec());
    }
    let n = ksize as usize;
    let sigma = if sigma > 0.0 {
        sigma
    } else {
        sigma_for_ksize(ksize)
    };
    let scale2 = -0.125 / (sigma * sigma);
    let half = (n - 1) / 2;
    let mut values = Vec::with_capacity(half);
    let mut sum = 0.0_f64;
    // x runs over 2 * (i - centre) like OpenCV (integer, exact), hence the -0.125 = -0.5/4.
    let mut x = 1 - n as i64;
    for _ in 0..half {
        let t = ((x * x) as f64 * scale2).exp();
        values.push(t);
        sum += t;
        x += 2;
    }
    sum *= 2.0;
    sum += 1.0;
    let mul = 1.0 / sum;
    let mut kernel = vec![0.0; n];
    for (i, v) in values.iter().enumerate() {
        let t = v * mul;
        kernel[i] = t;
        kernel[n - 1 - i] = t;
    }
    kernel[half] = mul;
    Ok(kernel)
}

/// The `f32` kernel OpenCV filters `CV_32F` images with (`gaussian_kernel` cast to `f32`).
///
/// # Errors
/// As [`gaussian_kernel`].
pub fn gaussian_kernel_f32(ksize: u32, sigma: f64) -> Result<Vec<f32>, ThresholdError> {
    Ok(gaussian_kernel(ksize, sigma)?
        .into_iter()
        .map(|v| v as f32)
        .collect())
}

/// The 8-bit-fraction fixed-point kernel of OpenCV's bit-exact 8U `GaussianBlur`.
///
/// Raw weights in units of 1/256 that sum to exactly 256: the first half is the `f64` kernel
/// times 256 rounded with error diffusion (round half to even, carrying the rounding error to
/// the next tap), mirrored, and the centre takes the remainder `256 - 2 * sum(first half)`.
/// OpenCV would wrap a negative centre (only possible for absurd size/sigma pairs); it is
/// clamped to 0 here.
///
/// # Errors
/// As [`gaussian_kernel`].
pub fn gaussian_kernel_fixed8(ksize: u32, sigma: f64) -> Result<Vec<u16>, ThresholdError> {
    let k = gaussian_kernel(ksize, sigma)?;
    let n = k.len();
    let half = n / 2;
    let mut out = vec![0_u16; n];
    let mut err = 0.0_f64;
    let mut sum: i64 = 0;
    for i in 0..half {
        let adj = k[i] * 256.0 + err;
        let v = adj.round_ties_even();
        err = adj - v;
        let v = v.clamp(0.0, 256.0) as i64;
        out[i] = v as u16;
        out[n - 1 - i] = v as u16;
        sum += v;
    }
    out[half] = (256 - 2 * sum).clamp(0, 256) as u16;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_tables_for_sigma_zero() {
        assert_eq!(gaussian_kernel(3, 0.0).unwrap(), vec![0.25, 0.5, 0.25]);
        assert_eq!(gaussian_kernel(1, -1.0).unwrap(), vec![1.0]);
        let k9 = gaussian_kernel(9, 0.0).unwrap();
        assert_eq!(k9[4] * 256.0, 60.0);
    }

    #[test]
    fn kernels_are_normalised_and_symmetric() {
        for n in (11..80).step_by(2) {
            for sigma in [0.0, 0.7, 2.5, 10.0] {
                let k = gaussian_kernel(n, sigma).unwrap();
                let s: f64 = k.iter().sum();
                assert!((s - 1.0).abs() < 1e-12, "n={n} sigma={sigma} sum={s}");
                for i in 0..k.len() {
                    assert_eq!(k[i], k[k.len() - 1 - i]);
                }
                // Monotone towards the centre.
                for i in 0..k.len() / 2 {
                    assert!(k[i] <= k[i + 1]);
                }
            }
        }
    }

    #[test]
    fn fixed_kernels_sum_to_256() {
        for n in (1..100).step_by(2) {
            for sigma in [0.0, 0.3, 1.0, 5.0] {
                let k = gaussian_kernel_fixed8(n, sigma).unwrap();
                assert_eq!(k.iter().map(|&v| u32::from(v)).sum::<u32>(), 256, "n={n}");
            }
        }
        assert_eq!(gaussian_kernel_fixed8(3, 0.0).unwrap(), vec![64, 128, 64]);
    }

    #[test]
    fn ksize_rules() {
        assert_eq!(ksize_for_sigma_u8(1.5).unwrap(), 11);
        assert_eq!(ksize_for_sigma_u8(0.25).unwrap(), 3); // round(2.5) = 2 (even), |1 = 3
        assert!(matches!(
            ksize_for_sigma_u8(0.0),
            Err(ThresholdError::NoKernelSize(_))
        ));
        assert!(matches!(
            gaussian_kernel(4, 1.0),
            Err(ThresholdError::InvalidKernelSize(4))
        ));
        assert!(matches!(
            gaussian_kernel(5, f64::NAN),
            Err(ThresholdError::InvalidSigma(_))
        ));
        assert!((sigma_for_ksize(11) - 2.0).abs() < 1e-15);
    }
}
