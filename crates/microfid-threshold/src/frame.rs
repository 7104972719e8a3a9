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
//! # Limits
//!
//! Every read is bounded, whatever the input: a file (or device) of more than
//! [`MAX_FRAME_FILE_BYTES`] is refused after reading one byte past the limit, the size in the
//! header is checked against [`MAX_FRAME_PIXELS`] and [`MAX_FRAME_SIDE`] before decoding, the
//! decoder may allocate at most [`MAX_DECODE_ALLOC`], and a JPEG must end with its end-of-image
//! marker (a truncated JPEG otherwise decodes to a partly grey frame without an error). Each is
//! a [`FrameError::Limit`] or [`FrameError::Decode`] naming the frame.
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
    /// The frame exceeds one of the limits of this module (file bytes, pixels, side), or is
    /// empty.
    #[error("frame {name}: {message}")]
    Limit {
        /// The frame's name.
        name: String,
        /// Which limit, with the frame's value.
        message: String,
    },
}

/// Largest frame file (or piped frame) read, bytes (256 MiB): a file larger than this, or a
/// device such as `/dev/zero`, is an error rather than an unbounded read.
pub const MAX_FRAME_FILE_BYTES: u64 = 256 << 20;

/// Largest frame decoded, pixels (8192 × 8192 = 67 108 864).
pub const MAX_FRAME_PIXELS: u64 = 8192 * 8192;

/// Largest side of a frame decoded, pixels.
pub const MAX_FRAME_SIDE: u32 = 65_535;

/// Largest allocation the image decoder may make for one frame, bytes (1 GiB).
pub const MAX_DECODE_ALLOC: u64 = 1 << 30;

/// Reads a frame file whole, refusing files (and devices) larger than
/// [`MAX_FRAME_FILE_BYTES`] without reading more than one byte past the limit.
///
/// # Errors
/// [`FrameError::Io`] when the file cannot be read, [`FrameError::Limit`] when it is too large.
pub fn read_frame_file(path: &Path) -> Result<Vec<u8>, FrameError> {
    use std::io::Read;
    let io = |source| FrameError::Io {
        path: path.to_owned(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    file.take(MAX_FRAME_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_FRAME_FILE_BYTES {
        return Err(FrameError::Limit {
            name: path.display().to_string(),
            message: format!("larger than {} MiB", MAX_FRAME_FILE_BYTES >> 20),
        });
    }
    Ok(bytes)
}

/// Decodes an encoded frame as it is (any depth and colour type), with the limits of this
/// module ([`MAX_FRAME_PIXELS`], [`MAX_FRAME_SIDE`], [`MAX_DECODE_ALLOC`]) and a completeness
/// check the decoders do not make ([`jpeg_complete`]). An empty (0 × 0) image is an error too.
///
/// # Errors
/// [`FrameError::Decode`] for bytes that are no (complete) image, [`FrameError::Limit`] for a
/// frame over the limits.
pub fn decode_image(bytes: &[u8], name: &str) -> Result<DynamicImage, FrameError> {
    let decode_err = |message: String| FrameError::Decode {
        name: name.to_owned(),
        message,
    };
    let reader = || {
        image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| decode_err(e.to_string()))
    };
    let probe = reader()?;
    if probe.format().is_none() {
        return Err(decode_err("not an image in a known format".into()));
    }
    if probe.format() == Some(image::ImageFormat::Jpeg) && !jpeg_complete(bytes) {
        return Err(decode_err(
            "truncated JPEG (no end-of-image marker after the last scan)".into(),
        ));
    }
    let (w, h) = probe
        .into_dimensions()
        .map_err(|e| decode_err(e.to_string()))?;
    check_frame_size(w, h, name)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_FRAME_SIDE);
    limits.max_image_height = Some(MAX_FRAME_SIDE);
    limits.max_alloc = Some(MAX_DECODE_ALLOC);
    let mut r = reader()?;
    r.limits(limits);
    r.decode().map_err(|e| decode_err(e.to_string()))
}

/// Checks a frame's size against [`MAX_FRAME_PIXELS`] and [`MAX_FRAME_SIDE`] (and that it
/// is not empty).
///
/// # Errors
/// [`FrameError::Limit`] naming the frame and its size.
pub fn check_frame_size(width: u32, height: u32, name: &str) -> Result<(), FrameError> {
    let limit = |message: String| FrameError::Limit {
        name: name.to_owned(),
        message,
    };
    if width == 0 || height == 0 {
        return Err(limit(format!("the image is empty ({width} × {height})")));
    }
    let pixels = u64::from(width) * u64::from(height);
    if width > MAX_FRAME_SIDE || height > MAX_FRAME_SIDE || pixels > MAX_FRAME_PIXELS {
        return Err(limit(format!(
            "{width} × {height} is larger than the largest frame ({MAX_FRAME_PIXELS} pixels, \
             at most {MAX_FRAME_SIDE} a side)"
        )));
    }
    Ok(())
}

/// True when a JPEG stream has an end-of-image marker (`FF D9`) after its last start-of-scan
/// (`FF DA`). Inside entropy-coded data every `FF` byte is followed by `00` or a restart
/// marker, so an `FF D9` there is the real end.
#[must_use]
pub fn jpeg_complete(bytes: &[u8]) -> bool {
    let last_sos = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]);
    let Some(sos) = last_sos else {
        return false;
    };
    bytes[sos..].windows(2).any(|w| w == [0xFF, 0xD9])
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

    /// Reads, decodes and converts one file, within the limits of the module docs.
    ///
    /// # Errors
    /// [`FrameError::Io`], [`FrameError::Limit`], [`FrameError::Decode`],
    /// [`FrameError::Convert`].
    pub fn load(&mut self, path: impl AsRef<Path>) -> Result<GrayImage, FrameError> {
        let path = path.as_ref();
        let bytes = read_frame_file(path)?;
        self.decode(&bytes, &path.display().to_string())
    }

    /// Decodes and converts an encoded frame (PNG, JPEG, TIFF, PNM) within the limits of the
    /// module docs; `name` names it in errors.
    ///
    /// # Errors
    /// [`FrameError::Limit`], [`FrameError::Decode`], [`FrameError::Convert`].
    pub fn decode(&mut self, bytes: &[u8], name: &str) -> Result<GrayImage, FrameError> {
        let img = decode_image(bytes, name)?;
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

    /// A device without end and an oversized header are limit errors, not unbounded reads or
    /// allocations; a truncated JPEG is a decode error.
    #[test]
    fn reads_are_bounded() {
        #[cfg(unix)]
        {
            let err = load_frame("/dev/zero").unwrap_err();
            assert!(
                matches!(&err, FrameError::Limit { message, .. } if message.contains("256 MiB")),
                "{err}"
            );
        }
        // A PGM header claiming 100 000 × 100 000 pixels.
        let err = decode_frame(b"P5 100000 100000 255\n\0\0", "huge.pgm").unwrap_err();
        assert!(
            matches!(&err, FrameError::Limit { name, .. } if name == "huge.pgm"),
            "{err}"
        );
        assert!(check_frame_size(0, 5, "empty").is_err());
        assert!(check_frame_size(8192, 8192, "largest").is_ok());
        let mut jpeg = std::io::Cursor::new(Vec::new());
        DynamicImage::ImageLuma8(GrayImage::new(16, 16))
            .write_to(&mut jpeg, image::ImageFormat::Jpeg)
            .unwrap();
        let jpeg = jpeg.into_inner();
        assert!(jpeg_complete(&jpeg));
        let err = decode_frame(&jpeg[..jpeg.len() - 2], "cut.jpg").unwrap_err();
        assert!(
            matches!(&err, FrameError::Decode { message, .. } if message.contains("truncated"))
        );
    }
}
