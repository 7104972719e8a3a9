//! Pose benchmarks: 4-point homography, single-marker IPPE + refinement, 48-point board PnP.
//!
//! Run: `cargo bench -p microfid-benches --bench pose -- --warm-up-time 1 --measurement-time 3`

#![allow(missing_docs)] // criterion_group! generates undocumented functions.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use microfid_camera::frame::{Board, Camera, Marker};
use microfid_camera::nalgebra::{Point2, Point3, Vector2, Vector3};
use microfid_camera::{CameraModel, Distortion, Pose};
use microfid_pose::{homography_dlt, solve_planar_pnp, solve_square_marker, square_marker_points};

fn camera() -> CameraModel {
    CameraModel {
        distortion: Distortion {
            k1: -0.12,
            k2: 0.05,
            p1: 0.0008,
            p2: -0.0005,
            k3: -0.01,
        },
        ..CameraModel::pinhole(2000.0, 2010.0, 650.0, 470.0)
    }
}

fn bench_pose(c: &mut Criterion) {
    let cam = camera();

    let src = [
        Point2::new(0.0, 0.0),
        Point2::new(6.0, 0.0),
        Point2::new(6.0, 6.0),
        Point2::new(0.0, 6.0),
    ];
    let dst = [
        Point2::new(312.4, 208.1),
        Point2::new(371.9, 211.7),
        Point2::new(368.2, 270.3),
        Point2::new(309.8, 266.0),
    ];
    c.bench_function("homography_dlt 4 points", |b| {
        b.iter(|| homography_dlt(black_box(&src), black_box(&dst)))
    });

    // A 60 px marker tilted by about 35°, seen through a distorted lens, corners with noise.
    let marker: Pose<Marker, Camera> =
        Pose::from_rvec_tvec(&Vector3::new(2.9, 0.5, 0.3), &Vector3::new(2.0, -1.5, 33.0));
    let clean = cam
        .project_points(&marker, &square_marker_points(1.0))
        .expect("in front");
    let noise = [0.03, -0.02, 0.01, 0.04, -0.03, 0.02, 0.0, -0.01];
    let corners: [Point2<f64>; 4] =
        std::array::from_fn(|i| clean[i] + Vector2::new(noise[2 * i], noise[2 * i + 1]));
    c.bench_function("IPPE + LM refinement, one marker", |b| {
        b.iter(|| solve_square_marker(black_box(&cam), 1.0, black_box(&corners)))
    });

    let object: Vec<Point3<f64>> = (0..6)
        .flat_map(|r| (0..8).map(move |col| Point3::new(col as f64, r as f64, 0.0)))
        .collect();
    let board: Pose<Board, Camera> = Pose::from_rvec_tvec(
        &Vector3::new(2.7, 0.4, 0.1),
        &Vector3::new(-3.0, -2.0, 40.0),
    );
    let image: Vec<Point2<f64>> = cam
        .project_points(&board, &object)
        .expect("in front")
        .iter()
        .enumerate()
        .map(|(i, p)| p + Vector2::new(noise[i % 8], noise[(i + 3) % 8]))
        .collect();
    c.bench_function("board PnP 48 points (IPPE + LM)", |b| {
        b.iter(|| solve_planar_pnp::<Board>(black_box(&cam), black_box(&object), black_box(&image)))
    });
}

criterion_group!(benches, bench_pose);
criterion_main!(benches);
