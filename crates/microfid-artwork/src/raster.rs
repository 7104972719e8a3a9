//! PNG raster output: every cell exactly `cell_px × cell_px` pixels.

use std::path::Path;

use image::{GrayImage, Luma};
use microfid_codec::{Polarity, encode};

use crate::{ArtworkError, Layout};

/// Grey level of bright areas (the border for bright polarity, the ground for dark).
pub const BRIGHT: u8 = 255;
/// Grey level of dark areas.
pub const DARK: u8 = 0;

/// The largest raster written, in pixels (width × height).
pub const MAX_PIXELS: u64 = 1 << 30;

/// A rendered sheet.
#[derive(Debug, Clone)]
pub struct Raster {
    /// The image: [`BRIGHT`] where the artwork is bright, [`DARK`] elsewhere.
    pub image: GrayImage,
    /// For each marker of the layout (same order), the image column and row of its top-left
    /// pixel; the marker covers `6 × cell_px` pixels from there, right and down.
    pub marker_top_left: Vec<[u32; 2]>,
    /// Pixels per cell.
    pub cell_px: u32,
}

/// Renders `layout` with `cell_px` pixels per cell.
///
/// The image is the sheet seen face-on (image row 0 is the top of the sheet: the sheet's Y axis
/// points up the image). Pixel size is `cell_size / cell_px`; each marker's origin is rounded to
/// the nearest whole pixel so that every cell is exactly `cell_px` pixels wide (positions are
/// thus within half a pixel of `LAYOUT.json` when the pitch is not a whole number of pixels).
/// PNG stores no physical scale: print it at `cell_px` pixels per cell size.
///
/// # Errors
///
/// [`ArtworkError::InvalidParameter`] for `cell_px = 0`, [`ArtworkError::ImageTooLarge`] above
/// [`MAX_PIXELS`], and layout errors from [`Layout::validate`].
pub fn render(layout: &Layout, cell_px: u32) -> Result<Raster, ArtworkError> {
    layout.validate()?;
    if cell_px == 0 {
        return Err(ArtworkError::InvalidParameter {
            name: "cell_px",
            reason: "must be at least 1".into(),
        });
    }
    let scale = f64::from(cell_px) / layout.cell_size; // pixels per layout unit
    let to_px = |v: f64| (v * scale).round().max(0.0);
    let (w, h) = (to_px(layout.sheet_size[0]), to_px(layout.sheet_size[1]));
    if w < 1.0 || h < 1.0 || w * h > MAX_PIXELS as f64 {
        return Err(ArtworkError::ImageTooLarge {
            width: w as u64,
            height: h as u64,
        });
    }
    let (w, h) = (w as u32, h as u32);
    let side = 6 * cell_px;
    let ground = if layout.polarity == Polarity::Dark {
        BRIGHT
    } else {
        DARK
    };
    let mut image = GrayImage::from_pixel(w, h, Luma([ground]));
    let mut marker_top_left = Vec::with_capacity(layout.markers.len());
    for m in &layout.markers {
        let grid = encode(m.id).map_err(|_| ArtworkError::IdOutOfRange { id: m.id.into() })?;
        // Marker origin in Y-up pixel units, then the image row of its top edge.
        let left = (to_px(m.origin[0]) as u32).min(w.saturating_sub(side));
        let bottom = (to_px(m.origin[1]) as u32).min(h.saturating_sub(side));
        let top = h.saturating_sub(bottom + side);
        marker_top_left.push([left, top]);
        for j in 0..6u32 {
            for i in 0..6u32 {
                let v = if layout.polarity.is_bright(grid.get(i as usize, j as usize)) {
                    BRIGHT
                } else {
                    DARK
                };
                // Cell row j counts up from the marker's bottom edge.
                let row0 = top + (5 - j) * cell_px;
                for y in row0..(row0 + cell_px).min(h) {
                    for x in left + i * cell_px..(left + (i + 1) * cell_px).min(w) {
                        image.put_pixel(x, y, Luma([v]));
                    }
                }
            }
        }
    }
    Ok(Raster {
        image,
        marker_top_left,
        cell_px,
    })
}

/// Renders `layout` and writes it as an 8-bit grey PNG.
///
/// # Errors
///
/// As [`render`], and [`ArtworkError::Image`] if the file cannot be written.
pub fn write_png(
    layout: &Layout,
    cell_px: u32,
    path: impl AsRef<Path>,
) -> Result<Raster, ArtworkError> {
    let raster = render(layout, cell_px)?;
    let path = path.as_ref();
    // Encoded in memory, then written with one checked write (an image `save` loses the
    // error of its last buffered write: a full disk would report success).
    let mut bytes = std::io::Cursor::new(Vec::new());
    raster
        .image
        .write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|source| ArtworkError::Image {
            path: path.to_path_buf(),
            source,
        })?;
    std::fs::write(path, bytes.into_inner()).map_err(|source| ArtworkError::Image {
        path: path.to_path_buf(),
        source: image::ImageError::IoError(source),
    })?;
    Ok(raster)
}
