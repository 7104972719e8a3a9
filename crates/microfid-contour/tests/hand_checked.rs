//! Tiny images whose contours are worked out by hand from the Suzuki–Abe rules (start pixel,
//! clockwise search for the last pixel, counter-clockwise following, OpenCV output order).

#![allow(clippy::unwrap_used)] // Test/measurement code: a failed unwrap is a failed run.

use image::{GrayImage, Luma};
use microfid_contour::{
    ApproxMethod, Contour, ContourTracer, Point, Rect, RetrievalMode, approx_poly_dp, find_contours,
};

fn image(w: u32, h: u32, fg: &[(u32, u32)]) -> GrayImage {
    let mut img = GrayImage::new(w, h);
    for &(x, y) in fg {
        img.put_pixel(x, y, Luma([255]));
    }
    img
}

fn fill(img: &mut GrayImage, x0: u32, y0: u32, x1: u32, y1: u32, v: u8) {
    for y in y0..y1 {
        for x in x0..x1 {
            img.put_pixel(x, y, Luma([v]));
        }
    }
}

fn pts(v: &[(i32, i32)]) -> Vec<Point> {
    v.iter().map(|&(x, y)| Point::new(x, y)).collect()
}

fn trace(img: &GrayImage, mode: RetrievalMode, method: ApproxMethod) -> Vec<Contour> {
    find_contours(img, mode, method).unwrap()
}

#[test]
fn empty_images_have_no_contours() {
    for (w, h) in [(0, 0), (0, 5), (5, 0), (4, 3)] {
        let img = GrayImage::new(w, h);
        assert!(trace(&img, RetrievalMode::Tree, ApproxMethod::None).is_empty());
    }
}

#[test]
fn single_pixel() {
    let img = image(5, 5, &[(2, 2)]);
    for method in [ApproxMethod::None, ApproxMethod::Simple] {
        let c = trace(&img, RetrievalMode::Tree, method);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].points, pts(&[(2, 2)]));
        assert!(!c[0].is_hole);
        assert_eq!(c[0].hierarchy(), [-1, -1, -1, -1]);
        assert_eq!(
            c[0].bbox,
            Rect {
                x: 2,
                y: 2,
                width: 1,
                height: 1
            }
        );
    }
}

#[test]
fn horizontal_line_goes_out_and_back() {
    let fg: Vec<(u32, u32)> = (1..8).map(|x| (x, 2)).collect();
    let img = image(9, 5, &fg);
    let none = trace(&img, RetrievalMode::List, ApproxMethod::None);
    assert_eq!(none.len(), 1);
    // Out along the line to (7, 2), back to (2, 2); (1, 2) is not repeated.
    let mut expected: Vec<(i32, i32)> = (1..8).map(|x| (x, 2)).collect();
    expected.extend((2..7).rev().map(|x| (x, 2)));
    assert_eq!(none[0].points, pts(&expected));
    let simple = trace(&img, RetrievalMode::List, ApproxMethod::Simple);
    assert_eq!(simple[0].points, pts(&[(1, 2), (7, 2)]));
}

#[test]
fn square_is_traced_counter_clockwise_from_its_top_left_corner() {
    let mut img = GrayImage::new(10, 10);
    fill(&mut img, 2, 2, 8, 8, 255);
    let c = trace(&img, RetrievalMode::Tree, ApproxMethod::Simple);
    assert_eq!(c.len(), 1);
    // Down the left side first (counter-clockwise on screen).
    assert_eq!(c[0].points, pts(&[(2, 2), (2, 7), (7, 7), (7, 2)]));
    let none = trace(&img, RetrievalMode::Tree, ApproxMethod::None);
    assert_eq!(none[0].points.len(), 20);
    assert_eq!(none[0].points[1], Point::new(2, 3));
    // Closed: the far-pair search goes (2,2) → (7,7) → (2,2) → (7,7), so the split is at the
    // start pixel and the output starts there: exactly the four corners.
    assert_eq!(
        approx_poly_dp(&none[0].points, 1.0, true).unwrap(),
        pts(&[(2, 2), (2, 7), (7, 7), (7, 2)])
    );
    // Open (textbook behaviour): both end pixels are kept, giving five vertices.
    assert_eq!(
        approx_poly_dp(&none[0].points, 1.0, false).unwrap(),
        pts(&[(2, 2), (2, 7), (7, 7), (7, 2), (3, 2)])
    );
}

#[test]
fn ring_has_an_outer_border_and_a_clockwise_hole() {
    let mut img = GrayImage::new(12, 12);
    fill(&mut img, 2, 2, 10, 10, 255);
    fill(&mut img, 4, 4, 8, 8, 0);
    let c = trace(&img, RetrievalMode::Tree, ApproxMethod::Simple);
    assert_eq!(c.len(), 2);
    assert!(!c[0].is_hole);
    assert_eq!(c[0].points, pts(&[(2, 2), (2, 9), (9, 9), (9, 2)]));
    assert!(c[1].is_hole);
    // Starts at the pixel left of the hole's first background pixel (4, 4), goes up-right.
    assert_eq!(
        c[1].points,
        pts(&[
            (3, 4),
            (4, 3),
            (7, 3),
            (8, 4),
            (8, 7),
            (7, 8),
            (4, 8),
            (3, 7)
        ])
    );
    assert_eq!(c[0].hierarchy(), [-1, -1, 1, -1]);
    assert_eq!(c[1].hierarchy(), [-1, -1, -1, 0]);
    // LIST: same contours, no nesting; EXTERNAL: the hole is dropped.
    let list = trace(&img, RetrievalMode::List, ApproxMethod::Simple);
    assert_eq!(list.len(), 2);
    assert!(
        list.iter()
            .all(|c| c.parent.is_none() && c.first_child.is_none())
    );
    let ext = trace(&img, RetrievalMode::External, ApproxMethod::Simple);
    assert_eq!(ext.len(), 1);
    assert_eq!(ext[0].points, c[0].points);
}

#[test]
fn nested_shapes_form_a_tree_and_two_level_ccomp() {
    // Ring containing a ring containing a solid square.
    let mut img = GrayImage::new(30, 30);
    fill(&mut img, 1, 1, 29, 29, 255);
    fill(&mut img, 4, 4, 26, 26, 0);
    fill(&mut img, 7, 7, 23, 23, 255);
    fill(&mut img, 10, 10, 20, 20, 0);
    fill(&mut img, 13, 13, 17, 17, 255);
    let tree = trace(&img, RetrievalMode::Tree, ApproxMethod::Simple);
    assert_eq!(tree.len(), 5);
    // Depth-first order: outer 0 ⊃ hole 1 ⊃ outer 2 ⊃ hole 3 ⊃ outer 4.
    for (i, c) in tree.iter().enumerate() {
        assert_eq!(c.is_hole, i % 2 == 1, "contour {i}");
        assert_eq!(c.parent, i.checked_sub(1), "contour {i}");
        assert_eq!(c.first_child, (i < 4).then_some(i + 1), "contour {i}");
    }
    assert_eq!(
        tree[4].points,
        pts(&[(13, 13), (13, 16), (16, 16), (16, 13)])
    );
    let ccomp = trace(&img, RetrievalMode::CComp, ApproxMethod::Simple);
    assert_eq!(ccomp.len(), 5);
    for c in &ccomp {
        match c.parent {
            None => assert!(!c.is_hole),
            Some(p) => {
                assert!(c.is_hole);
                assert!(!ccomp[p].is_hole && ccomp[p].parent.is_none());
            }
        }
    }
    let ext = trace(&img, RetrievalMode::External, ApproxMethod::Simple);
    assert_eq!(ext.len(), 1);
}

#[test]
fn foreground_touching_the_border_is_traced_through_edge_pixels() {
    let img = {
        let mut i = GrayImage::new(7, 6);
        fill(&mut i, 0, 0, 7, 6, 255);
        i
    };
    let c = trace(&img, RetrievalMode::Tree, ApproxMethod::Simple);
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].points, pts(&[(0, 0), (0, 5), (6, 5), (6, 0)]));
    // A column on the left edge: traced down and back up.
    let img = image(4, 4, &[(0, 0), (0, 1), (0, 2), (0, 3)]);
    let c = trace(&img, RetrievalMode::List, ApproxMethod::None);
    assert_eq!(c.len(), 1);
    assert_eq!(
        c[0].points,
        pts(&[(0, 0), (0, 1), (0, 2), (0, 3), (0, 2), (0, 1)])
    );
}

#[test]
fn diagonal_pixels_are_one_component_and_diagonal_holes_are_two() {
    let img = image(5, 5, &[(1, 1), (2, 2), (3, 3)]);
    let c = trace(&img, RetrievalMode::List, ApproxMethod::None);
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].points, pts(&[(1, 1), (2, 2), (3, 3), (2, 2)]));
    // Background is 4-connected: two diagonal background pixels are two holes.
    let mut img = GrayImage::new(6, 6);
    fill(&mut img, 0, 0, 6, 6, 255);
    img.put_pixel(2, 2, Luma([0]));
    img.put_pixel(3, 3, Luma([0]));
    let c = trace(&img, RetrievalMode::Tree, ApproxMethod::None);
    assert_eq!(c.len(), 3);
    assert_eq!(c.iter().filter(|c| c.is_hole).count(), 2);
    assert!(c.iter().filter(|c| c.is_hole).all(|h| h.parent == Some(0)));
}

#[test]
fn list_order_is_reverse_raster_order_of_start_pixels() {
    let img = image(9, 6, &[(1, 1), (6, 1), (3, 4)]);
    let c = trace(&img, RetrievalMode::List, ApproxMethod::None);
    let starts: Vec<Point> = c.iter().map(|c| c.points[0]).collect();
    assert_eq!(starts, pts(&[(3, 4), (6, 1), (1, 1)]));
    let h: Vec<[i32; 4]> = c.iter().map(Contour::hierarchy).collect();
    assert_eq!(h, [[1, -1, -1, -1], [2, 0, -1, -1], [-1, 1, -1, -1]]);
}

#[test]
fn tracer_reuse_gives_the_same_results_as_a_fresh_tracer() {
    let mut big = GrayImage::new(64, 48);
    fill(&mut big, 3, 3, 40, 30, 255);
    fill(&mut big, 10, 10, 20, 20, 0);
    fill(&mut big, 50, 5, 60, 45, 255);
    let small = image(6, 5, &[(1, 1), (2, 1), (4, 3)]);
    let mut tracer = ContourTracer::new();
    for img in [&big, &small, &big, &small] {
        for mode in [RetrievalMode::Tree, RetrievalMode::List] {
            let reused = tracer
                .trace(img, mode, ApproxMethod::Simple)
                .unwrap()
                .to_vec();
            assert_eq!(reused, trace(img, mode, ApproxMethod::Simple));
            assert_eq!(tracer.contours(), &reused[..]);
            assert_eq!(
                tracer.hierarchy(),
                reused.iter().map(Contour::hierarchy).collect::<Vec<_>>()
            );
        }
    }
}

#[test]
fn input_values_other_than_255_count_as_foreground() {
    let mut img = image(5, 5, &[(1, 1), (2, 1)]);
    img.put_pixel(2, 1, Luma([1]));
    img.put_pixel(3, 1, Luma([128]));
    let c = trace(&img, RetrievalMode::List, ApproxMethod::Simple);
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].points, pts(&[(1, 1), (3, 1)]));
}
