//! Every writer's output read back and checked against the layout and the codec.
#![allow(clippy::unwrap_used)] // Tests may unwrap (HELPERS.md); helpers here are test-only.

use std::path::PathBuf;

use microfid_artwork::{
    Layout, MarkerStyle, Polarity, Unit, annotate, gds, geometry::BrightMap, raster, svg,
};
use microfid_codec::{DecodeOptions, Rotation, decode, encode};

fn style(polarity: Polarity, quiet_zone_cells: u32) -> MarkerStyle {
    MarkerStyle {
        cell_size: 5.0,
        unit: Unit::Micrometre,
        quiet_zone_cells,
        polarity,
    }
}

fn sheets() -> Vec<Layout> {
    let ids: Vec<u16> = vec![0, 1, 2, 20, 2047, 1365, 682, 77, 1024, 3, 999];
    let mut v = Vec::new();
    for p in [Polarity::Bright, Polarity::Dark] {
        v.push(Layout::sheet(&ids, 4, Some(47.5), &style(p, 2)).unwrap());
        // Abutting markers (no quiet zone, pitch = side).
        v.push(Layout::sheet(&ids[..6], 3, Some(30.0), &style(p, 0)).unwrap());
        v.push(Layout::single(20, &style(p, 1)).unwrap());
    }
    v
}

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("microfid-artwork-tests");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Brightness at a point of the sheet, straight from the codec (independent of `BrightMap`).
fn expected_bright(l: &Layout, x: f64, y: f64) -> bool {
    for m in &l.markers {
        let (u, v) = (
            (x - m.origin[0]) / l.cell_size,
            (y - m.origin[1]) / l.cell_size,
        );
        if (0.0..6.0).contains(&u) && (0.0..6.0).contains(&v) {
            let g = encode(m.id).unwrap();
            return l.polarity.is_bright(g.get(u as usize, v as usize));
        }
    }
    l.polarity == Polarity::Dark
}

/// Expected bright area, counted cell by cell from the codec.
fn expected_area(l: &Layout) -> f64 {
    let c2 = l.cell_size * l.cell_size;
    let mut marker_bright = 0.0;
    for m in &l.markers {
        let g = encode(m.id).unwrap();
        let s = g.bits().count_ones() as f64;
        marker_bright += match l.polarity {
            Polarity::Bright => s,
            Polarity::Dark => 36.0 - s,
        } * c2;
    }
    match l.polarity {
        Polarity::Bright => marker_bright,
        Polarity::Dark => {
            let ground = l.sheet_size[0] * l.sheet_size[1]
                - l.markers.len() as f64 * l.marker_size * l.marker_size;
            ground + marker_bright
        }
    }
}

/// Test points: the centre of every marker cell and points of the quiet zone / sheet.
fn probe_points(l: &Layout) -> Vec<[f64; 2]> {
    let c = l.cell_size;
    let mut pts = Vec::new();
    for m in &l.markers {
        for j in 0..6 {
            for i in 0..6 {
                pts.push([
                    m.origin[0] + (i as f64 + 0.5) * c,
                    m.origin[1] + (j as f64 + 0.5) * c,
                ]);
            }
        }
    }
    let [w, h] = l.sheet_size;
    for k in 0..40 {
        let t = (k as f64 + 0.37) / 40.0;
        pts.push([t * w, 0.013 * h]);
        pts.push([0.011 * w, t * h]);
        pts.push([t * w, (1.0 - 0.017) * h]);
    }
    pts
}

/// Crossing-number point-in-polygon test.
fn inside(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut c = false;
    let n = poly.len();
    for k in 0..n {
        let (a, b) = (poly[k], poly[(k + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                c = !c;
            }
        }
    }
    c
}

fn signed_area(poly: &[[f64; 2]]) -> f64 {
    microfid_artwork::geometry::signed_area(poly)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn png_decodes_back_to_its_ids() {
    for l in sheets() {
        for cell_px in [3u32, 4] {
            let r = raster::render(&l, cell_px).unwrap();
            let img = &r.image;
            assert_eq!(
                img.width(),
                (l.sheet_size[0] / l.cell_size * cell_px as f64).round() as u32
            );
            for (m, tl) in l.markers.iter().zip(&r.marker_top_left) {
                let mut cells = [[false; 6]; 6];
                for (row, line) in cells.iter_mut().enumerate() {
                    for (col, c) in line.iter_mut().enumerate() {
                        let x = tl[0] + col as u32 * cell_px + cell_px / 2;
                        let y = tl[1] + row as u32 * cell_px + cell_px / 2;
                        *c = img.get_pixel(x, y).0[0] > 127;
                    }
                }
                let d = decode(&cells, &DecodeOptions::default()).unwrap();
                assert_eq!(
                    (d.id, d.rotation, d.polarity),
                    (m.id, Rotation::R0, l.polarity)
                );
                // The image pixel of the marker's origin corner is where the layout puts it.
                let scale = cell_px as f64 / l.cell_size;
                assert!((tl[0] as f64 - m.origin[0] * scale).abs() <= 0.5);
                let bottom = img.height() as f64 - (tl[1] + 6 * cell_px) as f64;
                assert!((bottom - m.origin[1] * scale).abs() <= 0.5);
            }
            // Quiet zone / ground pixels have the ground colour.
            if l.quiet_zone_cells > 0 {
                let ground = img.get_pixel(0, 0).0[0] > 127;
                assert_eq!(ground, l.polarity == Polarity::Dark);
            }
        }
    }
}

#[test]
fn png_file_is_written() {
    let l = Layout::sheet(&[5, 6], 2, None, &style(Polarity::Bright, 1)).unwrap();
    let p = tmp("two.png");
    raster::write_png(&l, 5, &p).unwrap();
    let img = image::open(&p).unwrap().to_luma8();
    // 2 quiet zones + 30 um + 40 um pitch = 80 um = 16 cells wide, 8 cells high.
    assert_eq!(img.dimensions(), (80, 40));
}

/// A minimal reader for the SVG this crate writes: viewBox, width, the flip transform and the
/// `d` of every `<path>` (M/L/Z commands).
struct ParsedSvg {
    width_attr: String,
    view_box: [f64; 4],
    flip_h: f64,
    paths: Vec<Vec<Vec<[f64; 2]>>>,
}

fn attr<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let start = tag.find(&key)? + key.len();
    let end = tag[start..].find('"')? + start;
    Some(&tag[start..end])
}

fn parse_svg(s: &str) -> ParsedSvg {
    let svg_tag = &s[s.find("<svg").unwrap()..];
    let svg_tag = &svg_tag[..svg_tag.find('>').unwrap()];
    let vb: Vec<f64> = attr(svg_tag, "viewBox")
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    let g = &s[s.find("<g ").unwrap()..];
    let m = attr(g, "transform").unwrap();
    let nums: Vec<f64> = m
        .trim_start_matches("matrix(")
        .trim_end_matches(')')
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(&nums[..5], &[1.0, 0.0, 0.0, -1.0, 0.0]);
    let mut paths = Vec::new();
    let mut rest = s;
    while let Some(k) = rest.find("<path ") {
        let tag = &rest[k..];
        let tag_end = tag.find("/>").unwrap();
        let d = attr(&tag[..tag_end], "d").unwrap();
        let mut loops = Vec::new();
        let mut cur: Vec<[f64; 2]> = Vec::new();
        for tok in d.split_whitespace() {
            if tok == "Z" {
                loops.push(std::mem::take(&mut cur));
                continue;
            }
            let (cmd, xy) = tok.split_at(1);
            assert!(cmd == "M" || cmd == "L", "unexpected command {tok}");
            if cmd == "M" {
                assert!(cur.is_empty());
            }
            let (x, y) = xy.split_once(',').unwrap();
            cur.push([x.parse().unwrap(), y.parse().unwrap()]);
        }
        assert!(cur.is_empty(), "unclosed loop");
        paths.push(loops);
        rest = &tag[tag_end..];
    }
    ParsedSvg {
        width_attr: attr(svg_tag, "width").unwrap().to_string(),
        view_box: [vb[0], vb[1], vb[2], vb[3]],
        flip_h: nums[5],
        paths,
    }
}

/// All vertex coordinates lie on cell edges of some marker or on the sheet edges.
fn on_grid(l: &Layout, v: f64, axis: usize) -> bool {
    close(v, 0.0)
        || close(v, l.sheet_size[axis])
        || l.markers
            .iter()
            .any(|m| (0..=6).any(|k| close(v, m.origin[axis] + k as f64 * l.cell_size)))
}

#[test]
fn svg_parses_back_to_the_layout_geometry() {
    for l in sheets() {
        let text = svg::svg_string(&l).unwrap();
        let p = parse_svg(&text);
        assert_eq!(p.view_box, [0.0, 0.0, l.sheet_size[0], l.sheet_size[1]]);
        assert_eq!(p.flip_h, l.sheet_size[1]);
        assert!(close(
            p.width_attr.trim_end_matches("mm").parse::<f64>().unwrap(),
            l.sheet_size[0] * 1e-3
        ));
        // Area: sum of signed loop areas (outer CCW, holes CW) equals the bright area.
        let area: f64 = p.paths.iter().flatten().map(|lp| signed_area(lp)).sum();
        assert!(
            close(area, expected_area(&l)),
            "{area} vs {}",
            expected_area(&l)
        );
        for region in &p.paths {
            for lp in region {
                for v in lp {
                    assert!(on_grid(&l, v[0], 0) && on_grid(&l, v[1], 1), "{v:?}");
                }
                // Rectilinear, no collinear or repeated vertices.
                let n = lp.len();
                for k in 0..n {
                    let (a, b, c) = (lp[k], lp[(k + 1) % n], lp[(k + 2) % n]);
                    let ab_h = a[1] == b[1] && a[0] != b[0];
                    let ab_v = a[0] == b[0] && a[1] != b[1];
                    let bc_h = b[1] == c[1] && b[0] != c[0];
                    assert!(ab_h || ab_v);
                    assert_eq!(ab_h, !bc_h, "collinear vertices");
                }
            }
        }
        // Even-odd membership of every probe point matches the codec.
        for pt in probe_points(&l) {
            let count = p.paths.iter().flatten().filter(|lp| inside(lp, pt)).count();
            assert_eq!(count % 2 == 1, expected_bright(&l, pt[0], pt[1]), "{pt:?}");
        }
        // Bright polarity: the bright regions lie within the marker squares.
        if l.polarity == Polarity::Bright && l.quiet_zone_cells > 0 {
            assert!(p.paths.len() >= l.markers.len());
            for region in &p.paths {
                let xs: Vec<f64> = region.iter().flatten().map(|v| v[0]).collect();
                let ys: Vec<f64> = region.iter().flatten().map(|v| v[1]).collect();
                let (x0, y0) = (
                    xs.iter().cloned().fold(f64::INFINITY, f64::min),
                    ys.iter().cloned().fold(f64::INFINITY, f64::min),
                );
                let m = l
                    .markers
                    .iter()
                    .find(|m| {
                        x0 >= m.origin[0] - 1e-9
                            && y0 >= m.origin[1] - 1e-9
                            && x0 < m.origin[0] + l.marker_size
                            && y0 < m.origin[1] + l.marker_size
                    })
                    .unwrap();
                for v in region.iter().flatten() {
                    assert!(v[0] <= m.origin[0] + l.marker_size + 1e-9);
                    assert!(v[1] <= m.origin[1] + l.marker_size + 1e-9);
                }
            }
        }
    }
}

#[test]
fn gds_parses_back_to_the_layout_geometry() {
    for (k, l) in sheets().into_iter().enumerate() {
        let path = tmp(&format!("sheet{k}.gds"));
        let opts = gds::GdsOptions {
            layer: 7,
            datatype: 3,
            ..Default::default()
        };
        let n = gds::write_gds(&l, &opts, &path).unwrap();
        let b = gds::read_gds_boundaries(&path).unwrap();
        assert_eq!(b.polygons.len(), n);
        assert!(close(b.db_in_user_units, 1e-3) && close(b.db_unit_m, 1e-9));
        let mut area_db2: i128 = 0;
        let mut polys_um = Vec::new();
        for (layer, datatype, xy) in &b.polygons {
            assert_eq!((*layer, *datatype), (7, 3));
            assert!(xy.len() >= 5);
            assert_eq!(xy.first(), xy.last(), "boundary not closed");
            let pts = &xy[..xy.len() - 1];
            let m = pts.len();
            let mut twice: i128 = 0;
            for i in 0..m {
                let (a, bb, c) = (pts[i], pts[(i + 1) % m], pts[(i + 2) % m]);
                assert!(a[0] == bb[0] || a[1] == bb[1], "edge not axis-parallel");
                assert_ne!(a, bb, "repeated vertex");
                let collinear =
                    (a[0] == bb[0] && bb[0] == c[0]) || (a[1] == bb[1] && bb[1] == c[1]);
                assert!(!collinear, "collinear vertices");
                twice += a[0] as i128 * bb[1] as i128 - bb[0] as i128 * a[1] as i128;
            }
            assert!(twice > 0, "boundary is not counter-clockwise");
            // Simple: no vertex visited twice.
            let mut sorted = pts.to_vec();
            sorted.sort();
            sorted.dedup();
            assert_eq!(sorted.len(), m, "boundary touches itself");
            area_db2 += twice / 2;
            polys_um.push(
                pts.iter()
                    .map(|p| [p[0] as f64 * 1e-3, p[1] as f64 * 1e-3])
                    .collect::<Vec<_>>(),
            );
        }
        let expected_db2 = (expected_area(&l) * 1e6).round() as i128;
        assert_eq!(area_db2, expected_db2);
        // Every probe point is covered by exactly one polygon if bright, none if dark: the
        // polygons do not overlap and cover exactly the bright area.
        for pt in probe_points(&l) {
            let count = polys_um.iter().filter(|p| inside(p, pt)).count();
            assert_eq!(
                count,
                usize::from(expected_bright(&l, pt[0], pt[1])),
                "{pt:?}"
            );
        }
    }
}

#[test]
fn polygon_counts_stay_small() {
    // One bright marker: the ring and its attached S cells need cutting because of holes; the
    // count must stay a handful. The ground of a dark sheet is one polygon per marker row + 1.
    let mut worst = 0;
    for id in 0..2048u16 {
        let l = Layout::single(id, &style(Polarity::Bright, 1)).unwrap();
        let n = BrightMap::new(&l).unwrap().simple_polygon_indices().len();
        worst = worst.max(n);
    }
    assert!(worst <= 5, "worst marker needs {worst} polygons");
    let ids: Vec<u16> = (0..12).collect();
    let l = Layout::sheet(&ids, 4, None, &style(Polarity::Dark, 1)).unwrap();
    let map = BrightMap::new(&l).unwrap();
    let polys = map.simple_polygons();
    let ground: Vec<_> = polys
        .iter()
        .filter(|p| p.iter().any(|v| v[0] == 0.0))
        .collect();
    assert_eq!(ground.len(), 3 + 1);
}

#[test]
fn layout_file_round_trip() {
    let l = Layout::sheet(
        &[9, 8, 7],
        2,
        Some(0.05),
        &MarkerStyle {
            cell_size: 0.005,
            unit: Unit::Millimetre,
            quiet_zone_cells: 1,
            polarity: Polarity::Dark,
        },
    )
    .unwrap();
    let p = tmp("LAYOUT.json");
    l.save(&p).unwrap();
    let back = Layout::load(&p).unwrap();
    assert_eq!(back, l);
    assert_eq!(back.marker_corners(7).unwrap()[0], [0.005, 0.005, 0.0]);
    assert!(Layout::load(tmp("missing.json")).is_err());
}

#[test]
fn annotated_picture_names_every_cell() {
    let s = annotate::annotated_svg(20, Polarity::Bright).unwrap();
    for k in 0..11 {
        assert!(s.contains(&format!(">b{k}<")), "b{k}");
    }
    for label in [
        ">A<",
        ">B<",
        ">C<",
        ">D<",
        ">P<",
        ">X<",
        ">Y<",
        "origin (0,0)",
        "marker ID 20 = 2^2 + 2^4",
    ] {
        assert!(s.contains(label), "{label}");
    }
    // bits 2 and 4 are set, the others not.
    assert_eq!(s.matches(">=1<").count(), 2);
    assert_eq!(s.matches(">=0<").count(), 9);
    assert!(annotate::annotated_svg(2048, Polarity::Bright).is_err());
}
