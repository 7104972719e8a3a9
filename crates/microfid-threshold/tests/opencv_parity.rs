//! Parity with OpenCV 4.12 outputs committed in `testdata/opencv/threshold/` (written by
//! `tools/opencv_ref/threshold.py`, run through `tools/opencv_reference.py threshold`). The
//! adaptive-threshold inputs are a numpy-drawn pattern, a frame rendered by `microfid-synth`
//! (`testdata/golden/many-markers.png`) and the real photos `left01.jpg` / `left12.jpg`
//! (full frames and crops). The photos are read from `../shared/datasets/opencv-left/`
//! relative to the workspace root; the test fails (does not skip) when they are missing.

#![allow(clippy::unwrap_used)] // tests may unwrap (helpers outside #[test] fns included)

use std::path::{Path, PathBuf};

use image::GrayImage;
use microfid_testkit::assert_pinned_opencv;
use microfid_threshold::{
    AdaptiveMethod, AdaptiveParams, AdaptiveThreshold, Gray16Scaling, ThresholdType, box_filter,
    gaussian_blur, gaussian_kernel, gaussian_kernel_f32, to_gray,
};
use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn manifest() -> Value {
    let path = root().join("testdata/opencv/threshold/manifest.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

#[test]
fn reference_records_pinned_opencv_version() {
    assert_pinned_opencv(
        manifest()["opencv_version"].as_str(),
        "testdata/opencv/threshold/manifest.json",
        "threshold",
    );
}

fn load_gray(rel: &str) -> GrayImage {
    let path = root().join(rel);
    assert!(
        path.exists(),
        "missing test input {} (the real photos live in ../shared/datasets relative to the \
         workspace root; this test needs them)",
        path.display()
    );
    image::open(&path)
        .unwrap_or_else(|e| panic!("cannot decode {}: {e}", path.display()))
        .to_luma8()
}

fn fnv1a64(data: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in data {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The input image of an adaptive entry.
///
/// PNG inputs are used as they are. For the real photos, JPEG decoders differ in the last bits
/// (OpenCV uses libjpeg-turbo, the `image` crate zune-jpeg), so the exact parity input is
/// OpenCV's decoding of the full frame, committed as PNG (`decoded`), cropped to `crop` when
/// the entry has one. The photo itself is read from `../shared` and our decoding must agree
/// with the committed frame up to decoder noise.
fn adaptive_input(input: &Value) -> GrayImage {
    let path = input["path"].as_str().unwrap();
    let Some(decoded_path) = input.get("decoded") else {
        let img = load_gray(path);
        assert_eq!(
            fnv1a64(img.as_raw()),
            input["fnv1a64"].as_str().unwrap(),
            "{path}"
        );
        return img;
    };
    let committed = load_gray(decoded_path.as_str().unwrap());
    assert_eq!(
        fnv1a64(committed.as_raw()),
        input["decoded_fnv1a64"].as_str().unwrap(),
        "committed decoding {decoded_path} was modified"
    );
    let photo = load_gray(path);
    assert_eq!(
        photo.dimensions(),
        (
            input["width"].as_u64().unwrap() as u32,
            input["height"].as_u64().unwrap() as u32
        )
    );
    assert_eq!(photo.dimensions(), committed.dimensions());
    let diffs: Vec<i32> = photo
        .pixels()
        .zip(committed.pixels())
        .map(|(a, b)| (i32::from(a[0]) - i32::from(b[0])).abs())
        .collect();
    let max = diffs.iter().copied().max().unwrap_or(0);
    let mean = diffs.iter().map(|&d| f64::from(d)).sum::<f64>() / diffs.len() as f64;
    assert!(
        max <= 2 && mean < 0.05,
        "{path}: our JPEG decoding is far from OpenCV's (max {max}, mean {mean})"
    );
    match input.get("crop") {
        None => committed,
        Some(crop) => {
            let c: Vec<u32> = crop
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap() as u32)
                .collect();
            image::imageops::crop_imm(&committed, c[0], c[1], c[2], c[3]).to_image()
        }
    }
}

fn first_difference(a: &GrayImage, b: &GrayImage) -> Option<(u32, u32, u8, u8)> {
    a.enumerate_pixels()
        .zip(b.pixels())
        .find(|((_, _, p), q)| p[0] != q[0])
        .map(|((x, y, p), q)| (x, y, p[0], q[0]))
}

#[test]
fn adaptive_threshold_parity() {
    let m = manifest();
    let mut failures = Vec::new();
    let mut gauss_diff = 0_usize;
    let mut gauss_total = 0_usize;
    let mut cases = 0;
    let mut inputs = std::collections::BTreeSet::new();
    let mut detector_masks = 0;
    for entry in m["adaptive"].as_array().unwrap() {
        let src = adaptive_input(&entry["input"]);
        inputs.insert(format!(
            "{} {:?}",
            entry["input"]["path"].as_str().unwrap(),
            entry["input"].get("crop")
        ));
        let packed = load_gray(entry["output"].as_str().unwrap());
        assert_eq!(packed.dimensions(), src.dimensions());
        let max_value = entry["max_value"].as_u64().unwrap() as u8;
        for (bit, case) in entry["cases"].as_array().unwrap().iter().enumerate() {
            let method = match case["method"].as_str().unwrap() {
                "mean" => AdaptiveMethod::Mean,
                "gaussian" => AdaptiveMethod::Gaussian,
                other => panic!("unknown method {other}"),
            };
            let threshold_type = match case["type"].as_str().unwrap() {
                "binary" => ThresholdType::Binary,
                "binary_inv" => ThresholdType::BinaryInv,
                other => panic!("unknown type {other}"),
            };
            let params = AdaptiveParams {
                method,
                threshold_type,
                block_size: case["block_size"].as_u64().unwrap() as u32,
                c: case["c"].as_f64().unwrap(),
                max_value,
            };
            let expected = GrayImage::from_fn(src.width(), src.height(), |x, y| {
                image::Luma([if (packed.get_pixel(x, y)[0] >> bit) & 1 == 1 {
                    max_value
                } else {
                    0
                }])
            });
            assert_eq!(
                expected.pixels().filter(|p| p[0] != 0).count() as u64,
                case["count_nonzero"].as_u64().unwrap()
            );
            let mut thr = AdaptiveThreshold::new(params).unwrap();
            let ours = thr.apply(&src).unwrap();
            cases += 1;
            let label = format!(
                "{} (crop {:?}) {:?}",
                entry["input"]["path"],
                entry["input"].get("crop"),
                params
            );
            if let Some(which) = case.get("detector").and_then(Value::as_str) {
                // The detector's own mask (MEAN, block 31, offset 7), made as the detector makes
                // it (`polarity_masks_into`, both masks in one pass), must be exactly this
                // OpenCV case: bright = BINARY with C = −7, dark = BINARY_INV with C = 8.
                let bright = which == "bright";
                let offset = if bright { -params.c } else { params.c - 1.0 };
                assert_eq!(params.block_size, 31, "{label}");
                let (w, h) = src.dimensions();
                let (mut b, mut d) = (GrayImage::new(w, h), GrayImage::new(w, h));
                AdaptiveThreshold::new(AdaptiveParams::mean(params.block_size, 0.0))
                    .unwrap()
                    .polarity_masks_into(&src, offset, Some(&mut b), Some(&mut d))
                    .unwrap();
                let mask = if bright { b } else { d };
                if let Some(d) = first_difference(&mask, &expected) {
                    failures.push(format!(
                        "detector {which} mask (offset {offset}) differs from OpenCV for {label} at {d:?}"
                    ));
                }
                detector_masks += 1;
            }
            match method {
                AdaptiveMethod::Mean => {
                    if let Some((x, y, o, e)) = first_difference(&ours, &expected) {
                        let mut mean = GrayImage::new(src.width(), src.height());
                        thr.local_mean_into(&src, &mut mean).unwrap();
                        failures.push(format!(
                            "MEAN_C not bit-exact for {label}: first difference at (x={x}, y={y}): \
                             ours {o}, OpenCV {e} (src {}, our mean {})",
                            src.get_pixel(x, y)[0],
                            mean.get_pixel(x, y)[0]
                        ));
                    }
                }
                AdaptiveMethod::Gaussian => {
                    let diff = ours
                        .pixels()
                        .zip(expected.pixels())
                        .filter(|(a, b)| a != b)
                        .count();
                    let n = (src.width() * src.height()) as usize;
                    gauss_diff += diff;
                    gauss_total += n;
                    if diff * 1000 > n {
                        failures.push(format!(
                            "GAUSSIAN_C differs on {diff} of {n} pixels (> 0.1 %) for {label}, first at {:?}",
                            first_difference(&ours, &expected)
                        ));
                    }
                }
            }
        }
    }
    println!(
        "adaptive parity: {cases} cases; GAUSSIAN_C differing pixels {gauss_diff} of {gauss_total} ({:.5} %)",
        100.0 * gauss_diff as f64 / gauss_total.max(1) as f64
    );
    println!(
        "{} inputs, {detector_masks} detector masks checked",
        inputs.len()
    );
    assert!(
        cases >= 300,
        "expected the full case matrix plus the frame cases, got {cases}"
    );
    // Pattern, rendered frame, two photo crops and two full photos.
    assert!(inputs.len() >= 6, "inputs: {inputs:?}");
    // Bright and dark mask on the rendered frame and both full photos.
    assert!(
        detector_masks >= 6,
        "only {detector_masks} detector masks checked"
    );
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn grayscale_parity() {
    let m = manifest();
    let entries = m["gray"].as_array().unwrap();
    assert_eq!(entries.len(), 2);
    for entry in entries {
        let path = root().join(entry["input"].as_str().unwrap());
        let img = image::open(&path).unwrap();
        let expected_color = match entry["code"].as_str().unwrap() {
            "RGB2GRAY" => image::ColorType::Rgb8,
            "RGBA2GRAY" => image::ColorType::Rgba8,
            other => panic!("unknown code {other}"),
        };
        assert_eq!(img.color(), expected_color);
        let ours = to_gray(&img, Gray16Scaling::default()).unwrap();
        let expected = load_gray(entry["output"].as_str().unwrap());
        assert_eq!(
            first_difference(&ours, &expected),
            None,
            "cvtColor parity for {}",
            path.display()
        );
    }
}

#[test]
fn box_filter_parity() {
    let m = manifest();
    for entry in m["box_filter"].as_array().unwrap() {
        let src = load_gray(entry["input"].as_str().unwrap());
        let (kx, ky) = match entry.get("ksize") {
            Some(k) => (k.as_u64().unwrap() as u32, k.as_u64().unwrap() as u32),
            None => (
                entry["ksize_x"].as_u64().unwrap() as u32,
                entry["ksize_y"].as_u64().unwrap() as u32,
            ),
        };
        let ours = box_filter(&src, kx, ky).unwrap();
        let expected = load_gray(entry["output"].as_str().unwrap());
        assert_eq!(
            first_difference(&ours, &expected),
            None,
            "boxFilter {kx}x{ky}"
        );
    }
}

#[test]
fn gaussian_blur_parity() {
    let m = manifest();
    for entry in m["gaussian_blur"].as_array().unwrap() {
        let src = load_gray(entry["input"].as_str().unwrap());
        let k = entry["ksize"].as_u64().unwrap() as u32;
        let sigma = entry["sigma"].as_f64().unwrap();
        let ours = gaussian_blur(&src, k, sigma).unwrap();
        let expected = load_gray(entry["output"].as_str().unwrap());
        assert_eq!(
            first_difference(&ours, &expected),
            None,
            "GaussianBlur ksize {k} sigma {sigma}"
        );
    }
}

#[test]
fn gaussian_kernel_parity() {
    let m = manifest();
    for entry in m["gaussian_kernels"].as_array().unwrap() {
        let n = entry["ksize"].as_u64().unwrap() as u32;
        let sigma = entry["sigma"].as_f64().unwrap();
        let cv: Vec<f64> = entry["values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let ours = gaussian_kernel(n, sigma).unwrap();
        assert_eq!(ours.len(), cv.len());
        for (i, (a, b)) in ours.iter().zip(&cv).enumerate() {
            assert!(
                ((a - b) / b).abs() <= 1e-14,
                "n={n} sigma={sigma} i={i}: {a} vs {b}"
            );
        }
        let ours32 = gaussian_kernel_f32(n, sigma).unwrap();
        let cv32: Vec<f32> = cv.iter().map(|&v| v as f32).collect();
        assert_eq!(ours32, cv32, "f32 kernel n={n} sigma={sigma}");
    }
}
