//! Parity with OpenCV 4.x: `cv2.findContours`, `cv2.approxPolyDP`, `cv2.arcLength` and
//! `cv2.contourArea` on the committed binary images in `testdata/contour/`, against the
//! outputs committed in `testdata/opencv/contour/` by `tools/opencv_ref/contour.py`.

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use std::path::{Path, PathBuf};

use microfid_contour::{
    ApproxMethod, ContourTracer, Point, RetrievalMode, approx_poly_dp, arc_length, signed_area,
};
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

fn all_files() -> Vec<PathBuf> {
    let dir = repo_root().join("testdata/opencv/contour");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    assert!(files.len() >= 10, "expected the committed reference files");
    files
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
        assert!(
            case.json["opencv_version"]
                .as_str()
                .unwrap()
                .starts_with('4')
        );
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
