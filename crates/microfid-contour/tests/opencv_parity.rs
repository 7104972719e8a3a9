//! Parity with OpenCV 4.x: `cv2.findContours`, `cv2.approxPolyDP`, `cv2.arcLength` and
//! `cv2.contourArea` on the committed binary images in `testdata/contour/`, against the
//! outputs committed in `testdata/opencv/contour/` by `tools/opencv_ref/contour.py` (run
//! through `tools/opencv_reference.py contour`). `testdata/opencv/contour/detector/` holds the
//! marker detector's polygon rule (ε = 0.05 × contour points, `RETR_EXTERNAL` /
//! `CHAIN_APPROX_NONE`) on OpenCV's versions of the detector's masks of the golden frames.

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use std::path::{Path, PathBuf};

use microfid_contour::{
    ApproxMethod, ContourTracer, Point, RetrievalMode, approx_poly_dp, arc_length, signed_area,
};
use microfid_testkit::assert_pinned_opencv;
use serde_json::Value;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The full reference files (`<name>.json`, not the `<name>.digest.json` digests).
fn reference_files() -> Vec<PathBuf> {
    all_files()
        .into_iter()
        .filter(|p| !p.to_string_lossy().ends_with(".digest.json"))
        .collect()
}

fn digest_files() -> Vec<PathBuf> {
    all_files()
        .into_iter()
        .filter(|p| p.to_string_lossy().ends_with(".digest.json"))
        .collect()
}

/// The `.json` files directly in `testdata/<sub>`, sorted.
fn json_files(sub: &str) -> Vec<PathBuf> {
    let dir = repo_root().join("testdata").join(sub);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    files
}

fn all_files() -> Vec<PathBuf> {
    let files = json_files("opencv/contour");
    assert!(files.len() >= 10, "expected the committed reference files");
    files
}

fn detector_files() -> Vec<PathBuf> {
    json_files("opencv/contour/detector")
}

#[test]
fn references_record_pinned_opencv_version() {
    let files: Vec<PathBuf> = all_files().into_iter().chain(detector_files()).collect();
    for path in &files {
        let json: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let file = path.display().to_string();
        assert_pinned_opencv(json["opencv_version"].as_str(), &file, "contour");
    }
    assert!(files.len() >= 25, "only {} reference files", files.len());
}

fn points(flat: &Value) -> Vec<Point> {
    let v: Vec<i32> = flat
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_i64().unwrap() as i32)
        .collect();
    v.chunks_exact(2).map(|c| Point::new(c[0], c[1])).collect()
}

fn mode(name: &str) -> RetrievalMode {
    match name {
        "EXTERNAL" => RetrievalMode::External,
        "LIST" => RetrievalMode::List,
        "CCOMP" => RetrievalMode::CComp,
        "TREE" => RetrievalMode::Tree,
        other => panic!("unknown mode {other}"),
    }
}

fn method(name: &str) -> ApproxMethod {
    match name {
        "NONE" => ApproxMethod::None,
        "SIMPLE" => ApproxMethod::Simple,
        other => panic!("unknown method {other}"),
    }
}

/// Index and description of the first difference between two point sequences.
fn first_point_difference(ours: &[Point], theirs: &[Point]) -> Option<String> {
    let n = ours.len().min(theirs.len());
    for i in 0..n {
        if ours[i] != theirs[i] {
            return Some(format!(
                "point {i}: ours {:?}, OpenCV {:?} (lengths {} / {})",
                ours[i],
                theirs[i],
                ours.len(),
                theirs.len()
            ));
        }
    }
    (ours.len() != theirs.len()).then(|| {
        format!(
            "lengths differ: ours {}, OpenCV {} (common prefix equal)",
            ours.len(),
            theirs.len()
        )
    })
}

struct Case {
    name: String,
    json: Value,
    image: image::GrayImage,
}

fn load(path: &Path) -> Case {
    let json: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let png = repo_root().join(json["image"].as_str().unwrap());
    let image = image::open(&png)
        .unwrap_or_else(|e| panic!("{}: {e}", png.display()))
        .into_luma8();
    assert_eq!(image.width() as u64, json["width"].as_u64().unwrap());
    assert_eq!(image.height() as u64, json["height"].as_u64().unwrap());
    let name = path.file_stem().unwrap().to_string_lossy().into_owned();
    Case { name, json, image }
}

#[test]
fn find_contours_matches_opencv() {
    let mut tracer = ContourTracer::new();
    let mut checked = 0;
    let mut failures = Vec::new();
    for path in reference_files() {
        let case = load(&path);
        for run in case.json["find"].as_array().unwrap() {
            let (m, a) = (
                run["mode"].as_str().unwrap(),
                run["method"].as_str().unwrap(),
            );
            let ours = tracer.trace(&case.image, mode(m), method(a)).unwrap();
            let theirs: Vec<Vec<Point>> = run["contours"]
                .as_array()
                .unwrap()
                .iter()
                .map(points)
                .collect();
            let hier: Vec<[i32; 4]> = run["hierarchy"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| {
                    let r = r.as_array().unwrap();
                    std::array::from_fn(|k| r[k].as_i64().unwrap() as i32)
                })
                .collect();
            let tag = format!("{} {m}/{a}", case.name);
            if ours.len() != theirs.len() {
                failures.push(format!(
                    "{tag}: {} contours, OpenCV {}",
                    ours.len(),
                    theirs.len()
                ));
                continue;
            }
            let mut bad = None;
            for (i, (o, t)) in ours.iter().zip(&theirs).enumerate() {
                if let Some(d) = first_point_difference(&o.points, t) {
                    bad = Some(format!("{tag}: contour {i}: {d}"));
                    break;
                }
                if o.hierarchy() != hier[i] {
                    bad = Some(format!(
                        "{tag}: contour {i}: hierarchy ours {:?}, OpenCV {:?}",
                        o.hierarchy(),
                        hier[i]
                    ));
                    break;
                }
                // Hole flag: in TREE and CCOMP OpenCV's nesting implies it; check consistency
                // with the parent (a hole's parent is an outer border and vice versa).
                if let Some(p) = o.parent {
                    assert_ne!(ours[p].is_hole, o.is_hole, "{tag}: contour {i}");
                }
            }
            if let Some(b) = bad {
                failures.push(b);
            }
            checked += 1;
        }
    }
    assert!(
        failures.is_empty(),
        "{} mismatches:\n{}",
        failures.len(),
        failures.join("\n")
    );
    assert!(checked >= 80, "only {checked} runs checked");
}

#[test]
fn approx_poly_dp_matches_opencv() {
    let mut tracer = ContourTracer::new();
    let mut failures = Vec::new();
    let mut checked = 0usize;
    for path in reference_files() {
        let case = load(&path);
        let contours = tracer
            .trace(&case.image, RetrievalMode::List, ApproxMethod::None)
            .unwrap()
            .to_vec();
        for run in case.json["approx"].as_array().unwrap() {
            let closed = run["closed"].as_bool().unwrap();
            let kind = run["epsilon_kind"].as_str().unwrap();
            let eps = run["epsilons"].as_array().unwrap();
            let results = run["results"].as_array().unwrap();
            assert_eq!(results.len(), contours.len(), "{}", case.name);
            for (i, c) in contours.iter().enumerate() {
                let e = eps[i].as_f64().unwrap();
                let ours = approx_poly_dp(&c.points, e, closed).unwrap();
                let theirs = points(&results[i]);
                if let Some(d) = first_point_difference(&ours, &theirs) {
                    failures.push(format!(
                        "{} contour {i} closed={closed} eps={e} ({kind}): {d}",
                        case.name
                    ));
                }
                checked += 1;
            }
        }
    }
    let shown: Vec<_> = failures.iter().take(10).cloned().collect();
    assert!(
        failures.is_empty(),
        "{} of {checked} mismatches, first:\n{}",
        failures.len(),
        shown.join("\n")
    );
    assert!(checked > 1000);
}

#[test]
fn arc_length_and_area_match_opencv() {
    let mut tracer = ContourTracer::new();
    for path in reference_files() {
        let case = load(&path);
        let contours = tracer
            .trace(&case.image, RetrievalMode::List, ApproxMethod::None)
            .unwrap();
        let refs = case.json["perimeter"].as_array().unwrap();
        assert_eq!(refs.len(), contours.len());
        for (i, (c, r)) in contours.iter().zip(refs).enumerate() {
            let len = r[0].as_f64().unwrap();
            let area = r[1].as_f64().unwrap();
            assert_eq!(
                arc_length(&c.points, true),
                len,
                "{} contour {i}",
                case.name
            );
            assert_eq!(signed_area(&c.points), area, "{} contour {i}", case.name);
        }
    }
}

/// FNV-1a 64 over 32-bit little-endian values (as in `tools/opencv_ref/contour.py`).
fn fnv1a(values: &[i32]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in values {
        for b in v.to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

#[test]
fn large_images_match_opencv_digests() {
    let files = digest_files();
    assert!(files.len() >= 2);
    let mut tracer = ContourTracer::new();
    for path in files {
        let case = load(&path);
        for run in case.json["digest"].as_array().unwrap() {
            let (m, a) = (
                run["mode"].as_str().unwrap(),
                run["method"].as_str().unwrap(),
            );
            let ours = tracer.trace(&case.image, mode(m), method(a)).unwrap();
            let mut values = vec![ours.len() as i32];
            for c in ours {
                values.push(c.points.len() as i32);
                values.extend(c.points.iter().flat_map(|p| [p.x, p.y]));
                values.extend(c.hierarchy());
            }
            let tag = format!("{} {m}/{a}", case.name);
            assert_eq!(
                ours.len() as u64,
                run["contours"].as_u64().unwrap(),
                "{tag}"
            );
            let npts: usize = ours.iter().map(|c| c.points.len()).sum();
            assert_eq!(npts as u64, run["points"].as_u64().unwrap(), "{tag}");
            assert_eq!(
                format!("{:016x}", fnv1a(&values)),
                run["fnv1a"].as_str().unwrap(),
                "{tag}: same counts, different points or hierarchy"
            );
        }
    }
}

/// The detector's own rule (`crates/microfid-detect/src/detector.rs` `collect_quads`): closed
/// `approx_poly_dp` with ε = `polygon_epsilon_rate` (0.05) × the number of points of every
/// `RETR_EXTERNAL` / `CHAIN_APPROX_NONE` contour in its size window, on OpenCV's masks of the
/// golden frames. The contours themselves must match OpenCV's (count, point count, digest).
#[test]
fn detector_polygon_rule_matches_opencv() {
    let files = detector_files();
    assert!(files.len() >= 7, "expected the 7 golden frames");
    let mut tracer = ContourTracer::new();
    let (mut checked, mut quads) = (0usize, 0usize);
    let mut failures = Vec::new();
    for path in files {
        let json: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let rate = json["rule"]["epsilon_rate"].as_f64().unwrap();
        assert_eq!(
            rate,
            0.05,
            "{}: the detector's polygon_epsilon_rate",
            path.display()
        );
        for mask in json["masks"].as_array().unwrap() {
            let png = repo_root().join(mask["image"].as_str().unwrap());
            let image = image::open(&png)
                .unwrap_or_else(|e| panic!("{}: {e}", png.display()))
                .into_luma8();
            let tag = format!(
                "{} {}",
                json["frame"].as_str().unwrap(),
                mask["polarity"].as_str().unwrap()
            );
            assert_eq!(
                image.width() as u64,
                mask["width"].as_u64().unwrap(),
                "{tag}"
            );
            let contours = tracer
                .trace(&image, RetrievalMode::External, ApproxMethod::None)
                .unwrap()
                .to_vec();
            let mut values = vec![contours.len() as i32];
            for c in &contours {
                values.push(c.points.len() as i32);
                values.extend(c.points.iter().flat_map(|p| [p.x, p.y]));
                values.extend(c.hierarchy());
            }
            assert_eq!(
                contours.len() as u64,
                mask["contours"].as_u64().unwrap(),
                "{tag}: contour count"
            );
            assert_eq!(
                format!("{:016x}", fnv1a(&values)),
                mask["fnv1a"].as_str().unwrap(),
                "{tag}: same count, different contours"
            );
            // The size window of collect_quads, recomputed from the recorded bounds.
            let (lo, hi) = (
                mask["min_points"].as_u64().unwrap() as usize,
                mask["max_points"].as_u64().unwrap() as usize,
            );
            let ours_indices: Vec<usize> = contours
                .iter()
                .enumerate()
                .filter(|(_, c)| (lo..=hi).contains(&c.points.len()))
                .map(|(i, _)| i)
                .collect();
            let theirs_indices: Vec<usize> = mask["indices"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap() as usize)
                .collect();
            assert_eq!(
                ours_indices, theirs_indices,
                "{tag}: contours in the size window"
            );
            let eps = mask["epsilons"].as_array().unwrap();
            let results = mask["results"].as_array().unwrap();
            for (k, &i) in theirs_indices.iter().enumerate() {
                let c = &contours[i].points;
                let e = rate * c.len() as f64;
                assert_eq!(e, eps[k].as_f64().unwrap(), "{tag} contour {i}: epsilon");
                let ours = approx_poly_dp(c, e, true).unwrap();
                let theirs = points(&results[k]);
                if let Some(d) = first_point_difference(&ours, &theirs) {
                    failures.push(format!("{tag} contour {i} eps={e}: {d}"));
                }
                quads += usize::from(theirs.len() == 4);
                checked += 1;
            }
        }
    }
    println!("detector rule: {checked} polygons, {quads} with four vertices");
    assert!(
        failures.is_empty(),
        "{} of {checked} polygons differ:\n{}",
        failures.len(),
        failures.join("\n")
    );
    assert!(
        checked >= 300 && quads >= 200,
        "{checked} polygons, {quads} quads"
    );
}
