//! Conversion of any supported `DynamicImage` to the pipeline's `GrayImage`.
//!
//! * 8-bit RGB / RGBA: OpenCV's `cvtColor(RGB2GRAY)` fixed point,
//!   `Y = (9798 R + 19235 G + 3735 B + 16384) >> 15` (weights 0.299, 0.587, 0.114 in 1/32768),
//!   bit-exact with `cv2.cvtColor`. Alpha is ignored (like `RGBA2GRAY`).
//! * 8-bit gray (and gray + alpha): copied (alpha ignored).
//! * 16-bit: the same weights on 16-bit values (OpenCV's 16U `cvtColor`), then mapped to 8 bits
//!   by [`Gray16Scaling`] — by default ([`Gray16Scaling::Auto`]) a **fixed** scale from the
//!   container's effective bit depth ([`effective_bit_depth`]: 8, 10, 12, 14 or 16, found while
//!   ignoring a few hot pixels), so that a 12-bit camera's frames use the whole 8-bit range
//!   rather than the 16 codes a plain `÷ 257` would leave them, and every frame of a sequence
//!   maps the same grey level to the same code. [`crate::FrameLoader`] fixes the depth of a
//!   whole sequence.
//! * 32-bit float RGB / RGBA (`[0, 1]` nominal range): `0.299 R + 0.587 G + 0.114 B`, times
//!   255, rounded half to even, saturated (NaN → 0).

use image::{DynamicImage, GrayImage};

use crate::ThresholdError;
use crate::error::{check_not_empty, check_same_size};

/// OpenCV's 15-bit fixed-point luma weights (R, G, B) used by `cvtColor(RGB2GRAY)` for 8- and
/// 16-bit images; they sum to 32768.
pub const RGB2GRAY_WEIGHTS: [u32; 3] = [9798, 19235, 3735];

/// Luma of an 8-bit RGB pixel, bit-exact with `cv2.cvtColor(…, COLOR_RGB2GRAY)`.
#[inline]
pub const fn rgb_to_gray(r: u8, g: u8, b: u8) -> u8 {
    ((r as u32 * RGB2GRAY_WEIGHTS[0]
        + g as u32 * RGB2GRAY_WEIGHTS[1]
        + b as u32 * RGB2GRAY_WEIGHTS[2]
        + (1 << 14))
        >> 15) as u8
}

/// Luma of a 16-bit RGB pixel with the same fixed-point weights (OpenCV's 16U `cvtColor`).
#[inline]
pub const fn rgb16_to_gray16(r: u16, g: u16, b: u16) -> u16 {
    ((r as u32 * RGB2GRAY_WEIGHTS[0]
        + g as u32 * RGB2GRAY_WEIGHTS[1]
        + b as u32 * RGB2GRAY_WEIGHTS[2]
        + (1 << 14))
        >> 15) as u16
}

/// How 16-bit grey values are mapped to 8 bits.
///
/// All mappings are linear and round to nearest (`Y8 = round((v - lo) * 255 / (hi - lo))`,
/// ties up), saturating outside `[lo, hi]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Gray16Scaling {
    /// `[0, 2^b - 1]` with `b` = [`effective_bit_depth`] of this frame (8, 10, 12, 14 or 16;
    /// after luma conversion): the rule of [`crate::load_frame`]. The default. A scale fixed by
    /// the bit depth, not by the frame's content: a few hot pixels saturate instead of
    /// flattening the frame. A single very dark frame of a deep camera may read as a lower
    /// depth; [`crate::FrameLoader`] keeps the first frame's depth for a whole sequence, and
    /// [`Gray16Scaling::BitDepth`] states it outright.
    #[default]
    Auto,
    /// `[lo, hi]` = the frame's own minimum and maximum (after luma conversion). The mapping
    /// changes with the frame's content (a single hot pixel widens it and flattens the rest),
    /// and a constant frame maps to 0: for looking at one frame only, never for measuring a
    /// sequence. Not used by [`crate::load_frame`].
    MinMax,
    /// `[0, 2^bits - 1]` for data of a known bit depth stored in the low bits (e.g. 12 for a
    /// 12-bit camera): stable from frame to frame. Values above the range saturate to 255.
    BitDepth(u8),
    /// `[0, 65535]` (`round(v / 257)`): for full-range or MSB-aligned data.
    FullRange,
}

/// A linear 16 → 8 bit map `[lo, hi] → [0, 255]`.
#[derive(Debug, Clone, Copy)]
struct Map16 {
    lo: u32,
    range: u32,
}

/// Frames of more pixels than this are mapped through a 65 536-entry table ([`Map16::table`])
/// instead of one division per pixel; the table costs about as much as mapping this many
/// pixels directly.
const TABLE_MIN_PIXELS: usize = 1 << 16;

impl Map16 {
    /// The map of every 16-bit value, `table[v] == self.apply(v)`.
    fn table(self) -> Vec<u8> {
        (0..=u16::MAX).map(|v| self.apply(v)).collect()
    }

    /// Maps `values` into `out` (pairwise), through [`Map16::table`] for large frames: the same
    /// results either way.
    fn apply_all(self, values: impl Iterator<Item = u16>, n: usize, out: &mut [u8]) {
        if n > TABLE_MIN_PIXELS {
            let table = self.table();
            for (o, v) in out.iter_mut().zip(values) {
                *o = table[usize::from(v)];
            }
        } else {
            for (o, v) in out.iter_mut().zip(values) {
                *o = self.apply(v);
            }
        }
    }

    #[inline(always)]
    fn apply(self, v: u16) -> u8 {
        if self.range == 0 {
            return 0;
        }
        let d = u32::from(v).saturating_sub(self.lo).min(self.range);
        ((u64::from(d) * 510 + u64::from(self.range)) / (2 * u64::from(self.range))) as u8
    }
}

/// The bit depths [`effective_bit_depth`] chooses from: those of real camera sensors.
pub const CAMERA_BIT_DEPTHS: [u8; 5] = [8, 10, 12, 14, 16];

/// How many of `n` pixels may lie above the effective range without widening it: hot pixels,
/// cosmic-ray hits, a speck of glare. One in a thousand, at least 4, and always fewer than
/// half the frame.
pub fn hot_pixel_allowance(n: usize) -> usize {
    (n / 1000).max(4).min(n.saturating_sub(1) / 2)
}

/// The effective bit depth of 16-bit grey values: the smallest of [`CAMERA_BIT_DEPTHS`] whose
/// range `[0, 2^b - 1]` holds all values but at most [`hot_pixel_allowance`] of them.
///
/// Data stored in the low bits of the container (a 12-bit camera writing 0..=4095) reads as its
/// own depth; data shifted to the top bits (MSB-aligned) or truly 16-bit reads as 16. An empty
/// input reads as 16.
pub fn effective_bit_depth(values: impl IntoIterator<Item = u16>) -> u8 {
    // Counts of values above 2^b - 1 for b = 8, 10, 12, 14.
    let mut above = [0usize; 4];
    let mut n = 0usize;
    for v in values {
        n += 1;
        for (count, &b) in above.iter_mut().zip(&CAMERA_BIT_DEPTHS) {
            *count += usize::from(u32::from(v) >= 1 << b);
        }
    }
    if n == 0 {
        return 16;
    }
    let allowance = hot_pixel_allowance(n);
    above
        .iter()
        .zip(CAMERA_BIT_DEPTHS)
        .find(|(count, _)| **count <= allowance)
        .map_or(16, |(_, b)| b)
}

/// The effective bit depth ([`effective_bit_depth`]) of a 16-bit image's luma, `None` for
/// 8-bit and float images (which need no scaling rule).
pub fn image_bit_depth(img: &DynamicImage) -> Option<u8> {
    let luma3 = |raw: &[u16], c: usize| {
        effective_bit_depth(
            raw.chunks_exact(c)
                .map(|p| rgb16_to_gray16(p[0], p[1], p[2])),
        )
    };
    match img {
        DynamicImage::ImageLuma16(src) => Some(effective_bit_depth(src.as_raw().iter().copied())),
        DynamicImage::ImageLumaA16(src) => Some(effective_bit_depth(
            src.as_raw().chunks_exact(2).map(|p| p[0]),
        )),
        DynamicImage::ImageRgb16(src) => Some(luma3(src.as_raw(), 3)),
        DynamicImage::ImageRgba16(src) => Some(luma3(src.as_raw(), 4)),
        _ => None,
    }
}

fn map_for(
    scaling: Gray16Scaling,
    values: impl Iterator<Item = u16>,
) -> Result<Map16, ThresholdError> {
    match scaling {
        Gray16Scaling::Auto => Ok(Map16 {
            lo: 0,
            range: (1_u32 << effective_bit_depth(values)) - 1,
        }),
        Gray16Scaling::FullRange => Ok(Map16 {
            lo: 0,
            range: 65535,
        }),
        Gray16Scaling::BitDepth(bits) => {
            if !(1..=16).contains(&bits) {
                return Err(ThresholdError::InvalidBitDepth(bits));
            }
            Ok(Map16 {
                lo: 0,
                range: (1_u32 << bits) - 1,
            })
        }
        Gray16Scaling::MinMax => {
            let (lo, hi) = values.fold((u16::MAX, 0_u16), |(lo, hi), v| (lo.min(v), hi.max(v)));
            let lo = u32::from(lo.min(hi));
            Ok(Map16 {
                lo,
                range: u32::from(hi).saturating_sub(lo),
            })
        }
    }
}

/// Converts `img` to an 8-bit grey image (see the module docs for each pixel type).
///
/// # Errors
/// [`ThresholdError::EmptyImage`], [`ThresholdError::UnsupportedColorType`],
/// [`ThresholdError::InvalidBitDepth`].
pub fn to_gray(img: &DynamicImage, scaling: Gray16Scaling) -> Result<GrayImage, ThresholdError> {
    let mut dst = GrayImage::new(img.width(), img.height());
    to_gray_into(img, scaling, &mut dst)?;
    Ok(dst)
}

/// [`to_gray`] into a caller-provided image of the same size (no allocation).
///
/// # Errors
/// As [`to_gray`], plus [`ThresholdError::SizeMismatch`].
pub fn to_gray_into(
    img: &DynamicImage,
    scaling: Gray16Scaling,
    dst: &mut GrayImage,
) -> Result<(), ThresholdError> {
    check_not_empty(img.width(), img.height())?;
    check_same_size((img.width(), img.height()), dst.dimensions())?;
    let out: &mut [u8] = dst;
    match img {
        DynamicImage::ImageLuma8(src) => out.copy_from_slice(src.as_raw()),
        DynamicImage::ImageLumaA8(src) => {
            for (o, p) in out.iter_mut().zip(src.as_raw().chunks_exact(2)) {
                *o = p[0];
            }
        }
        DynamicImage::ImageRgb8(src) => {
            for (o, p) in out.iter_mut().zip(src.as_raw().chunks_exact(3)) {
                *o = rgb_to_gray(p[0], p[1], p[2]);
            }
        }
        DynamicImage::ImageRgba8(src) => {
            for (o, p) in out.iter_mut().zip(src.as_raw().chunks_exact(4)) {
                *o = rgb_to_gray(p[0], p[1], p[2]);
            }
        }
        DynamicImage::ImageLuma16(src) => {
            let raw = src.as_raw();
            let map = map_for(scaling, raw.iter().copied())?;
            map.apply_all(raw.iter().copied(), raw.len(), out);
        }
        DynamicImage::ImageLumaA16(src) => {
            let raw = src.as_raw();
            let map = map_for(scaling, raw.chunks_exact(2).map(|p| p[0]))?;
            map.apply_all(raw.chunks_exact(2).map(|p| p[0]), raw.len() / 2, out);
        }
        DynamicImage::ImageRgb16(src) => gray16_channels(src.as_raw(), 3, scaling, out)?,
        DynamicImage::ImageRgba16(src) => gray16_channels(src.as_raw(), 4, scaling, out)?,
        DynamicImage::ImageRgb32F(src) => gray_f32_channels(src.as_raw(), 3, out),
        DynamicImage::ImageRgba32F(src) => gray_f32_channels(src.as_raw(), 4, out),
        other => return Err(ThresholdError::UnsupportedColorType(other.color())),
    }
    Ok(())
}

fn gray16_channels(
    raw: &[u16],
    channels: usize,
    scaling: Gray16Scaling,
    out: &mut [u8],
) -> Result<(), ThresholdError> {
    let luma = |p: &[u16]| rgb16_to_gray16(p[0], p[1], p[2]);
    let map = map_for(scaling, raw.chunks_exact(channels).map(luma))?;
    map.apply_all(
        raw.chunks_exact(channels).map(luma),
        raw.len() / channels,
        out,
    );
    Ok(())
}

fn gray_f32_channels(raw: &[f32], channels: usize, out: &mut [u8]) {
    for (o, p) in out.iter_mut().zip(raw.chunks_exact(channels)) {
        let y = (0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]) * 255.0;
        // `as u8` saturates and maps NaN to 0.
        *o = y.round_ties_even() as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Luma, Rgb};

    #[test]
    fn rgb_weights_hand_checked() {
        assert_eq!(rgb_to_gray(0, 0, 0), 0);
        assert_eq!(rgb_to_gray(255, 255, 255), 255);
        // 255 * 9798 / 32768 = 76.25 -> 76
        assert_eq!(rgb_to_gray(255, 0, 0), 76);
        // 255 * 19235 / 32768 = 149.69 -> 150
        assert_eq!(rgb_to_gray(0, 255, 0), 150);
        // 255 * 3735 / 32768 = 29.07 -> 29
        assert_eq!(rgb_to_gray(0, 0, 255), 29);
        assert_eq!(RGB2GRAY_WEIGHTS.iter().sum::<u32>(), 1 << 15);
        assert_eq!(rgb16_to_gray16(65535, 65535, 65535), 65535);
    }

    /// Large frames go through the lookup table, small ones through the division: the same
    /// map, value for value.
    #[test]
    fn table_and_direct_maps_agree() {
        let n = TABLE_MIN_PIXELS + 4321;
        let raw: Vec<u16> = (0..n).map(|i| ((i * 937) % 65536) as u16).collect();
        let img = DynamicImage::ImageLuma16(
            image::ImageBuffer::<image::Luma<u16>, _>::from_raw(n as u32, 1, raw.clone()).unwrap(),
        );
        for scaling in [
            Gray16Scaling::Auto,
            Gray16Scaling::FullRange,
            Gray16Scaling::BitDepth(12),
            Gray16Scaling::MinMax,
        ] {
            let map = map_for(scaling, raw.iter().copied()).unwrap();
            let gray = to_gray(&img, scaling).unwrap();
            for (&v, &g) in raw.iter().zip(gray.as_raw()) {
                assert_eq!(g, map.apply(v), "{scaling:?} at {v}");
            }
        }
    }

    #[test]
    fn sixteen_bit_scalings() {
        // A 12-bit frame using levels 1000..=1400.
        let img = ImageBuffer::<Luma<u16>, _>::from_raw(3, 1, vec![1000, 1200, 1400]).unwrap();
        let dynimg = DynamicImage::ImageLuma16(img);
        let mm = to_gray(&dynimg, Gray16Scaling::MinMax).unwrap();
        assert_eq!(mm.as_raw(), &vec![0, 128, 255]); // 127.5 rounds up
        let b12 = to_gray(&dynimg, Gray16Scaling::BitDepth(12)).unwrap();
        // round(1000*255/4095) = 62.27 -> 62; 1200 -> 74.73 -> 75; 1400 -> 87.18 -> 87
        assert_eq!(b12.as_raw(), &vec![62, 75, 87]);
        let full = to_gray(&dynimg, Gray16Scaling::FullRange).unwrap();
        // round(v / 257): 3.89 -> 4, 4.67 -> 5, 5.45 -> 5
        assert_eq!(full.as_raw(), &vec![4, 5, 5]);
        // Saturation above the declared depth.
        let sat = DynamicImage::ImageLuma16(
            ImageBuffer::<Luma<u16>, _>::from_raw(1, 1, vec![60000]).unwrap(),
        );
        assert_eq!(
            to_gray(&sat, Gray16Scaling::BitDepth(12)).unwrap().as_raw(),
            &vec![255]
        );
        // Constant frame under MinMax.
        assert_eq!(
            to_gray(&sat, Gray16Scaling::MinMax).unwrap().as_raw(),
            &vec![0]
        );
        assert!(matches!(
            to_gray(&sat, Gray16Scaling::BitDepth(17)),
            Err(ThresholdError::InvalidBitDepth(17))
        ));
    }

    #[test]
    fn rgb16_uses_luma_then_scaling() {
        let img =
            ImageBuffer::<Rgb<u16>, _>::from_raw(2, 1, vec![0, 0, 0, 4095, 4095, 4095]).unwrap();
        let g = to_gray(&DynamicImage::ImageRgb16(img), Gray16Scaling::BitDepth(12)).unwrap();
        assert_eq!(g.as_raw(), &vec![0, 255]);
    }

    #[test]
    fn errors_and_f32() {
        let img = DynamicImage::new_rgb8(4, 3);
        let mut dst = GrayImage::new(3, 4);
        assert!(matches!(
            to_gray_into(&img, Gray16Scaling::MinMax, &mut dst),
            Err(ThresholdError::SizeMismatch { .. })
        ));
        assert!(matches!(
            to_gray(&DynamicImage::new_luma8(0, 5), Gray16Scaling::MinMax),
            Err(ThresholdError::EmptyImage { .. })
        ));
        let f = image::Rgb32FImage::from_raw(
            3,
            1,
            vec![1.0, 1.0, 1.0, 2.0, 2.0, 2.0, f32::NAN, 0.0, 0.0],
        )
        .unwrap();
        let g = to_gray(&DynamicImage::ImageRgb32F(f), Gray16Scaling::MinMax).unwrap();
        assert_eq!(g.as_raw(), &vec![255, 255, 0]);
    }
}
