//! Writes the frames of the `detect` criterion bench (`benches/benches/detect.rs`) as PNG, with a
//! JSON manifest, so that other tools (the OpenCV timing script
//! `tools/opencv_ref/pipeline_timing.py`) can run on exactly the same pixels.
//!
//! ```sh
//! cargo run --release -j 1 -p microfid-benches --example bench_frames -- out/bench-frames
//! ```
//!
//! The frames are the bench's `MultiMarker` presets (640 × 480 with 1 marker, 1600 × 1200 with
//! 1, 5 and 12, 2592 × 1944 with 5; seed 5, everything else the preset's default), rendered and
//! quantised the same way. `manifest.json` lists, per frame, the bench's name (`640x480/1`), the
//! PNG file, the size, the marker count, the ground truth (ID, rotation, outer corners in the
//! spec's order) and the IDs microfid's default detector finds (single-threaded), as a check
//! for the other side.

use std::error::Error;
use std::fmt::Write as _;
use std::path::PathBuf;

use microfid_benches::{DETECT_FRAMES, DETECT_SEED, detect_frame, detect_preset};
use microfid_detect::{Detector, DetectorConfig};

/// A JSON string literal (the names here are plain ASCII, but escape anyway).
fn json_str(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if u32::from(c) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", u32::from(c));
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// A comma-separated list.
fn join<T, F: Fn(&T) -> String>(items: &[T], f: F) -> String {
    items.iter().map(f).collect::<Vec<_>>().join(", ")
}

fn main() -> Result<(), Box<dyn Error>> {
    let dir = std::env::args_os()
        .nth(1)
        .map(PathBuf::from)
        .ok_or("usage: bench_frames OUT_DIR")?;
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let preset = detect_preset(0, 0, 0);
    let mut detector = Detector::new(DetectorConfig {
        parallel: false,
        ..DetectorConfig::default()
    })?;

    let mut entries = Vec::new();
    for (name, width, height, count) in DETECT_FRAMES {
        let (img, truth) = detect_frame(width, height, count)?;
        let file = format!("{}.png", name.replace('/', "_"));
        let path = dir.join(&file);
        img.save(&path)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        let found: Vec<u16> = detector.detect(&img).iter().map(|d| d.id).collect();
        let markers = join(&truth.markers, |m| {
            format!(
                "{{\"id\": {}, \"rotation\": {}, \"in_image\": {}, \"corners\": [{}]}}",
                m.id,
                m.rotation,
                m.in_image,
                join(&m.corners, |c| format!("[{:.3}, {:.3}]", c[0], c[1]))
            )
        });
        entries.push(format!(
            "    {{\"name\": {}, \"file\": {}, \"width\": {width}, \"height\": {height}, \
             \"markers\": {count},\n     \"truth\": [{markers}],\n     \
             \"microfid_ids\": [{}]}}",
            json_str(name),
            json_str(&file),
            join(&found, u16::to_string),
        ));
        println!(
            "{name:>13}: {} ({width} x {height}, {count} markers; microfid finds {})",
            path.display(),
            found.len()
        );
    }
    let manifest = format!(
        "{{\n  \"bench\": \"benches/benches/detect.rs\",\n  \
         \"preset\": {{\"kind\": \"MultiMarker\", \"seed\": {DETECT_SEED}, \"side_px\": [{}, {}], \
         \"blur\": {}, \"noise\": {}, \"textured\": {}, \"tilt_deg\": {}}},\n  \
         \"frames\": [\n{}\n  ]\n}}\n",
        preset.side_px[0],
        preset.side_px[1],
        preset.blur,
        preset.noise,
        preset.textured,
        preset.tilt_deg,
        entries.join(",\n"),
    );
    let path = dir.join("manifest.json");
    std::fs::write(&path, manifest).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    println!("manifest: {}", path.display());
    Ok(())
}
