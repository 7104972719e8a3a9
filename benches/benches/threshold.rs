//! Criterion benchmarks of `microfid-threshold`: adaptive threshold (mean 31 and 51,
//! Gaussian 11), RGB → gray and 12-bit-in-16 → gray on synthetic 640×480, 1600×1200 and 2592×1944 frames.
//!
//! Run: `cargo bench -p microfid-benches --bench threshold -- --warm-up-time 1 --measurement-time 3`

#![allow(missing_docs)] // criterion_group! / criterion_main! generate undocumented items

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use image::{DynamicImage, GrayImage, Luma, RgbImage};
use microfid_threshold::{
    AdaptiveParams, AdaptiveThreshold, Gray16Scaling, ThresholdType, to_gray_into,
};

const SIZES: [(u32, u32); 3] = [(640, 480), (1600, 1200), (2592, 1944)];

/// A deterministic marker-like test frame: vignetted background, dark squares, hash noise.
fn synthetic_gray(w: u32, h: u32) -> GrayImage {
    GrayImage::from_fn(w, h, |x, y| {
        let (fx, fy) = (x as f32 / w as f32 - 0.5, y as f32 / h as f32 - 0.5);
        let background = 200.0 - 120.0 * (fx * fx + fy * fy);
        let cell = (x / 40 + y / 40) % 3 == 0 && (x % 40) > 8 && (y % 40) > 8;
        let noise = ((x.wrapping_mul(2_654_435_761) ^ y.wrapping_mul(40_503)) >> 7) % 17;
        let v = if cell { 40.0 } else { background } + noise as f32 - 8.0;
        Luma([v.clamp(0.0, 255.0) as u8])
    })
}

fn synthetic_rgb(w: u32, h: u32) -> RgbImage {
    let g = synthetic_gray(w, h);
    RgbImage::from_fn(w, h, |x, y| {
        let v = g.get_pixel(x, y)[0];
        image::Rgb([
            v,
            v.wrapping_add((x % 7) as u8),
            v.wrapping_sub((y % 5) as u8),
        ])
    })
}

fn bench_adaptive(c: &mut Criterion) {
    let mut group = c.benchmark_group("adaptive_threshold");
    for (w, h) in SIZES {
        let src = synthetic_gray(w, h);
        let mut dst = GrayImage::new(w, h);
        group.throughput(Throughput::Elements(u64::from(w) * u64::from(h)));
        for (name, params) in [
            ("mean31", AdaptiveParams::mean(31, 7.0)),
            ("mean51", AdaptiveParams::mean(51, 7.0)),
            ("gauss11", AdaptiveParams::gaussian(11, 7.0)),
        ] {
            let params = params.with_type(ThresholdType::BinaryInv);
            let mut thr = AdaptiveThreshold::new(params).expect("valid parameters");
            group.bench_with_input(
                BenchmarkId::new(name, format!("{w}x{h}")),
                &src,
                |b, src| {
                    b.iter(|| thr.apply_into(src, &mut dst).expect("same size"));
                },
            );
        }
    }
    group.finish();
}

fn bench_gray(c: &mut Criterion) {
    let mut group = c.benchmark_group("to_gray");
    for (w, h) in SIZES {
        let src = DynamicImage::ImageRgb8(synthetic_rgb(w, h));
        let mut dst = GrayImage::new(w, h);
        group.throughput(Throughput::Elements(u64::from(w) * u64::from(h)));
        group.bench_with_input(
            BenchmarkId::new("rgb8", format!("{w}x{h}")),
            &src,
            |b, src| {
                b.iter(|| {
                    to_gray_into(src, Gray16Scaling::default(), &mut dst).expect("same size")
                });
            },
        );
        // A 12-bit camera frame in a 16-bit container: the default rule finds its depth, a
        // known depth skips that pass.
        let g = synthetic_gray(w, h);
        let raw: Vec<u16> = g.as_raw().iter().map(|&v| u16::from(v) * 16).collect();
        let Some(img16) = image::ImageBuffer::<Luma<u16>, _>::from_raw(w, h, raw) else {
            continue;
        };
        let src16 = DynamicImage::ImageLuma16(img16);
        for (name, scaling) in [
            ("gray16_auto", Gray16Scaling::Auto),
            ("gray16_12bit", Gray16Scaling::BitDepth(12)),
        ] {
            group.bench_with_input(
                BenchmarkId::new(name, format!("{w}x{h}")),
                &src16,
                |b, src| {
                    b.iter(|| to_gray_into(src, scaling, &mut dst).expect("same size"));
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, bench_adaptive, bench_gray);
criterion_main!(benches);
