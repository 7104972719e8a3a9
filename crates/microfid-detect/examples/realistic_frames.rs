//! The realistic rows of the `accuracy` example as 8-bit PNG frames, for OpenCV to refine the
//! same corners; and the side-by-side table of microfid's and OpenCV's corners.
//!
//! ```sh
//! # Render the frames and truth.json (100 markers per row unless --markers N; the
//! # committed reference has 50):
//! cargo run --release -p microfid-detect --example realistic_frames -- out/realistic
//! # OpenCV's corners on them (offline, never in CI; see testdata/opencv/realistic/README.md):
//! .venv-opencv/bin/python tools/opencv_ref/realistic_corners.py out/realistic \
//!     testdata/opencv/realistic/opencv.json
//! # The table: re-renders the frames, checks each against the checksum OpenCV saw, runs the
//! # default Detector and compares the corners of both with the truth.
//! cargo run --release -p microfid-detect --example realistic_frames -- \
//!     --compare testdata/opencv/realistic/opencv.json
//! # The same, reading the PNGs of the first command instead of rendering (faster):
//! cargo run --release -p microfid-detect --example realistic_frames -- \
//!     --compare testdata/opencv/realistic/opencv.json --frames out/realistic
//! ```
//!
//! Rows: the `realistic` section of the `accuracy` example (bright-field microscope, blur σ
//! 1.2, noise σ 3, markers anywhere in the frame), sizes 14–400 px: tilt 0–60° with both
//! printings (seed 11) and face-on with the bright border (seed 12), marker `k` of a row
//! being `Condition::marker(seed, k)`, so frame `k` of a row is the accuracy example's marker
//! `k` of that row.

use microfid_codec::Polarity as CodecPolarity;
use microfid_detect::{Detection, Detector, DetectorConfig};
use microfid_synth::MarkerTruth;
use nalgebra::Point2;
use rayon::prelude::*;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

mod common;
use common::Condition;

/// Marker sides of the rows, pixels (the accuracy example's realistic sizes from 14 px).
const SIZES: [f64; 8] = [14.0, 20.0, 32.0, 48.0, 65.0, 100.0, 200.0, 400.0];

/// One row of frames: a condition, its seed and its name.
#[derive(Debug, Clone)]
struct Row {
    /// File-name prefix and JSON key, e.g. `tilt_65_bright`.
    name: String,
    /// The rendering condition.
    cond: Condition,
    /// The row's seed (`Condition::marker(seed, k)`).
    seed: u64,
}

/// `bright` or `dark`.
fn polarity_name(p: CodecPolarity) -> &'static str {
    if p == CodecPolarity::Bright {
        "bright"
    } else {
        "dark"
    }
}

/// The rows: tilt 0–60° with both printings (seed 11), then face-on, bright border (seed 12),
/// as in the accuracy example's realistic section.
fn rows() -> Vec<Row> {
    let mut rows = Vec::new();
    for side in SIZES {
        for p in [CodecPolarity::Bright, CodecPolarity::Dark] {
            rows.push(Row {
                name: format!("tilt_{side}_{}", polarity_name(p)),
                cond: Condition {
                    side_px: side,
                    polarity: p,
                    ..Condition::realistic()
                },
                seed: 11,
            });
        }
    }
    for side in SIZES {
        rows.push(Row {
            name: format!("faceon_{side}_bright"),
            cond: Condition {
                side_px: side,
                tilt_max: 0.0,
                ..Condition::realistic()
            },
            seed: 12,
        });
    }
    rows
}

/// The row a JSON row object describes (`side_px`, `tilt_max`, `seed`, `polarity`), so that
/// a reference file can be re-rendered without this example's row list.
fn row_from_json(v: &Value) -> Option<Row> {
    let polarity = match v["polarity"].as_str()? {
        "bright" => CodecPolarity::Bright,
        "dark" => CodecPolarity::Dark,
        _ => return None,
    };
    Some(Row {
        name: v["name"].as_str()?.to_string(),
        cond: Condition {
            side_px: v["side_px"].as_f64()?,
            tilt_max: v["tilt_max"].as_f64()?,
            polarity,
            ..Condition::realistic()
        },
        seed: v["seed"].as_u64()?,
    })
}

/// FNV-1a (32 bit) of the 8-bit pixels, row by row: what identifies a frame.
fn fnv1a32(pixels: &[u8]) -> u32 {
    pixels.iter().fold(0x811c_9dc5_u32, |h, &b| {
        (h ^ u32::from(b)).wrapping_mul(0x0100_0193)
    })
}

/// One rendered frame with its truth and microfid's detection.
struct Frame {
    /// The 8-bit frame.
    image: image::GrayImage,
    /// The marker's ID.
    id: u16,
    /// The true corners, spec order.
    truth: [Point2<f64>; 4],
    /// microfid's corners (spec order) when the default detector found the true ID near the
    /// true centre.
    microfid: Option<[Point2<f64>; 4]>,
}

/// Renders marker `k` of `row` and runs the detector on it.
fn render(row: &Row, k: usize, detector: &mut Detector) -> Option<Frame> {
    let rendered = row
        .cond
        .marker(row.seed, k)
        .scene()
        .and_then(|s| s.render())
        .ok()?;
    let image = rendered.image.to_gray8();
    let truth: &MarkerTruth = rendered.truth.markers.first()?;
    Some(detect(image, truth.id, truth.corner_points(), detector))
}

/// Reads frame `file` of `dir` (written by this example, with its truth from `truth.json`)
/// and runs the detector on it: the same frame as [`render`] gives, without rendering.
fn read(dir: &Path, fv: &Value, detector: &mut Detector) -> Option<Frame> {
    let image = image::open(dir.join(fv["file"].as_str()?)).ok()?.to_luma8();
    let id = u16::try_from(fv["id"].as_u64()?).ok()?;
    Some(detect(
        image,
        id,
        corners_from_json(&fv["truth"])?,
        detector,
    ))
}

/// Runs the detector on a frame of marker `id` with true corners `truth`.
fn detect(
    image: image::GrayImage,
    id: u16,
    truth: [Point2<f64>; 4],
    detector: &mut Detector,
) -> Frame {
    let found = detector.detect(&image);
    let microfid = matched(&found, id, &truth).map(|d| d.corners);
    Frame {
        image,
        id,
        truth,
        microfid,
    }
}

/// The detection of the true ID whose centre is within half a side of the true centre (the
/// accuracy example's rule, with the mean of the true corners as the centre).
fn matched<'a>(found: &'a [Detection], id: u16, t: &[Point2<f64>; 4]) -> Option<&'a Detection> {
    let tc = Point2::from(t.iter().map(|p| p.coords).sum::<nalgebra::Vector2<f64>>() / 4.0);
    let side = (t[1] - t[0]).norm().max(1.0);
    found
        .iter()
        .find(|d| d.id == id && (d.center - tc).norm() < 0.5 * side)
}

/// Corners as JSON, rounded to 1e-4 px.
fn corners_json(c: &[Point2<f64>; 4]) -> Value {
    let r = |v: f64| (v * 1e4).round() / 1e4;
    json!(c.iter().map(|p| [r(p.x), r(p.y)]).collect::<Vec<_>>())
}

/// Four corners from a JSON array `[[x, y], ...]` or a flat `[x0, y0, ...]`; `None` for null.
fn corners_from_json(v: &Value) -> Option<[Point2<f64>; 4]> {
    let flat: Vec<f64> = v
        .as_array()?
        .iter()
        .flat_map(|e| match e.as_array() {
            Some(a) => a.iter().filter_map(Value::as_f64).collect::<Vec<_>>(),
            None => e.as_f64().into_iter().collect(),
        })
        .collect();
    (flat.len() == 8).then(|| std::array::from_fn(|i| Point2::new(flat[2 * i], flat[2 * i + 1])))
}

/// `--markers N` (default 100).
fn markers_arg(args: &[String]) -> usize {
    args.iter()
        .position(|a| a == "--markers")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(100)
}

/// Renders every row's frames to `dir` as PNGs and writes `dir/truth.json`.
fn write_frames(dir: &Path, n: usize) {
    std::fs::create_dir_all(dir).expect("create the output folder");
    let mut out_rows = Vec::new();
    for row in rows() {
        let start = std::time::Instant::now();
        let frames: Vec<Value> = (0..n)
            .into_par_iter()
            .map_init(
                || Detector::new(DetectorConfig::default()).expect("default config is valid"),
                |detector, k| {
                    let f = render(&row, k, detector).expect("the realistic frames render");
                    let file = format!("{}_{k:03}.png", row.name);
                    f.image.save(dir.join(&file)).expect("write the PNG");
                    json!({
                        "k": k,
                        "file": file,
                        "width": f.image.width(),
                        "height": f.image.height(),
                        "fnv1a32": format!("{:08x}", fnv1a32(f.image.as_raw())),
                        "id": f.id,
                        "truth": corners_json(&f.truth),
                        "microfid": f.microfid.as_ref().map_or(Value::Null, corners_json),
                    })
                },
            )
            .collect();
        eprintln!(
            "{}: {n} frames in {:.1} s",
            row.name,
            start.elapsed().as_secs_f64()
        );
        out_rows.push(json!({
            "name": row.name,
            "side_px": row.cond.side_px,
            "tilt_max": row.cond.tilt_max,
            "seed": row.seed,
            "polarity": polarity_name(row.cond.polarity),
            "frames": frames,
        }));
    }
    let truth = json!({
        "about": "microfid realistic_frames example: bright-field microscope, blur 1.2, noise 3; \
                  corners in spec order, pixel centre (0, 0) at the top-left pixel",
        "markers_per_row": n,
        "rows": out_rows,
    });
    std::fs::write(
        dir.join("truth.json"),
        serde_json::to_string(&truth).expect("serialise"),
    )
    .expect("write truth.json");
    eprintln!("wrote {}", dir.join("truth.json").display());
}

/// Per-corner squared errors of one method over one row.
#[derive(Debug, Default, Clone)]
struct Errors {
    /// Frames where the method gave corners.
    found: usize,
    /// Squared corner errors, px² (four per frame).
    sq: Vec<f64>,
}

impl Errors {
    /// Adds the four corners of one frame.
    fn push(&mut self, c: &[Point2<f64>; 4], t: &[Point2<f64>; 4]) {
        self.sq
            .extend(c.iter().zip(t).map(|(c, t)| (c - t).norm_squared()));
    }

    /// `RMS / p99`, px.
    fn cell(&self) -> String {
        if self.sq.is_empty() {
            return "– / –".to_string();
        }
        let rms = (self.sq.iter().sum::<f64>() / self.sq.len() as f64).sqrt();
        let mut e: Vec<f64> = self.sq.iter().map(|s| s.sqrt()).collect();
        e.sort_by(f64::total_cmp);
        let p99 = e[((e.len() as f64 * 0.99).ceil() as usize).clamp(1, e.len()) - 1];
        format!("{rms:.4} / {p99:.4}")
    }
}

/// The OpenCV methods of `opencv.json`, in table order, with their column titles.
const METHODS: [(&str, &str); 3] = [
    ("quad", "OpenCV quad, unrefined"),
    ("subpix", "OpenCV cornerSubPix 5×5"),
    ("contour", "OpenCV contour lines (fitLine)"),
];

/// Re-renders the frames of `opencv.json` (or reads them from `frames_dir`, the folder this
/// example wrote), checks each against the checksum OpenCV saw and prints the per-size
/// markdown tables.
fn compare(path: &Path, frames_dir: Option<&Path>, n_max: Option<usize>) {
    let text = std::fs::read_to_string(path).expect("read opencv.json");
    let cv: Value = serde_json::from_str(&text).expect("parse opencv.json");
    // (row name, k) → the frame's entry of truth.json, when reading the frames.
    let mut truth_frames = std::collections::HashMap::new();
    if let Some(dir) = frames_dir {
        let t = std::fs::read_to_string(dir.join("truth.json")).expect("read truth.json");
        let t: Value = serde_json::from_str(&t).expect("parse truth.json");
        for row in t["rows"].as_array().into_iter().flatten() {
            let name = row["name"].as_str().unwrap_or_default().to_string();
            for fv in row["frames"].as_array().into_iter().flatten() {
                let k = fv["k"].as_u64().unwrap_or_default() as usize;
                truth_frames.insert((name.clone(), k), fv.clone());
            }
        }
    }
    let cv_rows = cv["rows"].as_array().expect("opencv.json has rows");
    let n_rows = cv_rows.len();
    let mut tables: Vec<(String, Vec<String>)> = Vec::new();
    for (ri, cv_row) in cv_rows.iter().enumerate() {
        let row = row_from_json(cv_row).expect("a row has name, side_px, tilt_max, seed, polarity");
        let frames = cv_row["frames"].as_array().expect("a row has frames");
        let frames = &frames[..n_max.unwrap_or(frames.len()).min(frames.len())];
        let results: (Errors, Vec<Errors>, usize) = frames
            .par_iter()
            .map_init(
                || Detector::new(DetectorConfig::default()).expect("default config is valid"),
                |detector, fv| {
                    let k = fv["k"].as_u64().expect("frame k") as usize;
                    let f = match (frames_dir, truth_frames.get(&(row.name.clone(), k))) {
                        (Some(dir), Some(tv)) => read(dir, tv, detector).unwrap_or_else(|| {
                            panic!("read {} frame {k} from {}", row.name, dir.display())
                        }),
                        (Some(dir), None) => panic!(
                            "{} frame {k} is not in {}/truth.json",
                            row.name,
                            dir.display()
                        ),
                        _ => render(&row, k, detector).expect("the realistic frames render"),
                    };
                    let fnv = format!("{:08x}", fnv1a32(f.image.as_raw()));
                    assert_eq!(
                        Some(fnv.as_str()),
                        fv["fnv1a32"].as_str(),
                        "{} frame {k}: the renderer no longer draws the frame OpenCV saw; \
                         regenerate the reference (testdata/opencv/realistic/README.md)",
                        row.name
                    );
                    let t = f.truth;
                    let cvc: Vec<Option<[Point2<f64>; 4]>> = METHODS
                        .iter()
                        .map(|(key, _)| corners_from_json(&fv[*key]))
                        .collect();
                    let mut mf = Errors::default();
                    let mut ocv = vec![Errors::default(); METHODS.len()];
                    if let Some(c) = &f.microfid {
                        mf.found = 1;
                        mf.push(c, &t);
                    }
                    for (e, c) in ocv.iter_mut().zip(&cvc) {
                        if let Some(c) = c {
                            e.found = 1;
                            e.push(c, &t);
                        }
                    }
                    (mf, ocv, 1)
                },
            )
            .reduce(
                || (Errors::default(), vec![Errors::default(); METHODS.len()], 0),
                |mut a, b| {
                    a.0.found += b.0.found;
                    a.0.sq.extend(b.0.sq);
                    for (x, y) in a.1.iter_mut().zip(b.1) {
                        x.found += y.found;
                        x.sq.extend(y.sq);
                    }
                    a.2 += b.2;
                    a
                },
            );
        let (mf, ocv, markers) = results;
        let pct = |found: usize| format!("{:.1} %", 100.0 * found as f64 / markers.max(1) as f64);
        let mut cells = vec![
            format!("{} px", row.cond.side_px),
            polarity_name(row.cond.polarity).to_string(),
            markers.to_string(),
            pct(mf.found),
            mf.cell(),
        ];
        for e in &ocv {
            cells.push(pct(e.found));
            cells.push(e.cell());
        }
        let title = if row.cond.tilt_max > 0.0 {
            format!("tilt 0–{}°", row.cond.tilt_max)
        } else {
            "face-on".to_string()
        };
        let line = format!("| {} |", cells.join(" | "));
        match tables.iter_mut().find(|(t, _)| *t == title) {
            Some((_, lines)) => lines.push(line),
            None => tables.push((title, vec![line])),
        }
        eprintln!("row {}/{n_rows} {} done", ri + 1, row.name);
    }
    let opencv = cv["opencv_version"].as_str().unwrap_or("?");
    for (title, lines) in tables {
        println!(
            "\n### Realistic frames, {title}: bright-field microscope, blur σ 1.2, noise σ 3 (OpenCV {opencv})\n"
        );
        let mut head =
            "| size | border | markers | microfid found | microfid RMS / p99 (px)".to_string();
        let mut rule = "|---|---|---|---|---".to_string();
        for (_, name) in METHODS {
            head.push_str(&format!(" | {name}: found | RMS / p99 (px)"));
            rule.push_str("|---|---");
        }
        println!("{head} |\n{rule}|");
        for l in lines {
            println!("{l}");
        }
    }
}

/// `realistic_frames OUT_DIR [--markers N]` renders; `--compare FILE [--frames DIR] [--markers N]` compares.
fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Some(i) = args.iter().position(|a| a == "--compare") {
        let path = PathBuf::from(args.get(i + 1).expect("--compare DIR/opencv.json"));
        let n = args
            .iter()
            .any(|a| a == "--markers")
            .then(|| markers_arg(&args));
        let frames = args
            .iter()
            .position(|a| a == "--frames")
            .and_then(|i| args.get(i + 1))
            .map(PathBuf::from);
        compare(&path, frames.as_deref(), n);
        return;
    }
    let n = markers_arg(&args);
    let dir = args
        .iter()
        .enumerate()
        .find(|(i, a)| !a.starts_with("--") && (*i == 0 || args[i - 1] != "--markers"))
        .map(|(_, a)| PathBuf::from(a))
        .expect("usage: realistic_frames OUT_DIR [--markers N] | --compare DIR/opencv.json");
    write_frames(&dir, n);
}
