//! `microfid synth` end to end: presets and scene files write PNGs and ground truth.

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use std::path::PathBuf;
use std::process::Command;

fn microfid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_microfid"))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("microfid-synth-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn marker_preset_writes_png_and_truth() {
    let dir = temp_dir("marker");
    let out = dir.join("m20.png");
    let status = microfid()
        .args([
            "synth",
            "--preset",
            "marker",
            "--id",
            "20",
            "--side-px",
            "40",
            "--tilt",
            "30",
            "--rotation",
            "95",
        ])
        .arg("--output")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let img = image::open(&out).unwrap().to_luma8();
    assert_eq!(img.dimensions(), (640, 480));
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("m20.json")).unwrap()).unwrap();
    let m = &truth["markers"][0];
    assert_eq!(m["id"], 20);
    assert_eq!(m["rotation"], 1);
    assert_eq!(m["corners"].as_array().unwrap().len(), 4);
    assert_eq!(truth["image"], "m20.png");
}

#[test]
fn nanopositioner_sequence_writes_frames_and_jsonl() {
    let dir = temp_dir("nano");
    let output = microfid()
        .args([
            "synth",
            "--preset",
            "nanopositioner",
            "--frames",
            "2",
            "--waveform",
            "square",
            "--amplitude",
            "17.731um",
        ])
        .args([
            "--noise",
            "3",
            "--blur",
            "1",
            "--period",
            "2",
            "--json",
            "--output-dir",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    for f in ["frame0000.png", "frame0001.png", "truth.jsonl"] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let text = std::fs::read_to_string(dir.join("truth.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["displacement"], 0.0);
    assert_eq!(lines[1]["displacement"], 17.731);
    assert_eq!(lines[1]["markers"].as_array().unwrap().len(), 3);
    assert_eq!(String::from_utf8_lossy(&output.stdout).lines().count(), 2);
}

#[test]
fn scene_file_renders_and_bad_input_fails() {
    let dir = temp_dir("scene");
    let scene =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../testdata/synth/marker-tilted.json");
    let status = microfid()
        .args(["synth", "--scene"])
        .arg(&scene)
        .arg("--output-dir")
        .arg(&dir)
        .status()
        .unwrap();
    assert!(status.success());
    assert!(dir.join("frame0000.png").exists());
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"camera\": 3}").unwrap();
    let status = microfid()
        .args(["synth", "--scene"])
        .arg(&bad)
        .arg("--output-dir")
        .arg(&dir)
        .status()
        .unwrap();
    assert!(!status.success());
}
