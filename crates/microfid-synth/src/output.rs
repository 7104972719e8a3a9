//! Rendered frames on disk: `PREFIX0000.png`, … with `truth.jsonl` (one [`GroundTruth`] per
//! line), optionally each frame's scene (`PREFIX0000.scene.json`); or one frame `FILE.png`
//! with its truth in `FILE.json`. Every write is checked (a full disk is an error).

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::{GroundTruth, Rendered, Scene, SynthError};

/// Why frames could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WriteError {
    /// The frame could not be rendered.
    #[error("rendering {name}")]
    Render {
        /// The frame's file stem.
        name: String,
        /// The renderer's error.
        #[source]
        source: SynthError,
    },
    /// A file or folder could not be created or written.
    #[error("cannot write {}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A frame could not be encoded as PNG.
    #[error("cannot encode {}", path.display())]
    Encode {
        /// The frame's file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: image::ImageError,
    },
    /// A file-name prefix with a path separator, `..` or NUL, or empty.
    #[error("prefix `{0}`: a file-name prefix without path separators or `..`")]
    Prefix(String),
    /// Truth or scene could not be serialised.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
    move |source| WriteError::Io {
        path: path.to_owned(),
        source,
    }
}

/// How frames are written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameFormat {
    /// 16-bit PNGs (grey level × 257) instead of 8-bit.
    pub sixteen_bit: bool,
    /// Also write each frame's scene description beside it (`STEM.scene.json`).
    pub write_scene: bool,
}

/// Encodes a frame as PNG in memory and writes it with one checked write (the image crate's
/// `save` loses the error of its final buffered write).
pub fn write_png(frame: &Rendered, path: &Path, sixteen_bit: bool) -> Result<(), WriteError> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    let result = if sixteen_bit {
        frame
            .image
            .to_gray16()
            .write_to(&mut bytes, image::ImageFormat::Png)
    } else {
        frame
            .image
            .to_gray8()
            .write_to(&mut bytes, image::ImageFormat::Png)
    };
    result.map_err(|source| WriteError::Encode {
        path: path.to_owned(),
        source,
    })?;
    fs::write(path, bytes.into_inner()).map_err(io_error(path))
}

/// Writes `text` and a final newline to `path`.
fn write_text(path: &Path, text: &str) -> Result<(), WriteError> {
    fs::write(path, format!("{text}\n")).map_err(io_error(path))
}

/// Renders `scene` into `out` (PNG) with its truth in `out` with extension `.json` (and the
/// scene in `.scene.json`); returns the truth, its `image` set to `out`'s file name.
pub fn write_single(
    scene: &Scene,
    out: &Path,
    format: &FrameFormat,
) -> Result<GroundTruth, WriteError> {
    let frame = scene.render().map_err(|source| WriteError::Render {
        name: out.display().to_string(),
        source,
    })?;
    write_png(&frame, out, format.sixteen_bit)?;
    let mut truth = frame.truth;
    truth.image = out.file_name().map(|n| n.to_string_lossy().into_owned());
    write_text(
        &out.with_extension("json"),
        &serde_json::to_string_pretty(&truth)?,
    )?;
    if format.write_scene {
        write_text(
            &out.with_extension("scene.json"),
            &serde_json::to_string_pretty(scene)?,
        )?;
    }
    Ok(truth)
}

/// Whether `prefix` can start a frame's file name: not empty, no path separator, no `..`,
/// no NUL (so that every frame stays inside its folder).
pub fn valid_prefix(prefix: &str) -> bool {
    !(prefix.is_empty()
        || prefix.contains(['/', '\\'])
        || prefix.contains("..")
        || prefix.contains('\0'))
}

/// A folder being filled with frames `PREFIX0000.png`, … and `truth.jsonl`.
#[derive(Debug)]
pub struct FrameWriter {
    dir: PathBuf,
    prefix: String,
    format: FrameFormat,
    truth_path: PathBuf,
    truth: std::io::BufWriter<fs::File>,
}

impl FrameWriter {
    /// Creates `dir` (if needed) and `dir/truth.jsonl`; frames will be named `PREFIXnnnn`.
    pub fn create(dir: &Path, prefix: &str, format: FrameFormat) -> Result<Self, WriteError> {
        if !valid_prefix(prefix) {
            return Err(WriteError::Prefix(prefix.to_owned()));
        }
        fs::create_dir_all(dir).map_err(io_error(dir))?;
        let truth_path = dir.join("truth.jsonl");
        let file = fs::File::create(&truth_path).map_err(io_error(&truth_path))?;
        Ok(Self {
            dir: dir.to_owned(),
            prefix: prefix.to_owned(),
            format,
            truth_path,
            truth: std::io::BufWriter::new(file),
        })
    }

    /// The truth file, `DIR/truth.jsonl`.
    pub fn truth_path(&self) -> &Path {
        &self.truth_path
    }

    /// Renders `scene` as frame `index` (`PREFIX{index:04}.png`), appends its truth to
    /// `truth.jsonl` and returns that line (without its newline).
    pub fn write(&mut self, scene: &Scene, index: usize) -> Result<String, WriteError> {
        let stem = format!("{}{index:04}", self.prefix);
        let frame = scene.render().map_err(|source| WriteError::Render {
            name: stem.clone(),
            source,
        })?;
        let name = format!("{stem}.png");
        write_png(&frame, &self.dir.join(&name), self.format.sixteen_bit)?;
        let mut truth = frame.truth;
        truth.image = Some(name);
        let line = serde_json::to_string(&truth)?;
        writeln!(self.truth, "{line}").map_err(io_error(&self.truth_path))?;
        if self.format.write_scene {
            let p = self.dir.join(format!("{stem}.scene.json"));
            write_text(&p, &serde_json::to_string_pretty(scene)?)?;
        }
        Ok(line)
    }

    /// Flushes `truth.jsonl`; returns its path.
    pub fn finish(mut self) -> Result<PathBuf, WriteError> {
        self.truth.flush().map_err(io_error(&self.truth_path))?;
        Ok(self.truth_path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::{Microscope, SingleMarker};

    fn scene() -> Scene {
        SingleMarker {
            side_px: 20.0,
            microscope: Microscope::flat(),
            ..SingleMarker::default()
        }
        .scene()
        .expect("a valid scene")
    }

    #[test]
    fn frames_and_their_truth_are_written() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let format = FrameFormat {
            sixteen_bit: true,
            write_scene: true,
        };
        let mut w = FrameWriter::create(dir.path(), "f", format).expect("created");
        let scene = scene();
        let lines = [w.write(&scene, 0), w.write(&scene, 1)].map(|l| l.expect("written"));
        let truth = w.finish().expect("flushed");
        let text = fs::read_to_string(truth).expect("truth.jsonl");
        assert_eq!(text, format!("{}\n{}\n", lines[0], lines[1]));
        let png = image::open(dir.path().join("f0001.png")).expect("a PNG");
        assert_eq!(png.color(), image::ColorType::L16);
        assert!(dir.path().join("f0000.scene.json").is_file());
        let t: GroundTruth = serde_json::from_str(&lines[1]).expect("a GroundTruth");
        assert_eq!(t.image.as_deref(), Some("f0001.png"));
    }

    #[test]
    fn bad_prefixes_and_folders_are_errors() {
        let format = FrameFormat {
            sixteen_bit: false,
            write_scene: false,
        };
        let dir = tempfile::tempdir().expect("a temporary folder");
        for p in ["", "a/b", "..x", "a\\b"] {
            let r = FrameWriter::create(dir.path(), p, format.clone());
            assert!(matches!(r, Err(WriteError::Prefix(_))), "{p}");
        }
        let file = dir.path().join("file");
        fs::write(&file, "x").expect("a file");
        let r = FrameWriter::create(&file.join("sub"), "f", format.clone());
        assert!(matches!(r, Err(WriteError::Io { .. })));
        let out = dir.path().join("one.png");
        let truth = write_single(&scene(), &out, &format).expect("written");
        assert_eq!(truth.image.as_deref(), Some("one.png"));
        assert!(out.with_extension("json").is_file());
    }
}
