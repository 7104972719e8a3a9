//! `microfid synth`: render synthetic microscope scenes (PNG) with their exact ground truth
//! (JSON), from a scene description file or a preset. See `docs/synth.md`.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use microfid_artwork::parse_id_list;
use microfid_codec::Polarity;
use microfid_synth::output::{self, FrameFormat, FrameWriter, valid_prefix};
use microfid_synth::presets::{
    ChessboardViews, Clutter, MultiMarker, Nanopositioner, SingleMarker, Waveform,
};
use microfid_synth::sequence::MAX_FRAMES;
use microfid_synth::{Levels, Scene, SceneSequence};

use crate::images::progress_bar;
use microfid_units::{Length, Unit};

/// The ready-made scenes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// The paper's nanopositioner: B and C fixed 244.29 µm apart, A moving along X.
    Nanopositioner,
    /// One marker in the middle of the image (`--id`, `--side-px`, `--tilt`, `--rotation`).
    Marker,
    /// Many markers at random positions and orientations (`--count`, `--ids`).
    Multi,
    /// Marker-free frames of rectangles, grids and texture (false-positive tests).
    Clutter,
    /// Random chessboard views through a distorted camera (calibration tests).
    Chessboard,
}

/// Motion profile of the nanopositioner's platform.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WaveformArg {
    /// 0 → amplitude → 0, linear.
    Triangle,
    /// 0 for half a period, amplitude for the other half.
    Square,
    /// Raised cosine.
    Sine,
    /// No motion (jitter sequences).
    Static,
}

impl From<WaveformArg> for Waveform {
    fn from(w: WaveformArg) -> Self {
        match w {
            WaveformArg::Triangle => Waveform::Triangle,
            WaveformArg::Square => Waveform::Square,
            WaveformArg::Sine => Waveform::Sine,
            WaveformArg::Static => Waveform::Static,
        }
    }
}

/// Options of `microfid synth`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scene description (JSON, the `Scene` format of docs/synth.md).
    #[arg(
        long,
        value_name = "SCENE.json",
        conflicts_with = "preset",
        required_unless_present = "preset"
    )]
    pub scene: Option<PathBuf>,
    /// A ready-made scene instead of a file.
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// Directory for the frames (`frame0000.png`, …) and `truth.jsonl` (created if needed).
    #[arg(long, value_name = "DIR", default_value = ".")]
    pub output_dir: PathBuf,
    /// Write a single frame to this PNG instead, with its truth beside it (`FILE.json`).
    #[arg(long, short = 'o', value_name = "FILE.png", conflicts_with = "frames")]
    pub output: Option<PathBuf>,
    /// Number of frames (each with its own noise; the nanopositioner moves A).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub frames: usize,
    /// File name prefix of the frames.
    #[arg(long, default_value = "frame")]
    pub prefix: String,
    /// Write 16-bit PNGs (grey level × 257) instead of 8-bit.
    #[arg(long)]
    pub sixteen_bit: bool,
    /// Also print every frame's ground truth as JSON Lines on stdout.
    #[arg(long)]
    pub json: bool,
    /// Also write each frame's scene description (`frame0000.scene.json`).
    #[arg(long)]
    pub write_scene: bool,
    /// Also write the scene's camera (exact, as rendered) as a calibration file for `--calib`
    /// of the other commands.
    #[arg(long, value_name = "FILE.json")]
    pub calib_out: Option<PathBuf>,
    /// Read noise σ, grey levels (preset default: nanopositioner 3, marker 0, others 2).
    #[arg(long, value_name = "SIGMA")]
    pub noise: Option<f64>,
    /// Gaussian blur σ, pixels (preset default: nanopositioner 1, marker 0).
    #[arg(long, value_name = "SIGMA")]
    pub blur: Option<f64>,
    /// Seed of noise (and positions / textures in the random presets).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Grey levels of dark and bright, e.g. `60,200` (default) or `100,140` (low contrast).
    #[arg(long, value_name = "DARK,BRIGHT")]
    pub levels: Option<String>,
    /// Nanopositioner: motion profile of A.
    #[arg(long, value_enum, default_value = "triangle")]
    pub waveform: WaveformArg,
    /// Nanopositioner: peak displacement of A (bare number: µm).
    #[arg(long, value_name = "LENGTH", default_value = "17.731um")]
    pub amplitude: Length,
    /// Nanopositioner: frames per waveform period (default: `--frames`).
    #[arg(long, value_name = "FRAMES")]
    pub period: Option<f64>,
    /// Nanopositioner: centre-to-centre distance of B and C (bare number: µm).
    #[arg(long, value_name = "LENGTH", default_value = "244.29um")]
    pub reference_distance: Length,
    /// Nanopositioner: sample-plane scale, µm per pixel.
    #[arg(long, default_value_t = 0.74)]
    pub um_per_px: f64,
    /// Nanopositioner: marker cell size (bare number: µm).
    #[arg(long, value_name = "LENGTH", default_value = "8um")]
    pub cell: Length,
    /// Marker ID (marker preset), default 20.
    #[arg(long)]
    pub id: Option<u16>,
    /// IDs: nanopositioner `A,B,C`; multi one per marker (`0-11`, `1,16,0`).
    #[arg(long, value_name = "LIST")]
    pub ids: Option<String>,
    /// Marker preset: side on the image, pixels.
    #[arg(long, default_value_t = 60.0)]
    pub side_px: f64,
    /// Marker preset: tilt about the image x axis, degrees; nanopositioner/multi: tilt of the
    /// sample plane.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub tilt: f64,
    /// Marker preset: in-plane rotation, degrees counter-clockwise on screen.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub rotation: f64,
    /// Marker and multi presets: border colour.
    #[arg(long, default_value = "bright", value_parser = crate::parse::polarity())]
    pub polarity: Polarity,
    /// Marker and multi presets: silicon/gold surface textures.
    #[arg(long)]
    pub textured: bool,
    /// Multi: number of markers (default 8); chessboard: number of views if `--frames` is 1.
    #[arg(long)]
    pub count: Option<usize>,
    /// Chessboard: inner corners, `COLSxROWS`.
    #[arg(long, value_name = "COLSxROWS", default_value = "9x6")]
    pub board: String,
    /// Chessboard: square size (its unit becomes the scene unit; bare number: mm).
    #[arg(long, value_name = "LENGTH", default_value = "25mm")]
    pub square: Length,
}

/// Largest rendered frame, pixels (the frame limit of every reader, 8192 × 8192): the
/// renderer needs about 47 bytes per pixel at its peak (docs/reliability.md).
pub const MAX_PIXELS: u64 = microfid_threshold::frame::MAX_FRAME_PIXELS;

fn parse_levels(s: &str) -> anyhow::Result<Levels> {
    let parts: Vec<&str> = s.split(',').collect();
    let [d, b] = parts.as_slice() else {
        bail!("--levels expects DARK,BRIGHT, got `{s}`")
    };
    let dark: f64 = d
        .trim()
        .parse()
        .with_context(|| format!("bad dark level in `{s}`"))?;
    let bright: f64 = b
        .trim()
        .parse()
        .with_context(|| format!("bad bright level in `{s}`"))?;
    let levels = Levels { dark, bright };
    levels.check().with_context(|| format!("--levels {s}"))?;
    Ok(levels)
}

fn parse_board(s: &str) -> anyhow::Result<(u32, u32)> {
    let (c, r) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--board expects COLSxROWS, got `{s}`"))?;
    Ok((
        c.trim().parse().context("bad board columns")?,
        r.trim().parse().context("bad board rows")?,
    ))
}

/// Checks the options that every preset shares.
fn check_args(args: &Args) -> anyhow::Result<()> {
    if args.frames == 0 || args.frames > MAX_FRAMES {
        bail!(
            "--frames {}: 1 to {MAX_FRAMES} frames per run (at most {MAX_FRAMES})",
            args.frames
        );
    }
    let p = &args.prefix;
    if !valid_prefix(p) {
        bail!("--prefix `{p}`: a file-name prefix without path separators or `..`");
    }
    Ok(())
}

/// The frames the options describe: a scene file or a preset.
fn sequence(args: &Args) -> anyhow::Result<SceneSequence> {
    check_args(args)?;
    let levels = args.levels.as_deref().map(parse_levels).transpose()?;
    let frames = args.frames;
    let seq = if let Some(path) = &args.scene {
        let text =
            fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let base: Scene = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a valid scene", path.display()))?;
        SceneSequence::repeat(base, frames)?
    } else {
        match args.preset.context("give --scene FILE or --preset NAME")? {
            Preset::Nanopositioner => {
                SceneSequence::nanopositioner(nanopositioner(args, levels)?, frames)?
            }
            Preset::Marker => SceneSequence::single_marker(single_marker(args, levels), frames)?,
            Preset::Multi => SceneSequence::multi(multi(args)?, frames)?.with_levels(levels),
            Preset::Clutter => SceneSequence::clutter(
                Clutter {
                    blur: args.blur.unwrap_or(0.8),
                    noise: args.noise.unwrap_or(2.0),
                    seed: args.seed,
                    ..Clutter::default()
                },
                frames,
            )?,
            Preset::Chessboard => {
                SceneSequence::chessboard(&chessboard(args)?)?.with_levels(levels)
            }
        }
    };
    Ok(seq.with_max_pixels(MAX_PIXELS))
}

fn nanopositioner(args: &Args, levels: Option<Levels>) -> anyhow::Result<Nanopositioner> {
    let um = |l: &Length| l.in_unit(Unit::Micrometre);
    let mut nano = Nanopositioner {
        waveform: args.waveform.into(),
        amplitude_um: um(&args.amplitude),
        period_frames: args.period.unwrap_or(args.frames as f64),
        reference_distance_um: um(&args.reference_distance),
        um_per_px: args.um_per_px,
        cell_um: um(&args.cell),
        tilt_deg: args.tilt,
        seed: args.seed,
        ..Nanopositioner::default()
    };
    nano.noise = args.noise.unwrap_or(nano.noise);
    nano.blur = args.blur.unwrap_or(nano.blur);
    nano.levels = levels.unwrap_or(nano.levels);
    if let Some(list) = &args.ids {
        let ids = parse_id_list(list)?;
        let [a, b, c] = ids.as_slice() else {
            bail!("--ids for the nanopositioner is A,B,C")
        };
        nano.ids = [*a, *b, *c];
    }
    Ok(nano)
}

fn single_marker(args: &Args, levels: Option<Levels>) -> SingleMarker {
    let marker = SingleMarker {
        id: args.id.unwrap_or(20),
        side_px: args.side_px,
        tilt_deg: args.tilt,
        rotation_deg: args.rotation,
        blur: args.blur.unwrap_or(0.0),
        noise: args.noise.unwrap_or(0.0),
        polarity: args.polarity,
        textured: args.textured,
        seed: args.seed,
        ..SingleMarker::default()
    };
    SingleMarker {
        levels: levels.unwrap_or(marker.levels),
        ..marker
    }
}

fn multi(args: &Args) -> anyhow::Result<MultiMarker> {
    Ok(MultiMarker {
        count: args.count.unwrap_or(8),
        ids: args.ids.as_deref().map(parse_id_list).transpose()?,
        tilt_deg: args.tilt,
        polarity: args.polarity,
        blur: args.blur.unwrap_or(0.8),
        noise: args.noise.unwrap_or(2.0),
        textured: true,
        seed: args.seed,
        ..MultiMarker::default()
    })
}

fn chessboard(args: &Args) -> anyhow::Result<ChessboardViews> {
    let (cols, rows) = parse_board(&args.board)?;
    Ok(ChessboardViews {
        cols,
        rows,
        square: args.square.value,
        unit: args.square.symbol_or("mm").to_owned(),
        count: if args.frames > 1 {
            args.frames
        } else {
            args.count.unwrap_or(1)
        },
        blur: args.blur.unwrap_or(0.7),
        noise: args.noise.unwrap_or(1.5),
        seed: args.seed,
        ..ChessboardViews::default()
    })
}

/// Runs `microfid synth`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let seq = sequence(args)?;
    if let Some(path) = &args.calib_out {
        write_camera(&seq.scene(0)?, path)?;
    }
    match &args.output {
        Some(out) => write_single(args, &seq.scene(0)?, out)?,
        None => write_sequence(args, &seq)?,
    }
    Ok(ExitCode::SUCCESS)
}

/// `-o FILE.png`: one frame, its truth beside it (`FILE.json`).
fn write_single(args: &Args, scene: &Scene, out: &Path) -> anyhow::Result<()> {
    let truth = output::write_single(scene, out, &format(args))?;
    if args.json {
        outln!("{}", serde_json::to_string(&truth)?);
    }
    eprintln!(
        "wrote {} and {}",
        out.display(),
        out.with_extension("json").display()
    );
    Ok(())
}

/// The frames into `--output-dir` with `truth.jsonl` (a progress bar on a terminal).
fn write_sequence(args: &Args, seq: &SceneSequence) -> anyhow::Result<()> {
    let mut w = FrameWriter::create(&args.output_dir, &args.prefix, format(args))?;
    let bar = progress_bar(seq.len() as u64, "rendering");
    for i in 0..seq.len() {
        let line = w.write(&seq.scene(i)?, i)?;
        if args.json {
            bar.suspend(|| crate::stdout::line(format_args!("{line}")))?;
        }
        bar.inc(1);
    }
    let truth_path = w.finish()?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {} frame(s) and {} to {}",
        seq.len(),
        truth_path.display(),
        args.output_dir.display()
    );
    Ok(())
}

fn format(args: &Args) -> FrameFormat {
    FrameFormat {
        sixteen_bit: args.sixteen_bit,
        write_scene: args.write_scene,
    }
}

/// Writes the camera of `scene` as a calibration file (`--calib-out`).
fn write_camera(scene: &microfid_synth::Scene, path: &std::path::Path) -> anyhow::Result<()> {
    let camera = &scene.camera;
    let calib = microfid_calib::Calibration::from_camera(
        &camera.model,
        [camera.width, camera.height],
        Some(scene.unit.clone()),
    );
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    calib.save(path)?;
    eprintln!("wrote the scene's camera to {}", path.display());
    Ok(())
}
