//! Parity with OpenCV 4.12's `cv2.cornerSubPix` on the committed reference data
//! (`testdata/opencv/subpix/*.json`, written by `tools/opencv_ref/subpix.py`, run through
//! `tools/opencv_reference.py subpix`).
#![allow(clippy::unwrap_used)] // Test/measurement code: a failure should panic loudly.

use std::path::PathBuf;

use microfid_subpix::{CornerSubPix, TermCriteria};
use microfid_testkit::assert_pinned_opencv;
use nalgebra::Point2;
use serde::Deserialize;

/// Largest allowed distance from OpenCV's result, in pixels.
const TOLERANCE_PX: f64 = 0.01;

#[derive(Deserialize)]
struct RefFile {
    opencv_version: String,
    image: String,
    cases: Vec<RefCase>,
}

#[derive(Deserialize)]
struct RefCase {
    name: String,
    win: [u32; 2],
    zero_zone: Option<[u32; 2]>,
    max_iter: u32,
    epsilon: f64,
    starts: Vec<[f64; 2]>,
    refined: Vec<[f64; 2]>,
}

fn testdata() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../testdata")
}

/// Runs every case of one reference file; returns (points compared, max error).
fn check_file(stem: &str) -> (usize, f64) {
    let path = testdata()
        .join("opencv/subpix")
        .join(format!("{stem}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let file: RefFile = serde_json::from_str(&text).unwrap();
    assert_pinned_opencv(
        Some(&file.opencv_version),
        &path.display().to_string(),
        "subpix",
    );
    let img = image::open(testdata().join("subpix").join(&file.image))
        .unwrap()
        .to_luma8();
    let mut compared = 0;
    let mut worst: f64 = 0.0;
    for case in &file.cases {
        let refiner = CornerSubPix::new(
            (case.win[0], case.win[1]),
            case.zero_zone.map(|z| (z[0], z[1])),
            TermCriteria::new(case.max_iter, case.epsilon),
        )
        .unwrap();
        assert_eq!(case.starts.len(), case.refined.len());
        for (i, (s, want)) in case.starts.iter().zip(&case.refined).enumerate() {
            let got = refiner.refine_point(&img, Point2::new(s[0], s[1])).unwrap();
            let err = (got.point - Point2::new(want[0], want[1])).norm();
            assert!(
                err <= TOLERANCE_PX,
                "{stem}/{} point {i}: start ({:.4}, {:.4}) -> ours ({:.4}, {:.4}) [{:?}, {} it], \
                 OpenCV ({:.4}, {:.4}); error {err:.4} px",
                case.name,
                s[0],
                s[1],
                got.point.x,
                got.point.y,
                got.status,
                got.iterations,
                want[0],
                want[1],
            );
            worst = worst.max(err);
            compared += 1;
        }
    }
    println!("{stem}: {compared} points, max |ours - OpenCV| = {worst:.2e} px");
    (compared, worst)
}

#[test]
fn synthetic_chessboard_matches_opencv() {
    let (n, _) = check_file("chessboard");
    assert!(n >= 100);
}

#[test]
fn border_cut_chessboard_matches_opencv() {
    let (n, _) = check_file("border_chessboard");
    assert!(n >= 10);
}

#[test]
fn noisy_squares_match_opencv() {
    let (n, _) = check_file("squares");
    assert!(n >= 16);
}

#[test]
fn left01_photo_matches_opencv() {
    let (n, _) = check_file("left01");
    assert_eq!(n, 108);
}

#[test]
fn batch_api_equals_point_api() {
    let path = testdata().join("opencv/subpix/chessboard.json");
    let file: RefFile = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let img = image::open(testdata().join("subpix").join(&file.image))
        .unwrap()
        .to_luma8();
    let case = &file.cases[0];
    let mut pts: Vec<_> = case
        .starts
        .iter()
        .map(|s| Point2::new(s[0], s[1]))
        .collect();
    let crit = TermCriteria::new(case.max_iter, case.epsilon);
    microfid_subpix::corner_sub_pix(&img, &mut pts, (case.win[0], case.win[1]), None, crit)
        .unwrap();
    let refiner = CornerSubPix::new((case.win[0], case.win[1]), None, crit).unwrap();
    for (p, s) in pts.iter().zip(&case.starts) {
        let one = refiner.refine_point(&img, Point2::new(s[0], s[1])).unwrap();
        assert_eq!(*p, one.point);
    }
}
