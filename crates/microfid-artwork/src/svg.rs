//! SVG output: exact geometry in physical units.
//!
//! The document's `viewBox` is the sheet in layout units and its `width`/`height` carry the
//! physical size (in `mm`, or `in` for inch layouts, since SVG has no `um` unit), so it prints and
//! imports at scale. Coordinates are written exactly as in the layout, in the sheet frame (Y up):
//! a `transform="matrix(1 0 0 -1 0 H)"` group flips them to SVG's Y-down screen, so no
//! coordinate is rounded by the flip. The picture shows the artwork as seen: a dark `<rect
//! id="ground">` and one white `<path class="bright">` per connected bright region (all its
//! boundary loops, `fill-rule="evenodd"`). The paths are the metal of a mask.

use std::fmt::Write as _;
use std::path::Path;

use crate::geometry::{BrightMap, Outline};
use crate::{ArtworkError, Layout, Unit};

/// The physical length `v` (layout units) as an SVG length attribute value (`mm` or `in`).
pub(crate) fn svg_length(v: f64, unit: Unit) -> String {
    match unit {
        Unit::Inch => format!("{v}in"),
        u => format!("{}mm", v * u.metres() * 1e3),
    }
}

/// Appends the outline loops as SVG path data (`M x,y L … Z`).
pub(crate) fn path_data(loops: &[Outline]) -> String {
    let mut d = String::new();
    for l in loops {
        for (k, p) in l.iter().enumerate() {
            let cmd = if k == 0 { 'M' } else { 'L' };
            let _ = write!(d, "{cmd}{},{} ", p[0], p[1]);
        }
        d.push_str("Z ");
    }
    d.truncate(d.trim_end().len());
    d
}

/// The SVG document of `layout`.
///
/// # Errors
///
/// Layout errors from [`Layout::validate`].
pub fn svg_string(layout: &Layout) -> Result<String, ArtworkError> {
    let map = BrightMap::new(layout)?;
    let [w, h] = layout.sheet_size;
    let u = layout.unit;
    let mut s = String::new();
    let _ = writeln!(s, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{}" height="{}" viewBox="0 0 {w} {h}">"#,
        svg_length(w, u),
        svg_length(h, u)
    );
    let ids: Vec<String> = layout.markers.iter().map(|m| m.id.to_string()).collect();
    let _ = writeln!(
        s,
        "  <title>microfid markers {}</title>\n  <desc>cell {}{u}, quiet zone {} cells, {} polarity; viewBox in {u}, sheet frame Y up</desc>",
        ids.join(","),
        layout.cell_size,
        layout.quiet_zone_cells,
        match layout.polarity {
            microfid_codec::Polarity::Bright => "bright",
            microfid_codec::Polarity::Dark => "dark",
        },
        u = u.symbol(),
    );
    let _ = writeln!(
        s,
        r##"  <rect id="ground" x="0" y="0" width="{w}" height="{h}" fill="#000000"/>"##
    );
    let _ = writeln!(s, r#"  <g transform="matrix(1 0 0 -1 0 {h})">"#);
    for region in map.outlines() {
        let _ = writeln!(
            s,
            r##"    <path class="bright" fill="#ffffff" fill-rule="evenodd" d="{}"/>"##,
            path_data(&region)
        );
    }
    let _ = writeln!(s, "  </g>\n</svg>");
    Ok(s)
}

/// Writes the SVG document of `layout` to `path`.
///
/// # Errors
///
/// As [`svg_string`], and [`ArtworkError::Io`].
pub fn write_svg(layout: &Layout, path: impl AsRef<Path>) -> Result<(), ArtworkError> {
    let s = svg_string(layout)?;
    let path = path.as_ref();
    std::fs::write(path, s).map_err(|source| ArtworkError::Io {
        path: path.to_path_buf(),
        source,
    })
}
