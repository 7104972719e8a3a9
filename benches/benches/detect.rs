//! Whole-frame detection and its stages on rendered microscope frames.
//!
//! ```sh
//! cargo bench -p microfid-benches --bench detect
//! ```
//!
//! Frames: 640 × 480, 1600 × 1200 with 1, 5 and 12 markers, and 2592 × 1944 with 5 markers;
//! markers of 40–90 px, textured silicon/gold, blur σ 0.8 px, noise σ 2. Stages are timed
//! separately (adaptive threshold to one mask, both masks in one pass as the detector makes
//! them, contour tracing of one mask, and on 1600 × 1200 the smoothing of noisy frames —
//! 3 × 3 box, 5 × 5 box (the general running-sum path), Gaussian σ 1 — and the noise estimate
//! that decides it; single-threaded)
//! and the whole detection single-threaded (`detect/full/1-thread`) and with rayon on both
//! cores (`detect/full/rayon`). `detect/small/1-thread` is an 800 × 600 frame of 12 markers of
//! 16–24 px (tilt ≤ 40°, blur σ 1.5, noise σ 8), whose candidates reach the small-marker
//! (codeword) reading. `detect/adversarial/1-thread` is a 1600 × 1200 field of 14 px
//! marker-like squares with random interiors on a 16 px pitch (the per-frame budget's case).
//!
//! The single-threaded groups measure the **CPU time of the benchmark thread**
//! (`microfid_benches::ThreadCpuTime`), not wall time: the machines are shared, and time the thread spends
//! descheduled is then not counted (cache and SMT contention still are). The rayon group
//! measures wall time, as CPU time of one thread says nothing about a parallel run.

#![allow(missing_docs)] // criterion_group! generates undocumented functions.

use criterion::measurement::Measurement;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use image::GrayImage;
use microfid_benches::{
    DETECT_FRAMES, ThreadCpuTime, detect_frame, small_marker_frame, square_field_frame,
};
use microfid_contour::{ApproxMethod, ContourTracer, RetrievalMode};
use microfid_detect::{Detector, DetectorConfig};
use microfid_threshold::{
    AdaptiveParams, AdaptiveThreshold, BinnedPolarityMasks, BoxFilter, GaussianBlur, noise_sigma,
};

fn frames() -> Vec<(String, GrayImage)> {
    DETECT_FRAMES
        .iter()
        .map(|&(name, w, h, n)| {
            let (img, _) = detect_frame(w, h, n).expect("the benchmark scene renders");
            (name.to_string(), img)
        })
        .collect()
}

/// One bench group timing `masks(frame, bright, dark)`, both masks of each frame.
fn bench_masks(
    c: &mut Criterion<ThreadCpuTime>,
    group: &str,
    frames: &[(String, GrayImage)],
    mut masks: impl FnMut(&GrayImage, &mut GrayImage, &mut GrayImage),
) {
    let mut g = c.benchmark_group(group);
    for (name, img) in frames {
        let mut bright = GrayImage::new(img.width(), img.height());
        let mut dark = GrayImage::new(img.width(), img.height());
        g.bench_with_input(BenchmarkId::from_parameter(name), img, |b, img| {
            b.iter(|| masks(img, &mut bright, &mut dark));
        });
    }
    g.finish();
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

    // Both polarities as the detector makes them by default (`ThresholdMean::Binned`: the
    // mean on the 2 × 2-binned frame, full-resolution masks).
    let offset = config.threshold_offset;
    let mut binned = BinnedPolarityMasks::new(config.threshold_block_size)
        .expect("valid block")
        .with_parallel(false);
    bench_masks(c, "detect/stage/masks_binned", &frames, |img, b, d| {
        binned
            .apply(img, offset, Some(b), Some(d))
            .expect("same size");
    });
    // Both polarities from one pass with the exact mean (`ThresholdMean::Exact`; pairs with
    // OpenCV's "both masks" columns in docs/opencv-speed.md).
    let mut exact = AdaptiveThreshold::new(AdaptiveParams::mean(config.threshold_block_size, 0.0))
        .expect("valid parameters")
        .with_parallel(false);
    bench_masks(c, "detect/stage/masks", &frames, |img, b, d| {
        exact
            .polarity_masks_into(img, offset, Some(b), Some(d))
            .expect("same size");
    });

    // The smoothing `Smoothing::Auto` applies to noisy frames (3 × 3 box) and, for scale, a
    // Gaussian σ 1, on the same frames (their content does not change the cost).
    let mut g = c.benchmark_group("detect/stage/smoothing");
    for (name, img) in frames.iter().filter(|(name, _)| *name == "1600x1200/5") {
        let mut out = GrayImage::new(img.width(), img.height());
        let mut box3 = BoxFilter::new(3, 3)
            .expect("valid size")
            .with_parallel(false);
        g.bench_with_input(BenchmarkId::new("box3", name), img, |b, img| {
            b.iter(|| box3.apply_into(img, &mut out).expect("same size"));
        });
        // The running-sum engine every window size but 3 × 3 takes.
        let mut box5 = BoxFilter::new(5, 5)
            .expect("valid size")
            .with_parallel(false);
        g.bench_with_input(BenchmarkId::new("box5", name), img, |b, img| {
            b.iter(|| box5.apply_into(img, &mut out).expect("same size"));
        });
        let mut gauss = GaussianBlur::new(0, 1.0)
            .expect("valid sigma")
            .with_parallel(false);
        g.bench_with_input(BenchmarkId::new("gaussian1", name), img, |b, img| {
            b.iter(|| gauss.apply_into(img, &mut out).expect("same size"));
        });
        g.bench_with_input(BenchmarkId::new("noise_sigma", name), img, |b, img| {
            b.iter(|| noise_sigma(img));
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

    let one_thread = DetectorConfig {
        parallel: false,
        ..config
    };
    // Small, blurred, noisy markers: the candidates that reach the codeword reader.
    let small = small_marker_frame().expect("the benchmark scene renders");
    let small = [("800x600/12".to_string(), small)];
    bench_detector(c, "detect/small/1-thread", &small, &one_thread);
    // The worst case: 1600 × 1200 of marker-like squares (7 400 candidates), bounded by the
    // per-frame budget (`docs/reliability.md`).
    let field = [(
        "1600x1200/squares".to_string(),
        square_field_frame(1600, 1200, 7),
    )];
    bench_detector(c, "detect/adversarial/1-thread", &field, &one_thread);
    bench_detector(c, "detect/full/1-thread", &frames, &one_thread);
    // The same frames and the squares field with `DetectorConfig::touching_candidates` off:
    // what the candidates of markers touching a structure cost, measured in the same run.
    let no_touching = DetectorConfig {
        touching_candidates: false,
        ..one_thread
    };
    bench_detector(
        c,
        "detect/no-touching/1-thread",
        frames.iter().chain(&field),
        &no_touching,
    );
}

/// One bench group timing `Detector::detect` with `config` on each of `frames`.
fn bench_detector<'a, M: Measurement>(
    c: &mut Criterion<M>,
    group: &str,
    frames: impl IntoIterator<Item = &'a (String, GrayImage)>,
    config: &DetectorConfig,
) {
    let mut g = c.benchmark_group(group);
    for (name, img) in frames {
        let mut detector = Detector::new(config.clone()).expect("the config is valid");
        g.bench_with_input(BenchmarkId::from_parameter(name), img, |b, img| {
            b.iter(|| detector.detect(img).len());
        });
    }
    g.finish();
}

fn bench_detect_parallel(c: &mut Criterion) {
    bench_detector(
        c,
        "detect/full/rayon",
        &frames(),
        &DetectorConfig::default(),
    );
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
