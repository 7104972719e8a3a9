//! Whole-frame detection and its stages on rendered microscope frames.
//!
//! ```sh
//! cargo bench -p microfid-benches --bench detect
//! ```
//!
//! Frames: 640 × 480, 1600 × 1200 with 1, 5 and 12 markers, and 2592 × 1944 with 5 markers;
//! markers of 40–90 px, textured silicon/gold, blur σ 0.8 px, noise σ 2. Stages are timed
//! separately (adaptive threshold to one mask, both masks in one pass as the detector makes
//! them, contour tracing of one mask; single-threaded)
//! and the whole detection single-threaded (`detect/full/1-thread`) and with rayon on both
//! cores (`detect/full/rayon`). `detect/small/1-thread` is an 800 × 600 frame of 12 markers of
//! 16–24 px (tilt ≤ 40°, blur σ 1.5, noise σ 8), whose candidates reach the small-marker
//! (codeword) reading.
//!
//! The single-threaded groups measure the **CPU time of the benchmark thread**
//! (`microfid_benches::ThreadCpuTime`), not wall time: the machines are shared, and time the thread spends
//! descheduled is then not counted (cache and SMT contention still are). The rayon group
//! measures wall time, as CPU time of one thread says nothing about a parallel run.

#![allow(missing_docs)] // criterion_group! generates undocumented functions.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use image::GrayImage;
use microfid_benches::{DETECT_FRAMES, ThreadCpuTime, detect_frame};
use microfid_contour::{ApproxMethod, ContourTracer, RetrievalMode};
use microfid_detect::{Detector, DetectorConfig};
use microfid_synth::presets::MultiMarker;
use microfid_threshold::{AdaptiveParams, AdaptiveThreshold};

fn frames() -> Vec<(String, GrayImage)> {
    DETECT_FRAMES
        .iter()
        .map(|&(name, w, h, n)| {
            let (img, _) = detect_frame(w, h, n).expect("the benchmark scene renders");
            (name.to_string(), img)
        })
        .collect()
}

/// 800 × 600, 12 textured markers of 16–24 px, tilt up to 40°, blur σ 1.5, noise σ 8.
fn small_marker_frame() -> GrayImage {
    let spec = MultiMarker {
        count: 12,
        side_px: [16.0, 24.0],
        width: 800,
        height: 600,
        tilt_deg: 40.0,
        blur: 1.5,
        noise: 8.0,
        textured: true,
        seed: 4242,
        ..MultiMarker::default()
    };
    spec.scene()
        .and_then(|s| s.render())
        .expect("the benchmark scene renders")
        .image
        .to_gray8()
}

fn bench_detect(c: &mut Criterion<ThreadCpuTime>) {
    let frames = frames();
    let config = DetectorConfig::default();

    let mut g = c.benchmark_group("detect/stage/threshold");
    for (name, img) in &frames {
        let mut thr =
            AdaptiveThreshold::new(AdaptiveParams::mean(config.threshold_block_size, -7.0))
                .expect("valid parameters")
                .with_parallel(false);
        let mut mask = GrayImage::new(img.width(), img.height());
        g.bench_with_input(BenchmarkId::from_parameter(name), img, |b, img| {
            b.iter(|| thr.apply_into(img, &mut mask).expect("same size"));
        });
    }
    g.finish();

    // Both polarities from one pass, as the detector makes them (pairs with OpenCV's
    // "both masks" columns in docs/opencv-speed.md).
    let mut g = c.benchmark_group("detect/stage/masks");
    for (name, img) in &frames {
        let mut thr =
            AdaptiveThreshold::new(AdaptiveParams::mean(config.threshold_block_size, 0.0))
                .expect("valid parameters")
                .with_parallel(false);
        let mut bright = GrayImage::new(img.width(), img.height());
        let mut dark = GrayImage::new(img.width(), img.height());
        let offset = config.threshold_offset;
        g.bench_with_input(BenchmarkId::from_parameter(name), img, |b, img| {
            b.iter(|| {
                thr.polarity_masks_into(img, offset, Some(&mut bright), Some(&mut dark))
                    .expect("same size");
            });
        });
    }
    g.finish();

    let mut g = c.benchmark_group("detect/stage/contours");
    for (name, img) in &frames {
        let mut thr =
            AdaptiveThreshold::new(AdaptiveParams::mean(config.threshold_block_size, -7.0))
                .expect("valid parameters");
        let mask = thr.apply(img).expect("non-empty");
        let mut tracer = ContourTracer::new();
        g.bench_with_input(BenchmarkId::from_parameter(name), &mask, |b, mask| {
            b.iter(|| {
                tracer
                    .trace(mask, RetrievalMode::External, ApproxMethod::None)
                    .map(|c| c.len())
                    .expect("fits i32")
            });
        });
    }
    g.finish();

    // Small, blurred, noisy markers: the candidates that reach the codeword reader.
    let mut g = c.benchmark_group("detect/small/1-thread");
    let small = small_marker_frame();
    let mut detector = Detector::new(DetectorConfig {
        parallel: false,
        ..config.clone()
    })
    .expect("default config is valid");
    g.bench_with_input(
        BenchmarkId::from_parameter("800x600/12"),
        &small,
        |b, img| {
            b.iter(|| detector.detect(img).len());
        },
    );
    g.finish();

    let mut g = c.benchmark_group("detect/full/1-thread");
    for (name, img) in &frames {
        let cfg = DetectorConfig {
            parallel: false,
            ..config.clone()
        };
        let mut detector = Detector::new(cfg).expect("default config is valid");
        g.bench_with_input(BenchmarkId::from_parameter(name), img, |b, img| {
            b.iter(|| detector.detect(img).len());
        });
    }
    g.finish();
}

fn bench_detect_parallel(c: &mut Criterion) {
    let mut g = c.benchmark_group("detect/full/rayon");
    for (name, img) in &frames() {
        let mut detector =
            Detector::new(DetectorConfig::default()).expect("default config is valid");
        g.bench_with_input(BenchmarkId::from_parameter(name), img, |b, img| {
            b.iter(|| detector.detect(img).len());
        });
    }
    g.finish();
}

criterion_group! {
    name = single_thread;
    config = Criterion::default().with_measurement(ThreadCpuTime::default()).sample_size(20);
    targets = bench_detect
}
criterion_group! {
    name = parallel;
    config = Criterion::default().sample_size(20);
    targets = bench_detect_parallel
}
criterion_main!(single_thread, parallel);
