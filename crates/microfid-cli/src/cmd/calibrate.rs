//! `microfid calibrate`: camera calibration from chessboard or marker-board views, as in
//! `cli-contract.md`.
//!
//! Every image is searched for the board (a progress bar on stderr when it is a terminal);
//! views where it is not found are listed as unused with the reason. The camera is then
//! calibrated (Zhang's closed form + Levenberg–Marquardt, `microfid-calib`) and printed as a
//! human summary, or as one JSON object with `--json`. `--output` writes the same object to
//! the calibration file that `detect --calib` reads; `--opencv-yaml` writes OpenCV
//! `FileStorage` YAML; `--report DIR` draws residual vectors per view and a coverage map
//! (`residuals_<image>.png`, `coverage.png`, and `report.json` with the arrow scale).
//!
//! Views of different sizes are an error ([`CalibError::MismatchedImageSize`]), as are fewer
//! than 3 usable views, non-finite or degenerate correspondences and non-convergence (the
//! solver's typed errors, with the number of usable views as context). Warnings about weakly
//! constrained data (few views, near-parallel views, poor coverage) go to stderr and into the
//! JSON (`warnings`, `warning_details`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use image::{GrayImage, Rgb, RgbImage};
use microfid_artwork::Layout;
use microfid_calib::{
    CalibError, Calibration, CalibrationFlags, CalibrationOptions, CalibrationResult,
    ChessboardConfig, ChessboardSpec, MarkerObservation, ViewPoints, ViewReport, calibrate,
    find_chessboard, marker_board_view,
};
use microfid_detect::{Detector, DetectorConfig};
use nalgebra::Point2;
use serde_json::json;

use microfid_threshold::FrameLoader;

use crate::images::{expand_paths, load_gray, progress_bar};
use crate::units::Length;

/// The calibration target given with `--board`.
#[derive(Debug, Clone, PartialEq)]
pub enum Board {
    /// `chessboard:COLSxROWS:SQUARE` — inner corners and square side (with unit).
    Chessboard {
        /// Inner corners per row.
        cols: usize,
        /// Inner corners per column.
        rows: usize,
        /// Square side as given.
        square: Length,
    },
    /// `markers:LAYOUT.json` — a marker sheet written by `microfid marker`.
    Markers(PathBuf),
}

impl std::str::FromStr for Board {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Some(rest) = s.strip_prefix("chessboard:") {
            let (size, square) = rest
                .split_once(':')
                .context("expected chessboard:COLSxROWS:SQUARE, e.g. chessboard:9x6:25mm")?;
            let (c, r) = size
                .split_once(['x', 'X'])
                .context("board size must be COLSxROWS inner corners, e.g. 9x6")?;
            let cols: usize = c
                .trim()
                .parse()
                .with_context(|| format!("bad column count `{c}`"))?;
            let rows: usize = r
                .trim()
                .parse()
                .with_context(|| format!("bad row count `{r}`"))?;
            if cols < 2 || rows < 2 || cols.saturating_mul(rows) > 100_000 {
                bail!(
                    "a chessboard has at least 2 x 2 and at most 100000 inner corners, got \
                     {cols} x {rows}"
                );
            }
            Ok(Self::Chessboard {
                cols,
                rows,
                square: square.parse()?,
            })
        } else if let Some(path) = s.strip_prefix("markers:") {
            if path.is_empty() {
                bail!("expected markers:LAYOUT.json");
            }
            Ok(Self::Markers(PathBuf::from(path)))
        } else {
            bail!("unknown board `{s}` (use chessboard:COLSxROWS:SQUARE or markers:LAYOUT.json)")
        }
    }
}

/// Options of `microfid calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Calibration target: `chessboard:COLSxROWS:SQUARE` (inner corners, square side with
    /// unit, e.g. `chessboard:9x6:25mm`) or `markers:LAYOUT.json`.
    #[arg(long, value_name = "BOARD")]
    pub board: Board,
    /// Views of the board (PNG, JPEG, TIFF, PGM), all of the same size; shell globs are
    /// expanded if the shell did not.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Machine output: one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write the calibration file (same JSON as `--json`; read by `detect --calib`).
    #[arg(long, value_name = "CALIB.json")]
    pub output: Option<PathBuf>,
    /// Also write OpenCV FileStorage YAML (`camera_matrix`, `distortion_coefficients`).
    #[arg(long, value_name = "FILE.yml")]
    pub opencv_yaml: Option<PathBuf>,
    /// Write residual-vector pictures per view and a coverage map (PNG) into this folder.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    /// Keep fx/fy fixed (at 1, or at the guess's ratio with --guess).
    #[arg(long)]
    pub fix_aspect_ratio: bool,
    /// Keep the principal point at the image centre (or at the guess's).
    #[arg(long)]
    pub fix_principal_point: bool,
    /// No tangential distortion (p1 = p2 = 0).
    #[arg(long)]
    pub zero_tangent_dist: bool,
    /// Keep k1 fixed (0, or the guess's).
    #[arg(long)]
    pub fix_k1: bool,
    /// Keep k2 fixed (0, or the guess's).
    #[arg(long)]
    pub fix_k2: bool,
    /// Keep k3 fixed (0, or the guess's).
    #[arg(long)]
    pub fix_k3: bool,
    /// No k3 term (the same as --fix-k3 without a guess: k3 = 0).
    #[arg(long)]
    pub no_k3: bool,
    /// Start from this calibration file instead of the closed form (OpenCV's
    /// CALIB_USE_INTRINSIC_GUESS); fixed parameters keep its values.
    #[arg(long, value_name = "CALIB.json")]
    pub guess: Option<PathBuf>,
    /// Maximum Levenberg–Marquardt iterations.
    #[arg(long, default_value_t = 200)]
    pub max_iterations: usize,
    /// cornerSubPix half window for chessboard corners (default: min(11, (spacing − 1)/2)).
    #[arg(long, value_name = "PX")]
    pub subpix_window: Option<u32>,
}

/// What one image gave.
enum Found {
    Points(ViewPoints),
    Unused(String),
}

/// Runs `microfid calibrate`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let mut flags = CalibrationFlags {
        fix_aspect_ratio: args.fix_aspect_ratio,
        fix_principal_point: args.fix_principal_point,
        zero_tangent_dist: args.zero_tangent_dist,
        fix_k1: args.fix_k1,
        fix_k2: args.fix_k2,
        fix_k3: args.fix_k3 || args.no_k3,
        use_intrinsic_guess: false,
    };
    let mut initial = None;
    if let Some(g) = &args.guess {
        let c = Calibration::load(g).context("--guess")?;
        let mut cam = c.camera()?;
        if args.no_k3 {
            cam.distortion.k3 = 0.0;
        }
        initial = Some(cam);
        flags.use_intrinsic_guess = true;
    }
    let options = CalibrationOptions {
        flags,
        initial,
        max_iterations: args.max_iterations,
        ..Default::default()
    };

    let mut source = Source::new(&args.board, args.subpix_window)?;
    let images = expand_paths(&args.images)?;
    let bar = progress_bar(images.len() as u64, "finding the board");
    let mut size: Option<(u32, u32)> = None;
    let mut found: Vec<(String, Found)> = Vec::with_capacity(images.len());
    let mut gray_images: Vec<Option<GrayImage>> = Vec::new();
    let mut read_error = false;
    let mut loader = FrameLoader::new();
    // One view per distinct image: the same pixels given twice (a repeated or copied file)
    // would count one view twice and shrink the uncertainties without new information.
    let mut pixels_seen: std::collections::HashMap<(u32, u32, u64), String> =
        std::collections::HashMap::new();
    for path in &images {
        let name = path.display().to_string();
        bar.set_message(name.clone());
        let result = match load_gray(&mut loader, path) {
            Err(e) => {
                let msg = crate::errors::chain(&e);
                eprintln!("microfid: error: {msg}");
                read_error = true;
                gray_images.push(None);
                Found::Unused(format!("cannot read image: {msg}"))
            }
            Ok(img) => {
                let dims = img.dimensions();
                if let Some(expected) = size.filter(|s| *s != dims) {
                    // One camera, one sensor: a view of another size is a user error (another
                    // camera, binning or crop), never silently dropped.
                    bar.finish_and_clear();
                    return Err(anyhow::Error::new(CalibError::MismatchedImageSize {
                        index: found.len(),
                        expected,
                        got: dims,
                    })
                    .context(format!("{name}: all views must have the same size")));
                }
                size = Some(dims);
                let key = (dims.0, dims.1, fnv1a(img.as_raw()));
                if let Some(first) = pixels_seen.get(&key) {
                    eprintln!("microfid: warning: {name}: the same image as {first}; not used");
                    gray_images.push(None);
                    found.push((name, Found::Unused(format!("the same image as {first}"))));
                    bar.inc(1);
                    continue;
                }
                pixels_seen.insert(key, name.clone());
                let r = source.find(&img);
                gray_images.push(args.report.is_some().then_some(img));
                r
            }
        };
        found.push((name, result));
        bar.inc(1);
    }
    bar.finish_and_clear();
    let Some(size) = size else {
        bail!("no image could be read")
    };

    let used: Vec<usize> = (0..found.len())
        .filter(|&i| matches!(found[i].1, Found::Points(_)))
        .collect();
    let views: Vec<ViewPoints> = used
        .iter()
        .filter_map(|&i| match &found[i].1 {
            Found::Points(v) => Some(v.clone()),
            Found::Unused(_) => None,
        })
        .collect();
    let result = calibrate(&views, size, &options).with_context(|| {
        format!(
            "calibration failed ({} of {} views usable)",
            views.len(),
            found.len()
        )
    })?;

    let names: Vec<String> = used.iter().map(|&i| found[i].0.clone()).collect();
    let mut calib = Calibration::from_result(&result, &names, flags);
    calib.unit = Some(source.unit());
    // A solution the file format refuses (e.g. the principal point outside the image) is no
    // calibration: fail instead of writing it.
    calib
        .validate()
        .context("calibration failed: the solution is not a usable camera")?;
    let mut used_iter = calib.views.clone().into_iter();
    calib.views = found
        .iter()
        .map(|(name, f)| match f {
            Found::Points(_) => used_iter
                .next()
                .unwrap_or_else(|| ViewReport::unused(name.clone(), "internal")),
            Found::Unused(reason) => ViewReport::unused(name.clone(), reason.clone()),
        })
        .collect();

    if let Some(out) = &args.output {
        calib
            .save(out)
            .with_context(|| format!("cannot write {}", out.display()))?;
    }
    if let Some(yaml) = &args.opencv_yaml {
        std::fs::write(yaml, calib.to_opencv_yaml())
            .with_context(|| format!("cannot write {}", yaml.display()))?;
    }
    if let Some(dir) = &args.report {
        write_report(dir, &result, &views, &used, &found, &gray_images)?;
    }
    if args.json {
        let mut value = serde_json::to_value(&calib)?;
        if let Some(obj) = value.as_object_mut() {
            obj.insert(
                "initial_camera_matrix".into(),
                json!(matrix_rows(&result.initial_camera.camera_matrix())),
            );
        }
        outln!("{}", serde_json::to_string(&value)?);
    } else {
        print_summary(&calib, &result)?;
    }
    for w in &result.warnings {
        eprintln!("microfid: warning: {w}");
    }
    Ok(if read_error {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// 64-bit FNV-1a hash of the pixels (to find the same image given twice).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn matrix_rows(k: &nalgebra::Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [k[(0, 0)], k[(0, 1)], k[(0, 2)]],
        [k[(1, 0)], k[(1, 1)], k[(1, 2)]],
        [k[(2, 0)], k[(2, 1)], k[(2, 2)]],
    ]
}

/// Finds the board's correspondences in one image.
enum Source {
    Chessboard {
        spec: ChessboardSpec,
        config: ChessboardConfig,
        unit: String,
    },
    Markers {
        layout: Box<Layout>,
        detector: Box<Detector>,
    },
}

impl Source {
    fn new(board: &Board, subpix_window: Option<u32>) -> anyhow::Result<Self> {
        Ok(match board {
            Board::Chessboard { cols, rows, square } => Self::Chessboard {
                spec: ChessboardSpec::new(*cols, *rows, square.value)?,
                config: ChessboardConfig {
                    subpix_half_window: subpix_window,
                    ..Default::default()
                },
                unit: square.symbol_or("square").to_string(),
            },
            Board::Markers(path) => {
                let layout = Layout::load(path)
                    .with_context(|| format!("cannot read layout {}", path.display()))?;
                let detector =
                    Detector::new(DetectorConfig::default()).context("detector configuration")?;
                Self::Markers {
                    layout: Box::new(layout),
                    detector: Box::new(detector),
                }
            }
        })
    }

    fn unit(&self) -> String {
        match self {
            Self::Chessboard { unit, .. } => unit.clone(),
            Self::Markers { layout, .. } => serde_json::to_value(layout.unit)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
        }
    }

    fn find(&mut self, img: &GrayImage) -> Found {
        match self {
            Self::Chessboard { spec, config, .. } => match find_chessboard(img, spec, config) {
                Ok(corners) => Found::Points(ViewPoints {
                    object: spec.object_points(),
                    image: corners,
                }),
                Err(e) => Found::Unused(format!("board not found ({e})")),
            },
            Self::Markers { layout, detector } => {
                let obs: Vec<MarkerObservation> = detector
                    .detect(img)
                    .iter()
                    .map(|d| MarkerObservation {
                        id: d.id,
                        corners: d.corners,
                    })
                    .collect();
                let view = marker_board_view(layout, &obs);
                if view.ids.len() < 2 {
                    Found::Unused(format!(
                        "board not found ({} markers of the sheet detected)",
                        view.ids.len()
                    ))
                } else {
                    Found::Points(view.points)
                }
            }
        }
    }
}

fn print_summary(calib: &Calibration, result: &CalibrationResult) -> anyhow::Result<()> {
    let k = calib.camera_matrix;
    let s = &calib.std_devs;
    let d = &calib.dist_coeffs;
    let used = calib.views.iter().filter(|v| v.used).count();
    outln!(
        "calibrated from {used} of {} views, image {} x {}: rms {:.4} px ({} iterations, {:?})",
        calib.views.len(),
        calib.image_size[0],
        calib.image_size[1],
        calib.rms,
        result.iterations,
        result.stop_reason
    );
    outln!(
        "  fx = {:.4} ± {:.4}   fy = {:.4} ± {:.4} px",
        k[0][0],
        s.fx,
        k[1][1],
        s.fy
    );
    outln!(
        "  cx = {:.4} ± {:.4}   cy = {:.4} ± {:.4} px",
        k[0][2],
        s.cx,
        k[1][2],
        s.cy
    );
    outln!(
        "  k1 = {:.6} ± {:.6}   k2 = {:.6} ± {:.6}   k3 = {:.6} ± {:.6}",
        d[0],
        s.k1,
        d[1],
        s.k2,
        d.get(4).copied().unwrap_or(0.0),
        s.k3
    );
    outln!(
        "  p1 = {:.6} ± {:.6}   p2 = {:.6} ± {:.6}",
        d[2],
        s.p1,
        d[3],
        s.p2
    );
    for v in &calib.views {
        match (v.used, v.rms, &v.reason) {
            (true, Some(rms), _) => {
                outln!("  {}: rms {rms:.4} px", v.image)
            }
            (_, _, Some(reason)) => {
                outln!("  {}: not used: {reason}", v.image)
            }
            _ => {
                outln!("  {}: not used", v.image)
            }
        }
    }
    Ok(())
}

/// Residual arrows per view (on the image) and a coverage map of all corners.
fn write_report(
    dir: &Path,
    result: &CalibrationResult,
    views: &[ViewPoints],
    used: &[usize],
    found: &[(String, Found)],
    images: &[Option<GrayImage>],
) -> anyhow::Result<()> {
    use imageproc::drawing::{draw_hollow_circle_mut, draw_hollow_rect_mut, draw_line_segment_mut};
    use imageproc::rect::Rect;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let (w, h) = result.image_size;
    // One scale for every view: the largest residual becomes 5 % of the image diagonal.
    let max_res = result
        .residuals
        .iter()
        .flatten()
        .map(|e| e.norm())
        .fold(0.0, f64::max)
        .max(1e-9);
    let scale = 0.05 * f64::from(w).hypot(f64::from(h)) / max_res;
    for (k, &i) in used.iter().enumerate() {
        let Some(Some(gray)) = images.get(i) else {
            continue;
        };
        let mut rgb = RgbImage::from_fn(w, h, |x, y| {
            let g = gray.get_pixel(x, y)[0] / 2 + 64;
            Rgb([g, g, g])
        });
        for (p, e) in views[k].image.iter().zip(&result.residuals[k]) {
            let a = (p.x as f32, p.y as f32);
            let b = ((p.x + scale * e.x) as f32, (p.y + scale * e.y) as f32);
            draw_hollow_circle_mut(
                &mut rgb,
                (p.x.round() as i32, p.y.round() as i32),
                2,
                Rgb([0, 200, 0]),
            );
            draw_line_segment_mut(&mut rgb, a, b, Rgb([255, 40, 40]));
        }
        let stem = Path::new(&found[i].0)
            .file_stem()
            .map_or_else(|| format!("view{i}"), |s| s.to_string_lossy().into_owned());
        let path = dir.join(format!("residuals_{stem}.png"));
        rgb.save(&path)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let mut cov = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    for gx in 1..4 {
        let x = (f64::from(w) * f64::from(gx) / 4.0) as f32;
        draw_line_segment_mut(&mut cov, (x, 0.0), (x, h as f32), Rgb([200, 200, 200]));
        let y = (f64::from(h) * f64::from(gx) / 4.0) as f32;
        draw_line_segment_mut(&mut cov, (0.0, y), (w as f32, y), Rgb([200, 200, 200]));
    }
    let palette = [
        [230, 25, 75],
        [60, 180, 75],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 160, 160],
        [240, 50, 230],
        [128, 128, 0],
    ];
    for (k, v) in views.iter().enumerate() {
        let c = palette[k % palette.len()];
        for p in &v.image {
            let r = Rect::at(p.x.round() as i32 - 1, p.y.round() as i32 - 1).of_size(3, 3);
            draw_hollow_rect_mut(&mut cov, r, Rgb(c));
        }
        draw_outline(&mut cov, &v.image, Rgb(c));
    }
    let path = dir.join("coverage.png");
    cov.save(&path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    // What the pictures show, in numbers (the arrows have no legend).
    let index = json!({
        "coverage": "coverage.png",
        "residual_arrow_scale": scale,
        "residual_arrow_scale_note": "arrow length in image pixels per pixel of residual (projected − observed)",
        "max_residual_px": max_res,
        "views": used.iter().enumerate().map(|(k, &i)| {
            let stem = Path::new(&found[i].0)
                .file_stem()
                .map_or_else(|| format!("view{i}"), |s| s.to_string_lossy().into_owned());
            json!({
                "image": found[i].0,
                "picture": format!("residuals_{stem}.png"),
                "rms": result.view_rms.get(k),
            })
        }).collect::<Vec<_>>(),
    });
    let path = dir.join("report.json");
    std::fs::write(&path, serde_json::to_string_pretty(&index)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Joins consecutive points (board rows) lightly so the views can be told apart.
fn draw_outline(img: &mut RgbImage, pts: &[Point2<f64>], c: Rgb<u8>) {
    let faded = Rgb([c[0] / 2 + 127, c[1] / 2 + 127, c[2] / 2 + 127]);
    for pair in pts.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if (b - a).norm() < 0.25 * f64::from(img.width()) {
            imageproc::drawing::draw_line_segment_mut(
                img,
                (a.x as f32, a.y as f32),
                (b.x as f32, b.y as f32),
                faded,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_boards() {
        match "chessboard:9x6:25mm".parse::<Board>().unwrap() {
            Board::Chessboard { cols, rows, square } => {
                assert_eq!((cols, rows), (9, 6));
                assert_eq!(square.value, 25.0);
                assert_eq!(square.symbol_or("?"), "mm");
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            "markers:sheet/LAYOUT.json".parse::<Board>().unwrap(),
            Board::Markers("sheet/LAYOUT.json".into())
        );
        for bad in [
            "chessboard:9x6",
            "chessboard:1x6:1mm",
            "chessboard:9by6:1mm",
            "markers:",
            "grid:3x3:1",
        ] {
            assert!(bad.parse::<Board>().is_err(), "{bad}");
        }
    }
}
