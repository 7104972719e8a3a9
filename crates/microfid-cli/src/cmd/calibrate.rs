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

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use image::GrayImage;
use microfid_calib::{
    BoardSpec, Calibration, CalibrationFlags, CalibrationOptions, ViewOutcome, ViewSet,
};
use microfid_threshold::FrameLoader;

use crate::images::{expand_paths, load_gray, progress_bar};

/// Options of `microfid calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Calibration target: `chessboard:COLSxROWS:SQUARE` (inner corners, square side with
    /// unit, e.g. `chessboard:9x6:25mm`) or `markers:LAYOUT.json`.
    #[arg(long, value_name = "BOARD")]
    pub board: BoardSpec,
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

/// Runs `microfid calibrate`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let options = options(args)?;
    let mut set = ViewSet::new(args.board.target(args.subpix_window)?);
    let images = expand_paths(&args.images)?;
    let (kept, read_error) = collect_views(&mut set, &images, args.report.is_some())?;
    if set.image_size().is_none() {
        bail!("no image could be read");
    }
    let usable = set.used_count();
    let cal = set.calibrate(&options).with_context(|| {
        format!(
            "calibration failed ({usable} of {} views usable)",
            set.views().len()
        )
    })?;
    if let Some(out) = &args.output {
        cal.calibration
            .save(out)
            .with_context(|| format!("cannot write {}", out.display()))?;
    }
    if let Some(yaml) = &args.opencv_yaml {
        std::fs::write(yaml, cal.calibration.to_opencv_yaml())
            .with_context(|| format!("cannot write {}", yaml.display()))?;
    }
    if let Some(dir) = &args.report {
        microfid_viz::write_report(dir, &set, &cal, &kept).context("--report")?;
    }
    if args.json {
        outln!("{}", serde_json::to_string(&cal.record())?);
    } else {
        outln!("{}", cal.to_string().trim_end());
    }
    for w in &cal.result.warnings {
        eprintln!("microfid: warning: {w}");
    }
    Ok(if read_error {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// The solver's options from the model flags and `--guess`.
fn options(args: &Args) -> anyhow::Result<CalibrationOptions> {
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
        let mut cam = Calibration::load(g).context("--guess")?.camera()?;
        if args.no_k3 {
            cam.distortion.k3 = 0.0;
        }
        initial = Some(cam);
        flags.use_intrinsic_guess = true;
    }
    Ok(CalibrationOptions {
        flags,
        initial,
        max_iterations: args.max_iterations,
        ..Default::default()
    })
}

/// Reads every image into the view set (a progress bar on a terminal); returns the images of
/// the used views when `keep` (for the report) and whether an image could not be read.
fn collect_views(
    set: &mut ViewSet,
    images: &[PathBuf],
    keep: bool,
) -> anyhow::Result<(Vec<Option<GrayImage>>, bool)> {
    let bar = progress_bar(images.len() as u64, "finding the board");
    let mut loader = FrameLoader::new();
    let mut kept = Vec::with_capacity(images.len());
    let mut read_error = false;
    for path in images {
        let name = path.display().to_string();
        bar.set_message(name.clone());
        match load_gray(&mut loader, path) {
            Err(e) => {
                let msg = crate::errors::chain(&e);
                bar.suspend(|| eprintln!("microfid: error: {msg}"));
                read_error = true;
                set.add_unreadable(name, &msg);
                kept.push(None);
            }
            Ok(img) => {
                let outcome = set.add(name.clone(), &img).map_err(|e| {
                    bar.finish_and_clear();
                    anyhow::Error::new(e)
                        .context(format!("{name}: all views must have the same size"))
                })?;
                let used = matches!(outcome, ViewOutcome::Used(_));
                if let ViewOutcome::Unused(reason) = outcome
                    && reason.starts_with("the same image as")
                {
                    bar.suspend(|| eprintln!("microfid: warning: {name}: {reason}; not used"));
                }
                kept.push((keep && used).then_some(img));
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok((kept, read_error))
}
