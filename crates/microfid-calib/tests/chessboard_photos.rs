//! The chessboard detector on the 13 OpenCV sample photos (`left*.jpg`, 9 × 6 inner corners),
//! compared with OpenCV's `findChessboardCorners` + `cornerSubPix` (recorded in
//! `testdata/opencv/calib/left.json` by `tools/opencv_ref/calib.py`).
//!
//! The photos are read from `../shared/datasets/opencv-left/` relative to the workspace root;
//! the test fails (it does not skip) when they are absent.
//!
//! OpenCV's `cornerSubPix` with the sample's 11-px half window drifts along an edge towards the
//! board's outer boundary on a few corners of steeply tilted views (`left02`, `left07`,
//! `left09`, `left13`; up to 6.4 px): the reference records them (`drifted`, found by the same
//! 5-px-window check our detector applies) with OpenCV's 5-px-window result
//! (`corners_check_window`). Our corners are compared with OpenCV's 11-px result everywhere
//! else, and with the 5-px one on drifted corners.
#![allow(clippy::unwrap_used)] // Tests may unwrap.

use std::path::PathBuf;

use microfid_calib::{
    CalibrationOptions, ChessboardConfig, ChessboardSpec, ViewPoints, calibrate, find_chessboard,
};
use microfid_testkit::assert_pinned_opencv;
use nalgebra::Point2;
use serde_json::Value;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn photos_match_opencv_corners_and_calibration() {
    let dir = root().join("../shared/datasets/opencv-left");
    assert!(
        dir.is_dir(),
        "the OpenCV sample photos are required at {} (see shared/datasets/README.md)",
        dir.display()
    );
    let text = std::fs::read_to_string(root().join("testdata/opencv/calib/left.json")).unwrap();
    let data: Value = serde_json::from_str(&text).unwrap();
    assert_pinned_opencv(
        data["cv2_version"].as_str(),
        "testdata/opencv/calib/left.json",
        "calib",
    );
    let spec = ChessboardSpec::new(9, 6, 1.0).unwrap();
    let config = ChessboardConfig::default();
    let (mut ours_found, mut cv_found, mut worst) = (0, 0, 0.0f64);
    let (mut drifted_total, mut worst_drifted) = (0, 0.0f64);
    let mut views = Vec::new();
    let mut missed = Vec::new();
    for view in data["views"].as_array().unwrap() {
        let name = view["image"].as_str().unwrap();
        let img = image::open(dir.join(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .to_luma8();
        let ours = find_chessboard(&img, &spec, &config);
        let cv = view["found"].as_bool().unwrap();
        cv_found += usize::from(cv);
        let Ok(corners) = ours else {
            println!(
                "{name}: not found by us ({:?}), OpenCV found = {cv}",
                ours.err()
            );
            if cv {
                missed.push(name.to_owned());
            }
            continue;
        };
        ours_found += 1;
        if cv {
            let points = |key: &str| -> Vec<Point2<f64>> {
                view[key]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| Point2::new(p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
                    .collect()
            };
            let (cv_pts, cv_small) = (points("corners"), points("corners_check_window"));
            let drifted: Vec<usize> = view["drifted"]
                .as_array()
                .unwrap()
                .iter()
                .map(|i| i.as_u64().unwrap() as usize)
                .collect();
            assert_eq!(corners.len(), cv_pts.len(), "{name}");
            let (mut d, mut dd) = (0.0f64, 0.0f64);
            for (k, p) in corners.iter().enumerate() {
                if drifted.contains(&k) {
                    dd = dd.max((p - cv_small[k]).norm());
                    // Our corner must not have drifted with OpenCV's.
                    assert!(
                        (p - cv_pts[k]).norm() > 0.5,
                        "{name}: corner {k} follows OpenCV's drifted 11-px result"
                    );
                } else {
                    d = d.max((p - cv_pts[k]).norm());
                }
            }
            println!(
                "{name}: max corner difference to OpenCV {d:.4} px; {} drifted OpenCV corners, \
                 ours within {dd:.4} px of OpenCV's 5-px-window result there",
                drifted.len()
            );
            worst = worst.max(d);
            worst_drifted = worst_drifted.max(dd);
            drifted_total += drifted.len();
        }
        views.push(ViewPoints {
            object: spec.object_points(),
            image: corners,
        });
    }
    println!(
        "found: ours {ours_found}, OpenCV {cv_found}; worst corner difference {worst:.4} px; \
         {drifted_total} drifted OpenCV corners, ours within {worst_drifted:.4} px of OpenCV's \
         5-px result there"
    );
    assert!(
        missed.is_empty(),
        "boards OpenCV found and we did not: {missed:?}"
    );
    assert!(
        ours_found >= cv_found,
        "found {ours_found} boards, OpenCV {cv_found}"
    );
    assert!(worst < 0.05, "corner difference {worst} px");
    assert!(
        worst_drifted < 0.5,
        "drifted corners: {worst_drifted} px from OpenCV's 5-px-window result"
    );
    let r = calibrate(&views, (640, 480), &CalibrationOptions::default()).unwrap();
    let cv_rms = data["results"]["default"]["rms"].as_f64().unwrap();
    println!("rms ours {:.6} OpenCV {cv_rms:.6}", r.rms);
    assert!(r.rms <= cv_rms + 1e-3, "rms {} vs OpenCV {cv_rms}", r.rms);
}
