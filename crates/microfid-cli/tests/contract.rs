//! The command line against `../shared/cli-contract.md`: every JSON field the contract names
//! for a command must appear in that command's `--json` output, with the contract's type.
//!
//! The fields are read from the contract itself (every `"name":` in a command's section), so a
//! field added to the contract is checked without editing this test. Each command runs end to
//! end on rendered frames chosen to produce every optional field (poses with an alternative, an
//! unreadable image, a frame with a marker missing, an unusable calibration view).
// Test helpers panic on failure: that is how a test fails.
#![allow(clippy::unwrap_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_microfid");

/// The contract's sections: command name (`detect`, …) → the field names its JSON examples
/// and prose give as `"name":`.
fn contract_fields() -> BTreeMap<String, BTreeSet<String>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/cli-contract.md");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (the contract lives in ../shared beside the repository)",
            path.display()
        )
    });
    let mut sections = BTreeMap::new();
    let mut current: Option<String> = None;
    for line in text.lines() {
        if let Some(head) = line.strip_prefix("## `microfid ") {
            let name = head.split([' ', '`']).next().unwrap().to_owned();
            current = Some(name);
            continue;
        }
        let Some(cmd) = &current else { continue };
        let fields: &mut BTreeSet<String> = sections.entry(cmd.clone()).or_default();
        let mut rest = line;
        while let Some(start) = rest.find('"') {
            let after = &rest[start + 1..];
            let Some(end) = after.find('"') else { break };
            let (name, tail) = (&after[..end], &after[end + 1..]);
            let is_key = tail.trim_start().starts_with(':');
            let is_name = !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
            if is_key && is_name {
                fields.insert(name.to_owned());
            }
            rest = tail;
        }
    }
    sections
}

/// Every object key anywhere in `v` as a dotted path through objects (arrays are
/// transparent: `markers.pose.rvec`), with the JSON types it was seen with.
fn collect_keys(v: &Value, prefix: &str, keys: &mut BTreeMap<String, BTreeSet<&'static str>>) {
    match v {
        Value::Object(map) => {
            for (k, x) in map {
                let path = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                keys.entry(path.clone()).or_default().insert(type_name(x));
                collect_keys(x, &path, keys);
            }
        }
        Value::Array(items) => items.iter().for_each(|x| collect_keys(x, prefix, keys)),
        _ => {}
    }
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "bool",
        Value::Number(_) => "number",
        Value::String(_) => "string",
        Value::Array(_) => "array",
        Value::Object(_) => "object",
    }
}

/// Runs `microfid ARGS` and parses every stdout line as JSON (the exit status is the caller's
/// concern: several runs here fail on purpose for one input).
fn json_lines(args: &[&str], extra: &[PathBuf]) -> Vec<Value> {
    let out = Command::new(BIN).args(args).args(extra).output().unwrap();
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(
        !stdout.trim().is_empty(),
        "microfid {args:?}: no output; stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect()
}

fn synth(dir: &Path, args: &[&str]) {
    let status = Command::new(BIN)
        .arg("synth")
        .args(args)
        .arg("--output-dir")
        .arg(dir)
        .status()
        .unwrap();
    assert!(status.success(), "synth {args:?}");
}

fn frames(dir: &Path, n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|i| dir.join(format!("frame{i:04}.png")))
        .collect()
}

/// Fails with every contract field missing from `outputs` (at any depth) or printed with
/// another type than `expected_types` says (dotted paths as [`collect_keys`] writes them;
/// fields not listed there may have any type).
fn check(command: &str, outputs: &[Value], expected_types: &[(&str, &str)]) {
    let contract = contract_fields();
    let fields = contract
        .get(command)
        .unwrap_or_else(|| panic!("no section for `{command}` in the contract"));
    assert!(
        fields.len() >= 5,
        "{command}: only {fields:?} in the contract"
    );
    let mut keys = BTreeMap::new();
    outputs.iter().for_each(|v| collect_keys(v, "", &mut keys));
    let leaf = |path: &str| path.rsplit('.').next().unwrap_or(path).to_owned();
    let names: BTreeSet<String> = keys.keys().map(|k| leaf(k)).collect();
    let missing: Vec<&String> = fields.iter().filter(|f| !names.contains(*f)).collect();
    assert!(
        missing.is_empty(),
        "`microfid {command} --json` lacks the contract's fields {missing:?}"
    );
    for (field, ty) in expected_types {
        let seen = keys
            .get(*field)
            .unwrap_or_else(|| panic!("{command}: no `{field}` in the output"));
        assert!(
            seen.iter().all(|t| t == ty || *t == "null"),
            "{command}: `{field}` printed as {seen:?}, the contract has {ty}"
        );
    }
}

#[test]
fn detect_prints_every_contract_field() {
    let dir = tempfile::tempdir().unwrap();
    let calib = dir.path().join("calib.json");
    synth(dir.path(), &["--preset", "nanopositioner", "--frames", "2"]);
    let status = Command::new(BIN)
        .args(["synth", "--preset", "nanopositioner", "-o"])
        .arg(dir.path().join("unused.png"))
        .arg("--calib-out")
        .arg(&calib)
        .status()
        .unwrap();
    assert!(status.success());
    let unreadable = dir.path().join("broken.png");
    std::fs::write(&unreadable, b"not an image").unwrap();
    let mut images = frames(dir.path(), 2);
    images.push(unreadable);
    let calib = calib.display().to_string();
    let lines = json_lines(
        &[
            "detect",
            "--json",
            "--calib",
            &calib,
            "--marker-size",
            "48um",
            "--reference",
            "2",
        ],
        &images,
    );
    assert_eq!(lines.len(), 3, "one line per image");
    assert!(lines[2].get("error").is_some(), "{}", lines[2]);
    let with_pose = lines[0]["markers"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["pose"].is_object())
        .count();
    assert!(with_pose >= 3, "{}", lines[0]);
    check(
        "detect",
        &lines,
        &[
            ("image", "string"),
            ("width", "number"),
            ("markers", "array"),
            ("markers.id", "number"),
            ("markers.corners", "array"),
            ("markers.center", "array"),
            ("markers.rotation", "number"),
            ("markers.confidence", "number"),
            ("markers.pose", "object"),
            ("markers.pose.rvec", "array"),
            ("markers.pose.tvec", "array"),
            ("markers.pose.reprojection_error_px", "number"),
            ("markers.pose.alternative", "object"),
            ("markers.pose.alternative.tvec", "array"),
            ("elapsed_ms", "number"),
            ("error", "string"),
        ],
    );
}

#[test]
fn calibrate_prints_every_contract_field() {
    let dir = tempfile::tempdir().unwrap();
    synth(
        dir.path(),
        &["--preset", "chessboard", "--noise", "2", "--frames", "6"],
    );
    let mut images = frames(dir.path(), 6);
    let (w, h) = image::image_dimensions(&images[0]).unwrap();
    let blank = dir.path().join("blank.png");
    image::GrayImage::from_pixel(w, h, image::Luma([128]))
        .save(&blank)
        .unwrap();
    images.push(blank);
    let lines = json_lines(
        &["calibrate", "--board", "chessboard:9x6:25mm", "--json"],
        &images,
    );
    assert_eq!(lines.len(), 1, "one object");
    let views = lines[0]["views"].as_array().unwrap();
    assert!(views.iter().any(|v| v["used"] == false), "{}", lines[0]);
    check(
        "calibrate",
        &lines,
        &[
            ("image_size", "array"),
            ("camera_matrix", "array"),
            ("dist_coeffs", "array"),
            ("rms", "number"),
            ("std_devs", "object"),
            ("std_devs.fx", "number"),
            ("std_devs.k3", "number"),
            ("views", "array"),
            ("views.image", "string"),
            ("views.used", "bool"),
            ("views.rms", "number"),
            ("views.reason", "string"),
        ],
    );
}

#[test]
fn displacement_prints_every_contract_field() {
    let dir = tempfile::tempdir().unwrap();
    synth(dir.path(), &["--preset", "nanopositioner", "--frames", "3"]);
    // A frame in which no marker can be seen: `displacement` null and a `missing` list.
    let empty = dir.path().join("frame0003.png");
    image::GrayImage::from_pixel(640, 480, image::Luma([60]))
        .save(&empty)
        .unwrap();
    let lines = json_lines(
        &[
            "displacement",
            "--reference",
            "2,5",
            "--reference-distance",
            "244.29um",
            "--moving",
            "20",
            "--fps",
            "30",
            "--json",
        ],
        &frames(dir.path(), 4),
    );
    assert_eq!(lines.len(), 5, "4 frames and the summary");
    assert!(lines[3]["displacement"].is_null(), "{}", lines[3]);
    assert!(lines[4]["summary"].is_object());
    check(
        "displacement",
        &lines,
        &[
            ("frame", "string"),
            ("index", "number"),
            ("displacement", "number"),
            ("unit", "string"),
            ("scale_um_per_px", "number"),
            ("markers_seen", "array"),
            ("summary", "object"),
            ("summary.frames", "number"),
            ("summary.std", "number"),
            ("summary.range", "number"),
            ("missing", "array"),
        ],
    );
}

#[test]
fn the_contract_names_the_fields_this_test_checks() {
    let c = contract_fields();
    for (command, field) in [
        ("detect", "reprojection_error_px"),
        ("calibrate", "std_devs"),
        ("displacement", "markers_seen"),
    ] {
        assert!(c[command].contains(field), "{command}: {:?}", c[command]);
    }
}
