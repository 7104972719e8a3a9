//! Cost of `microfid-subpix`: `corner_sub_pix` (half windows 5 and 11, i.e. 11 x 11 and
//! 23 x 23 windows, one corner per call) and `refine_quad` on one marker-like quad of
//! side 30, 60 and 120 px (blur ~1 px, mild noise).
//!
//! Run: `cargo bench -p microfid-benches --bench subpix -- --warm-up-time 1 --measurement-time 3`

#![allow(missing_docs)] // criterion_group! generates undocumented functions.
#![allow(clippy::unwrap_used)] // Test/measurement code: a failure should panic loudly.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use image::{GrayImage, Luma};
use microfid_subpix::{CornerSubPix, Point2, QuadRefineParams, TermCriteria, refine_quad};

/// A bright convex quad on a dark ground: 8 x 8 supersampling, a 5-tap binomial blur
/// (sigma = 1 px) and deterministic uniform noise of +-4 grey levels.
fn render(size: u32, quad: &[Point2<f64>; 4]) -> GrayImage {
    let inside = |x: f64, y: f64| {
        (0..4).all(|i| {
            let a = quad[i];
            let b = quad[(i + 1) % 4];
            (b.x - a.x) * (y - a.y) - (b.y - a.y) * (x - a.x) >= 0.0
        })
    };
    let n = size as usize;
    let mut img = vec![0.0f64; n * n];
    for y in 0..n {
        for x in 0..n {
            let mut hits = 0;
            for sy in 0..8 {
                for sx in 0..8 {
                    let px = x as f64 - 0.5 + (sx as f64 + 0.5) / 8.0;
                    let py = y as f64 - 0.5 + (sy as f64 + 0.5) / 8.0;
                    hits += usize::from(inside(px, py));
                }
            }
            img[y * n + x] = 50.0 + 150.0 * hits as f64 / 64.0;
        }
    }
    let k = [1.0, 4.0, 6.0, 4.0, 1.0].map(|v| v / 16.0);
    let mut tmp = img.clone();
    for y in 0..n {
        for x in 0..n {
            tmp[y * n + x] = (0..5)
                .map(|i| k[i] * img[y * n + (x + i).clamp(2, n + 1) - 2])
                .sum();
        }
    }
    let mut state = 12345u64;
    GrayImage::from_fn(size, size, |x, y| {
        let (x, y) = (x as usize, y as usize);
        let v: f64 = (0..5)
            .map(|i| k[i] * tmp[((y + i).clamp(2, n + 1) - 2) * n + x])
            .sum();
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let noise = ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 8.0;
        Luma([(v + noise).round().clamp(0.0, 255.0) as u8])
    })
}

/// Corners of a square of `side` px, rotated by 0.3 rad, centred in the image (clockwise on
/// screen, i.e. positive cross products in image coordinates).
fn square(size: u32, side: f64) -> [Point2<f64>; 4] {
    let c = f64::from(size) / 2.0 + 0.3;
    let (s, co) = 0.3f64.sin_cos();
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(u, v): (f64, f64)| {
        let (x, y) = (u * side / 2.0, v * side / 2.0);
        Point2::new(c + co * x - s * y, c + s * x + co * y)
    })
}

fn bench_corner_sub_pix(c: &mut Criterion) {
    let size = 120;
    let quad = square(size, 60.0);
    let img = render(size, &quad);
    let start = Point2::new(quad[0].x + 0.7, quad[0].y - 0.6);
    let mut group = c.benchmark_group("corner_sub_pix");
    for half in [5u32, 11] {
        let csp = CornerSubPix::new((half, half), None, TermCriteria::new(30, 0.001)).unwrap();
        group.bench_with_input(BenchmarkId::new("half_window", half), &half, |b, _| {
            b.iter(|| csp.refine_point(black_box(&img), black_box(start)).unwrap())
        });
    }
    group.finish();
}

fn bench_refine_quad(c: &mut Criterion) {
    let mut group = c.benchmark_group("refine_quad");
    for side in [30.0f64, 60.0, 120.0] {
        let size = (side * 1.8 + 24.0) as u32;
        let quad = square(size, side);
        let img = render(size, &quad);
        let start = quad.map(|p| Point2::new(p.x + 0.6, p.y - 0.4));
        for (name, model) in [("edge_model", true), ("profiles_only", false)] {
            let params = QuadRefineParams {
                edge_model: model,
                ..QuadRefineParams::for_cell_size(side / 6.0)
            };
            group.bench_with_input(BenchmarkId::new(name, side as u32), &side, |b, _| {
                b.iter(|| refine_quad(black_box(&img), black_box(&start), &params).unwrap())
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_corner_sub_pix, bench_refine_quad);
criterion_main!(benches);
