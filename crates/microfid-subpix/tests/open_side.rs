//! A quad one of whose edges something of its own colour covers from outside (a trace or pad
//! touching a marker): `QuadRefineParams::open_side` and `refine_quad_with_fixed_side`.
#![allow(clippy::unwrap_used)] // Test code: a failure should panic loudly.

mod common;

use common::{Conditions, Shape, render};
use microfid_subpix::{QuadRefineParams, SubpixError, refine_quad, refine_quad_with_fixed_side};
use nalgebra::Point2;

/// A 60 px square (level 210 on 40, blur 1, noise 2) with corners at `x0 + {0, 60}`,
/// `y0 + {0, 60}`, and a rectangle of the same level against its right side (edge 1) from
/// `y0 + ya` to `y0 + yb`, 30 px wide.
fn scene(ya: f64, yb: f64) -> (image::GrayImage, [Point2<f64>; 4]) {
    let (x0, y0) = (20.3, 20.6);
    let corners = [
        Point2::new(x0, y0),
        Point2::new(x0 + 60.0, y0),
        Point2::new(x0 + 60.0, y0 + 60.0),
        Point2::new(x0, y0 + 60.0),
    ];
    let rect = vec![
        Point2::new(x0 + 60.0, y0 + ya),
        Point2::new(x0 + 90.0, y0 + ya),
        Point2::new(x0 + 90.0, y0 + yb),
        Point2::new(x0 + 60.0, y0 + yb),
    ];
    let shapes = [
        Shape {
            poly: corners.to_vec(),
            value: 210.0,
        },
        Shape {
            poly: rect,
            value: 210.0,
        },
    ];
    let cond = Conditions {
        background: 40.0,
        blur_sigma: 1.0,
        noise_sigma: 2.0,
        seed: 3,
    };
    (render(130, 110, &shapes, cond), corners)
}

fn worst(a: &[Point2<f64>; 4], b: &[Point2<f64>; 4]) -> f64 {
    (0..4).map(|i| (a[i] - b[i]).norm()).fold(0.0, f64::max)
}

/// The corners 1.5 px off, as a traced outline gives them.
fn start(truth: &[Point2<f64>; 4]) -> [Point2<f64>; 4] {
    let d = [(1.2, -0.9), (-1.0, 1.1), (0.8, 1.3), (-1.4, -0.6)];
    std::array::from_fn(|i| truth[i] + nalgebra::Vector2::new(d[i].0, d[i].1))
}

#[test]
fn a_trace_on_the_open_side_is_left_out_of_the_fit() {
    let (img, truth) = scene(22.0, 38.0);
    let mut params = QuadRefineParams::for_cell_size(10.0);
    params.open_side = Some(1);
    let open = refine_quad(&img, &start(&truth), &params).unwrap();
    let e = worst(&open.corners, &truth);
    assert!(e < 0.06, "open side: worst corner {e:.3} px");
    let hidden = open.edges[1].hidden;
    assert!((0.3..0.5).contains(&hidden), "hidden share {hidden:.2}");
    assert!(
        open.edges
            .iter()
            .enumerate()
            .all(|(i, f)| i == 1 || f.hidden == 0.0)
    );
}

#[test]
fn a_side_covered_all_along_is_an_error_or_kept_fixed() {
    // A pad flush against the whole right side, wider than it.
    let (img, truth) = scene(-15.0, 75.0);
    let mut params = QuadRefineParams::for_cell_size(10.0);
    params.open_side = Some(1);
    let err = refine_quad(&img, &start(&truth), &params).unwrap_err();
    assert!(
        matches!(err, SubpixError::HiddenEdge { edge: 1, .. }),
        "{err}"
    );
    // With the hidden side's line given (here the true one), the other three are fitted.
    let mut given = start(&truth);
    given[1] = truth[1] + nalgebra::Vector2::new(0.0, 1.0);
    given[2] = truth[2] + nalgebra::Vector2::new(0.0, -1.2);
    let fixed = refine_quad_with_fixed_side(&img, &given, 1, &params).unwrap();
    let e = worst(&fixed.corners, &truth);
    assert!(e < 0.06, "fixed side: worst corner {e:.3} px");
    assert_eq!(fixed.edges[1].hidden, 1.0);
    // The corners on the fixed side stay on its line x = 80.3.
    for c in [fixed.corners[1], fixed.corners[2]] {
        assert!((c.x - 80.3).abs() < 1e-6, "{c:?}");
    }
}
