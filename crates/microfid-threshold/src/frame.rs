//! Reading frames from files or bytes: the one loader of the CLI, the tracking crate, the
//! `microfid` facade and the C API.
//!
//! # The rule
//!
//! Every frame is decoded by the `image` crate (PNG, JPEG, TIFF, PGM/PPM/PAM) and converted to
//! 8-bit grey by [`to_gray`]:
//!
//! * **colour** frames: luma `0.299 R + 0.587 G + 0.114 B` in OpenCV's 15-bit fixed point
//!   (bit-exact with `cvtColor(RGB2GRAY)`), alpha ignored, at the frame's own bit depth;
//! * **8-bit** frames: as they are;
//! * **16-bit containers** (10-, 12-, 14- or 16-bit cameras, gray or colour): a fixed linear
//!   scale `Y8 = round(v · 255 / (2^b − 1))`, saturating, where `b` is
//!   - given explicitly ([`FrameLoader::with_bit_depth`], the CLI's `--bit-depth`), or else
//!   - the **effective bit depth** of the first 16-bit frame the loader reads
//!     ([`effective_bit_depth`](crate::effective_bit_depth): the smallest of 8, 10, 12, 14,
//!     16 that holds all pixels but one in a thousand — hot pixels saturate instead of setting
//!     the scale), kept for every later frame of the same loader, so one sequence has one
//!     mapping.
//!
//! Never the frame's own min..max: one hot pixel would flatten the frame, and the mapping
//! would change from frame to frame. MSB-aligned data (a 12-bit value shifted left by 4, as
//! many cameras write PNG and TIFF) reads as 16-bit, which is then exact.
//!
//! ```
//! use microfid_threshold::{FrameLoader, decode_frame};
//! # fn png16(values: &[u16]) -> Vec<u8> {
//! #     let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(values.len() as u32, 1, values.to_vec()).unwrap();
//! #     let mut out = std::io::Cursor::new(Vec::new());
//! #     image::DynamicImage::ImageLuma16(img).write_to(&mut out, image::ImageFormat::Png).unwrap();
//! #     out.into_inner()
//! # }
//! // A 12-bit camera frame (values 0..=4095 in a 16-bit PNG) with one hot pixel at 65535:
//! let bytes = png16(&[0, 1000, 2047, 4095, 65535]);
//! let mut loader = FrameLoader::new();
//! let gray = loader.decode(&bytes, "frame.png")?;
//! assert_eq!(loader.bit_depth(), Some(12));
//! assert_eq!(gray.as_raw(), &[0, 62, 127, 255, 255]);
//! // A single frame: the same rule without keeping state.
//! assert_eq!(decode_frame(&bytes, "frame.png")?, gray);
//! # Ok::<(), microfid_threshold::FrameError>(())
//! ```

use std::path::{Path, PathBuf};

use image::{DynamicImage, GrayImage};

use crate::ThresholdError;
use crate::gray::{Gray16Scaling, image_bit_depth, to_gray};

/// What can go wrong when reading a frame.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The bytes are not an image the `image` crate decodes here.
    #[error("cannot decode {name} as an image: {message}")]
    Decode {
        /// The frame's name (its path, or what the caller called it).
        name: String,
        /// What the decoder said.
        message: String,
    },
    /// The decoded image could not be converted to grey (empty, or an unsupported pixel type).
    #[error("cannot convert {name} to gray: {source}")]
    Convert {
        /// The frame's name.
        name: String,
        /// Why.
        source: ThresholdError,
    },
    /// An explicit bit depth outside `1..=16`.
    #[error("bit depth {0} must be in 1..=16")]
    InvalidBitDepth(u8),
}

/// Loads frames with one 16-bit mapping for the whole sequence (see the module docs).
///
/// `Clone` it after the first frame to give parallel workers the same mapping.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FrameLoader {
    bit_depth: Option<u8>,
}

impl FrameLoader {
    /// A loader that takes the bit depth from the first 16-bit frame it reads.
    pub fn new() -> Self {
        Self::default()
    }

    /// A loader with a known bit depth of 16-bit frames (e.g. 12 for a 12-bit camera writing
    /// its values in the low bits, 16 for full-range or MSB-aligned data).
    ///
    /// # Errors
    /// [`FrameError::InvalidBitDepth`] outside `1..=16`.
    pub fn with_bit_depth(bits: u8) -> Result<Self, FrameError> {
        if !(1..=16).contains(&bits) {
            return Err(FrameError::InvalidBitDepth(bits));
        }
        Ok(Self {
            bit_depth: Some(bits),
        })
    }

    /// A loader with an optional explicit bit depth (`None`: from the first 16-bit frame).
    ///
    /// # Errors
    /// As [`FrameLoader::with_bit_depth`].
    pub fn with_optional_bit_depth(bits: Option<u8>) -> Result<Self, FrameError> {
        bits.map_or_else(|| Ok(Self::new()), Self::with_bit_depth)
    }

    /// The bit depth 16-bit frames are mapped with: the explicit one, or the one found in the
    /// first 16-bit frame; `None` while no 16-bit frame was read.
    pub fn bit_depth(&self) -> Option<u8> {
        self.bit_depth
    }

    /// Reads, decodes and converts one file.
    ///
    /// # Errors
    /// [`FrameError::Io`], [`FrameError::Decode`], [`FrameError::Convert`].
    pub fn load(&mut self, path: impl AsRef<Path>) -> Result<GrayImage, FrameError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| FrameError::Io {
            path: path.to_owned(),
            source,
        })?;
        self.decode(&bytes, &path.display().to_string())
    }

    /// Decodes and converts an encoded frame (PNG, JPEG, TIFF, PNM); `name` names it in errors.
    ///
    /// # Errors
    /// [`FrameError::Decode`], [`FrameError::Convert`].
    pub fn decode(&mut self, bytes: &[u8], name: &str) -> Result<GrayImage, FrameError> {
        let img = image::load_from_memory(bytes).map_err(|e| FrameError::Decode {
            name: name.to_owned(),
            message: e.to_string(),
        })?;
        self.convert(&img).map_err(|source| FrameError::Convert {
            name: name.to_owned(),
            source,
        })
    }

    /// Converts a decoded image by the rule (fixing the bit depth on the first 16-bit image).
    ///
    /// # Errors
    /// As [`to_gray`].
    pub fn convert(&mut self, img: &DynamicImage) -> Result<GrayImage, ThresholdError> {
        let scaling = match (self.bit_depth, image_bit_depth(img)) {
            (Some(bits), _) => Gray16Scaling::BitDepth(bits),
            (None, Some(found)) => {
                // Only a frame that converts fixes the depth.
                let gray = to_gray(img, Gray16Scaling::BitDepth(found))?;
                self.bit_depth = Some(found);
                return Ok(gray);
            }
            // 8-bit and float frames need no depth (and do not fix one).
            (None, None) => Gray16Scaling::Auto,
        };
        to_gray(img, scaling)
    }
}

/// Reads one frame file by the rule of this module (its own bit depth if 16-bit).
///
/// # Errors
/// As [`FrameLoader::load`].
pub fn load_frame(path: impl AsRef<Path>) -> Result<GrayImage, FrameError> {
    FrameLoader::new().load(path)
}

/// Decodes one encoded frame by the rule of this module; `name` names it in errors.
///
/// # Errors
/// As [`FrameLoader::decode`].
pub fn decode_frame(bytes: &[u8], name: &str) -> Result<GrayImage, FrameError> {
    FrameLoader::new().decode(bytes, name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Luma, Rgb};

    fn luma16(values: Vec<u16>, width: u32) -> DynamicImage {
        let height = values.len() as u32 / width;
        DynamicImage::ImageLuma16(
            ImageBuffer::<Luma<u16>, _>::from_raw(width, height, values).unwrap(),
        )
    }

    fn encode(img: &DynamicImage, format: image::ImageFormat) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, format).unwrap();
        out.into_inner()
    }

    /// A 100 × 100 12-bit frame: a ramp over 0..=4095 (every pixel's value known).
    fn ramp12() -> Vec<u16> {
        (0..10_000u32).map(|i| (i * 4095 / 9999) as u16).collect()
    }

    #[test]
    fn hot_pixels_do_not_set_the_scale() {
        let mut values = ramp12();
        // Ten hot pixels (0.1 % of the frame) at full scale.
        for i in 0..10 {
            values[i * 997] = 65535;
        }
        let img = luma16(values.clone(), 100);
        let mut loader = FrameLoader::new();
        let gray = loader.convert(&img).unwrap();
        assert_eq!(loader.bit_depth(), Some(12));
        for (g, &v) in gray.as_raw().iter().zip(&values) {
            let expected = if v > 4095 {
                255
            } else {
                (f64::from(v) * 255.0 / 4095.0).round() as u8
            };
            assert_eq!(*g, expected, "value {v}");
        }
        // The old min..max mapping would have crushed the ramp into 0..=16.
        let minmax = to_gray(&img, Gray16Scaling::MinMax).unwrap();
        assert!(
            minmax
                .as_raw()
                .iter()
                .filter(|&&g| g < 255)
                .all(|&g| g <= 16)
        );
    }

    #[test]
    fn ten_twelve_and_sixteen_bit_data() {
        // 10-bit: values 0..=1023.
        let v10: Vec<u16> = (0..1024).collect();
        let g10 = FrameLoader::new().convert(&luma16(v10, 32)).unwrap();
        assert_eq!(g10.as_raw()[1023], 255);
        assert_eq!(g10.as_raw()[512], 128); // 512·255/1023 = 127.6
        // 12-bit, stored in the low bits, through a 16-bit PGM file.
        let img12 = luma16(ramp12(), 100);
        let bytes = encode(&img12, image::ImageFormat::Pnm);
        let mut loader = FrameLoader::new();
        let g12 = loader.decode(&bytes, "ramp.pgm").unwrap();
        assert_eq!(loader.bit_depth(), Some(12));
        assert_eq!(g12.as_raw()[9999], 255);
        assert_eq!(g12.as_raw()[0], 0);
        // The same data MSB-aligned (<< 4) reads as 16-bit and maps to the same codes ± 1.
        let msb: Vec<u16> = ramp12().iter().map(|v| v << 4).collect();
        let mut loader16 = FrameLoader::new();
        let g16 = loader16.convert(&luma16(msb, 100)).unwrap();
        assert_eq!(loader16.bit_depth(), Some(16));
        for (a, b) in g12.as_raw().iter().zip(g16.as_raw()) {
            assert!(a.abs_diff(*b) <= 1, "{a} vs {b}");
        }
        // Full 16-bit data: round(v / 257), as `to_luma8`.
        let full = luma16(vec![0, 257, 32768, 65535], 4);
        let g = FrameLoader::new().convert(&full).unwrap();
        assert_eq!(g.as_raw(), &[0, 1, 128, 255]);
    }

    #[test]
    fn a_sequence_keeps_its_first_mapping() {
        let mut loader = FrameLoader::new();
        loader.convert(&luma16(ramp12(), 100)).unwrap();
        // A dark later frame (all below 1024) would read as 10-bit on its own …
        let dark = luma16(vec![0, 511, 1023, 1023], 4);
        assert_eq!(image_bit_depth(&dark), Some(10));
        // … but keeps the sequence's 12-bit scale.
        let g = loader.convert(&dark).unwrap();
        assert_eq!(loader.bit_depth(), Some(12));
        assert_eq!(g.as_raw(), &[0, 32, 64, 64]);
        // An explicit depth wins from the start.
        let mut fixed = FrameLoader::with_bit_depth(14).unwrap();
        let g = fixed.convert(&dark).unwrap();
        assert_eq!(g.as_raw(), &[0, 8, 16, 16]);
        assert!(matches!(
            FrameLoader::with_bit_depth(0),
            Err(FrameError::InvalidBitDepth(0))
        ));
    }

    #[test]
    fn colour_frames() {
        // 8-bit RGB: OpenCV's luma, no depth fixed.
        let rgb = DynamicImage::ImageRgb8(
            ImageBuffer::<Rgb<u8>, _>::from_raw(3, 1, vec![255, 0, 0, 0, 255, 0, 0, 0, 255])
                .unwrap(),
        );
        let mut loader = FrameLoader::new();
        let bytes = encode(&rgb, image::ImageFormat::Png);
        assert_eq!(
            loader.decode(&bytes, "rgb.png").unwrap().as_raw(),
            &[76, 150, 29]
        );
        assert_eq!(loader.bit_depth(), None);
        // 16-bit RGB from a 12-bit colour camera: luma, then the 12-bit scale.
        let rgb16 = DynamicImage::ImageRgb16(
            ImageBuffer::<Rgb<u16>, _>::from_raw(
                2,
                2,
                vec![4095, 4095, 4095, 4095, 0, 0, 0, 4095, 0, 2048, 2048, 2048],
            )
            .unwrap(),
        );
        let bytes = encode(&rgb16, image::ImageFormat::Png);
        let g = loader.decode(&bytes, "rgb16.png").unwrap();
        assert_eq!(loader.bit_depth(), Some(12));
        // Luma of red 4095 = 1224.5 -> 1224 (fixed point) -> 76.2 -> 76; green 2404 -> 150.
        assert_eq!(g.as_raw(), &[255, 76, 150, 128]);
    }

    #[test]
    fn errors_name_the_frame() {
        let err = decode_frame(b"not an image", "junk.png").unwrap_err();
        assert!(matches!(&err, FrameError::Decode { name, .. } if name == "junk.png"));
        let err = load_frame("/nonexistent/frame.png").unwrap_err();
        assert!(matches!(err, FrameError::Io { .. }));
    }
}
