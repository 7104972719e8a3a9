//! Accuracy of single-marker pose under Gaussian corner noise.
//!
//! Exact corners of a marker of side 1 (about 60 px on the image) are projected through the
//! camera model and Gaussian noise of σ px is added to every coordinate (corner-noise
//! simulation, not rendered images). Prints a Markdown table per camera.
//!
//! ```text
//! cargo run --release -p microfid-pose --example pose_accuracy [trials per cell, default 2000]
//! ```

use microfid_camera::frame::{Camera, Marker};
use microfid_camera::{CameraModel, Distortion, Pose, rvec_to_matrix};
use microfid_pose::{pose_covariance, solve_square_marker, square_marker_points};
use nalgebra::{Point2, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// A unit marker centred at `centre`, facing the camera, tilted by `tilt` rad about a random
/// in-plane axis and spun randomly about its normal.
fn facing_pose(rng: &mut StdRng, centre: Vector3<f64>, tilt: f64) -> Pose<Marker, Camera> {
    let face = rvec_to_matrix(&Vector3::new(std::f64::consts::PI, 0.0, 0.0));
    let spin = rvec_to_matrix(&Vector3::new(
        0.0,
        0.0,
        rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
    ));
    let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let tilt = rvec_to_matrix(&(Vector3::new(a.cos(), a.sin(), 0.0) * tilt));
    let rot = tilt * face * spin;
    Pose::new(rot, centre - rot * Vector3::new(0.5, 0.5, 0.0))
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

struct Cell {
    rot_deg: Vec<f64>,
    trans_rel: Vec<f64>,
    correct: Vec<bool>,
    ratio: Vec<f64>,
    gap: Vec<f64>,
    predicted_rot_deg: f64,
}

fn run(
    camera: &CameraModel,
    depth: f64,
    tilt_deg: f64,
    sigma: f64,
    trials: usize,
    seed: u64,
) -> Cell {
    let mut rng = StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma.max(1e-300)).expect("valid sigma");
    let f = camera.intrinsics.fx;
    let mut cell = Cell {
        rot_deg: vec![],
        trans_rel: vec![],
        correct: vec![],
        ratio: vec![],
        gap: vec![],
        predicted_rot_deg: 0.0,
    };
    let mut predicted = Vec::new();
    for _ in 0..trials {
        let px = Vector3::new(
            rng.random_range(-400.0..400.0),
            rng.random_range(-300.0..300.0),
            f,
        );
        let truth = facing_pose(&mut rng, px / f * depth, tilt_deg.to_radians());
        let clean = camera
            .project_points(&truth, &square_marker_points(1.0))
            .expect("in front");
        let mut corners = [Point2::origin(); 4];
        for (c, p) in corners.iter_mut().zip(&clean) {
            *c = if sigma > 0.0 {
                p + nalgebra::Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng))
            } else {
                *p
            };
        }
        let Ok(solved) = solve_square_marker(camera, 1.0, &corners) else {
            continue;
        };
        let best_err = solved.best.pose.rotation_angle_to(&truth);
        let alt_err = solved
            .alternative
            .map_or(f64::INFINITY, |a| a.pose.rotation_angle_to(&truth));
        cell.rot_deg.push(best_err.to_degrees());
        cell.trans_rel
            .push((solved.best.pose.tvec() - truth.tvec()).norm() / truth.tvec().norm());
        cell.correct.push(best_err <= alt_err);
        cell.ratio.push(solved.error_ratio);
        cell.gap.push(if sigma > 0.0 {
            solved.chi2_gap(sigma)
        } else {
            f64::INFINITY
        });
        if sigma > 0.0
            && let Ok(cov) = pose_covariance(camera, &truth, &square_marker_points(1.0), sigma)
        {
            predicted.push(cov.rotation_angle_std().to_degrees());
        }
    }
    cell.predicted_rot_deg = rms(&predicted);
    cell
}

/// (share of frames passing `pass`, share of those where the choice was right).
fn clear_share(cell: &Cell, pass: impl Fn(usize) -> bool) -> String {
    let idx: Vec<usize> = (0..cell.correct.len()).filter(|&i| pass(i)).collect();
    let ok = idx.iter().filter(|&&i| cell.correct[i]).count();
    let share = 100.0 * idx.len() as f64 / cell.correct.len().max(1) as f64;
    if idx.is_empty() {
        format!("{share:.1} %, —")
    } else {
        format!(
            "{share:.1} %, {:.2} %",
            100.0 * ok as f64 / idx.len() as f64
        )
    }
}

fn main() {
    let trials: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000);
    let cameras = [
        (
            "f = 2000 px, no distortion",
            CameraModel::pinhole(2000.0, 2000.0, 640.0, 480.0),
            2000.0 / 60.0,
        ),
        (
            "f = 2000 px, distorted (k1 = -0.12, k2 = 0.05, p1 = 8e-4, p2 = -5e-4, k3 = -0.01)",
            CameraModel {
                distortion: Distortion {
                    k1: -0.12,
                    k2: 0.05,
                    p1: 0.0008,
                    p2: -0.0005,
                    k3: -0.01,
                },
                ..CameraModel::pinhole(2000.0, 2010.0, 650.0, 470.0)
            },
            2000.0 / 60.0,
        ),
        (
            "near-affine: f = 60000 px",
            CameraModel::pinhole(60_000.0, 60_000.0, 640.0, 480.0),
            1000.0,
        ),
    ];
    let tilts = [0.0, 15.0, 30.0, 45.0, 60.0];
    println!("marker side 1, about 60 px on the image; errors of the chosen (best) pose\n");
    for (ci, (name, camera, depth)) in cameras.iter().enumerate() {
        println!("### {name}\n");
        let (mut max_rot, mut max_t) = (0.0f64, 0.0f64);
        for (ti, &tilt) in tilts.iter().enumerate() {
            let cell = run(
                camera,
                *depth,
                tilt,
                0.0,
                trials.min(500),
                10 * ci as u64 + ti as u64,
            );
            max_rot = cell
                .rot_deg
                .iter()
                .fold(max_rot, |a, &b| a.max(b.to_radians()));
            max_t = cell.trans_rel.iter().fold(max_t, |a, &b| a.max(b));
        }
        println!(
            "noise-free, tilts 0–60°, {} poses each: max rotation error {max_rot:.1e} rad, max |Δt|/|t| {max_t:.1e}\n",
            trials.min(500)
        );
        println!(
            "| σ px | tilt ° | rot median ° | rot RMS ° | predicted rot σ ° | median \\|Δt\\|/\\|t\\| | correct choice | ratio ≥ 2: share, correct | ratio ≥ 4: share, correct | χ² gap ≥ 10: share, correct |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|");
        for (si, &sigma) in [0.03, 0.1, 0.3].iter().enumerate() {
            for (ti, &tilt) in tilts.iter().enumerate() {
                let seed = 1000 + 100 * ci as u64 + 10 * si as u64 + ti as u64;
                let mut cell = run(camera, *depth, tilt, sigma, trials, seed);
                let count = cell.correct.len().max(1) as f64;
                let correct = cell.correct.iter().filter(|&&c| c).count() as f64 / count;
                let r2 = clear_share(&cell, |i| cell.ratio[i] >= 2.0);
                let r4 = clear_share(&cell, |i| cell.ratio[i] >= 4.0);
                let g10 = clear_share(&cell, |i| cell.gap[i] >= 10.0);
                let rot_rms = rms(&cell.rot_deg);
                println!(
                    "| {sigma} | {tilt} | {:.3} | {:.3} | {:.3} | {:.1e} | {:.1} % | {r2} | {r4} | {g10} |",
                    median(&mut cell.rot_deg),
                    rot_rms,
                    cell.predicted_rot_deg,
                    median(&mut cell.trans_rel),
                    100.0 * correct,
                );
            }
        }
        println!();
    }
}
