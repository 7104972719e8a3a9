//! Quick wall-clock timing of [`ContourTracer::trace`] on synthetic frames (the same generator
//! as `benches/benches/contour.rs`); prints the median of repeated runs per frame size, and
//! for an empty frame of the same size (the cost of copying into the label buffer and
//! scanning background).
//!
//! `cargo run --release -p microfid-contour --example trace_timing`

use std::time::Instant;

use image::{GrayImage, Luma};
use microfid_contour::{ApproxMethod, ContourTracer, RetrievalMode};

fn lcg(s: &mut u64) -> u32 {
    *s = s
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*s >> 33) as u32
}

fn frame(w: u32, h: u32, seed: u64) -> GrayImage {
    let mut s = seed;
    let mut below = |n: u32| lcg(&mut s) % n.max(1);
    let mut img = GrayImage::new(w, h);
    let rect = |img: &mut GrayImage, x0: u32, y0: u32, rw: u32, rh: u32, v: u8| {
        for y in y0..(y0 + rh).min(h) {
            for x in x0..(x0 + rw).min(w) {
                img.put_pixel(x, y, Luma([v]));
            }
        }
    };
    for _ in 0..(w * h) / 3000 {
        let (rw, rh) = (6 + below(55), 6 + below(55));
        let (x0, y0) = (below(w), below(h));
        rect(&mut img, x0, y0, rw, rh, 255);
        if below(2) == 0 {
            let t = 2 + below(4);
            if rw > 2 * t + 2 && rh > 2 * t + 2 {
                rect(&mut img, x0 + t, y0 + t, rw - 2 * t, rh - 2 * t, 0);
                let (iw, ih) = (rw - 2 * t, rh - 2 * t);
                if iw > 8 && ih > 8 {
                    rect(&mut img, x0 + t + iw / 4, y0 + t + ih / 4, iw / 2, ih / 2, 255);
                }
            }
        }
    }
    for _ in 0..(w * h) / 333 {
        let (x, y) = (below(w), below(h));
        let v = if img.get_pixel(x, y)[0] == 0 { 255 } else { 0 };
        img.put_pixel(x, y, Luma([v]));
    }
    img
}

fn median_ms(mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..21)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() -> Result<(), microfid_contour::ContourError> {
    let mut tracer = ContourTracer::new();
    for (w, h) in [(640, 480), (1600, 1200), (2592, 1944)] {
        let img = frame(w, h, u64::from(w));
        let empty = GrayImage::new(w, h);
        let n = tracer.trace(&img, RetrievalMode::List, ApproxMethod::None)?.len();
        let mut full = |mode, method| {
            median_ms(|| {
                let _ = tracer.trace(&img, mode, method);
            })
        };
        let list_none = full(RetrievalMode::List, ApproxMethod::None);
        let tree_simple = full(RetrievalMode::Tree, ApproxMethod::Simple);
        let blank = median_ms(|| {
            let _ = tracer.trace(&empty, RetrievalMode::List, ApproxMethod::None);
        });
        println!(
            "{w}x{h}: {n} contours; LIST/NONE {list_none:.3} ms, TREE/SIMPLE {tree_simple:.3} ms, \
             empty frame {blank:.3} ms"
        );
    }
    Ok(())
}
