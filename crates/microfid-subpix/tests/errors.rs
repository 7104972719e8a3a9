//! Typed errors for invalid inputs.
#![allow(clippy::unwrap_used)] // Test/measurement code: a failure should panic loudly.

mod common;

use common::{Conditions, Pose, Shape, render};
use image::GrayImage;
use microfid_subpix::{
    CornerStatus, CornerSubPix, QuadRefineParams, SubpixError, TermCriteria, refine_quad,
};
use nalgebra::Point2;

fn square_image() -> (GrayImage, [Point2<f64>; 4]) {
    let pose = Pose {
        centre: Point2::new(50.3, 49.6),
        side: 60.0,
        angle: 0.2,
        tilt: (0.0, 0.0),
    };
    let cond = Conditions {
        background: 40.0,
        blur_sigma: 1.0,
        noise_sigma: 0.0,
        seed: 0,
    };
    let img = render(
        100,
        100,
        &[Shape {
            poly: pose.corners().to_vec(),
            value: 210.0,
        }],
        cond,
    );
    (img, pose.corners())
}

fn p(x: f64, y: f64) -> Point2<f64> {
    Point2::new(x, y)
}

#[test]
fn refine_quad_rejects_non_finite_corners() {
    let (img, mut q) = square_image();
    q[2].y = f64::NAN;
    let e = refine_quad(&img, &q, &QuadRefineParams::for_cell_size(10.0)).unwrap_err();
    assert!(
        matches!(e, SubpixError::NonFinite { index: 2, .. }),
        "{e:?}"
    );
}

#[test]
fn refine_quad_rejects_bowtie_and_tiny_quads() {
    let (img, q) = square_image();
    let params = QuadRefineParams::for_cell_size(10.0);
    let bowtie = [q[0], q[2], q[1], q[3]];
    let e = refine_quad(&img, &bowtie, &params).unwrap_err();
    assert!(matches!(e, SubpixError::DegenerateQuad { .. }), "{e:?}");
    let tiny = [p(50.0, 50.0), p(52.0, 50.0), p(52.0, 52.0), p(50.0, 52.0)];
    let e = refine_quad(&img, &tiny, &params).unwrap_err();
    assert!(matches!(e, SubpixError::DegenerateQuad { .. }), "{e:?}");
}

#[test]
fn refine_quad_rejects_quads_at_the_image_border() {
    let (img, q) = square_image();
    let shifted = q.map(|c| p(c.x - 18.0, c.y));
    let e = refine_quad(&img, &shifted, &QuadRefineParams::for_cell_size(10.0)).unwrap_err();
    assert!(matches!(e, SubpixError::TooCloseToBorder { .. }), "{e:?}");
}

#[test]
fn refine_quad_reports_missing_edges() {
    let flat = GrayImage::from_pixel(100, 100, image::Luma([90]));
    let (_, q) = square_image();
    let e = refine_quad(&flat, &q, &QuadRefineParams::for_cell_size(10.0)).unwrap_err();
    assert!(matches!(e, SubpixError::TooFewEdgeSamples { .. }), "{e:?}");
}

#[test]
fn refine_quad_reports_parallel_neighbouring_edges() {
    // A bright triangle; the quad puts two neighbouring edges on its straight base, whose
    // fitted lines then coincide.
    let tri = vec![p(10.0, 30.0), p(90.0, 30.0), p(50.0, 70.0)];
    let cond = Conditions {
        background: 40.0,
        blur_sigma: 1.0,
        noise_sigma: 0.0,
        seed: 0,
    };
    let img = render(
        100,
        100,
        &[Shape {
            poly: tri,
            value: 210.0,
        }],
        cond,
    );
    let quad = [p(10.0, 30.0), p(50.0, 29.6), p(90.0, 30.0), p(50.0, 70.0)];
    let params = QuadRefineParams {
        polarity: None,
        ..QuadRefineParams::for_cell_size(6.0)
    };
    let e = refine_quad(&img, &quad, &params).unwrap_err();
    assert!(
        matches!(
            e,
            SubpixError::ParallelEdges {
                first: 0,
                second: 1
            }
        ),
        "{e:?}"
    );
}

#[test]
fn quad_params_are_validated() {
    let (img, q) = square_image();
    let mut params = QuadRefineParams::for_cell_size(10.0);
    params.half_range = -1.0;
    let e = refine_quad(&img, &q, &params).unwrap_err();
    assert!(
        matches!(
            e,
            SubpixError::InvalidParameter {
                name: "half_range",
                ..
            }
        ),
        "{e:?}"
    );
    let params = QuadRefineParams {
        iterations: 0,
        ..QuadRefineParams::for_cell_size(10.0)
    };
    assert!(params.validate().is_err());
}

#[test]
fn corner_sub_pix_rejects_bad_inputs() {
    let (img, _) = square_image();
    let crit = TermCriteria::new(30, 0.001);
    let csp = CornerSubPix::new((5, 5), None, crit).unwrap();
    let e = csp.refine_point(&img, p(f64::INFINITY, 3.0)).unwrap_err();
    assert!(matches!(e, SubpixError::NonFinite { .. }), "{e:?}");
    // OpenCV rounds before testing: -0.4 is pixel 0 (inside), 99.6 is pixel 100 (outside).
    assert!(csp.refine_point(&img, p(-0.4, 10.0)).is_ok());
    let e = csp.refine_point(&img, p(99.6, 10.0)).unwrap_err();
    assert!(matches!(e, SubpixError::OutsideImage { .. }), "{e:?}");
    let mut pts = [p(20.0, 20.0), p(-3.0, 4.0)];
    let e = csp.refine(&img, &mut pts).unwrap_err();
    assert!(
        matches!(e, SubpixError::OutsideImage { index: 1, .. }),
        "{e:?}"
    );
    let small = GrayImage::new(14, 40);
    let e = csp.refine_point(&small, p(7.0, 7.0)).unwrap_err();
    assert!(matches!(e, SubpixError::ImageTooSmall { .. }), "{e:?}");
}

#[test]
fn corner_sub_pix_parameters_are_validated() {
    let crit = TermCriteria::new(30, 0.001);
    assert!(CornerSubPix::new((0, 5), None, crit).is_err());
    assert!(CornerSubPix::new((5, 5), Some((5, 1)), crit).is_err());
    assert!(CornerSubPix::new((5, 5), Some((4, 4)), crit).is_ok());
    assert!(CornerSubPix::new((5, 5), None, TermCriteria::new(0, 0.1)).is_err());
    assert!(CornerSubPix::new((5, 5), None, TermCriteria::new(5, -1.0)).is_err());
    assert!(CornerSubPix::new((5, 5), None, TermCriteria::new(5, f64::NAN)).is_err());
}

#[test]
fn corner_sub_pix_reports_flat_windows_as_singular() {
    let flat = GrayImage::from_pixel(40, 40, image::Luma([90]));
    let csp = CornerSubPix::new((5, 5), None, TermCriteria::default()).unwrap();
    let r = csp.refine_point(&flat, p(20.2, 19.7)).unwrap();
    assert_eq!(r.status, CornerStatus::Singular);
    assert_eq!(r.point, p(20.2, 19.7));
    assert_eq!(r.iterations, 0);
}
