//! Golden-image regression: `microfid detect --json` on the frames in `testdata/golden/` must
//! give the committed output — the same IDs, and every corner and centre within 1e-3 px.
//!
//! To rewrite the frames and the expected output on purpose (after a deliberate change):
//!
//! ```sh
//! UPDATE_GOLDEN=1 cargo test -p microfid-cli --test golden
//! ```
//!
//! That renders every scene below with the renderer, writes `NAME.png` and the renderer's
//! `NAME.truth.json`, runs the detector and writes `NAME.expected.json`. Review the diff.

use std::path::{Path, PathBuf};
use std::process::Command;

use microfid_codec::Polarity;
use microfid_synth::Scene;
use microfid_synth::presets::{Clutter, ClutterKind, MultiMarker, SingleMarker};
use serde_json::Value;

/// Largest corner or centre movement that is not a regression, in pixels.
const TOLERANCE_PX: f64 = 1e-3;

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../testdata/golden")
}

/// The golden scenes: sizes, tilts, blur, noise, both polarities, many markers, no marker.
fn scenes() -> Vec<(&'static str, Scene)> {
    let single = |id, side_px, tilt_deg, rotation_deg, blur, noise, polarity| {
        SingleMarker {
            id,
            side_px,
            tilt_deg,
            rotation_deg,
            blur,
            noise,
            polarity,
            seed: u64::from(id),
            offset_px: [13.3, -7.7],
            microscope: microfid_synth::presets::Microscope::flat(),
            ..SingleMarker::default()
        }
        .scene()
        .expect("golden scene is valid")
    };
    vec![
        (
            "small-16px",
            single(5, 16.0, 10.0, 20.0, 0.8, 2.0, Polarity::Bright),
        ),
        (
            "nominal-60px",
            single(20, 60.0, 30.0, 75.0, 1.0, 4.0, Polarity::Bright),
        ),
        (
            "large-200px-dark",
            single(1234, 200.0, 20.0, 200.0, 1.5, 3.0, Polarity::Dark),
        ),
        (
            "tilt-60",
            single(777, 70.0, 60.0, 135.0, 1.0, 4.0, Polarity::Bright),
        ),
        (
            "blurry-noisy",
            single(2047, 50.0, 15.0, 300.0, 2.0, 8.0, Polarity::Dark),
        ),
        (
            "many-markers",
            MultiMarker {
                count: 12,
                width: 800,
                height: 600,
                side_px: [20.0, 70.0],
                seed: 11,
                ..MultiMarker::default()
            }
            .scene()
            .expect("golden scene is valid"),
        ),
        (
            "clutter",
            Clutter {
                kind: ClutterKind::Mixed,
                seed: 3,
                ..Clutter::default()
            }
            .scene()
            .expect("golden scene is valid"),
        ),
    ]
}

fn detect_json(images: &[PathBuf]) -> Vec<Value> {
    let out = Command::new(env!("CARGO_BIN_EXE_microfid"))
        .arg("detect")
        .arg("--json")
        .args(images)
        .output()
        .expect("microfid runs");
    assert!(
        out.status.success(),
        "detect failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("utf-8 output")
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is JSON"))
        .collect()
}

fn point(v: &Value) -> [f64; 2] {
    [v[0].as_f64().expect("x"), v[1].as_f64().expect("y")]
}

fn update() {
    let dir = golden_dir();
    std::fs::create_dir_all(&dir).expect("golden dir");
    for (name, scene) in scenes() {
        let rendered = scene.render().expect("golden scene renders");
        rendered
            .image
            .to_gray8()
            .save(dir.join(format!("{name}.png")))
            .expect("write frame");
        let truth = serde_json::to_string_pretty(&rendered.truth).expect("truth serializes");
        std::fs::write(dir.join(format!("{name}.truth.json")), truth + "\n").expect("write truth");
    }
    for (name, _) in scenes() {
        let png = dir.join(format!("{name}.png"));
        let mut line = detect_json(std::slice::from_ref(&png)).remove(0);
        // Paths and timings are not part of the regression.
        line["image"] = Value::String(format!("{name}.png"));
        line.as_object_mut().expect("object").remove("elapsed_ms");
        let text = serde_json::to_string_pretty(&line).expect("serializes");
        std::fs::write(dir.join(format!("{name}.expected.json")), text + "\n")
            .expect("write expected");
    }
}

#[test]
fn detection_matches_the_golden_outputs() {
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        update();
    }
    let dir = golden_dir();
    let names: Vec<&str> = scenes().iter().map(|(n, _)| *n).collect();
    let images: Vec<PathBuf> = names.iter().map(|n| dir.join(format!("{n}.png"))).collect();
    for p in &images {
        assert!(
            p.exists(),
            "missing golden frame {} (run with UPDATE_GOLDEN=1)",
            p.display()
        );
    }
    let lines = detect_json(&images);
    assert_eq!(lines.len(), names.len());
    let mut total_markers = 0;
    for (name, got) in names.iter().zip(&lines) {
        let text = std::fs::read_to_string(dir.join(format!("{name}.expected.json")))
            .expect("expected output");
        let want: Value = serde_json::from_str(&text).expect("expected output is JSON");
        let (gm, wm) = (
            got["markers"].as_array().expect("markers"),
            want["markers"].as_array().expect("markers"),
        );
        let ids = |m: &[Value]| {
            m.iter()
                .map(|x| x["id"].as_u64().expect("id"))
                .collect::<Vec<_>>()
        };
        assert_eq!(ids(gm), ids(wm), "{name}: the IDs changed");
        // The committed expectation itself must agree with the renderer's ground truth (every
        // marker found, no extra, corners within 0.25 px), so a regeneration cannot bless a
        // broken detector.
        let truth: Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(format!("{name}.truth.json"))).expect("truth file"),
        )
        .expect("truth is JSON");
        let tm = truth["markers"].as_array().expect("truth markers");
        let mut truth_ids = ids(tm);
        truth_ids.sort_unstable();
        let mut want_ids = ids(wm);
        want_ids.sort_unstable();
        assert_eq!(
            want_ids, truth_ids,
            "{name}: expected IDs differ from the truth"
        );
        for w in wm {
            let t = tm
                .iter()
                .find(|t| t["id"] == w["id"])
                .expect("ID is in the truth");
            for k in 0..4 {
                let (a, b) = (point(&w["corners"][k]), point(&t["corners"][k]));
                let d = (a[0] - b[0]).hypot(a[1] - b[1]);
                assert!(
                    d < 0.25,
                    "{name}: marker {} corner {k} is {d:.3} px off the truth",
                    w["id"]
                );
            }
        }
        for (g, w) in gm.iter().zip(wm) {
            for k in 0..4 {
                let (a, b) = (point(&g["corners"][k]), point(&w["corners"][k]));
                let d = (a[0] - b[0]).hypot(a[1] - b[1]);
                assert!(
                    d <= TOLERANCE_PX,
                    "{name}: marker {} corner {k} moved {d:.2e} px: {a:?} vs {b:?}",
                    w["id"]
                );
            }
            let (a, b) = (point(&g["center"]), point(&w["center"]));
            assert!(
                (a[0] - b[0]).hypot(a[1] - b[1]) <= TOLERANCE_PX,
                "{name}: marker {} centre moved",
                w["id"]
            );
            assert_eq!(g["rotation"], w["rotation"], "{name}: rotation changed");
        }
        total_markers += wm.len();
    }
    // The set is only meaningful if it holds markers (and the clutter frame none).
    assert!(
        total_markers >= 15,
        "golden set has only {total_markers} markers"
    );
}
