//! GDSII stream output (and a reader for checking it), through the `gds21` crate.
//!
//! The library holds one structure ([`GdsOptions::structure`], default `MICROFID`) with one
//! BOUNDARY per simple polygon of the bright area (see [`crate::geometry`]: GDSII boundaries
//! cannot have holes, so regions with holes are cut into hole-free parts), all on
//! [`GdsOptions::layer`] / [`GdsOptions::datatype`]. Bright is metal: for bright polarity the
//! boundaries are the markers' border and S cells, for dark polarity the ground and the D
//! cells.
//!
//! - **Units**: the user unit is the layout's unit (e.g. 1 µm) and the database unit is
//!   [`GdsOptions::db_unit_m`] (default 1 nm). Every coordinate is rounded once to a whole
//!   number of database units; pick a cell size that is a whole number of them.
//! - **Frame**: GDSII's X right, Y up is the sheet frame, origin at the sheet's bottom-left.
//! - **Polygons** are counter-clockwise, closed by repeating the first point, axis-parallel,
//!   without collinear or repeated vertices, at most 8190 vertices each.
//! - **Timestamps** are fixed (2000-01-01 00:00:00) so the same input gives the same bytes.

use std::path::Path;

use gds21::{
    GdsBoundary, GdsDateTime, GdsDateTimes, GdsElement, GdsLibrary, GdsPoint, GdsStruct, GdsUnits,
};

use crate::geometry::BrightMap;
use crate::{ArtworkError, Layout};

/// The largest vertex count of one BOUNDARY (the XY record holds at most 8191 points,
/// including the repeated first one).
pub const MAX_VERTICES: usize = 8190;

/// GDSII writing options.
#[derive(Debug, Clone, PartialEq)]
pub struct GdsOptions {
    /// GDSII layer number of the boundaries.
    pub layer: i16,
    /// GDSII datatype of the boundaries.
    pub datatype: i16,
    /// Database unit in metres (default 1e-9, 1 nm).
    pub db_unit_m: f64,
    /// Name of the structure (cell) holding the sheet.
    pub structure: String,
}

impl Default for GdsOptions {
    fn default() -> Self {
        Self {
            layer: 1,
            datatype: 0,
            db_unit_m: 1e-9,
            structure: "MICROFID".into(),
        }
    }
}

/// Boundaries read back from a GDSII file.
#[derive(Debug, Clone, PartialEq)]
pub struct GdsBoundaries {
    /// Database unit in user units (first UNITS value).
    pub db_in_user_units: f64,
    /// Database unit in metres (second UNITS value).
    pub db_unit_m: f64,
    /// Every BOUNDARY of every structure: layer, datatype and vertices in database units, as
    /// stored (closed: the last point repeats the first).
    pub polygons: Vec<(i16, i16, Vec<[i32; 2]>)>,
}

fn fixed_dates() -> GdsDateTimes {
    let t = GdsDateTime {
        year: 100, // gds21 stores years since 1900
        month: 1,
        day: 1,
        hour: 0,
        minute: 0,
        second: 0,
    };
    GdsDateTimes {
        modified: t.clone(),
        accessed: t,
    }
}

/// Builds the GDSII library of `layout`.
///
/// # Errors
///
/// [`ArtworkError::InvalidParameter`] for a database unit that is not positive,
/// [`ArtworkError::Gds`] if a coordinate overflows 32 bits or a polygon has more than
/// [`MAX_VERTICES`] vertices; layout errors from [`Layout::validate`].
pub fn gds_library(layout: &Layout, options: &GdsOptions) -> Result<GdsLibrary, ArtworkError> {
    if !(options.db_unit_m.is_finite() && options.db_unit_m > 0.0) {
        return Err(ArtworkError::InvalidParameter {
            name: "db_unit_m",
            reason: format!("must be positive, got {}", options.db_unit_m),
        });
    }
    let map = BrightMap::new(layout)?;
    let per_db = layout.unit.metres() / options.db_unit_m; // database units per layout unit
    let cell_db = layout.cell_size * per_db;
    if cell_db.is_nan() || cell_db < 1.0 {
        return Err(ArtworkError::InvalidParameter {
            name: "cell_size",
            reason: format!(
                "{}{} is smaller than one GDSII database unit ({} m): every polygon would \
                 collapse to a point",
                layout.cell_size,
                layout.unit.symbol(),
                options.db_unit_m
            ),
        });
    }
    let to_db = |v: f64| -> Result<i32, ArtworkError> {
        let d = (v * per_db).round();
        if d.abs() > f64::from(i32::MAX) {
            return Err(ArtworkError::Gds(format!(
                "coordinate {v}{} overflows GDSII's 32-bit database units",
                layout.unit.symbol()
            )));
        }
        Ok(d as i32)
    };
    let xs = map
        .xs()
        .iter()
        .map(|&v| to_db(v))
        .collect::<Result<Vec<_>, _>>()?;
    let ys = map
        .ys()
        .iter()
        .map(|&v| to_db(v))
        .collect::<Result<Vec<_>, _>>()?;
    let mut elems = Vec::new();
    for poly in map.simple_polygon_indices() {
        if poly.len() > MAX_VERTICES {
            return Err(ArtworkError::Gds(format!(
                "a polygon has {} vertices, more than GDSII's {MAX_VERTICES}",
                poly.len()
            )));
        }
        let mut xy: Vec<GdsPoint> = poly
            .iter()
            .map(|&(x, y)| GdsPoint::new(xs[x], ys[y]))
            .collect();
        if let Some(first) = xy.first().cloned() {
            xy.push(first);
        }
        elems.push(GdsElement::GdsBoundary(GdsBoundary {
            layer: options.layer,
            datatype: options.datatype,
            xy,
            ..Default::default()
        }));
    }
    let mut lib = GdsLibrary::new("microfid");
    lib.dates = fixed_dates();
    lib.units = GdsUnits::new(options.db_unit_m / layout.unit.metres(), options.db_unit_m);
    lib.structs.push(GdsStruct {
        name: options.structure.clone(),
        dates: fixed_dates(),
        elems,
    });
    Ok(lib)
}

/// Writes the GDSII file of `layout`; returns the number of boundaries written.
///
/// # Errors
///
/// As [`gds_library`], and [`ArtworkError::Gds`] if writing fails.
pub fn write_gds(
    layout: &Layout,
    options: &GdsOptions,
    path: impl AsRef<Path>,
) -> Result<usize, ArtworkError> {
    let lib = gds_library(layout, options)?;
    let n = lib.structs.iter().map(|s| s.elems.len()).sum();
    let path = path.as_ref();
    // Encoded in memory, then written with one checked write: `GdsLibrary::save` buffers
    // and loses the error of its last write (a full disk would report success).
    let mut bytes = Vec::new();
    lib.write(&mut bytes)
        .map_err(|e| ArtworkError::Gds(format!("cannot encode {}: {e}", path.display())))?;
    std::fs::write(path, bytes)
        .map_err(|e| ArtworkError::Gds(format!("cannot write {}: {e}", path.display())))?;
    Ok(n)
}

/// Reads every BOUNDARY of a GDSII file (to check what [`write_gds`] wrote).
///
/// # Errors
///
/// [`ArtworkError::Gds`] if the file cannot be read or parsed.
pub fn read_gds_boundaries(path: impl AsRef<Path>) -> Result<GdsBoundaries, ArtworkError> {
    let path = path.as_ref();
    let lib = GdsLibrary::open(path)
        .map_err(|e| ArtworkError::Gds(format!("cannot read {}: {e}", path.display())))?;
    Ok(boundaries_of(&lib))
}

/// The boundaries of an in-memory library.
pub fn boundaries_of(lib: &GdsLibrary) -> GdsBoundaries {
    let polygons = lib
        .structs
        .iter()
        .flat_map(|s| s.elems.iter())
        .filter_map(|e| match e {
            GdsElement::GdsBoundary(b) => Some((
                b.layer,
                b.datatype,
                b.xy.iter().map(|p| [p.x, p.y]).collect(),
            )),
            _ => None,
        })
        .collect();
    GdsBoundaries {
        db_in_user_units: lib.units.0,
        db_unit_m: lib.units.1,
        polygons,
    }
}
