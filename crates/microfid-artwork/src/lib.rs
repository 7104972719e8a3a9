//! Marker artwork: single markers and sheets as PNG, SVG and GDSII, with `LAYOUT.json`.
//!
//! The cells come from [`microfid_codec`]; this crate places markers in physical units and
//! writes them out.
//!
//! - [`Layout`] is the `LAYOUT.json` schema that calibration with marker boards and tracking
//!   read: every marker's ID, origin and centre in the **sheet frame** (X right, Y up, origin at
//!   the sheet's bottom-left corner, Z out of the printed face, in [`Layout::unit`]), plus the
//!   cell size, marker size, quiet zone and polarity. [`Layout::marker_corners`] gives a
//!   marker's four corners as object points, origin first, counter-clockwise seen face-on.
//!   Build one with [`Layout::single`] or [`Layout::sheet`], read one with [`Layout::load`].
//! - [`raster::render`] / [`raster::write_png`]: a grey raster with exactly `cell_px` pixels per
//!   cell.
//! - [`svg::svg_string`] / [`svg::write_svg`]: exact geometry in physical units.
//! - [`gds::write_gds`]: GDSII for a lithography mask (through the `gds21` crate), with
//!   [`gds::read_gds_boundaries`] to read boundaries back.
//! - [`geometry::BrightMap`]: the bright area as merged outlines (with holes, for SVG) or as
//!   hole-free simple polygons (for GDSII); the module docs describe the merging.
//! - [`annotate::annotated_svg`]: the documentation picture of one marker's cells.
//!
//! **Polarity and metal**: [`Polarity::Bright`] means a bright border on a dark ground (gold on
//! silicon); [`Polarity::Dark`] a dark border on a bright ground (ink on paper). Vector outputs
//! draw the *bright* area, which in a mask is the metal: for bright polarity the border and the
//! S cells, for dark polarity the ground around the markers and their D cells.
//!
//! ```
//! use microfid_artwork::{Layout, MarkerStyle, Polarity, Unit, geometry::BrightMap};
//!
//! let style = MarkerStyle {
//!     cell_size: 5.0,
//!     unit: Unit::Micrometre,
//!     quiet_zone_cells: 1,
//!     polarity: Polarity::Bright,
//! };
//! let layout = Layout::sheet(&[0, 1, 2, 3], 2, Some(50.0), &style).unwrap();
//! assert_eq!(layout.sheet_size, [90.0, 90.0]);
//! // Marker 0 is top-left: its origin (bottom-left outer corner) is one quiet zone plus one
//! // pitch up from the sheet's bottom edge.
//! assert_eq!(layout.marker_corners(0).unwrap()[0], [5.0, 55.0, 0.0]);
//! let map = BrightMap::new(&layout).unwrap();
//! assert!(map.simple_polygons().len() >= 4);
//! ```

pub mod annotate;
pub mod gds;
pub mod geometry;
mod layout;
pub mod output;
pub mod raster;
pub mod svg;

use std::path::PathBuf;

pub use layout::{LAYOUT_FORMAT, LAYOUT_VERSION, Layout, LayoutMarker, MarkerStyle, parse_id_list};
pub use microfid_codec::Polarity;
pub use microfid_units::Unit;
pub use output::{ArtworkFormat, ArtworkRecord, write_artwork};

/// Errors of the artwork crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ArtworkError {
    /// A marker ID above 2047.
    #[error("marker ID {id} is out of range (0..=2047)")]
    IdOutOfRange {
        /// The ID given.
        id: u32,
    },
    /// An ID appears twice in a sheet.
    #[error("marker ID {id} appears more than once")]
    DuplicateId {
        /// The repeated ID.
        id: u16,
    },
    /// An ID list that does not parse.
    #[error("bad ID list `{list}`: {reason} (expected e.g. `0-11` or `1,16,0`)")]
    IdList {
        /// The list as given.
        list: String,
        /// What is wrong.
        reason: String,
    },
    /// A parameter out of its range.
    #[error("invalid {name}: {reason}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The layout has no marker with this ID.
    #[error("the layout has no marker {id}")]
    UnknownMarker {
        /// The ID asked for.
        id: u16,
    },
    /// A layout that breaks an invariant of the schema.
    #[error("invalid layout: {0}")]
    InvalidLayout(String),
    /// A raster that would be too large (or empty).
    #[error("raster of {width} x {height} pixels is empty or too large")]
    ImageTooLarge {
        /// Width in pixels.
        width: u64,
        /// Height in pixels.
        height: u64,
    },
    /// File I/O failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// JSON (de)serialisation failed.
    #[error("{}JSON error: {source}", path.as_ref().map(|p| format!("{}: ", p.display())).unwrap_or_default())]
    Json {
        /// The file, if any.
        path: Option<PathBuf>,
        /// The cause.
        source: serde_json::Error,
    },
    /// Writing a PNG failed.
    #[error("{}: {source}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: image::ImageError,
    },
    /// GDSII writing or reading failed.
    #[error("GDSII: {0}")]
    Gds(String),
}
