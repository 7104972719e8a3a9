//! `microfid marker` end to end: the binary writes artwork and LAYOUT.json that read back.
#![allow(clippy::unwrap_used)] // Tests may unwrap.

use std::path::PathBuf;
use std::process::Command;

use microfid_artwork::Layout;
use microfid_codec::{DecodeOptions, decode};

fn dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("microfid-cli-marker")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn microfid(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_microfid"))
        .arg("marker")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn png_sheet_writes_layout_and_decodes() {
    let d = dir("png");
    let out = d.join("sheet.png");
    let o = microfid(&[
        "--ids",
        "1,16,0,5-7",
        "--cols",
        "3",
        "--cell",
        "5um",
        "--cell-px",
        "4",
        "--pitch",
        "0.05mm",
        "--output",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["format"], "png");
    assert_eq!(summary["ids"], serde_json::json!([1, 16, 0, 5, 6, 7]));
    assert_eq!(summary["pitch"], 50.0);

    let layout = Layout::load(d.join("LAYOUT.json")).unwrap();
    assert_eq!(layout.unit.symbol(), "um");
    assert_eq!((layout.cols, layout.rows), (3, 2));
    let img = image::open(&out).unwrap().to_luma8();
    // Pixel scale: 4 px per 5 um cell. Sample each marker's cells at their centres.
    let s = 4.0 / 5.0;
    for m in &layout.markers {
        let left = (m.origin[0] * s).round() as u32;
        let top = img.height() - ((m.origin[1] * s).round() as u32) - 24;
        let mut cells = [[false; 6]; 6];
        for (row, line) in cells.iter_mut().enumerate() {
            for (col, c) in line.iter_mut().enumerate() {
                *c = img
                    .get_pixel(left + col as u32 * 4 + 2, top + row as u32 * 4 + 2)
                    .0[0]
                    > 127;
            }
        }
        assert_eq!(decode(&cells, &DecodeOptions::default()).unwrap().id, m.id);
    }
}

#[test]
fn svg_and_gds_single_marker() {
    let d = dir("vec");
    let svg = d.join("m.svg");
    let o = microfid(&[
        "--id",
        "20",
        "--cell",
        "2um",
        "--output",
        svg.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&svg).unwrap();
    // 6 cells + 2 quiet-zone cells of 2 um = 16 um = 0.016 mm.
    assert!(text.contains(r#"width="0.016mm""#), "{text}");
    assert!(
        !d.join("LAYOUT.json").exists(),
        "a single marker writes no layout by default"
    );

    let gds = d.join("m.gds");
    let lay = d.join("one.json");
    let o = microfid(&[
        "--id",
        "20",
        "--output",
        gds.to_str().unwrap(),
        "--layer",
        "5",
        "--datatype",
        "2",
        "--polarity",
        "dark",
        "--layout",
        lay.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let b = microfid_artwork::gds::read_gds_boundaries(&gds).unwrap();
    assert!(!b.polygons.is_empty());
    assert!(b.polygons.iter().all(|(l, t, _)| (*l, *t) == (5, 2)));
    let layout = Layout::load(&lay).unwrap();
    assert_eq!(layout.marker(20).unwrap().origin, [5.0, 5.0]);
}

#[test]
fn bad_requests_fail_clearly() {
    let d = dir("bad");
    let o = microfid(&["--id", "3", "--output", d.join("m.pdf").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown output format `.pdf`"));
    let o = microfid(&[
        "--id",
        "2048",
        "--output",
        d.join("m.png").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let o = microfid(&[
        "--ids",
        "1,1",
        "--output",
        d.join("m.png").to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("more than once"));
    let o = microfid(&[
        "--id",
        "3",
        "--cell",
        "5",
        "--output",
        d.join("m.svg").to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("needs a unit"));
}

#[test]
fn annotate_writes_the_doc_picture() {
    let d = dir("ann");
    let p = d.join("cells.svg");
    let o = microfid(&["--id", "20", "--annotate", "--output", p.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.contains(">b10<") && text.contains(">P<"));
    let o = microfid(&[
        "--ids",
        "1-2",
        "--annotate",
        "--output",
        p.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
}
