//! Contour tracing and polygon simplification: `microfid-contour` against `imageproc` 0.27.
//!
//! Run: `cargo bench -p microfid-benches --bench contour -- --warm-up-time 1 --measurement-time 3`
//!
//! Frames are synthetic binary images (filled and hollow rectangles plus salt-and-pepper
//! noise, roughly what an adaptive threshold of a marker sheet produces), generated here with a
//! fixed-seed LCG so the bench depends on nothing but the two libraries.

#![allow(missing_docs)] // criterion_group! generates undocumented functions.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use image::{GrayImage, Luma};
use microfid_contour::{ApproxMethod, ContourTracer, RetrievalMode, approx_poly_dp, arc_length};

struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 33) as u32
    }
    fn below(&mut self, n: u32) -> u32 {
        self.next() % n.max(1)
    }
}

/// A binary frame: one rectangle per ~3000 px² (side 6–60 px, half of them hollow with a
/// 2–5 px wall, some containing a smaller square), plus 0.3 % noise pixels.
fn synthetic_frame(w: u32, h: u32, seed: u64) -> GrayImage {
    let mut rng = Lcg(seed);
    let mut img = GrayImage::new(w, h);
    let rect = |img: &mut GrayImage, x0: u32, y0: u32, rw: u32, rh: u32, v: u8| {
        for y in y0..(y0 + rh).min(h) {
            for x in x0..(x0 + rw).min(w) {
                img.put_pixel(x, y, Luma([v]));
            }
        }
    };
    let n = (w * h) / 3000;
    for _ in 0..n {
        let (rw, rh) = (6 + rng.below(55), 6 + rng.below(55));
        let (x0, y0) = (rng.below(w), rng.below(h));
        rect(&mut img, x0, y0, rw, rh, 255);
        if rng.below(2) == 0 {
            let t = 2 + rng.below(4);
            if rw > 2 * t + 2 && rh > 2 * t + 2 {
                rect(&mut img, x0 + t, y0 + t, rw - 2 * t, rh - 2 * t, 0);
                let (iw, ih) = (rw - 2 * t, rh - 2 * t);
                if iw > 8 && ih > 8 {
                    rect(
                        &mut img,
                        x0 + t + iw / 4,
                        y0 + t + ih / 4,
                        iw / 2,
                        ih / 2,
                        255,
                    );
                }
            }
        }
    }
    for _ in 0..(w * h) / 333 {
        let (x, y) = (rng.below(w), rng.below(h));
        let v = if img.get_pixel(x, y)[0] == 0 { 255 } else { 0 };
        img.put_pixel(x, y, Luma([v]));
    }
    img
}

const SIZES: [(u32, u32); 3] = [(640, 480), (1600, 1200), (2592, 1944)];

fn bench_trace(c: &mut Criterion) {
    let mut group = c.benchmark_group("contour_trace");
    for (w, h) in SIZES {
        let img = synthetic_frame(w, h, u64::from(w));
        let label = format!("{w}x{h}");
        group.throughput(Throughput::Elements(u64::from(w * h)));
        let mut tracer = ContourTracer::new();
        let n = tracer
            .trace(&img, RetrievalMode::List, ApproxMethod::None)
            .map(<[_]>::len)
            .unwrap_or(0);
        eprintln!("{label}: {n} contours");
        for (name, mode, method) in [
            (
                "microfid_list_none",
                RetrievalMode::List,
                ApproxMethod::None,
            ),
            (
                "microfid_list_simple",
                RetrievalMode::List,
                ApproxMethod::Simple,
            ),
            (
                "microfid_tree_simple",
                RetrievalMode::Tree,
                ApproxMethod::Simple,
            ),
        ] {
            group.bench_with_input(BenchmarkId::new(name, &label), &img, |b, img| {
                b.iter(|| {
                    let cs = tracer.trace(black_box(img), mode, method).map(<[_]>::len);
                    black_box(cs.ok())
                });
            });
        }
        group.bench_with_input(
            BenchmarkId::new("imageproc_find_contours", &label),
            &img,
            |b, img| {
                b.iter(|| {
                    black_box(imageproc::contours::find_contours::<i32>(black_box(img)).len())
                });
            },
        );
    }
    group.finish();
}

fn bench_approx(c: &mut Criterion) {
    let img = synthetic_frame(640, 480, 640);
    let mut tracer = ContourTracer::new();
    let contours: Vec<Vec<microfid_contour::Point>> = tracer
        .trace(&img, RetrievalMode::List, ApproxMethod::None)
        .map(|cs| cs.iter().map(|c| c.points.clone()).collect())
        .unwrap_or_default();
    let eps: Vec<f64> = contours
        .iter()
        .map(|p| (0.02 * arc_length(p, true)).max(0.5))
        .collect();
    let ip: Vec<Vec<imageproc::point::Point<i32>>> = contours
        .iter()
        .map(|p| {
            p.iter()
                .map(|q| imageproc::point::Point::new(q.x, q.y))
                .collect()
        })
        .collect();
    let total: usize = contours.iter().map(Vec::len).sum();
    let mut group = c.benchmark_group("contour_approx_640x480");
    group.throughput(Throughput::Elements(total as u64));
    group.bench_function("microfid_approx_poly_dp_closed", |b| {
        b.iter(|| {
            let mut kept = 0;
            for (p, &e) in contours.iter().zip(&eps) {
                kept += approx_poly_dp(black_box(p), e, true).map_or(0, |v| v.len());
            }
            black_box(kept)
        });
    });
    group.bench_function("imageproc_approximate_polygon_dp", |b| {
        b.iter(|| {
            let mut kept = 0;
            for (p, &e) in ip.iter().zip(&eps) {
                kept += imageproc::geometry::approximate_polygon_dp(black_box(p), e, true).len();
            }
            black_box(kept)
        });
    });
    group.finish();
}

criterion_group!(benches, bench_trace, bench_approx);
criterion_main!(benches);
