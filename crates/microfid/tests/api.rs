//! The facade's public API, held still by two checks:
//!
//! 1. `tests/api.txt` lists every public item of the facade (`microfid::…` = where it comes
//!    from), read from `src/lib.rs`; an item added, removed or moved fails
//!    `api_listing_is_current` until the listing is regenerated with
//!    `MICROFID_UPDATE_API=1 cargo test -p microfid --test api` and the change reviewed.
//! 2. `signatures_of_the_entry_points` pins the types of the main entry points: a changed
//!    signature stops this file compiling.

use std::path::Path;

/// The public items of `src/lib.rs`, one `facade path = source path` line each, sorted.
fn listing(source: &str) -> Vec<String> {
    // Drop comments (line comments and doc comments; the facade has no block comments).
    let code: String = source
        .lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n");
    let mut items = Vec::new();
    let mut modules: Vec<String> = vec!["microfid".into()];
    let mut depth_of_module: Vec<usize> = Vec::new();
    let mut depth = 0usize;
    let mut rest = code.as_str();
    while let Some(c) = rest.chars().next() {
        if rest.starts_with("pub mod ") {
            let after = &rest["pub mod ".len()..];
            let name: String = after
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            items.push(format!("{}::{name} (module)", modules.join("::")));
            modules.push(name.clone());
            depth_of_module.push(depth + 1);
            rest = &after[name.len()..];
            continue;
        }
        if rest.starts_with("pub use ") {
            let end = rest.find(';').expect("`pub use` ends with `;`");
            let stmt: String = rest["pub use ".len()..end]
                .chars()
                .filter(|c| !c.is_whitespace())
                .collect();
            let (prefix, names) = match stmt.split_once("::{") {
                Some((p, list)) => (
                    format!("{p}::"),
                    list.trim_end_matches('}')
                        .split(',')
                        .filter(|s| !s.is_empty())
                        .map(str::to_owned)
                        .collect(),
                ),
                None => (String::new(), vec![stmt.clone()]),
            };
            for name in names {
                let last = name.rsplit("::").next().unwrap_or(&name).to_owned();
                items.push(format!("{}::{last} = {prefix}{name}", modules.join("::")));
            }
            rest = &rest[end + 1..];
            continue;
        }
        match c {
            '{' => depth += 1,
            '}' => {
                if depth_of_module.last() == Some(&depth) {
                    depth_of_module.pop();
                    modules.pop();
                }
                depth = depth.saturating_sub(1);
            }
            _ => {}
        }
        rest = &rest[c.len_utf8()..];
    }
    items.sort();
    items
}

#[test]
fn api_listing_is_current() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let source = std::fs::read_to_string(dir.join("src/lib.rs")).unwrap();
    let now = listing(&source).join("\n") + "\n";
    let committed_path = dir.join("tests/api.txt");
    if std::env::var_os("MICROFID_UPDATE_API").is_some() {
        std::fs::write(&committed_path, &now).unwrap();
    }
    let committed = std::fs::read_to_string(&committed_path).unwrap_or_default();
    assert_eq!(
        committed, now,
        "the facade's public items changed: review, then regenerate tests/api.txt with \
         MICROFID_UPDATE_API=1 cargo test -p microfid --test api"
    );
    // The listing reader sees the items (a broken reader would give an empty listing).
    assert!(now.contains("microfid::Detector = microfid_detect::Detector"));
    assert!(now.contains("microfid::track::Tracker = microfid_track::Tracker"));
}

#[test]
fn internals_are_not_reexported() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let source = std::fs::read_to_string(dir.join("src/lib.rs")).unwrap();
    for line in listing(&source) {
        for internal in [
            "microfid_contour",
            "microfid_subpix",
            "microfid_codec",
            "::cells",
            "::codebook",
            "::quad",
            "::markerfit",
            "adaptive",
        ] {
            assert!(!line.contains(internal), "internal item exported: {line}");
        }
    }
}

#[test]
fn signatures_of_the_entry_points() {
    use microfid::{
        DetectError, Detection, Detector, DetectorConfig, FrameError, FrameLoader, GrayImage,
        Region,
    };
    let _: fn(DetectorConfig) -> Result<Detector, DetectError> = Detector::new;
    let _: fn(&mut Detector, &GrayImage) -> Vec<Detection> = Detector::detect;
    let _: fn(&mut Detector, &GrayImage, Region) -> Vec<Detection> = Detector::detect_in_region;
    let _: fn(&'static str) -> Result<GrayImage, FrameError> = microfid::load_frame;
    let _: fn(&[u8], &str) -> Result<GrayImage, FrameError> = microfid::decode_frame;
    let _: fn(u8) -> Result<FrameLoader, FrameError> = FrameLoader::with_bit_depth;
    let _: fn(&mut FrameLoader, &'static str) -> Result<GrayImage, FrameError> = FrameLoader::load;
    let _: fn(
        microfid::track::DisplacementConfig,
    ) -> Result<microfid::track::DisplacementSensor, microfid::track::TrackError> =
        microfid::track::DisplacementSensor::new;
    // The fields users read.
    let d = Detection::new(
        7,
        [nalgebra::Point2::origin(); 4],
        nalgebra::Point2::origin(),
        0,
        1.0,
        microfid::Polarity::Bright,
        nalgebra::Matrix3::identity(),
    );
    let (_id, _c, _m, _r, _q): (
        u16,
        [nalgebra::Point2<f64>; 4],
        nalgebra::Point2<f64>,
        u8,
        f64,
    ) = (d.id, d.corners, d.center, d.rotation, d.confidence);
    // Configs stay exhaustive: the `..Default::default()` pattern compiles.
    let config = DetectorConfig {
        threshold_offset: 12.0,
        ..Default::default()
    };
    assert_eq!(config.threshold_offset, 12.0);
    assert_eq!(d.id, 7);
}

use microfid::nalgebra;

/// The workspace README's "Use from Rust" example is this crate's doctest without its hidden
/// lines (so the example readers see is the one that runs).
#[test]
fn workspace_readme_shows_the_doctest() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let ours = std::fs::read_to_string(dir.join("README.md")).unwrap();
    let workspace = std::fs::read_to_string(dir.join("../../README.md")).unwrap();
    let start = ours.find("```rust\n").expect("a rust example") + "```rust\n".len();
    let end = start + ours[start..].find("```").expect("closed example");
    let visible: String = ours[start..end]
        .lines()
        .filter(|l| !l.starts_with("# "))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(visible.contains("detector.detect(&frame)"));
    assert!(
        workspace.contains(&visible),
        "README.md's \"Use from Rust\" example differs from crates/microfid/README.md's:\n{visible}"
    );
}
