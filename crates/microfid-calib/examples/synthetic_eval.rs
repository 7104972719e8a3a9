//! Synthetic calibration accuracy: renders chessboard views with `microfid-synth` (known
//! camera and distortion), detects the board with [`find_chessboard`], calibrates, and
//! compares with the truth. Writes the images, the truth (`truth.json`) and our corners and
//! result (`ours.json`) to a folder so that `tools/opencv_ref/calib.py --synth DIR` can run OpenCV on
//! exactly the same pixels (offline; never needed by a build or test).
//!
//! ```text
//! cargo run --release -p microfid-calib --example synthetic_eval -- out/calib-synth [VIEWS] [NOISE] [SEED] [flat|bright-field]
//! .venv-opencv/bin/python tools/opencv_ref/calib.py --synth out/calib-synth
//! ```
//!
//! `NOISE` is the renderer's read noise σ in grey levels (default 2), `VIEWS` the number of
//! views (default 18); `bright-field` renders the views through
//! `Microscope::bright_field()` (uneven illumination, textures, defocus gradient) instead of
//! flat. Corner errors are index-wise against the renderer's truth, after the one
//! board symmetry (identity, rows reversed, columns reversed, both) that maps the renderer's
//! board frame to ours (the renderer's `y` axis points the other way, so its rows come out
//! reversed; an ordering that is wrong in any other way shows as a large error).

use std::path::PathBuf;

use microfid_calib::{
    CalibrationOptions, ChessboardConfig, ChessboardSpec, ViewPoints, calibrate, find_chessboard,
};
use microfid_synth::presets::{ChessboardViews, Microscope};
use nalgebra::Point2;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(args.get(1).map_or("out/calib-synth", String::as_str));
    let count: usize = args.get(2).map_or(Ok(18), |s| s.parse())?;
    let noise: f64 = args.get(3).map_or(Ok(2.0), |s| s.parse())?;
    let seed: u64 = args.get(4).map_or(Ok(7), |s| s.parse())?;
    let microscope = match args.get(5).map(String::as_str) {
        None | Some("flat") => Microscope::flat(),
        Some("bright-field") => Microscope::bright_field(),
        Some(other) => {
            return Err(format!("unknown condition {other:?} (flat|bright-field)").into());
        }
    };
    std::fs::create_dir_all(&dir)?;
    let preset = ChessboardViews {
        count,
        noise,
        seed,
        microscope,
        ..Default::default()
    };
    let truth_cam = preset.camera.model;
    let scenes = preset.scenes()?;
    let spec = ChessboardSpec::new(preset.cols as usize, preset.rows as usize, preset.square)?;
    let config = ChessboardConfig::default();
    let mut views = Vec::new();
    let (mut worst, mut sum_sq, mut n) = (0.0f64, 0.0, 0usize);
    let mut truth_json = Vec::new();
    let mut ours_json = Vec::new();
    for (i, scene) in scenes.iter().enumerate() {
        let rendered = scene.render()?;
        let img = rendered.image.to_gray8();
        let name = format!("view{i:02}.png");
        img.save(dir.join(&name))?;
        let truth: Vec<Point2<f64>> = rendered
            .truth
            .chessboards
            .first()
            .map(|c| c.corners.iter().map(|p| Point2::new(p[0], p[1])).collect())
            .unwrap_or_default();
        truth_json.push(serde_json::json!({"image": name, "corners": truth.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>()}));
        match find_chessboard(&img, &spec, &config) {
            Ok(corners) => {
                if truth.len() != corners.len() {
                    return Err(format!("{name}: {} truth corners", truth.len()).into());
                }
                ours_json.push(serde_json::json!({"image": name, "corners": corners.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>()}));
                let (cols, rows) = (spec.cols, spec.rows);
                let mapped = |flip_r: bool, flip_c: bool, k: usize| {
                    let (c, r) = (k % cols, k / cols);
                    let c = if flip_c { cols - 1 - c } else { c };
                    let r = if flip_r { rows - 1 - r } else { r };
                    truth[r * cols + c]
                };
                let (flip_r, flip_c) = [(false, false), (true, false), (false, true), (true, true)]
                    .into_iter()
                    .min_by(|a, b| {
                        let e = |f: &(bool, bool)| {
                            corners
                                .iter()
                                .enumerate()
                                .map(|(k, p)| (mapped(f.0, f.1, k) - p).norm())
                                .fold(0.0, f64::max)
                        };
                        e(a).total_cmp(&e(b))
                    })
                    .unwrap_or((false, false));
                if i == 0 {
                    println!(
                        "renderer's frame → ours: rows reversed {flip_r}, columns reversed {flip_c}"
                    );
                }
                for (k, p) in corners.iter().enumerate() {
                    let d = (mapped(flip_r, flip_c, k) - p).norm();
                    worst = worst.max(d);
                    sum_sq += d * d;
                    n += 1;
                }
                views.push(ViewPoints {
                    object: spec.object_points(),
                    image: corners,
                });
            }
            Err(e) => println!("{name}: not found: {e}"),
        }
    }
    std::fs::write(
        dir.join("truth.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "camera_matrix": [[truth_cam.intrinsics.fx, 0.0, truth_cam.intrinsics.cx], [0.0, truth_cam.intrinsics.fy, truth_cam.intrinsics.cy], [0.0, 0.0, 1.0]],
            "dist_coeffs": truth_cam.dist_coeffs(),
            "cols": preset.cols, "rows": preset.rows, "square": preset.square, "noise": noise, "blur": preset.blur, "seed": seed,
            "views": truth_json,
        }))?,
    )?;
    println!(
        "found {} of {} views; corner error vs truth: rms {:.4} px, max {:.4} px",
        views.len(),
        scenes.len(),
        (sum_sq / n.max(1) as f64).sqrt(),
        worst
    );
    let r = calibrate(
        &views,
        (preset.camera.width, preset.camera.height),
        &CalibrationOptions::default(),
    )?;
    let (t, e) = (truth_cam.intrinsics, r.camera.intrinsics);
    println!(
        "rms {:.4} px, {} iterations ({:?})",
        r.rms, r.iterations, r.stop_reason
    );
    println!(
        "fx {:.3} (truth {:.3}, {:+.3} %)  fy {:.3} (truth {:.3}, {:+.3} %)",
        e.fx,
        t.fx,
        100.0 * (e.fx / t.fx - 1.0),
        e.fy,
        t.fy,
        100.0 * (e.fy / t.fy - 1.0)
    );
    println!(
        "cx {:.3} (truth {:.3}, {:+.3} px)  cy {:.3} (truth {:.3}, {:+.3} px)",
        e.cx,
        t.cx,
        e.cx - t.cx,
        e.cy,
        t.cy,
        e.cy - t.cy
    );
    let (td, ed) = (truth_cam.dist_coeffs(), r.camera.dist_coeffs());
    println!("dist {ed:.5?} truth {td:.5?}");
    println!("k1 error {:+.5}", ed[0] - td[0]);
    let sd = r.std_devs;
    println!(
        "std devs: fx {:.3} fy {:.3} cx {:.3} cy {:.3} px, k1 {:.5}",
        sd.fx, sd.fy, sd.cx, sd.cy, sd.k1
    );
    std::fs::write(
        dir.join("ours.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "views": ours_json,
            "rms": r.rms,
            "camera_matrix": [[e.fx, 0.0, e.cx], [0.0, e.fy, e.cy], [0.0, 0.0, 1.0]],
            "dist_coeffs": ed,
            "corner_error_rms": (sum_sq / n.max(1) as f64).sqrt(),
            "corner_error_max": worst,
        }))?,
    )?;
    for w in &r.warnings {
        println!("warning: {w}");
    }
    Ok(())
}
