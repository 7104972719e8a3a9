//! Unit tests of the pattern fit: the analytic derivatives against finite differences, and the
//! fit on a rendered marker.

use super::model::{Lines, share};
use super::*;

/// A tilted, rotated marker's starting geometry and a pattern with bright and dark cells.
fn geometry() -> (Frame, GVec, Pattern) {
    let corners = [
        Point2::new(40.3, 30.7),
        Point2::new(101.2, 38.1),
        Point2::new(95.4, 88.9),
        Point2::new(37.6, 84.2),
    ];
    let frame = Frame::of(&corners).expect("a quad");
    let h = cell_homography(&corners).expect("a homography");
    let mut theta = frame.theta_of(&h).expect("invertible");
    theta[SIGMA] = 1.3;
    let mut bright = [[true; 6]; 6];
    for (j, row) in bright.iter_mut().enumerate().take(5).skip(1) {
        for (i, cell) in row.iter_mut().enumerate().take(5).skip(1) {
            *cell = (i * 7 + j * 3) % 3 == 0;
        }
    }
    (frame, theta, Pattern::new(&bright, false))
}

#[test]
fn share_gradient_matches_finite_differences() {
    let (frame, theta, pattern) = geometry();
    let h = frame.homography_of(&theta).expect("invertible");
    let mut checked = 0;
    // Points on and near the outer border and internal boundaries, in cell coordinates.
    for &(u, v) in &[
        (0.05, 2.5),
        (-0.2, 3.3),
        (1.02, 1.1),
        (2.9, 0.98),
        (4.1, 4.05),
        (5.95, 5.9),
        (3.0, 6.1),
        (2.5, 2.02),
    ] {
        let p = h * Vector3::new(u, v, 1.0);
        let (x, y) = frame.normalise(p.x / p.z, p.y / p.z);
        let cell = (u.floor() as i32, v.floor() as i32);
        let lines = Lines::new(&theta, frame.s).expect("lines");
        let (s0, g) = share(&lines, &pattern, (x, y), cell, true);
        assert!((0.0..=1.0).contains(&s0));
        for k in 0..NG {
            let eps = if k == SIGMA { 1e-6 } else { 1e-7 };
            let mut tp = theta;
            let mut tm = theta;
            tp[k] += eps;
            tm[k] -= eps;
            let sp = share(
                &Lines::new(&tp, frame.s).expect("lines"),
                &pattern,
                (x, y),
                cell,
                false,
            )
            .0;
            let sm = share(
                &Lines::new(&tm, frame.s).expect("lines"),
                &pattern,
                (x, y),
                cell,
                false,
            )
            .0;
            let numeric = (sp - sm) / (2.0 * eps);
            let tol = 1e-5 * (1.0 + numeric.abs());
            assert!(
                (numeric - g[k]).abs() < tol,
                "parameter {k} at ({u}, {v}): analytic {} numeric {numeric}",
                g[k]
            );
            checked += usize::from(g[k] != 0.0);
        }
    }
    assert!(
        checked > 20,
        "too few non-zero derivatives checked: {checked}"
    );
}

#[test]
fn lines_are_the_cell_boundaries() {
    let (frame, theta, _) = geometry();
    let h = frame.homography_of(&theta).expect("invertible");
    let lines = Lines::new(&theta, frame.s).expect("lines");
    for k in -2..=8 {
        for t in [0.3, 2.7, 5.1] {
            let on_u = h * Vector3::new(f64::from(k), t, 1.0);
            let (x, y) = frame.normalise(on_u.x / on_u.z, on_u.y / on_u.z);
            let d = lines.distance(false, k, x, y).expect("in range");
            assert!(d.abs() < 1e-9, "u = {k}: {d}");
            let on_v = h * Vector3::new(t, f64::from(k), 1.0);
            let (x, y) = frame.normalise(on_v.x / on_v.z, on_v.y / on_v.z);
            assert!(lines.distance(true, k, x, y).expect("in range").abs() < 1e-9);
        }
    }
    // Positive where u > k.
    let p = h * Vector3::new(3.5, 3.0, 1.0);
    let (x, y) = frame.normalise(p.x / p.z, p.y / p.z);
    assert!(lines.distance(false, 3, x, y).expect("in range") > 0.0);
    assert!(lines.distance(false, 4, x, y).expect("in range") < 0.0);
}

#[test]
fn homography_round_trips_through_the_parameters() {
    let (frame, theta, _) = geometry();
    let h = frame.homography_of(&theta).expect("invertible");
    let back = frame.theta_of(&h).expect("invertible");
    for k in 0..SIGMA {
        assert!((back[k] - theta[k]).abs() < 1e-9);
    }
}
