//! An annotated picture of one marker for documentation: cell indices, bit numbers, corners A–D,
//! the parity cell, the origin, the X and Y axes and the corner order.

use std::fmt::Write as _;

use microfid_codec::{
    BIT_CELLS, CORNER_A, CORNER_B, CORNER_C, CORNER_D, GRID_SIZE, Grid, PARITY_CELL, Polarity,
    encode, is_border,
};

use crate::ArtworkError;

/// Drawing units per cell.
const S: f64 = 60.0;
/// Left and right margins.
const ML: f64 = 110.0;
/// Top margin.
const MT: f64 = 120.0;
/// Bottom margin.
const MB: f64 = 120.0;

/// SVG position of the marker point `(x, y)` in cell units (marker frame, Y up).
fn at(x: f64, y: f64) -> (f64, f64) {
    (ML + x * S, MT + (6.0 - y) * S)
}

/// An SVG picture of marker `id` with every cell annotated (not to physical scale: 60 drawing
/// units per cell). S cells are drawn in the border's colour (gold for [`Polarity::Bright`],
/// black for [`Polarity::Dark`]), D cells in the other.
///
/// # Errors
///
/// [`ArtworkError::IdOutOfRange`] for an ID above 2047.
pub fn annotated_svg(id: u16, polarity: Polarity) -> Result<String, ArtworkError> {
    let grid = encode(id).map_err(|_| ArtworkError::IdOutOfRange { id: id.into() })?;
    let (w, h) = (2.0 * ML + 6.0 * S, MT + 6.0 * S + MB);
    let mut o = String::new();
    let _ = writeln!(o, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        o,
        r#"<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans, Arial, sans-serif">"#
    );
    let _ = writeln!(o, r##"  <rect width="{w}" height="{h}" fill="#ffffff"/>"##);
    title_lines(&mut o, id, w);
    cells(&mut o, &grid, polarity);
    cell_indices(&mut o);
    axes(&mut o);
    corners_and_legend(&mut o, polarity, w, h);
    let _ = writeln!(o, "</svg>");
    Ok(o)
}

/// The ID as a sum of powers of two, and what the labels mean.
fn title_lines(o: &mut String, id: u16, w: f64) {
    let ones: Vec<String> = (0..11)
        .filter(|k| id >> k & 1 == 1)
        .map(|k| format!("2^{k}"))
        .collect();
    let sum = if ones.is_empty() {
        "0".to_string()
    } else {
        ones.join(" + ")
    };
    let _ = writeln!(
        o,
        r#"  <text x="{}" y="30" font-size="20" text-anchor="middle">marker ID {id} = {sum}</text>"#,
        w / 2.0
    );
    let _ = writeln!(
        o,
        r#"  <text x="{}" y="54" font-size="13" text-anchor="middle">cells (i, j) in the marker frame, seen face-on; bk = bit k (1 when S), P = parity</text>"#,
        w / 2.0
    );
}

/// Every cell in its colour, the inner ones labelled (corners A–D, bits, parity).
fn cells(o: &mut String, grid: &Grid, polarity: Polarity) {
    let (bright, dark) = ("#e8c34a", "#2b2b2b");
    let (s_fill, d_fill) = match polarity {
        Polarity::Bright => (bright, dark),
        Polarity::Dark => (dark, "#f4f4f4"),
    };
    let text_on = |s: bool| {
        let fill = if s { s_fill } else { d_fill };
        if fill == dark { "#ffffff" } else { "#000000" }
    };
    for j in 0..GRID_SIZE {
        for i in 0..GRID_SIZE {
            let s = grid.get(i, j);
            let (x, y) = at(i as f64, j as f64 + 1.0);
            let _ = writeln!(
                o,
                r##"  <rect x="{x}" y="{y}" width="{S}" height="{S}" fill="{}" stroke="#888888" stroke-width="1"/>"##,
                if s { s_fill } else { d_fill }
            );
            let label: Option<(String, String)> = if is_border(i, j) {
                None
            } else if (i, j) == CORNER_A {
                Some(("A".into(), "S".into()))
            } else if (i, j) == CORNER_B {
                Some(("B".into(), "D".into()))
            } else if (i, j) == CORNER_C {
                Some(("C".into(), "D".into()))
            } else if (i, j) == CORNER_D {
                Some(("D".into(), "D".into()))
            } else if (i, j) == PARITY_CELL {
                Some(("P".into(), if s { "S".into() } else { "D".into() }))
            } else {
                BIT_CELLS
                    .iter()
                    .position(|&c| c == (i, j))
                    .map(|k| (format!("b{k}"), format!("={}", u8::from(s))))
            };
            let (cx, cy) = at(i as f64 + 0.5, j as f64 + 0.5);
            if let Some((big, small)) = label {
                let _ = writeln!(
                    o,
                    r#"  <text x="{cx}" y="{}" font-size="20" font-weight="bold" text-anchor="middle" fill="{t}">{big}</text>"#,
                    cy + 2.0,
                    t = text_on(s)
                );
                let _ = writeln!(
                    o,
                    r#"  <text x="{cx}" y="{}" font-size="12" text-anchor="middle" fill="{t}">{small}</text>"#,
                    cy + 20.0,
                    t = text_on(s)
                );
            }
        }
    }
}

/// The column and row indices along the top and left.
fn cell_indices(o: &mut String) {
    for k in 0..GRID_SIZE {
        let (x, y) = at(k as f64 + 0.5, 0.0);
        let _ = writeln!(
            o,
            r#"  <text x="{x}" y="{}" font-size="13" text-anchor="middle">i={k}</text>"#,
            y + 18.0
        );
        let (x, y) = at(0.0, k as f64 + 0.5);
        let _ = writeln!(
            o,
            r#"  <text x="{}" y="{}" font-size="13" text-anchor="end">j={k}</text>"#,
            x - 8.0,
            y + 5.0
        );
    }
}

/// Axes from the origin: X green, Y red (as in the paper's Fig. 2), drawn along the edges.
fn axes(o: &mut String) {
    let (ox, oy) = at(0.0, 0.0);
    let (xe, _) = at(6.9, 0.0);
    let (_, ye) = at(0.0, 6.65);
    let _ = writeln!(
        o,
        r##"  <line x1="{ox}" y1="{oy}" x2="{xe}" y2="{oy}" stroke="#1a9a1a" stroke-width="4"/>
  <polygon points="{},{} {},{} {},{}" fill="#1a9a1a"/>
  <text x="{}" y="{}" font-size="18" font-weight="bold" fill="#1a9a1a">X</text>"##,
        xe + 12.0,
        oy,
        xe,
        oy - 7.0,
        xe,
        oy + 7.0,
        xe + 16.0,
        oy + 6.0
    );
    let _ = writeln!(
        o,
        r##"  <line x1="{ox}" y1="{oy}" x2="{ox}" y2="{ye}" stroke="#c01818" stroke-width="4"/>
  <polygon points="{},{} {},{} {},{}" fill="#c01818"/>
  <text x="{}" y="{}" font-size="18" font-weight="bold" fill="#c01818">Y</text>"##,
        ox,
        ye - 12.0,
        ox - 7.0,
        ye,
        ox + 7.0,
        ye,
        ox + 10.0,
        ye - 2.0
    );
    let _ = writeln!(
        o,
        r##"  <circle cx="{ox}" cy="{oy}" r="6" fill="#1f4fd0"/>"##
    );
}

/// The corners' order and the colour legend.
fn corners_and_legend(o: &mut String, polarity: Polarity, w: f64, h: f64) {
    let corners = [
        (0.0, 0.0, "0: origin (0,0)"),
        (6.0, 0.0, "1: (6,0)"),
        (6.0, 6.0, "2: (6,6)"),
        (0.0, 6.0, "3: (0,6)"),
    ];
    for (n, &(x, y, label)) in corners.iter().enumerate() {
        let (px, py) = at(x, y);
        let (dx, dy, anchor) = match n {
            0 => (-6.0, 40.0, "start"),
            1 => (0.0, 40.0, "middle"),
            2 => (8.0, -10.0, "start"),
            _ => (-8.0, -10.0, "end"),
        };
        let _ = writeln!(
            o,
            r##"  <text x="{}" y="{}" font-size="13" fill="#1f4fd0" text-anchor="{anchor}">{label}</text>"##,
            px + dx,
            py + dy
        );
    }
    let _ = writeln!(
        o,
        r#"  <text x="{}" y="{}" font-size="13" text-anchor="middle">corners 0, 1, 2, 3: counter-clockwise seen face-on; Z = X × Y points out of the page</text>"#,
        w / 2.0,
        h - 40.0
    );
    let polarity_text = match polarity {
        Polarity::Bright => "here a bright border on a dark ground",
        Polarity::Dark => "here a dark border on a bright ground",
    };
    let _ = writeln!(
        o,
        r#"  <text x="{}" y="{}" font-size="13" text-anchor="middle">S = border colour ({polarity_text}); an even number of D cells</text>"#,
        w / 2.0,
        h - 20.0
    );
}
