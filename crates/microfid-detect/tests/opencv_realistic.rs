//! The committed OpenCV reference of the realistic frames (`testdata/opencv/realistic/`) was
//! made from the frames the renderer draws today: a handful of them are re-rendered and their
//! pixel checksums compared with what the reference recorded. Needs no OpenCV. When this
//! fails, the renderer (or `Condition::marker`) changed: regenerate the reference as
//! `testdata/opencv/realistic/README.md` says.

use microfid_codec::Polarity as CodecPolarity;
use serde_json::Value;

#[path = "../examples/common/mod.rs"]
mod common;
use common::Condition;

/// The committed reference.
fn reference() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../testdata/opencv/realistic/opencv.json"
    );
    let text = std::fs::read_to_string(path).expect("testdata/opencv/realistic/opencv.json");
    serde_json::from_str(&text).expect("valid JSON")
}

/// FNV-1a (32 bit) of the 8-bit pixels, as the `realistic_frames` example computes it.
fn fnv1a32(pixels: &[u8]) -> u32 {
    pixels.iter().fold(0x811c_9dc5_u32, |h, &b| {
        (h ^ u32::from(b)).wrapping_mul(0x0100_0193)
    })
}

/// The row's condition, from its JSON parameters.
fn condition(row: &Value) -> Condition {
    Condition {
        side_px: row["side_px"].as_f64().expect("side_px"),
        tilt_max: row["tilt_max"].as_f64().expect("tilt_max"),
        polarity: match row["polarity"].as_str().expect("polarity") {
            "bright" => CodecPolarity::Bright,
            _ => CodecPolarity::Dark,
        },
        ..Condition::realistic()
    }
}

#[test]
fn reference_has_the_rows_of_the_example() {
    let doc = reference();
    assert!(
        doc["opencv_version"]
            .as_str()
            .is_some_and(|v| v.starts_with("4.12"))
    );
    let rows = doc["rows"].as_array().expect("rows");
    // 8 sizes × 2 printings tilted, 8 sizes face-on.
    assert_eq!(rows.len(), 24);
    let n = doc["markers_per_row"].as_u64().expect("markers_per_row") as usize;
    for row in rows {
        assert_eq!(row["frames"].as_array().expect("frames").len(), n);
    }
}

#[test]
fn renderer_still_draws_the_reference_frames() {
    let doc = reference();
    let rows = doc["rows"].as_array().expect("rows");
    // A handful of small frames (640 × 480), tilted and face-on, both printings: fast in
    // debug builds.
    let picks = [
        ("tilt_14_bright", 0),
        ("tilt_20_dark", 1),
        ("tilt_48_bright", 2),
        ("tilt_65_dark", 3),
        ("faceon_32_bright", 4),
    ];
    for (name, k) in picks {
        let row = rows
            .iter()
            .find(|r| r["name"] == name)
            .unwrap_or_else(|| panic!("row {name} in the reference"));
        let frame = &row["frames"][k];
        assert_eq!(frame["k"].as_u64(), Some(k as u64));
        let seed = row["seed"].as_u64().expect("seed");
        let rendered = condition(row)
            .marker(seed, k)
            .scene()
            .and_then(|s| s.render())
            .expect("renders");
        let gray = rendered.image.to_gray8();
        assert_eq!(
            Some(format!("{:08x}", fnv1a32(gray.as_raw())).as_str()),
            frame["fnv1a32"].as_str(),
            "{name} frame {k}: the renderer no longer draws the frame the OpenCV reference was \
             made from; regenerate it (testdata/opencv/realistic/README.md)"
        );
        // The reference's corners belong to this marker: OpenCV's cornerSubPix corners (when
        // it found a quad) are within 2 px of the true ones, in the same order.
        if let Some(c) = frame["subpix"].as_array() {
            let truth = rendered.truth.markers[0].corner_points();
            for (i, t) in truth.iter().enumerate() {
                let (x, y) = (
                    c[2 * i].as_f64().expect("x"),
                    c[2 * i + 1].as_f64().expect("y"),
                );
                assert!(
                    (x - t.x).hypot(y - t.y) < 2.0,
                    "{name} frame {k} corner {i}: OpenCV ({x}, {y}) vs truth ({}, {})",
                    t.x,
                    t.y
                );
            }
        }
    }
}
