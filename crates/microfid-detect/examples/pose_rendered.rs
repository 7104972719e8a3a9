//! Pose accuracy on rendered markers through the real detector (issue 6).
//!
//! ```sh
//! cargo run --release -p microfid-detect --example pose_rendered            # 200 frames per row
//! cargo run --release -p microfid-detect --example pose_rendered -- --quick # 40 frames per row
//! ```
//!
//! Renders one 60 px marker per frame (`SingleMarker`: blur σ 1 px, read noise σ 4 grey levels,
//! random ID, in-plane rotation and subpixel offset, fixed seeds), detects it with the default
//! `Detector`, solves its pose with `solve_square_marker` from the detected corners and the
//! truth's side, and compares with the renderer's ground-truth pose. Two cameras: the preset's
//! f = 1000 px, and a near-affine f = 20000 px (marker 20 × farther, same size on the image).
//! Prints a markdown table for `docs/pose.md`.
#![allow(clippy::unwrap_used)]

use microfid_detect::{Detection, Detector, DetectorConfig};
use microfid_pose::solve_square_marker;
use microfid_synth::presets::SingleMarker;
use microfid_synth::{CameraSpec, Object, Placement, Scene};
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// Per-coordinate corner noise σ (px) assumed for `chi2_gap`: the detector's measured corner
/// RMS at this condition (0.033 px Euclidean, `docs/accuracy.md`) divided by √2.
const SIGMA_PX: f64 = 0.033 / std::f64::consts::SQRT_2;

/// What one detected frame measured.
#[derive(Debug, Clone, Copy)]
struct Frame {
    rot_deg: f64,
    rel_t: f64,
    correct: bool,
    /// Both IPPE solutions refined to the same pose (no distinct alternative).
    single: bool,
    ratio: f64,
    gap: f64,
    corner_sq: f64,
}

/// The preset's scene, optionally moved to a camera of focal length `f` (same image size): the
/// marker and the background move along the optical axis by `f / 1000`, so the marker keeps its
/// size and position on the image.
fn scene(spec: &SingleMarker, f: f64) -> Scene {
    let mut scene = spec.scene().unwrap();
    let k = f / scene.camera.model.intrinsics.fx;
    if (k - 1.0).abs() > 1e-12 {
        scene.camera = CameraSpec::pinhole(scene.camera.width, scene.camera.height, f);
        if let Some(Placement::Facing { center, .. }) = scene.background.pose.as_mut() {
            center[2] *= k;
        }
        for object in &mut scene.objects {
            if let Object::Marker(m) = object
                && let Placement::Facing { center, .. } = &mut m.pose
            {
                center[2] *= k;
            }
        }
    }
    scene
}

fn run_frame(detector: &mut Detector, tilt: f64, f: f64, seed: u64) -> Option<Frame> {
    let mut rng = StdRng::seed_from_u64(seed);
    let spec = SingleMarker {
        id: rng.random_range(0..=2047),
        side_px: 60.0,
        tilt_deg: tilt,
        rotation_deg: rng.random_range(0.0..360.0),
        offset_px: [rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0)],
        blur: 1.0,
        noise: 4.0,
        seed: rng.random(),
        ..SingleMarker::default()
    };
    let scene = scene(&spec, f);
    let rendered = scene.render().unwrap();
    let truth = &rendered.truth.markers[0];
    let found = detector.detect(&rendered.image.to_gray8());
    let det: &Detection = found.iter().find(|d| d.id == truth.id)?;
    let corner_sq = det
        .corners
        .iter()
        .zip(truth.corner_points())
        .map(|(a, b)| (a - b).norm_squared())
        .sum::<f64>()
        / 4.0;
    let solved = solve_square_marker(&scene.camera.model, truth.side, &det.corners).ok()?;
    let true_pose = truth.pose();
    let rot = solved.best.pose.rotation_angle_to(&true_pose);
    let correct = solved
        .alternative
        .is_none_or(|alt| rot <= alt.pose.rotation_angle_to(&true_pose));
    let t_true = Vector3::from(truth.tvec);
    Some(Frame {
        rot_deg: rot.to_degrees(),
        rel_t: (solved.best.pose.tvec() - t_true).norm() / t_true.norm(),
        correct,
        single: solved.alternative.is_none(),
        ratio: solved.error_ratio,
        gap: solved.chi2_gap(SIGMA_PX),
        corner_sq,
    })
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// "share %, correct %" of the frames passing `test`.
fn restricted(frames: &[Frame], test: impl Fn(&Frame) -> bool) -> String {
    let pass: Vec<&Frame> = frames.iter().filter(|f| test(f)).collect();
    let share = 100.0 * pass.len() as f64 / frames.len().max(1) as f64;
    if pass.is_empty() {
        format!("{share:.1} %, —")
    } else {
        let ok = pass.iter().filter(|f| f.correct).count();
        format!(
            "{share:.1} %, {:.1} %",
            100.0 * ok as f64 / pass.len() as f64
        )
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let n: u64 = if quick { 40 } else { 200 };
    println!(
        "{n} frames per row; 60 px marker, blur σ 1 px, noise σ 4; χ² gap with σ = {SIGMA_PX:.4} px\n"
    );
    println!(
        "| f px | tilt ° | detected | rot median ° | rot RMS ° | median \\|Δt\\|/\\|t\\| | corner RMS px | single solution | correct | ratio ≥ 2: share, correct | ratio ≥ 4 | χ² gap ≥ 10 |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (fi, f) in [1000.0, 20000.0].into_iter().enumerate() {
        for (ti, tilt) in [0.0, 15.0, 30.0, 45.0, 60.0].into_iter().enumerate() {
            let base = 6_000_000 + 100_000 * fi as u64 + 10_000 * ti as u64;
            let frames: Vec<Frame> = (0..n)
                .into_par_iter()
                .map_init(
                    || Detector::new(DetectorConfig::default()).unwrap(),
                    |detector, k| run_frame(detector, tilt, f, base + k),
                )
                .flatten()
                .collect();
            let m = frames.len().max(1) as f64;
            let mut rot: Vec<f64> = frames.iter().map(|f| f.rot_deg).collect();
            let rot_rms = (rot.iter().map(|r| r * r).sum::<f64>() / m).sqrt();
            let mut rel: Vec<f64> = frames.iter().map(|f| f.rel_t).collect();
            let corner_rms = (frames.iter().map(|f| f.corner_sq).sum::<f64>() / m).sqrt();
            let correct = 100.0 * frames.iter().filter(|f| f.correct).count() as f64 / m;
            println!(
                "| {f:.0} | {tilt:.0} | {}/{n} | {:.3} | {:.3} | {:.1e} | {:.4} | {:.1} % | {:.1} % | {} | {} | {} |",
                frames.len(),
                median(&mut rot),
                rot_rms,
                median(&mut rel),
                corner_rms,
                100.0 * frames.iter().filter(|f| f.single).count() as f64 / m,
                correct,
                restricted(&frames, |f| f.ratio >= 2.0),
                restricted(&frames, |f| f.ratio >= 4.0),
                restricted(&frames, |f| f.gap >= 10.0),
            );
        }
    }
}
