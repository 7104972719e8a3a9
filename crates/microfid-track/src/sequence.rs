//! Where frames come from and when they were taken: file lists, watched folders, timestamps.
//!
//! # Timestamps
//!
//! Every frame gets a time in seconds, chosen in this order of precedence:
//!
//! 1. a **sidecar** file ([`Timestamps::from_sidecar`]) that names the frame (by file name or
//!    by index) — the camera's own clock, the most trustworthy;
//! 2. a **frame rate** (`--fps`): frame `i` is at `i / fps`;
//! 3. the file's **modification time**, relative to the first frame's;
//! 4. for piped frames, the **arrival time** relative to the first frame's.
//!
//! A frame the chosen source cannot time (e.g. missing from the sidecar) has no time
//! (`None`); it is still processed.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

use image::GrayImage;
use microfid_threshold::{FrameError, FrameLoader};

use crate::error::{Result, TrackError};

/// One frame to process from disk: its name for reports, its path and (optional) time.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameInput {
    /// The name printed in reports (the path as the user gave it).
    pub name: String,
    /// Where to read the frame.
    pub path: PathBuf,
    /// The frame's time in seconds, if known.
    pub time: Option<f64>,
}

impl FrameInput {
    /// A frame named after its path, without a time.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        let path = path.into();
        Self {
            name: path.display().to_string(),
            path,
            time: None,
        }
    }
}

/// Reads and decodes one image file to 8-bit gray by the frame rule of
/// [`microfid_threshold::frame`] (colour to luma, 16-bit by its effective bit depth).
///
/// Each call maps a 16-bit frame by its own depth; a sequence should use one
/// [`FrameLoader`] through [`load_gray_with`] so that every frame keeps the first one's.
pub fn load_gray(path: &Path) -> Result<GrayImage> {
    load_gray_with(&mut FrameLoader::new(), path)
}

/// [`load_gray`] with a loader kept over a sequence (one 16-bit mapping for all frames).
pub fn load_gray_with(loader: &mut FrameLoader, path: &Path) -> Result<GrayImage> {
    loader.load(path).map_err(frame_error)
}

/// Decodes an encoded frame (PNG, PGM, JPEG, TIFF) to 8-bit gray; `name` is for the error.
pub fn decode_gray(bytes: &[u8], name: &str) -> Result<GrayImage> {
    decode_gray_with(&mut FrameLoader::new(), bytes, name)
}

/// [`decode_gray`] with a loader kept over a stream (one 16-bit mapping for all frames).
pub fn decode_gray_with(loader: &mut FrameLoader, bytes: &[u8], name: &str) -> Result<GrayImage> {
    loader.decode(bytes, name).map_err(frame_error)
}

/// The frame loader's errors as this crate's.
pub(crate) fn frame_error(e: FrameError) -> TrackError {
    match e {
        FrameError::Io { path, source } => TrackError::Io { path, source },
        FrameError::Decode { name, message } => TrackError::Decode { name, message },
        FrameError::Convert { name, source } => TrackError::Decode {
            name,
            message: source.to_string(),
        },
        FrameError::InvalidBitDepth(bits) => TrackError::InvalidParameter {
            name: "bit_depth",
            message: format!("{bits} is not in 1..=16"),
        },
        other => TrackError::Decode {
            name: String::new(),
            message: other.to_string(),
        },
    }
}

/// Frame times from a sidecar file, keyed by file name and/or frame index.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timestamps {
    by_name: HashMap<String, f64>,
    by_index: HashMap<usize, f64>,
}

impl Timestamps {
    /// Reads a sidecar: `.json` or anything else as CSV.
    ///
    /// - CSV: one `frame,time` pair per line (seconds); `frame` is a file name (matched on the
    ///   file name without directories) or a 0-based index. A first line whose time is not a
    ///   number is taken as a header; `#` starts a comment line.
    /// - JSON: an object `{"f0001.png": 0.0, …}`, an array of numbers (times by index), or an
    ///   array of objects `{"frame": "f0001.png" | 0, "time": 0.0}`.
    pub fn from_sidecar(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| TrackError::Io {
            path: path.to_owned(),
            source,
        })?;
        let bad = |message: String| TrackError::Sidecar {
            path: path.to_owned(),
            message,
        };
        let is_json = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"));
        if is_json {
            Self::parse_json(&text).map_err(bad)
        } else {
            Self::parse_csv(&text).map_err(bad)
        }
    }

    /// Parses the CSV form (see [`Timestamps::from_sidecar`]).
    pub fn parse_csv(text: &str) -> std::result::Result<Self, String> {
        let mut out = Self::default();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut fields = line.split([',', ';', '\t']).map(str::trim);
            let (Some(frame), Some(time)) = (fields.next(), fields.next()) else {
                return Err(format!("line {}: expected `frame,time`", n + 1));
            };
            let Ok(t) = time.parse::<f64>() else {
                if out.is_empty() && n == 0 {
                    continue; // header
                }
                return Err(format!("line {}: `{time}` is not a time in seconds", n + 1));
            };
            out.insert(frame, t);
        }
        Ok(out)
    }

    /// Parses the JSON form (see [`Timestamps::from_sidecar`]).
    pub fn parse_json(text: &str) -> std::result::Result<Self, String> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
        let mut out = Self::default();
        match value {
            serde_json::Value::Object(map) => {
                for (k, v) in map {
                    let t = v
                        .as_f64()
                        .ok_or_else(|| format!("time of `{k}` is not a number"))?;
                    out.insert(&k, t);
                }
            }
            serde_json::Value::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    if let Some(t) = item.as_f64() {
                        out.by_index.insert(i, t);
                        continue;
                    }
                    let t = item
                        .get("time")
                        .and_then(serde_json::Value::as_f64)
                        .ok_or_else(|| format!("entry {i} has no numeric `time`"))?;
                    match item.get("frame") {
                        Some(serde_json::Value::String(s)) => out.insert(s, t),
                        Some(v) if v.as_u64().is_some() => {
                            let k = v.as_u64().and_then(|k| usize::try_from(k).ok());
                            out.by_index.insert(k.unwrap_or(i), t);
                        }
                        _ => return Err(format!("entry {i} has no `frame`")),
                    }
                }
            }
            _ => return Err("expected an object or an array".into()),
        }
        Ok(out)
    }

    fn insert(&mut self, frame: &str, t: f64) {
        match frame.parse::<usize>() {
            Ok(i) => {
                self.by_index.insert(i, t);
            }
            Err(_) => {
                self.by_name.insert(file_name(frame), t);
            }
        }
    }

    /// True when no frame has a time.
    pub fn is_empty(&self) -> bool {
        self.by_name.is_empty() && self.by_index.is_empty()
    }

    /// The time of frame `index` named `name` (file name preferred over index).
    pub fn lookup(&self, index: usize, name: &str) -> Option<f64> {
        self.by_name
            .get(&file_name(name))
            .or_else(|| self.by_index.get(&index))
            .copied()
    }
}

fn file_name(s: &str) -> String {
    Path::new(s)
        .file_name()
        .map_or_else(|| s.to_owned(), |n| n.to_string_lossy().into_owned())
}

/// How to give frames their times (see the module documentation for the precedence).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TimeBase {
    /// Times from a sidecar, highest precedence.
    pub sidecar: Option<Timestamps>,
    /// Frames per second, used when there is no sidecar.
    pub fps: Option<f64>,
    /// Use file modification times when neither of the above is given.
    pub use_mtime: bool,
}

impl TimeBase {
    /// Validates the frame rate.
    pub fn validate(&self) -> Result<()> {
        match self.fps {
            Some(f) if !(f.is_finite() && f > 0.0) => Err(TrackError::InvalidParameter {
                name: "fps",
                message: format!("{f} is not a positive frame rate"),
            }),
            _ => Ok(()),
        }
    }

    /// Assigns times to the frames of a recorded sequence (in place), by precedence.
    pub fn assign(&self, frames: &mut [FrameInput]) {
        if let Some(sidecar) = &self.sidecar {
            for (i, f) in frames.iter_mut().enumerate() {
                f.time = sidecar.lookup(i, &f.name);
            }
        } else if let Some(fps) = self.fps {
            for (i, f) in frames.iter_mut().enumerate() {
                f.time = Some(i as f64 / fps);
            }
        } else if self.use_mtime {
            let times: Vec<Option<SystemTime>> = frames
                .iter()
                .map(|f| std::fs::metadata(&f.path).and_then(|m| m.modified()).ok())
                .collect();
            let t0 = times.iter().flatten().min().copied();
            for (f, t) in frames.iter_mut().zip(times) {
                f.time = t.zip(t0).map(|(t, t0)| seconds_between(t0, t));
            }
        }
    }

    /// The time of a live frame: sidecar, fps, then `arrival − first_arrival`.
    pub fn live_time(&self, index: usize, name: &str, arrival: Instant, first: Instant) -> f64 {
        if let Some(t) = self.sidecar.as_ref().and_then(|s| s.lookup(index, name)) {
            return t;
        }
        if let Some(fps) = self.fps {
            return index as f64 / fps;
        }
        arrival.saturating_duration_since(first).as_secs_f64()
    }
}

fn seconds_between(t0: SystemTime, t: SystemTime) -> f64 {
    match t.duration_since(t0) {
        Ok(d) => d.as_secs_f64(),
        Err(e) => -e.duration().as_secs_f64(),
    }
}

/// The file extensions a watched folder picks up (case-insensitive).
pub const FRAME_EXTENSIONS: [&str; 7] = ["png", "pgm", "pnm", "tif", "tiff", "jpg", "jpeg"];

/// A folder watched for new frames, by polling.
///
/// Each poll lists the folder; a file with a frame extension that was not seen before and
/// whose size did not change since the previous poll (so a writer has finished it) is a new
/// frame. New frames are returned in file-name order. Files present when watching starts are
/// skipped unless `include_existing` is set.
#[derive(Debug)]
pub struct WatchDir {
    dir: PathBuf,
    seen: BTreeSet<PathBuf>,
    pending: HashMap<PathBuf, u64>,
    /// Time between polls.
    pub poll_interval: Duration,
    /// Stop when no new frame arrived for this long (`None`: watch until interrupted).
    pub idle_timeout: Option<Duration>,
    last_new: Instant,
}

impl WatchDir {
    /// Starts watching `dir`.
    pub fn new(dir: impl Into<PathBuf>, include_existing: bool) -> Result<Self> {
        let dir = dir.into();
        let mut w = Self {
            seen: BTreeSet::new(),
            pending: HashMap::new(),
            poll_interval: Duration::from_millis(20),
            idle_timeout: Some(Duration::from_secs(10)),
            last_new: Instant::now(),
            dir,
        };
        if !include_existing {
            w.seen = w.list()?.into_iter().map(|(p, _)| p).collect();
        }
        Ok(w)
    }

    fn list(&self) -> Result<Vec<(PathBuf, u64)>> {
        let rd = std::fs::read_dir(&self.dir).map_err(|source| TrackError::Io {
            path: self.dir.clone(),
            source,
        })?;
        let mut out = Vec::new();
        for entry in rd.flatten() {
            let path = entry.path();
            let is_frame = path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| FRAME_EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)));
            if !is_frame {
                continue;
            }
            if let Ok(meta) = entry.metadata()
                && meta.is_file()
            {
                out.push((path, meta.len()));
            }
        }
        out.sort();
        Ok(out)
    }

    /// Polls once: the new, complete frames in name order (maybe none).
    pub fn poll(&mut self) -> Result<Vec<PathBuf>> {
        let mut ready = Vec::new();
        for (path, size) in self.list()? {
            if self.seen.contains(&path) {
                continue;
            }
            match self.pending.get(&path) {
                Some(&prev) if prev == size && size > 0 => {
                    self.pending.remove(&path);
                    self.seen.insert(path.clone());
                    ready.push(path);
                }
                _ => {
                    self.pending.insert(path, size);
                }
            }
        }
        if !ready.is_empty() || !self.pending.is_empty() {
            self.last_new = Instant::now();
        }
        Ok(ready)
    }

    /// Blocks until new frames arrive (returns them) or the idle timeout passes (returns an
    /// empty list), polling every `poll_interval`. `stop` is checked between polls, so a
    /// Ctrl-C handler can end the watch.
    pub fn wait(&mut self, stop: &dyn Fn() -> bool) -> Result<Vec<PathBuf>> {
        loop {
            let ready = self.poll()?;
            if !ready.is_empty() {
                return Ok(ready);
            }
            if stop()
                || self
                    .idle_timeout
                    .is_some_and(|t| self.last_new.elapsed() >= t)
            {
                return Ok(Vec::new());
            }
            std::thread::sleep(self.poll_interval);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_and_json_sidecars() {
        let t =
            Timestamps::parse_csv("frame,time\n# c\nf0.png,0.5\ndir/f1.png, 1.25\n7,3\n").unwrap();
        assert_eq!(t.lookup(0, "other/f0.png"), Some(0.5));
        assert_eq!(t.lookup(1, "f1.png"), Some(1.25));
        assert_eq!(t.lookup(7, "x.png"), Some(3.0));
        assert_eq!(t.lookup(2, "f2.png"), None);
        assert!(Timestamps::parse_csv("a,b\nc,d\n").is_err());
        let j = Timestamps::parse_json(r#"{"a.png": 1.5}"#).unwrap();
        assert_eq!(j.lookup(9, "a.png"), Some(1.5));
        let j = Timestamps::parse_json("[0.0, 0.1, 0.2]").unwrap();
        assert_eq!(j.lookup(2, "z"), Some(0.2));
        let j =
            Timestamps::parse_json(r#"[{"frame": "b.png", "time": 2}, {"frame": 4, "time": 3}]"#)
                .unwrap();
        assert_eq!(j.lookup(0, "b.png"), Some(2.0));
        assert_eq!(j.lookup(4, "q"), Some(3.0));
        assert!(Timestamps::parse_json(r#"{"a": "x"}"#).is_err());
    }

    #[test]
    fn precedence_sidecar_then_fps() {
        let mut frames = vec![FrameInput::new("a.png"), FrameInput::new("b.png")];
        let tb = TimeBase {
            sidecar: Some(Timestamps::parse_csv("b.png,9\n").unwrap()),
            fps: Some(10.0),
            use_mtime: true,
        };
        tb.assign(&mut frames);
        assert_eq!(frames[0].time, None);
        assert_eq!(frames[1].time, Some(9.0));
        let tb = TimeBase {
            sidecar: None,
            fps: Some(4.0),
            use_mtime: true,
        };
        tb.assign(&mut frames);
        assert_eq!(frames[1].time, Some(0.25));
        assert!(
            TimeBase {
                fps: Some(0.0),
                ..TimeBase::default()
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn watch_dir_picks_up_complete_new_files_only() {
        let dir = std::env::temp_dir().join(format!("microfid-track-watch-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("old.png"), b"x").unwrap();
        let mut w = WatchDir::new(&dir, false).unwrap();
        w.poll_interval = Duration::from_millis(1);
        w.idle_timeout = Some(Duration::from_millis(50));
        std::fs::write(dir.join("f1.png"), b"abc").unwrap();
        std::fs::write(dir.join("notes.txt"), b"abc").unwrap();
        // First poll sees the file; the second (same size) releases it.
        assert!(w.poll().unwrap().is_empty());
        assert_eq!(w.poll().unwrap(), vec![dir.join("f1.png")]);
        assert!(
            w.wait(&|| false).unwrap().is_empty(),
            "idle timeout ends the watch"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
