//! `microfid detect`: markers per image, as in `cli-contract.md`.
//!
//! One JSON line per image with `--json` (in the order given), a short human summary
//! otherwise. An image that cannot be read gives an error line and a message on stderr; the
//! other images are still processed and the exit code is 1.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use microfid::record::{ImageError, ImageLine, ImageRecord, MarkerPoser, round_to};
use microfid_calib::Calibration;
use microfid_detect::{Detector, DetectorConfig, PolarityMode, Smoothing};
use microfid_threshold::FrameLoader;

use crate::images::{expand_paths, load_gray, progress_bar};
use microfid_units::Length;
use microfid_viz::overlay::{PoseAxes, overlay};

/// Options of `microfid detect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Images to process (PNG, JPEG, TIFF, PGM/PPM; 8- or 16-bit, gray or colour); shell
    /// globs such as `frames/*.png` are expanded if the shell did not.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Machine output: one JSON object per image on stdout (JSON Lines).
    #[arg(long)]
    pub json: bool,
    /// Which printings to look for (bright = bright border on a dark ground) [default: auto,
    /// or the `--config` file's].
    #[arg(long, value_parser = crate::parse::polarity_mode())]
    pub polarity: Option<PolarityMode>,
    /// Camera calibration (written by `microfid calibrate --output`); with --marker-size adds
    /// each marker's pose.
    #[arg(long, value_name = "CALIB.json")]
    pub calib: Option<PathBuf>,
    /// Outer side of the markers (e.g. `30um`); `tvec` is in this unit.
    #[arg(long, value_name = "SIZE")]
    pub marker_size: Option<Length>,
    /// With --calib: add every other marker's pose relative to this marker's frame.
    #[arg(long, value_name = "ID")]
    pub reference: Option<u16>,
    /// Draw the markers found on the (single) image into this PNG.
    #[arg(long, value_name = "OUT.png")]
    pub overlay: Option<PathBuf>,
    /// Draw the markers found on every image into this folder (one PNG per image).
    #[arg(long, value_name = "DIR")]
    pub overlay_dir: Option<PathBuf>,
    /// Adaptive threshold block size, odd, in pixels [default: 31, or the `--config`
    /// file's].
    #[arg(long)]
    pub block_size: Option<u32>,
    /// How far (grey levels) marker pixels stand out from their local mean [default: 7, or
    /// the `--config` file's].
    #[arg(long, allow_negative_numbers = true)]
    pub threshold_offset: Option<f64>,
    /// Gaussian smoothing σ (pixels, 0 to 20) before thresholding; 0 = none. Default:
    /// automatic (a 3 × 3 box filter on frames whose noise σ is at least 3 grey levels).
    #[arg(long, allow_negative_numbers = true)]
    pub smooth: Option<f32>,
    /// Smallest marker side worth decoding, in pixels (4 to 1e6) [default: 12, or the
    /// `--config` file's].
    #[arg(long, allow_negative_numbers = true)]
    pub min_side: Option<f64>,
    /// Bit depth of 16-bit frames (e.g. 12 for a 12-bit camera writing 0..=4095). Default: the
    /// effective depth of the first 16-bit image (8, 10, 12, 14 or 16, ignoring hot pixels),
    /// kept for all images of the run.
    #[arg(long, value_name = "BITS", value_parser = clap::value_parser!(u8).range(1..=16))]
    pub bit_depth: Option<u8>,
    /// Detector configuration as JSON (fields of `DetectorConfig`); options given on the
    /// command line are applied on top.
    #[arg(long, value_name = "CONFIG.json")]
    pub config: Option<PathBuf>,
}

/// Runs `microfid detect`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let images = expand_paths(&args.images)?;
    check_args(args, images.len())?;
    let config = build_config(args)?;
    let mut detector = Detector::new(config).context("invalid detector configuration")?;
    let poser = match (&args.calib, &args.marker_size) {
        (Some(calib), Some(size)) => Some(
            MarkerPoser::from_calibration(&Calibration::load(calib)?, size.value)
                .with_context(|| format!("{}: invalid camera", calib.display()))?,
        ),
        _ => None,
    };
    let tvec_unit = args.marker_size.map(|m| m.symbol_or("calibration units"));
    let mut loader = FrameLoader::with_optional_bit_depth(args.bit_depth)?;
    let bar = progress_bar(images.len() as u64, "detecting");
    let mut failed = 0usize;
    for (path, overlay) in images.iter().zip(overlay_paths(args, &images)) {
        let frame = Frame {
            path,
            overlay: overlay.as_deref(),
            poser: poser.as_ref(),
            reference: args.reference,
        };
        let line = match process(&frame, &mut loader, &mut detector) {
            Ok(record) => ImageLine::Image(record),
            Err(err) => {
                failed += 1;
                let error = crate::errors::chain(&err);
                bar.suspend(|| eprintln!("microfid: error: {error}"));
                let image = path.display().to_string();
                ImageLine::Error(ImageError { image, error })
            }
        };
        bar.suspend(|| -> anyhow::Result<()> {
            match (&line, args.json) {
                (_, true) => outln!("{}", serde_json::to_string(&line)?),
                // Errors went to stderr above; stdout gets only results.
                (ImageLine::Image(r), false) => outln!("{}", r.human(tvec_unit)),
                (ImageLine::Error(_), false) => {}
            }
            Ok(())
        })?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Refuses option combinations that cannot work, before any image is read.
fn check_args(args: &Args, images: usize) -> anyhow::Result<()> {
    if args.overlay.is_some() && images != 1 {
        bail!("--overlay takes one image; use --overlay-dir for {images} images");
    }
    if args.marker_size.is_some() != args.calib.is_some() {
        bail!("--calib and --marker-size go together (pose needs both)");
    }
    if args.reference.is_some() && args.calib.is_none() {
        bail!("--reference needs --calib and --marker-size");
    }
    if let Some(dir) = &args.overlay_dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create overlay folder {}", dir.display()))?;
    }
    Ok(())
}

fn build_config(args: &Args) -> anyhow::Result<DetectorConfig> {
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            serde_json::from_str(&text)
                .with_context(|| format!("{} is not a detector configuration", path.display()))?
        }
        None => DetectorConfig::default(),
    };
    // Options given on the command line override the file; the others keep its values.
    if let Some(p) = args.polarity {
        config.polarity = p;
    }
    if let Some(b) = args.block_size {
        config.threshold_block_size = b;
    }
    if let Some(t) = args.threshold_offset {
        config.threshold_offset = t;
    }
    if let Some(m) = args.min_side {
        config.min_side_px = m;
    }
    match args.smooth {
        Some(sigma) if !(sigma.is_finite() && (0.0..=20.0).contains(&sigma)) => {
            bail!("--smooth {sigma}: expected a σ from 0 (no smoothing) to 20 pixels")
        }
        Some(sigma) if sigma > 0.0 => config.smoothing = Smoothing::Gaussian { sigma },
        Some(_) => config.smoothing = Smoothing::None,
        None => {}
    }
    Ok(config)
}

/// One image to process and what to add to its record.
struct Frame<'a> {
    path: &'a Path,
    overlay: Option<&'a Path>,
    poser: Option<&'a MarkerPoser>,
    reference: Option<u16>,
}

fn process(
    frame: &Frame<'_>,
    loader: &mut FrameLoader,
    detector: &mut Detector,
) -> anyhow::Result<ImageRecord> {
    let gray = load_gray(loader, frame.path)?;
    let start = Instant::now();
    let found = detector.detect(&gray);
    let mut record = ImageRecord::new(
        frame.path.display().to_string(),
        gray.dimensions(),
        &found,
        0.0,
    );
    let poses = match frame.poser {
        Some(poser) => poser.annotate(&mut record, &found, frame.reference)?,
        None => Vec::new(),
    };
    record.elapsed_ms = round_to(start.elapsed().as_secs_f64() * 1e3, 3);
    if let Some(out) = frame.overlay {
        let axes = frame.poser.map(|p| PoseAxes {
            camera: p.camera(),
            side: p.side(),
            poses: &poses,
        });
        microfid_viz::save_rgb(&overlay(&gray, &found, axes), out).context("--overlay")?;
        record.overlay = Some(out.display().to_string());
    }
    // The per-frame budget of expensive work was spent: say how much was left undone.
    let skipped = detector.stats().budget_skipped;
    record.budget_skipped = (skipped > 0).then_some(skipped);
    Ok(record)
}

/// The overlay file of every image: `--overlay`, or `DIR/STEM.overlay.png` with
/// `--overlay-dir`, where images whose file stems collide (`a/x.png`, `b/x.png`, `x.jpg`)
/// get `STEM-2.overlay.png`, `STEM-3…` in the order given, so no overlay overwrites another.
fn overlay_paths(args: &Args, images: &[PathBuf]) -> Vec<Option<PathBuf>> {
    if let Some(p) = &args.overlay {
        return images.iter().map(|_| Some(p.clone())).collect();
    }
    let Some(dir) = args.overlay_dir.as_ref() else {
        return images.iter().map(|_| None).collect();
    };
    let mut used = std::collections::HashSet::new();
    images
        .iter()
        .map(|image| {
            let stem = image
                .file_stem()
                .map_or_else(|| "image".into(), |s| s.to_string_lossy().into_owned());
            let mut name = format!("{stem}.overlay.png");
            let mut k = 2;
            while !used.insert(name.clone()) {
                name = format!("{stem}-{k}.overlay.png");
                k += 1;
            }
            Some(dir.join(name))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    /// `detect`'s arguments on their own, as the binary parses them.
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn smoothing_of(extra: &[&str]) -> Smoothing {
        let argv = ["detect", "frame.png"].iter().chain(extra);
        let cli = Cli::try_parse_from(argv).expect("valid arguments");
        build_config(&cli.args).expect("valid config").smoothing
    }

    #[test]
    fn smooth_option_chooses_the_smoothing() {
        assert_eq!(smoothing_of(&[]), Smoothing::default());
        assert_eq!(smoothing_of(&["--smooth", "0"]), Smoothing::None);
        assert_eq!(
            smoothing_of(&["--smooth", "1.5"]),
            Smoothing::Gaussian { sigma: 1.5 }
        );
    }
}
