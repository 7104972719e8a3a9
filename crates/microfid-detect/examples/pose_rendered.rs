//! Pose accuracy on rendered markers through the real detector, and how reliable each test
//! of the two-solution ambiguity is (issue 6).
//!
//! ```sh
//! cargo run --release -j 1 -p microfid-detect --example pose_rendered            # 200 frames per row
//! cargo run --release -j 1 -p microfid-detect --example pose_rendered -- --quick # 40 frames per row
//! # hold-out seed, other frame count / cameras, raw per-frame CSV:
//! cargo run --release -j 1 -p microfid-detect --example pose_rendered -- \
//!     --seed 9000000 --frames 200 --focal 1000,20000,50000 --dump frames.csv
//! ```
//!
//! Renders one 60 px marker per frame (`SingleMarker`: blur σ 1 px, read noise σ 4 grey levels,
//! random ID, in-plane rotation and subpixel offset, seeds from `--seed`, default 6000000),
//! detects it with the default `Detector`, solves its pose with `solve_square_marker` from the
//! detected corners and the truth's side, and compares with the renderer's ground-truth pose.
//! Cameras (`--focal`, default 1000, 20000, 50000 px): the preset's f = 1000 px, and
//! near-affine ones with the marker moved `f / 1000` × farther (same size on the image).
//! Prints two markdown tables for `docs/pose.md`: accuracy, and the decision tests
//! (`error_ratio`, the isotropic `chi2_gap`, and `assess_square_marker` with
//! `CornerNoise::microfid_detector()`, whose `is_clear()` is the recommended rule).
//! `--dump` writes one CSV line per detected frame: f, tilt, seed, cx, cy, side, the detected
//! and true corners (x, y each), rvec/tvec of best, alternative (= best if none) and truth,
//! both RMS errors, correct (0/1), the edge-line χ² gap and best χ².
#![allow(clippy::unwrap_used)]

use microfid_detect::{Detection, Detector, DetectorConfig};
use microfid_pose::{Ambiguity, CornerNoise, assess_square_marker, solve_square_marker};
use microfid_synth::presets::SingleMarker;
use microfid_synth::{CameraSpec, Object, Placement, Scene};
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// Per-coordinate corner noise σ (px) assumed for `chi2_gap`: the detector's measured corner
/// RMS at this condition with its earlier per-edge fits (0.033 px Euclidean,
/// `docs/accuracy.md`) divided by √2, kept for comparison with the earlier runs.
const SIGMA_PX: f64 = 0.033 / std::f64::consts::SQRT_2;

/// What one detected frame measured.
#[derive(Debug, Clone)]
struct Frame {
    rot_deg: f64,
    rel_t: f64,
    correct: bool,
    /// Both IPPE solutions refined to the same pose (no distinct alternative).
    single: bool,
    ratio: f64,
    gap: f64,
    /// `assess_square_marker(.., CornerNoise::microfid_detector())`.
    ambiguity: Ambiguity,
    corner_sq: f64,
    /// One CSV line of raw data for `--dump`.
    csv: String,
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
        microscope: microfid_synth::presets::Microscope::flat(),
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
    let ambiguity = assess_square_marker(
        &scene.camera.model,
        truth.side,
        &det.corners,
        &solved,
        &CornerNoise::microfid_detector(),
    )
    .unwrap();
    let k = &scene.camera.model.intrinsics;
    let mut csv = format!("{f},{tilt},{seed},{},{},{}", k.cx, k.cy, truth.side);
    for p in det.corners.iter().chain(truth.corner_points().iter()) {
        csv += &format!(",{},{}", p.x, p.y);
    }
    let alt = solved.alternative.unwrap_or(solved.best);
    for v in [
        solved.best.pose.rvec(),
        solved.best.pose.tvec(),
        alt.pose.rvec(),
        alt.pose.tvec(),
        Vector3::from(truth.rvec),
        t_true,
    ] {
        csv += &format!(",{},{},{}", v.x, v.y, v.z);
    }
    csv += &format!(
        ",{},{},{},{},{}",
        solved.best.rms_error_px,
        alt.rms_error_px,
        u8::from(correct),
        ambiguity.chi2_gap,
        ambiguity.best_chi2
    );
    Some(Frame {
        rot_deg: rot.to_degrees(),
        rel_t: (solved.best.pose.tvec() - t_true).norm() / t_true.norm(),
        correct,
        single: solved.alternative.is_none(),
        ratio: solved.error_ratio,
        gap: solved.chi2_gap(SIGMA_PX),
        ambiguity,
        corner_sq,
        csv,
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

/// Command-line options (see the module docs).
struct Options {
    frames: u64,
    seed: u64,
    focals: Vec<f64>,
    dump: Option<std::path::PathBuf>,
}

fn options() -> Options {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let quick = args.iter().any(|a| a == "--quick");
    Options {
        frames: value("--frames")
            .map(|v| v.parse().unwrap())
            .unwrap_or(if quick { 40 } else { 200 }),
        seed: value("--seed")
            .map(|v| v.parse().unwrap())
            .unwrap_or(6_000_000),
        focals: value("--focal")
            .map(|v| v.split(',').map(|x| x.parse().unwrap()).collect())
            .unwrap_or_else(|| vec![1000.0, 20000.0, 50000.0]),
        dump: value("--dump").map(Into::into),
    }
}

fn main() {
    let opts = options();
    let n = opts.frames;
    let mut dump = Vec::new();
    let mut decisions = Vec::new();
    println!(
        "{n} frames per row; 60 px marker, blur σ 1 px, noise σ 4; χ² gap with σ = {SIGMA_PX:.4} px\n"
    );
    println!(
        "| f px | tilt ° | detected | rot median ° | rot RMS ° | median \\|Δt\\|/\\|t\\| | corner RMS px | single solution | correct | ratio ≥ 2: share, correct | ratio ≥ 4 | χ² gap ≥ 10 |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (fi, &f) in opts.focals.iter().enumerate() {
        for (ti, tilt) in [0.0, 15.0, 30.0, 45.0, 60.0].into_iter().enumerate() {
            let base = opts.seed + 100_000 * fi as u64 + 10_000 * ti as u64;
            let frames: Vec<Frame> = (0..n)
                .into_par_iter()
                .map_init(
                    || Detector::new(DetectorConfig::default()).unwrap(),
                    |detector, k| run_frame(detector, tilt, f, base + k),
                )
                .flatten()
                .collect();
            dump.extend(frames.iter().map(|f| f.csv.clone()));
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
            let clear: Vec<&Frame> = frames.iter().filter(|f| f.ambiguity.is_clear()).collect();
            let finite: Vec<f64> = frames
                .iter()
                .map(|f| f.ambiguity.best_chi2)
                .filter(|c| c.is_finite())
                .collect();
            decisions.push(format!(
                "| {f:.0} | {tilt:.0} | {correct:.1} % | {} | {} | **{}** | {} of {} | {:.2} | {} | {:.2} |",
                restricted(&frames, |f| f.ratio >= 4.0),
                restricted(&frames, |f| f.gap >= 10.0),
                restricted(&frames, |f| f.ambiguity.is_clear()),
                clear.iter().filter(|f| !f.correct).count(),
                clear.len(),
                clear.iter().map(|f| f.ambiguity.p_alternative()).sum::<f64>() + 0.0,
                restricted(&frames, |f| f.ambiguity.is_clear_at(10.0)),
                finite.iter().sum::<f64>() / finite.len().max(1) as f64,
            ));
        }
    }
    println!(
        "\n| f px | tilt ° | correct | ratio ≥ 4: share, correct | χ² gap (σ = {SIGMA_PX:.4} px) ≥ 10 | `is_clear()`: share, correct | wrong of clear | Σ p_alternative over clear | edge-line gap ≥ 10 | mean best χ² (expect 2) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for line in decisions {
        println!("{line}");
    }
    if let Some(path) = opts.dump {
        std::fs::write(path, dump.join("\n") + "\n").unwrap();
    }
}
