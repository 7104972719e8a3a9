//! Property tests on random binary images and polygons.

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use image::{GrayImage, Luma};
use microfid_contour::{
    ApproxMethod, ContourTracer, Point, RetrievalMode, approx_poly_dp, arc_length, bounding_rect,
};
use proptest::prelude::*;

/// Random binary images up to 20 × 20 with a random foreground density.
fn binary_image() -> impl Strategy<Value = GrayImage> {
    (1u32..20, 1u32..20, 0.05f64..0.8).prop_flat_map(|(w, h, density)| {
        proptest::collection::vec(proptest::bool::weighted(density), (w * h) as usize).prop_map(
            move |bits| {
                GrayImage::from_fn(w, h, |x, y| {
                    Luma([if bits[(y * w + x) as usize] { 255 } else { 0 }])
                })
            },
        )
    })
}

fn is_fg(img: &GrayImage, x: i32, y: i32) -> bool {
    x >= 0
        && y >= 0
        && (x as u32) < img.width()
        && (y as u32) < img.height()
        && img.get_pixel(x as u32, y as u32)[0] != 0
}

/// Labels the connected components of the non-zero pixels of `img` (labels 1.., 0 for
/// background) by flood fill, with 8- or 4-connectivity. A plain reference for the tests
/// (imageproc 0.27's `connected_components` panics on some one-pixel-wide images).
fn label(img: &GrayImage, eight: bool) -> (Vec<u32>, u32) {
    let (w, h) = (img.width() as i32, img.height() as i32);
    let mut labels = vec![0u32; (w * h) as usize];
    let mut next = 0;
    let mut stack = Vec::new();
    for start in 0..w * h {
        if labels[start as usize] != 0 || !is_fg(img, start % w, start / w) {
            continue;
        }
        next += 1;
        labels[start as usize] = next;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if (dx == 0 && dy == 0) || (!eight && dx != 0 && dy != 0) {
                        continue;
                    }
                    let (nx, ny) = (x + dx, y + dy);
                    if is_fg(img, nx, ny) && labels[(ny * w + nx) as usize] == 0 {
                        labels[(ny * w + nx) as usize] = next;
                        stack.push(ny * w + nx);
                    }
                }
            }
        }
    }
    (labels, next)
}

/// Number of 8-connected foreground components.
fn components(img: &GrayImage) -> usize {
    label(img, true).1 as usize
}

/// Number of 8-connected foreground components that touch the background region connected
/// (4-connectivity) to the outside of the image, i.e. components not enclosed by others.
fn outermost_components(img: &GrayImage) -> usize {
    let (w, h) = img.dimensions();
    // Background of the padded image, as foreground of an inverted image.
    let bg = GrayImage::from_fn(w + 2, h + 2, |x, y| {
        let inside = x >= 1 && y >= 1 && x <= w && y <= h;
        let fg = inside && img.get_pixel(x - 1, y - 1)[0] != 0;
        Luma([if fg { 0 } else { 255 }])
    });
    let (bg_labels, _) = label(&bg, false);
    let bg_at = |x: u32, y: u32| bg_labels[(y * (w + 2) + x) as usize];
    let outside = bg_at(0, 0);
    let (fg_labels, _) = label(img, true);
    let mut touching = std::collections::BTreeSet::new();
    for y in 0..h {
        for x in 0..w {
            let l = fg_labels[(y * w + x) as usize];
            if l == 0 {
                continue;
            }
            // 4-neighbours in padded coordinates (x + 1, y + 1).
            let (px, py) = (x + 1, y + 1);
            let n = [(px - 1, py), (px + 1, py), (px, py - 1), (px, py + 1)];
            if n.iter().any(|&(nx, ny)| bg_at(nx, ny) == outside) {
                touching.insert(l);
            }
        }
    }
    touching.len()
}

/// Whether `sub` is a subsequence of the cyclic sequence `seq` read from some start.
fn is_cyclic_subsequence(sub: &[Point], seq: &[Point]) -> bool {
    if sub.is_empty() {
        return true;
    }
    let n = seq.len();
    (0..n).filter(|&s| seq[s] == sub[0]).any(|s| {
        let mut k = 0;
        for i in 0..n {
            if k < sub.len() && seq[(s + i) % n] == sub[k] {
                k += 1;
            }
        }
        k == sub.len()
    })
}

fn is_subsequence(sub: &[Point], seq: &[Point]) -> bool {
    let mut it = seq.iter();
    sub.iter().all(|p| it.any(|q| q == p))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn contour_points_are_foreground_border_pixels(img in binary_image()) {
        let mut tracer = ContourTracer::new();
        for mode in [RetrievalMode::List, RetrievalMode::Tree] {
            let contours = tracer.trace(&img, mode, ApproxMethod::None).unwrap();
            for c in contours {
                prop_assert!(!c.points.is_empty());
                for p in &c.points {
                    prop_assert!(is_fg(&img, p.x, p.y), "{p:?} not foreground");
                    let border = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                        .iter()
                        .any(|&(dx, dy)| !is_fg(&img, p.x + dx, p.y + dy));
                    prop_assert!(border, "{p:?} has no background 4-neighbour");
                }
                // Consecutive points (cyclically) are distinct 8-neighbours.
                if c.points.len() > 1 {
                    for (i, p) in c.points.iter().enumerate() {
                        let q = c.points[(i + 1) % c.points.len()];
                        let (dx, dy) = ((q.x - p.x).abs(), (q.y - p.y).abs());
                        prop_assert!(dx <= 1 && dy <= 1 && (dx, dy) != (0, 0));
                    }
                }
                prop_assert_eq!(Some(c.bbox), bounding_rect(&c.points));
            }
        }
    }

    #[test]
    fn outer_borders_count_connected_components(img in binary_image()) {
        let mut tracer = ContourTracer::new();
        let list = tracer.trace(&img, RetrievalMode::List, ApproxMethod::Simple).unwrap();
        let outer = list.iter().filter(|c| !c.is_hole).count();
        prop_assert_eq!(outer, components(&img));
        let ext = tracer.trace(&img, RetrievalMode::External, ApproxMethod::Simple).unwrap();
        prop_assert!(ext.iter().all(|c| !c.is_hole));
        prop_assert_eq!(ext.len(), outermost_components(&img));
    }

    #[test]
    fn simple_points_are_a_subsequence_of_all_points(img in binary_image()) {
        let mut tracer = ContourTracer::new();
        let none = tracer.trace(&img, RetrievalMode::Tree, ApproxMethod::None).unwrap().to_vec();
        let simple = tracer.trace(&img, RetrievalMode::Tree, ApproxMethod::Simple).unwrap();
        prop_assert_eq!(none.len(), simple.len());
        for (a, b) in none.iter().zip(simple) {
            // (The start pixel itself is dropped in SIMPLE when it lies inside a straight run.)
            prop_assert!(is_subsequence(&b.points, &a.points));
            prop_assert_eq!(a.hierarchy(), b.hierarchy());
            prop_assert_eq!(a.is_hole, b.is_hole);
        }
        // Tree and list modes find the same borders.
        let list = tracer.trace(&img, RetrievalMode::List, ApproxMethod::None).unwrap();
        let mut a: Vec<_> = none.iter().map(|c| c.points.clone()).collect();
        let mut b: Vec<_> = list.iter().map(|c| c.points.clone()).collect();
        a.sort();
        b.sort();
        prop_assert_eq!(a, b);
    }

    #[test]
    fn approx_output_is_a_subsequence_of_the_input(img in binary_image(), eps in 0.0f64..6.0) {
        let mut tracer = ContourTracer::new();
        let contours = tracer.trace(&img, RetrievalMode::List, ApproxMethod::None).unwrap();
        for c in contours {
            let closed = approx_poly_dp(&c.points, eps, true).unwrap();
            prop_assert!(!closed.is_empty());
            prop_assert!(closed.len() <= c.points.len());
            prop_assert!(is_cyclic_subsequence(&closed, &c.points), "{closed:?} / {:?}", c.points);
            let open = approx_poly_dp(&c.points, eps, false).unwrap();
            prop_assert!(is_subsequence(&open, &c.points));
            prop_assert_eq!(open.first(), c.points.first());
            if c.points.len() > 1 {
                prop_assert_eq!(open.last(), c.points.last());
            }
        }
    }

    #[test]
    fn closed_rectangle_gives_its_four_corners(
        x0 in 0u32..10, y0 in 0u32..10, w in 4u32..40, h in 4u32..40, frac in 0.0f64..1.0,
    ) {
        let mut img = GrayImage::new(x0 + w + 3, y0 + h + 3);
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                img.put_pixel(x, y, Luma([255]));
            }
        }
        let mut tracer = ContourTracer::new();
        let c = &tracer.trace(&img, RetrievalMode::External, ApproxMethod::None).unwrap()[0];
        // Any tolerance below half the shorter side keeps exactly the corners.
        let eps = 0.5 + frac * (0.49 * f64::from(w.min(h) - 1) - 0.5).max(0.0);
        let quad = approx_poly_dp(&c.points, eps, true).unwrap();
        let (x0, y0, x1, y1) = (x0 as i32, y0 as i32, (x0 + w - 1) as i32, (y0 + h - 1) as i32);
        let mut got = quad.clone();
        got.sort();
        let mut want = vec![
            Point::new(x0, y0), Point::new(x0, y1), Point::new(x1, y0), Point::new(x1, y1),
        ];
        want.sort();
        prop_assert_eq!(got, want, "eps {}", eps);
        prop_assert_eq!(arc_length(&quad, true), f64::from(2 * (w - 1 + h - 1)));
    }
}
