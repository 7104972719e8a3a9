//! One call from a layout to an artwork file: the format follows the file's extension
//! (`.png`, `.svg`, `.gds`), and the [`ArtworkRecord`] says what was written (the JSON of
//! `microfid marker --json`).

use std::path::Path;

use serde::Serialize;

use crate::gds::{GdsOptions, write_gds};
use crate::raster::write_png;
use crate::svg::svg_string;
use crate::{ArtworkError, Layout, Polarity};

/// An artwork file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ArtworkFormat {
    /// Raster (for printing and tests).
    Png,
    /// Exact vector geometry in physical units.
    Svg,
    /// GDSII, for a lithography mask.
    Gds,
}

impl ArtworkFormat {
    /// The format of `path`'s extension (`.png`, `.svg`, `.gds`, `.gds2`, `.gdsii`; any case).
    pub fn from_path(path: &Path) -> Result<Self, ArtworkError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let reason = match ext.as_deref() {
            Some("png") => return Ok(Self::Png),
            Some("svg") => return Ok(Self::Svg),
            Some("gds" | "gds2" | "gdsii") => return Ok(Self::Gds),
            Some(other) => format!("unknown output format `.{other}` for {}", path.display()),
            None => format!("output {} has no extension", path.display()),
        };
        Err(ArtworkError::InvalidParameter {
            name: "output",
            reason: format!("{reason}: use .png, .svg or .gds"),
        })
    }

    /// The format's name (`png`, `svg`, `gds`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Png => "png",
            Self::Svg => "svg",
            Self::Gds => "gds",
        }
    }
}

/// What an artwork file holds: the layout's geometry and what was drawn.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArtworkRecord {
    /// The file written.
    pub output: String,
    /// Its format.
    pub format: ArtworkFormat,
    /// The markers' IDs, in layout order.
    pub ids: Vec<u16>,
    /// Markers per row.
    pub cols: u32,
    /// Rows.
    pub rows: u32,
    /// The unit of every length.
    pub unit: String,
    /// Cell side.
    pub cell_size: f64,
    /// Marker side (6 cells).
    pub marker_size: f64,
    /// Centre-to-centre distance of neighbouring markers.
    pub pitch: f64,
    /// Width and height of the sheet.
    pub sheet_size: [f64; 2],
    /// Which colour the border is.
    pub polarity: Polarity,
    /// Paths (SVG) or boundaries (GDS) drawn; `null` for PNG.
    pub shapes: Option<usize>,
    /// Width and height of a PNG, pixels; `null` otherwise.
    pub pixels: Option<[u32; 2]>,
    /// The layout file written beside the artwork, if any.
    pub layout: Option<String>,
}

/// Writes `layout` to `path` in `format`: PNG at `cell_px` pixels per cell, GDSII with
/// `gds`'s layer and datatype.
pub fn write_artwork(
    layout: &Layout,
    format: ArtworkFormat,
    cell_px: u32,
    gds: &GdsOptions,
    path: &Path,
) -> Result<ArtworkRecord, ArtworkError> {
    let (mut shapes, mut pixels) = (None, None);
    match format {
        ArtworkFormat::Png => {
            let r = write_png(layout, cell_px, path)?;
            pixels = Some([r.image.width(), r.image.height()]);
        }
        ArtworkFormat::Svg => {
            let text = svg_string(layout)?;
            std::fs::write(path, &text).map_err(|source| ArtworkError::Io {
                path: path.to_owned(),
                source,
            })?;
            shapes = Some(text.matches("<path ").count());
        }
        ArtworkFormat::Gds => shapes = Some(write_gds(layout, gds, path)?),
    }
    Ok(ArtworkRecord {
        output: path.display().to_string(),
        format,
        ids: layout.markers.iter().map(|m| m.id).collect(),
        cols: layout.cols,
        rows: layout.rows,
        unit: layout.unit.symbol().to_owned(),
        cell_size: layout.cell_size,
        marker_size: layout.marker_size,
        pitch: layout.pitch,
        sheet_size: layout.sheet_size,
        polarity: layout.polarity,
        shapes,
        pixels,
        layout: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_follows_extension() {
        let f = |p: &str| ArtworkFormat::from_path(Path::new(p));
        assert_eq!(f("a.PNG").unwrap(), ArtworkFormat::Png);
        assert_eq!(f("d/a.svg").unwrap(), ArtworkFormat::Svg);
        assert_eq!(f("a.gds").unwrap(), ArtworkFormat::Gds);
        let err = f("a.pdf").unwrap_err().to_string();
        assert!(err.contains(".pdf") && err.contains(".gds"), "{err}");
        assert!(f("noext").is_err());
    }
}
