//! Where `imageproc` 0.27 (evaluated as an alternative) differs from OpenCV and from this crate.
//! These tests pin down the reasons given in the crate documentation for not using it.

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use image::{GrayImage, Luma};
use imageproc::contours::{BorderType, find_contours as ip_find_contours};
use imageproc::geometry::approximate_polygon_dp;
use imageproc::point::Point as IpPoint;
use microfid_contour::{ApproxMethod, Point, RetrievalMode, approx_poly_dp, find_contours};

fn ip_contours(img: &GrayImage) -> Vec<(Vec<Point>, bool)> {
    ip_find_contours::<i32>(img)
        .into_iter()
        .map(|c| {
            (
                c.points.iter().map(|p| Point::new(p.x, p.y)).collect(),
                c.border_type == BorderType::Hole,
            )
        })
        .collect()
}

fn ours(img: &GrayImage) -> Vec<(Vec<Point>, bool)> {
    find_contours(img, RetrievalMode::List, ApproxMethod::None)
        .unwrap()
        .into_iter()
        .map(|c| (c.points, c.is_hole))
        .collect()
}

fn blobs(w: u32, h: u32, seed: u64, margin: u32) -> GrayImage {
    // Small deterministic LCG so the test needs no extra dependency.
    let mut s = seed;
    let mut next = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 33) as u32
    };
    let mut img = GrayImage::new(w, h);
    for _ in 0..12 {
        let (rw, rh) = (2 + next() % 9, 2 + next() % 9);
        let x0 = margin + next() % (w - 2 * margin - rw);
        let y0 = margin + next() % (h - 2 * margin - rh);
        let v = if next() % 4 == 0 { 0 } else { 255 };
        for y in y0..y0 + rh {
            for x in x0..x0 + rw {
                img.put_pixel(x, y, Luma([v]));
            }
        }
    }
    img
}

#[test]
fn away_from_the_image_edge_imageproc_finds_the_same_borders_in_reverse_order() {
    for seed in 0..20 {
        let img = blobs(48, 40, seed, 1);
        let mut theirs = ip_contours(&img);
        theirs.reverse();
        assert_eq!(ours(&img), theirs, "seed {seed}");
    }
}

#[test]
fn imageproc_reports_a_component_on_the_left_edge_as_a_hole() {
    // A bar along the left edge: OpenCV (and this crate) trace it through the edge pixels.
    let mut img = GrayImage::new(6, 6);
    for y in 1..5 {
        img.put_pixel(0, y, Luma([255]));
        img.put_pixel(1, y, Luma([255]));
    }
    let o = ours(&img);
    assert_eq!(o.len(), 1);
    assert_eq!(o[0].0[0], Point::new(0, 1));
    assert!(!o[0].1);
    // imageproc does not pad: column 0 never starts an outer border, and the first pixel with
    // background on its right starts a "hole" with no parent.
    let t = ip_contours(&img);
    assert_eq!(t.len(), 1, "imageproc changed; revisit the crate docs");
    assert!(
        t[0].1,
        "imageproc now finds the outer border; revisit the crate docs"
    );
    assert_eq!(t[0].0[0], Point::new(1, 1));
}

#[test]
fn imageproc_dp_keeps_the_start_pixel_of_a_closed_contour() {
    // A diamond traced from its top vertex is fine for both; a square whose border starts in
    // the middle of a side is not: imageproc splits at the start pixel, OpenCV does not.
    let mut img = GrayImage::new(12, 12);
    for y in 2..10 {
        for x in 2..10 {
            img.put_pixel(x, y, Luma([255]));
        }
    }
    let contour = &find_contours(&img, RetrievalMode::External, ApproxMethod::None).unwrap()[0];
    // Rotate so that the sequence starts in the middle of the left side.
    let mut pts = contour.points.clone();
    pts.rotate_left(3);
    assert_eq!(pts[0], Point::new(2, 5));
    let quad = approx_poly_dp(&pts, 1.0, true).unwrap();
    assert_eq!(quad.len(), 4);
    let ip: Vec<IpPoint<i32>> = pts.iter().map(|p| IpPoint::new(p.x, p.y)).collect();
    let ip_quad = approximate_polygon_dp(&ip, 1.0, true);
    assert!(ip_quad.iter().any(|p| (p.x, p.y) == (2, 5)));
    assert_eq!(ip_quad.len(), 5);
}
