//! Whole-frame detection and its stages on rendered microscope frames.
//!
//! ```sh
//! cargo bench -p microfid-benches --bench detect
//! ```
//!
//! Frames: 640 × 480, 1600 × 1200 with 1, 5 and 12 markers, and 2592 × 1944 with 5 markers;
//! markers of 40–90 px, textured silicon/gold, blur σ 0.8 px, noise σ 2. Stages are timed
//! separately (adaptive threshold, contour tracing of its mask; single-threaded) and the whole
//! detection single-threaded (`detect/full/1-thread`) and with rayon on both cores.

#![allow(missing_docs)] // criterion_group! generates undocumented functions.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use image::GrayImage;
use microfid_contour::{ApproxMethod, ContourTracer, RetrievalMode};
use microfid_detect::{Detector, DetectorConfig};
use microfid_synth::presets::MultiMarker;
use microfid_threshold::{AdaptiveParams, AdaptiveThreshold};

fn frame(width: u32, height: u32, count: usize) -> GrayImage {
    let spec = MultiMarker {
        count,
        width,
        height,
        seed: 5,
        ..MultiMarker::default()
    };
    spec.scene()
        .and_then(|s| s.render())
        .map(|r| r.image.to_gray8())
        .expect("the benchmark scene renders")
}

fn frames() -> Vec<(String, GrayImage)> {
    vec![
        ("640x480/1".into(), frame(640, 480, 1)),
        ("1600x1200/1".into(), frame(1600, 1200, 1)),
        ("1600x1200/5".into(), frame(1600, 1200, 5)),
        ("1600x1200/12".into(), frame(1600, 1200, 12)),
        ("2592x1944/5".into(), frame(2592, 1944, 5)),
    ]
}

fn bench_detect(c: &mut Criterion) {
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

    for (group, parallel) in [("detect/full/1-thread", false), ("detect/full/rayon", true)] {
        let mut g = c.benchmark_group(group);
        for (name, img) in &frames {
            let cfg = DetectorConfig {
                parallel,
                ..config.clone()
            };
            let mut detector = Detector::new(cfg).expect("default config is valid");
            g.bench_with_input(BenchmarkId::from_parameter(name), img, |b, img| {
                b.iter(|| detector.detect(img).len());
            });
        }
        g.finish();
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench_detect
}
criterion_main!(benches);
