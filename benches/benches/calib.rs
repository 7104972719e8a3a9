//! Calibration benchmarks: chessboard detection on a rendered 640 × 480 view (9 × 6 inner
//! corners, the `ChessboardViews` preset), and the full solver (closed form + Levenberg–Marquardt
//! over 9 intrinsics and 12 poses) on the corners of 12 such views.
//!
//! Run: `cargo bench -p microfid-benches --bench calib -- --warm-up-time 1 --measurement-time 3`

#![allow(missing_docs)] // criterion_group! generates undocumented functions.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use microfid_calib::{
    CalibrationOptions, ChessboardConfig, ChessboardSpec, ViewPoints, calibrate, find_chessboard,
};
use microfid_synth::presets::ChessboardViews;

fn bench_calib(c: &mut Criterion) {
    let preset = ChessboardViews {
        count: 12,
        noise: 2.0,
        seed: 7,
        ..Default::default()
    };
    let Ok(scenes) = preset.scenes() else {
        eprintln!("calib bench: the preset did not build");
        return;
    };
    let images: Vec<_> = scenes
        .iter()
        .filter_map(|s| s.render().ok())
        .map(|r| r.image.to_gray8())
        .collect();
    let Ok(spec) = ChessboardSpec::new(preset.cols as usize, preset.rows as usize, preset.square)
    else {
        return;
    };
    let config = ChessboardConfig::default();
    let views: Vec<ViewPoints> = images
        .iter()
        .filter_map(|img| find_chessboard(img, &spec, &config).ok())
        .map(|corners| ViewPoints {
            object: spec.object_points(),
            image: corners,
        })
        .collect();
    if images.is_empty() || views.len() < 3 {
        eprintln!("calib bench: boards not found");
        return;
    }

    c.bench_function("find_chessboard 640x480 9x6", |b| {
        b.iter(|| find_chessboard(black_box(&images[0]), &spec, &config));
    });
    let size = (preset.camera.width, preset.camera.height);
    let options = CalibrationOptions::default();
    c.bench_function("calibrate 12 views x 54 corners", |b| {
        b.iter(|| calibrate(black_box(&views), size, &options));
    });
}

criterion_group!(benches, bench_calib);
criterion_main!(benches);
