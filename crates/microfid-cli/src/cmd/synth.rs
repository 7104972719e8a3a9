//! `microfid synth`: render synthetic microscope scenes (PNG) with their exact ground truth
//! (JSON), from a scene description file or a preset. See `docs/synth.md`.

use std::fs;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use microfid_artwork::parse_id_list;
use microfid_codec::Polarity;
use microfid_synth::presets::{
    ChessboardViews, Clutter, MultiMarker, Nanopositioner, SingleMarker, Waveform, frame_seed,
};
use microfid_synth::{GroundTruth, Levels, Scene};

use crate::units::{Length, LengthUnit};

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

/// Which colour the marker border is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PolarityArg {
    /// Bright border on a dark ground (gold on silicon).
    Bright,
    /// Dark border on a bright ground (ink on paper).
    Dark,
}

impl From<PolarityArg> for Polarity {
    fn from(p: PolarityArg) -> Self {
        match p {
            PolarityArg::Bright => Polarity::Bright,
            PolarityArg::Dark => Polarity::Dark,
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
    #[arg(long, value_enum, default_value = "bright")]
    pub polarity: PolarityArg,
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

/// One frame to write: its scene, and the file stem.
struct Job {
    scene: Scene,
    stem: String,
}

/// Most frames one run writes.
pub const MAX_FRAMES: usize = 1_000_000;
/// Most chessboard views one run renders (their scenes are drawn together up front).
pub const MAX_CHESSBOARD_VIEWS: usize = 10_000;
/// Largest rendered frame, pixels (the frame limit of every reader, 8192 × 8192): the
/// renderer needs about 47 bytes per pixel at its peak (docs/reliability.md).
pub const MAX_PIXELS: u64 = microfid_io::sequence::MAX_FRAME_PIXELS;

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
    let grey = 0.0..=255.0;
    if !(grey.contains(&dark) && grey.contains(&bright)) {
        bail!("--levels {s}: grey levels are 0 to 255");
    }
    if dark >= bright {
        bail!("--levels {s}: the dark level must be below the bright one");
    }
    Ok(Levels { dark, bright })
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

fn stem(args: &Args, index: usize) -> String {
    format!("{}{index:04}", args.prefix)
}

/// Checks the options that every preset shares.
fn check_args(args: &Args) -> anyhow::Result<()> {
    if args.frames == 0 {
        bail!("--frames 0: nothing to render (give 1 to {MAX_FRAMES})");
    }
    if args.frames > MAX_FRAMES {
        bail!(
            "--frames {}: at most {MAX_FRAMES} frames per run",
            args.frames
        );
    }
    let p = &args.prefix;
    if p.is_empty() || p.contains(['/', '\\']) || p.contains("..") || p.contains('\0') {
        bail!("--prefix `{p}`: a file-name prefix without path separators or `..`");
    }
    Ok(())
}

/// The frames to write, built one at a time (a million frames need no more memory than one).
enum Jobs {
    /// Each frame's scene from its index.
    Lazy {
        count: usize,
        make: Box<dyn Fn(usize) -> anyhow::Result<Scene>>,
    },
    /// Scenes drawn together (chessboard views).
    Eager(Vec<Scene>),
}

impl Jobs {
    fn len(&self) -> usize {
        match self {
            Self::Lazy { count, .. } => *count,
            Self::Eager(v) => v.len(),
        }
    }

    fn job(&self, args: &Args, i: usize) -> anyhow::Result<Job> {
        let scene = match self {
            Self::Lazy { make, .. } => make(i)?,
            Self::Eager(v) => v.get(i).cloned().context("no such frame")?,
        };
        let (w, h) = (scene.camera.width, scene.camera.height);
        if u64::from(w) * u64::from(h) > MAX_PIXELS {
            bail!("the scene is {w} × {h}: at most {MAX_PIXELS} pixels (8192 × 8192) per frame");
        }
        let l = scene.levels;
        if !((0.0..=255.0).contains(&l.dark)
            && (0.0..=255.0).contains(&l.bright)
            && l.dark < l.bright)
        {
            bail!(
                "levels {},{}: grey levels are 0 to 255, dark below bright",
                l.dark,
                l.bright
            );
        }
        Ok(Job {
            scene,
            stem: stem(args, i),
        })
    }
}

fn build_jobs(args: &Args) -> anyhow::Result<Jobs> {
    check_args(args)?;
    let frames = args.frames;
    let levels = args.levels.as_deref().map(parse_levels).transpose()?;
    let lazy = |make: Box<dyn Fn(usize) -> anyhow::Result<Scene>>| Jobs::Lazy {
        count: frames,
        make,
    };
    if let Some(path) = &args.scene {
        let text =
            fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let base: Scene = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a valid scene", path.display()))?;
        return Ok(lazy(Box::new(move |i| {
            let mut scene = base.clone();
            if frames > 1 {
                scene.sensor.seed = frame_seed(base.sensor.seed, i);
            }
            Ok(scene)
        })));
    }
    let preset = args.preset.context("give --scene FILE or --preset NAME")?;
    Ok(match preset {
        Preset::Nanopositioner => {
            let mut nano = Nanopositioner {
                waveform: args.waveform.into(),
                amplitude_um: args.amplitude.in_unit(LengthUnit::Micrometre),
                period_frames: args.period.unwrap_or(frames as f64),
                reference_distance_um: args.reference_distance.in_unit(LengthUnit::Micrometre),
                um_per_px: args.um_per_px,
                cell_um: args.cell.in_unit(LengthUnit::Micrometre),
                tilt_deg: args.tilt,
                seed: args.seed,
                ..Nanopositioner::default()
            };
            if let Some(n) = args.noise {
                nano.noise = n;
            }
            if let Some(b) = args.blur {
                nano.blur = b;
            }
            if let Some(l) = levels {
                nano.levels = l;
            }
            if let Some(list) = &args.ids {
                let ids = parse_id_list(list)?;
                let [a, b, c] = ids.as_slice() else {
                    bail!("--ids for the nanopositioner is A,B,C")
                };
                nano.ids = [*a, *b, *c];
            }
            // The first frame now, so that a bad option fails before anything is written.
            nano.frame(0)?;
            lazy(Box::new(move |i| Ok(nano.frame(i)?)))
        }
        Preset::Marker => {
            let mut marker = SingleMarker {
                id: args.id.unwrap_or(20),
                side_px: args.side_px,
                tilt_deg: args.tilt,
                rotation_deg: args.rotation,
                blur: args.blur.unwrap_or(0.0),
                noise: args.noise.unwrap_or(0.0),
                polarity: args.polarity.into(),
                textured: args.textured,
                ..SingleMarker::default()
            };
            if let Some(l) = levels {
                marker.levels = l;
            }
            let seed = args.seed;
            marker.scene()?;
            lazy(Box::new(move |i| {
                let mut m = marker.clone();
                m.seed = frame_seed(seed, i);
                Ok(m.scene()?)
            }))
        }
        Preset::Multi => {
            let count = args.count.unwrap_or(8);
            let ids = args.ids.as_deref().map(parse_id_list).transpose()?;
            let polarity: Polarity = args.polarity.into();
            let (tilt, seed) = (args.tilt, args.seed);
            let (blur, noise) = (args.blur.unwrap_or(0.8), args.noise.unwrap_or(2.0));
            let make = move |i: usize| -> anyhow::Result<Scene> {
                let multi = MultiMarker {
                    count,
                    ids: ids.clone(),
                    tilt_deg: tilt,
                    polarity,
                    blur,
                    noise,
                    textured: true,
                    seed: frame_seed(seed, i),
                    ..MultiMarker::default()
                };
                let mut scene = multi.scene()?;
                if let Some(l) = levels {
                    scene.levels = l;
                }
                Ok(scene)
            };
            make(0)?;
            lazy(Box::new(make))
        }
        Preset::Clutter => {
            let (blur, noise, seed) = (
                args.blur.unwrap_or(0.8),
                args.noise.unwrap_or(2.0),
                args.seed,
            );
            let make = move |i: usize| -> anyhow::Result<Scene> {
                let clutter = Clutter {
                    blur,
                    noise,
                    seed: frame_seed(seed, i),
                    ..Clutter::default()
                };
                Ok(clutter.scene()?)
            };
            make(0)?;
            lazy(Box::new(make))
        }
        Preset::Chessboard => {
            let (cols, rows) = parse_board(&args.board)?;
            let count = if frames > 1 {
                frames
            } else {
                args.count.unwrap_or(1)
            };
            if count == 0 || count > MAX_CHESSBOARD_VIEWS {
                bail!("chessboard views: 1 to {MAX_CHESSBOARD_VIEWS}, got {count}");
            }
            let views = ChessboardViews {
                cols,
                rows,
                square: args.square.value,
                unit: args.square.symbol_or("mm").to_owned(),
                count,
                blur: args.blur.unwrap_or(0.7),
                noise: args.noise.unwrap_or(1.5),
                seed: args.seed,
                ..ChessboardViews::default()
            };
            let mut scenes = views.scenes()?;
            if let Some(l) = levels {
                for scene in &mut scenes {
                    scene.levels = l;
                }
            }
            Jobs::Eager(scenes)
        }
    })
}

/// Encodes a frame as PNG in memory and writes it with one checked write, so that a full
/// disk is an error (an image crate `save` loses the error of its final buffered write).
fn write_png(
    scene_frame: &microfid_synth::Rendered,
    path: &Path,
    sixteen: bool,
) -> anyhow::Result<()> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    let result = if sixteen {
        scene_frame
            .image
            .to_gray16()
            .write_to(&mut bytes, image::ImageFormat::Png)
    } else {
        scene_frame
            .image
            .to_gray8()
            .write_to(&mut bytes, image::ImageFormat::Png)
    };
    result.with_context(|| format!("cannot encode {}", path.display()))?;
    fs::write(path, bytes.into_inner()).with_context(|| format!("cannot write {}", path.display()))
}

/// Runs `microfid synth`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let jobs = build_jobs(args)?;
    if let Some(path) = &args.calib_out {
        write_camera(&jobs.job(args, 0)?.scene, path)?;
    }
    if let Some(out) = &args.output {
        let job = &jobs.job(args, 0)?;
        let frame = job.scene.render()?;
        write_png(&frame, out, args.sixteen_bit)?;
        let mut truth: GroundTruth = frame.truth;
        truth.image = out.file_name().map(|n| n.to_string_lossy().into_owned());
        let truth_path = out.with_extension("json");
        let text = serde_json::to_string_pretty(&truth)?;
        fs::write(&truth_path, text + "\n")
            .with_context(|| format!("cannot write {}", truth_path.display()))?;
        if args.write_scene {
            let p = out.with_extension("scene.json");
            fs::write(&p, serde_json::to_string_pretty(&job.scene)? + "\n")
                .with_context(|| format!("cannot write {}", p.display()))?;
        }
        if args.json {
            outln!("{}", serde_json::to_string(&truth)?);
        }
        eprintln!("wrote {} and {}", out.display(), truth_path.display());
        return Ok(ExitCode::SUCCESS);
    }
    fs::create_dir_all(&args.output_dir)
        .with_context(|| format!("cannot create {}", args.output_dir.display()))?;
    let truth_path = args.output_dir.join("truth.jsonl");
    let mut truth_file = std::io::BufWriter::new(
        fs::File::create(&truth_path)
            .with_context(|| format!("cannot create {}", truth_path.display()))?,
    );
    let progress = if jobs.len() > 1 && std::io::stderr().is_terminal() {
        let bar = indicatif::ProgressBar::new(jobs.len() as u64);
        if let Ok(style) =
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {eta} left")
        {
            bar.set_style(style);
        }
        Some(bar)
    } else {
        None
    };
    for i in 0..jobs.len() {
        let job = &jobs.job(args, i)?;
        let frame = job
            .scene
            .render()
            .with_context(|| format!("rendering {}", job.stem))?;
        let name = format!("{}.png", job.stem);
        write_png(&frame, &args.output_dir.join(&name), args.sixteen_bit)?;
        let mut truth = frame.truth;
        truth.image = Some(name);
        let line = serde_json::to_string(&truth)?;
        writeln!(truth_file, "{line}")
            .with_context(|| format!("cannot write {}", truth_path.display()))?;
        if args.write_scene {
            let p = args.output_dir.join(format!("{}.scene.json", job.stem));
            fs::write(&p, serde_json::to_string_pretty(&job.scene)? + "\n")
                .with_context(|| format!("cannot write {}", p.display()))?;
        }
        if args.json {
            outln!("{line}");
        }
        if let Some(bar) = &progress {
            bar.inc(1);
        }
    }
    truth_file
        .flush()
        .with_context(|| format!("cannot write {}", truth_path.display()))?;
    if let Some(bar) = progress {
        bar.finish_and_clear();
    }
    eprintln!(
        "wrote {} frame(s) and {} to {}",
        jobs.len(),
        truth_path.display(),
        args.output_dir.display()
    );
    Ok(ExitCode::SUCCESS)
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
