//! `LAYOUT.json`: where every marker of a sheet is, in physical units.
//!
//! # The sheet frame
//!
//! Every coordinate in a [`Layout`] is in the **sheet frame**: X to the right, Y up, origin at
//! the bottom-left corner of the sheet, Z = X × Y out of the printed face (towards a viewer who
//! sees the face), in [`Layout::unit`]. The sheet is the rectangle
//! `[0, sheet_size[0]] × [0, sheet_size[1]]`; it includes the quiet zone around the outermost
//! markers.
//!
//! Markers are printed upright: each marker's frame (`marker-spec.md`: X along the edge through
//! B, Y along the edge through D) is the sheet frame translated to the marker's `origin`, its
//! outer bottom-left corner. A point `(x, y)` in cell units of marker `m` is at
//! `m.origin + cell_size · (x, y)` in the sheet frame.
//!
//! Markers are laid out in reading order: the `n`-th ID of the list is at column `n % cols`
//! and row `n / cols`, where **row 0 is the top row** of the sheet (as the list reads when the
//! sheet is seen face-on) and column 0 the leftmost. Centre-to-centre spacing is `pitch` in both
//! X and Y.
//!
//! # Example file
//!
//! ```json
//! {
//!   "format": "microfid-layout",
//!   "version": 1,
//!   "unit": "um",
//!   "cell_size": 5.0,
//!   "marker_size": 30.0,
//!   "quiet_zone_cells": 1,
//!   "quiet_zone": 5.0,
//!   "polarity": "bright",
//!   "cols": 2,
//!   "rows": 1,
//!   "pitch": 40.0,
//!   "sheet_size": [80.0, 40.0],
//!   "markers": [
//!     { "id": 0, "col": 0, "row": 0, "origin": [5.0, 5.0], "center": [20.0, 20.0] },
//!     { "id": 7, "col": 1, "row": 0, "origin": [45.0, 5.0], "center": [60.0, 20.0] }
//!   ]
//! }
//! ```

use std::collections::HashSet;
use std::path::Path;

use microfid_codec::{MAX_ID, Polarity};
use serde::{Deserialize, Serialize};

use crate::{ArtworkError, Unit};

/// The value of [`Layout::format`].
pub const LAYOUT_FORMAT: &str = "microfid-layout";

/// The schema version this crate writes and reads.
pub const LAYOUT_VERSION: u32 = 1;

/// Relative tolerance (of the cell size) for consistency checks on loaded layouts.
const REL_TOL: f64 = 1e-6;

/// How markers are drawn, common to every marker of a sheet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerStyle {
    /// Side of one cell, in `unit` (the marker's side is 6 cells).
    pub cell_size: f64,
    /// The unit of every length.
    pub unit: Unit,
    /// Width of the clear margin kept around each marker, in cells.
    pub quiet_zone_cells: u32,
    /// Which colour the border is: [`Polarity::Bright`] = bright border on a dark ground (in a
    /// mask the border is metal), [`Polarity::Dark`] = dark border on a bright ground (the
    /// ground is metal).
    pub polarity: Polarity,
}

/// One marker of a [`Layout`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LayoutMarker {
    /// The marker ID (0..=2047).
    pub id: u16,
    /// Column in the sheet, 0 = leftmost.
    pub col: u32,
    /// Row in the sheet, 0 = **top** row.
    pub row: u32,
    /// The marker's origin (outer corner nearest to A, the bottom-left one) in the sheet frame.
    pub origin: [f64; 2],
    /// The marker's centre (cell point (3, 3)) in the sheet frame: `origin + marker_size / 2`.
    pub center: [f64; 2],
}

/// The `LAYOUT.json` document: every marker's ID, position and size in physical units.
///
/// See the module docs for the sheet frame. Read it with [`Layout::load`]; calibration with
/// marker boards uses [`Layout::marker_corners`] as object points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Layout {
    /// Always `"microfid-layout"`.
    pub format: String,
    /// Schema version, currently 1.
    pub version: u32,
    /// The unit of every length in the file.
    pub unit: Unit,
    /// Side of one cell.
    pub cell_size: f64,
    /// Side of a marker (outer edge of the border), `6 × cell_size`.
    pub marker_size: f64,
    /// The quiet zone around each marker, in cells.
    pub quiet_zone_cells: u32,
    /// The quiet zone around each marker, `quiet_zone_cells × cell_size`.
    pub quiet_zone: f64,
    /// Which colour the border is (`"bright"`: bright border on a dark ground, the drawn mask
    /// polygons include the border; `"dark"`: dark border on a bright ground).
    #[serde(with = "polarity_serde")]
    pub polarity: Polarity,
    /// Number of columns of the sheet.
    pub cols: u32,
    /// Number of rows of the sheet.
    pub rows: u32,
    /// Centre-to-centre distance of neighbouring markers, in X and in Y.
    pub pitch: f64,
    /// Width and height of the sheet (markers plus quiet zones).
    pub sheet_size: [f64; 2],
    /// The markers, in the order of the ID list.
    pub markers: Vec<LayoutMarker>,
}

mod polarity_serde {
    use microfid_codec::Polarity;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(p: &Polarity, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(match p {
            Polarity::Bright => "bright",
            Polarity::Dark => "dark",
        })
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Polarity, D::Error> {
        let s = String::deserialize(d)?;
        match s.as_str() {
            "bright" => Ok(Polarity::Bright),
            "dark" => Ok(Polarity::Dark),
            other => Err(serde::de::Error::custom(format!(
                "polarity must be \"bright\" or \"dark\", not {other:?}"
            ))),
        }
    }
}

/// Parses an ID list: comma-separated IDs and inclusive ranges, e.g. `0-11`, `1,16,0`,
/// `0-3,8,10-12`. Order is kept.
///
/// # Errors
///
/// [`ArtworkError::IdList`] for syntax errors or descending ranges, [`ArtworkError::IdOutOfRange`]
/// for an ID above 2047, [`ArtworkError::DuplicateId`] if an ID appears twice.
pub fn parse_id_list(list: &str) -> Result<Vec<u16>, ArtworkError> {
    let bad = |reason: &str| ArtworkError::IdList {
        list: list.to_string(),
        reason: reason.to_string(),
    };
    let parse_one = |s: &str| -> Result<u16, ArtworkError> {
        let v: u32 = s
            .trim()
            .parse()
            .map_err(|_| bad(&format!("`{}` is not an ID", s.trim())))?;
        u16::try_from(v)
            .ok()
            .filter(|&v| v <= MAX_ID)
            .ok_or(ArtworkError::IdOutOfRange { id: v })
    };
    let mut ids = Vec::new();
    for part in list.split(',') {
        let part = part.trim();
        if part.is_empty() {
            return Err(bad("empty entry"));
        }
        if let Some((a, b)) = part.split_once('-') {
            let (a, b) = (parse_one(a)?, parse_one(b)?);
            if a > b {
                return Err(bad(&format!("range `{part}` is descending")));
            }
            ids.extend(a..=b);
        } else {
            ids.push(parse_one(part)?);
        }
    }
    check_unique(&ids)?;
    Ok(ids)
}

fn check_unique(ids: &[u16]) -> Result<(), ArtworkError> {
    let mut seen = HashSet::new();
    for &id in ids {
        if !seen.insert(id) {
            return Err(ArtworkError::DuplicateId { id });
        }
    }
    Ok(())
}

fn check_positive(name: &'static str, value: f64) -> Result<(), ArtworkError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ArtworkError::InvalidParameter {
            name,
            reason: format!("must be positive and finite, got {value}"),
        })
    }
}

impl Layout {
    /// A sheet holding one marker, surrounded by its quiet zone.
    ///
    /// # Errors
    ///
    /// As [`Layout::sheet`].
    pub fn single(id: u16, style: &MarkerStyle) -> Result<Self, ArtworkError> {
        Self::sheet(&[id], 1, None, style)
    }

    /// A sheet of markers in reading order, `cols` per row, `pitch` apart centre to centre
    /// (default: marker side plus twice the quiet zone, so that quiet zones just touch).
    ///
    /// # Errors
    ///
    /// [`ArtworkError::InvalidParameter`] for an empty list, zero columns, a cell size that is
    /// not positive or a pitch smaller than the marker side plus one quiet zone (a marker would
    /// intrude into its neighbour's quiet zone); [`ArtworkError::IdOutOfRange`],
    /// [`ArtworkError::DuplicateId`].
    pub fn sheet(
        ids: &[u16],
        cols: u32,
        pitch: Option<f64>,
        style: &MarkerStyle,
    ) -> Result<Self, ArtworkError> {
        if ids.is_empty() {
            return Err(ArtworkError::InvalidParameter {
                name: "ids",
                reason: "no marker IDs given".into(),
            });
        }
        if cols == 0 {
            return Err(ArtworkError::InvalidParameter {
                name: "cols",
                reason: "must be at least 1".into(),
            });
        }
        check_positive("cell size", style.cell_size)?;
        if let Some(&id) = ids.iter().find(|&&id| id > MAX_ID) {
            return Err(ArtworkError::IdOutOfRange { id: id.into() });
        }
        check_unique(ids)?;
        let n = u32::try_from(ids.len()).map_err(|_| ArtworkError::InvalidParameter {
            name: "ids",
            reason: "too many markers".into(),
        })?;
        let cell = style.cell_size;
        let side = 6.0 * cell;
        let qz = f64::from(style.quiet_zone_cells) * cell;
        let min_pitch = side + qz;
        let pitch = pitch.unwrap_or(side + 2.0 * qz);
        check_positive("pitch", pitch)?;
        if pitch < min_pitch * (1.0 - REL_TOL) {
            return Err(ArtworkError::InvalidParameter {
                name: "pitch",
                reason: format!(
                    "{pitch}{u} is less than the marker side plus one quiet zone, {min_pitch}{u}",
                    u = style.unit.symbol()
                ),
            });
        }
        let cols = cols.min(n);
        let rows = n.div_ceil(cols);
        let width = 2.0 * qz + side + f64::from(cols - 1) * pitch;
        let height = 2.0 * qz + side + f64::from(rows - 1) * pitch;
        let markers = ids
            .iter()
            .zip(0u32..)
            .map(|(&id, k)| {
                let (col, row) = (k % cols, k / cols);
                let x0 = qz + f64::from(col) * pitch;
                let y0 = qz + f64::from(rows - 1 - row) * pitch;
                LayoutMarker {
                    id,
                    col,
                    row,
                    origin: [x0, y0],
                    center: [x0 + side / 2.0, y0 + side / 2.0],
                }
            })
            .collect();
        Ok(Self {
            format: LAYOUT_FORMAT.into(),
            version: LAYOUT_VERSION,
            unit: style.unit,
            cell_size: cell,
            marker_size: side,
            quiet_zone_cells: style.quiet_zone_cells,
            quiet_zone: qz,
            polarity: style.polarity,
            cols,
            rows,
            pitch,
            sheet_size: [width, height],
            markers,
        })
    }

    /// The drawing style shared by every marker.
    pub fn style(&self) -> MarkerStyle {
        MarkerStyle {
            cell_size: self.cell_size,
            unit: self.unit,
            quiet_zone_cells: self.quiet_zone_cells,
            polarity: self.polarity,
        }
    }

    /// Checks the invariants a loaded file must satisfy: format and version, positive sizes,
    /// `marker_size = 6 × cell_size`, IDs in range and unique, centres consistent with origins,
    /// markers inside the sheet and not overlapping.
    ///
    /// # Errors
    ///
    /// [`ArtworkError::InvalidLayout`] naming the first broken rule.
    pub fn validate(&self) -> Result<(), ArtworkError> {
        let bad = |s: String| Err(ArtworkError::InvalidLayout(s));
        if self.format != LAYOUT_FORMAT {
            return bad(format!(
                "format is {:?}, expected {LAYOUT_FORMAT:?}",
                self.format
            ));
        }
        if self.version != LAYOUT_VERSION {
            return bad(format!("unsupported version {}", self.version));
        }
        let c = self.cell_size;
        if !(c.is_finite() && c > 0.0) {
            return bad(format!("cell_size {c} is not positive"));
        }
        let tol = c * REL_TOL;
        if (self.marker_size - 6.0 * c).abs() > tol {
            return bad(format!(
                "marker_size {} is not 6 × cell_size",
                self.marker_size
            ));
        }
        if (self.quiet_zone - f64::from(self.quiet_zone_cells) * c).abs() > tol {
            return bad("quiet_zone is not quiet_zone_cells × cell_size".into());
        }
        let [w, h] = self.sheet_size;
        if !(w.is_finite() && h.is_finite()) {
            return bad("sheet_size is not finite".into());
        }
        let s = self.marker_size;
        let mut ids = HashSet::new();
        for m in &self.markers {
            if m.id > MAX_ID {
                return bad(format!("marker ID {} is above {MAX_ID}", m.id));
            }
            if !ids.insert(m.id) {
                return bad(format!("marker ID {} appears twice", m.id));
            }
            let [x, y] = m.origin;
            if !(x.is_finite() && y.is_finite()) {
                return bad(format!("marker {} has a non-finite origin", m.id));
            }
            if (m.center[0] - x - s / 2.0).abs() > tol || (m.center[1] - y - s / 2.0).abs() > tol {
                return bad(format!(
                    "marker {}: center is not origin + marker_size / 2",
                    m.id
                ));
            }
            if x < -tol || y < -tol || x + s > w + tol || y + s > h + tol {
                return bad(format!("marker {} lies outside the sheet", m.id));
            }
        }
        for (k, a) in self.markers.iter().enumerate() {
            for b in &self.markers[k + 1..] {
                let dx = (a.origin[0] - b.origin[0]).abs();
                let dy = (a.origin[1] - b.origin[1]).abs();
                if dx < s - tol && dy < s - tol {
                    return bad(format!("markers {} and {} overlap", a.id, b.id));
                }
            }
        }
        Ok(())
    }

    /// The marker with this ID, if the sheet has it.
    pub fn marker(&self, id: u16) -> Option<&LayoutMarker> {
        self.markers.iter().find(|m| m.id == id)
    }

    /// The object points of one marker in its own frame, in the spec's corner order (origin,
    /// `(s,0)`, `(s,s)`, `(0,s)`, counter-clockwise seen face-on), `z = 0`, `s = marker_size`.
    pub fn object_points(&self) -> [[f64; 3]; 4] {
        let s = self.marker_size;
        [[0.0, 0.0, 0.0], [s, 0.0, 0.0], [s, s, 0.0], [0.0, s, 0.0]]
    }

    /// The four corners of marker `id` in the sheet frame, in the spec's order (origin first,
    /// counter-clockwise seen face-on), `z = 0`: the object points of a marker board.
    ///
    /// # Errors
    ///
    /// [`ArtworkError::UnknownMarker`] if the sheet has no marker `id`.
    pub fn marker_corners(&self, id: u16) -> Result<[[f64; 3]; 4], ArtworkError> {
        let m = self.marker(id).ok_or(ArtworkError::UnknownMarker { id })?;
        let [x, y] = m.origin;
        Ok(self.object_points().map(|p| [x + p[0], y + p[1], 0.0]))
    }

    /// The centre of marker `id` (cell point (3, 3)) in the sheet frame, `z = 0`.
    ///
    /// # Errors
    ///
    /// [`ArtworkError::UnknownMarker`] if the sheet has no marker `id`.
    pub fn marker_center(&self, id: u16) -> Result<[f64; 3], ArtworkError> {
        let m = self.marker(id).ok_or(ArtworkError::UnknownMarker { id })?;
        Ok([m.center[0], m.center[1], 0.0])
    }

    /// Serialises to pretty JSON.
    ///
    /// # Errors
    ///
    /// [`ArtworkError::Json`] (only for non-finite numbers, which a valid layout has not).
    pub fn to_json_string(&self) -> Result<String, ArtworkError> {
        serde_json::to_string_pretty(self)
            .map_err(|source| ArtworkError::Json { path: None, source })
    }

    /// Parses and validates a `LAYOUT.json` document.
    ///
    /// # Errors
    ///
    /// [`ArtworkError::Json`] for malformed JSON, [`ArtworkError::InvalidLayout`] as in
    /// [`Layout::validate`].
    pub fn from_json_str(json: &str) -> Result<Self, ArtworkError> {
        let layout: Self = serde_json::from_str(json)
            .map_err(|source| ArtworkError::Json { path: None, source })?;
        layout.validate()?;
        Ok(layout)
    }

    /// Reads and validates a `LAYOUT.json` file.
    ///
    /// # Errors
    ///
    /// [`ArtworkError::Io`], [`ArtworkError::Json`], [`ArtworkError::InvalidLayout`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ArtworkError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ArtworkError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json_str(&text).map_err(|e| match e {
            ArtworkError::Json { source, .. } => ArtworkError::Json {
                path: Some(path.to_path_buf()),
                source,
            },
            other => other,
        })
    }

    /// Writes the layout as pretty JSON (with a final newline).
    ///
    /// # Errors
    ///
    /// [`ArtworkError::Io`], [`ArtworkError::Json`].
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), ArtworkError> {
        let path = path.as_ref();
        let mut text = self.to_json_string()?;
        text.push('\n');
        std::fs::write(path, text).map_err(|source| ArtworkError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn style() -> MarkerStyle {
        MarkerStyle {
            cell_size: 5.0,
            unit: Unit::Micrometre,
            quiet_zone_cells: 1,
            polarity: Polarity::Bright,
        }
    }

    #[test]
    fn id_lists() {
        assert_eq!(parse_id_list("0-3").unwrap(), vec![0, 1, 2, 3]);
        assert_eq!(parse_id_list("1,16,0").unwrap(), vec![1, 16, 0]);
        assert_eq!(parse_id_list(" 5 , 0-2 ").unwrap(), vec![5, 0, 1, 2]);
        assert!(matches!(
            parse_id_list("3-1"),
            Err(ArtworkError::IdList { .. })
        ));
        assert!(matches!(
            parse_id_list("1,,2"),
            Err(ArtworkError::IdList { .. })
        ));
        assert!(matches!(
            parse_id_list("x"),
            Err(ArtworkError::IdList { .. })
        ));
        assert!(matches!(
            parse_id_list("2048"),
            Err(ArtworkError::IdOutOfRange { id: 2048 })
        ));
        assert!(matches!(
            parse_id_list("1,0-2"),
            Err(ArtworkError::DuplicateId { id: 1 })
        ));
    }

    #[test]
    fn sheet_positions_follow_reading_order() {
        let l = Layout::sheet(&[10, 11, 12], 2, Some(50.0), &style()).unwrap();
        assert_eq!((l.cols, l.rows), (2, 2));
        assert_eq!(l.sheet_size, [5.0 + 30.0 + 50.0 + 5.0, 90.0]);
        // First marker top-left: origin y = qz + pitch.
        assert_eq!(l.marker(10).unwrap().origin, [5.0, 55.0]);
        assert_eq!(l.marker(11).unwrap().origin, [55.0, 55.0]);
        assert_eq!(l.marker(12).unwrap().origin, [5.0, 5.0]);
        assert_eq!(l.marker_center(12).unwrap(), [20.0, 20.0, 0.0]);
        let c = l.marker_corners(11).unwrap();
        assert_eq!(
            c,
            [
                [55.0, 55.0, 0.0],
                [85.0, 55.0, 0.0],
                [85.0, 85.0, 0.0],
                [55.0, 85.0, 0.0]
            ]
        );
        assert!(matches!(
            l.marker_corners(3),
            Err(ArtworkError::UnknownMarker { id: 3 })
        ));
        l.validate().unwrap();
    }

    #[test]
    fn rejects_bad_sheets() {
        let s = style();
        assert!(Layout::sheet(&[], 1, None, &s).is_err());
        assert!(Layout::sheet(&[1], 0, None, &s).is_err());
        assert!(Layout::sheet(&[1, 1], 2, None, &s).is_err());
        assert!(Layout::sheet(&[1, 2], 2, Some(34.0), &s).is_err()); // < 30 + 5
        assert!(Layout::sheet(&[1, 2], 2, Some(35.0), &s).is_ok());
        assert!(Layout::sheet(&[2048], 1, None, &s).is_err());
        let bad = MarkerStyle {
            cell_size: -1.0,
            ..s
        };
        assert!(Layout::single(1, &bad).is_err());
    }

    #[test]
    fn json_round_trip_and_validation() {
        let l = Layout::sheet(&[3, 4, 5, 6], 3, None, &style()).unwrap();
        let json = l.to_json_string().unwrap();
        assert!(json.contains("\"unit\": \"um\""));
        assert!(json.contains("\"polarity\": \"bright\""));
        assert_eq!(Layout::from_json_str(&json).unwrap(), l);

        let mut broken = l.clone();
        broken.markers[1].origin = broken.markers[0].origin;
        broken.markers[1].center = broken.markers[0].center;
        assert!(matches!(
            broken.validate(),
            Err(ArtworkError::InvalidLayout(_))
        ));
        let mut broken = l.clone();
        broken.marker_size = 31.0;
        assert!(broken.validate().is_err());
        assert!(matches!(
            Layout::from_json_str("{"),
            Err(ArtworkError::Json { .. })
        ));
    }
}
