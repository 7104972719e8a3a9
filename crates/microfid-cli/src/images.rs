//! Reading frames from disk, expanding the globs a shell left quoted, and showing progress:
//! shared by every command that takes images.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use image::GrayImage;
use indicatif::{ProgressBar, ProgressStyle};
use microfid_threshold::FrameLoader;

/// Reads an image file (any format the `image` crate reads here: PNG, JPEG, TIFF, PNM) and
/// converts it to 8-bit gray by the one frame rule of [`microfid_threshold::frame`]: colour to
/// luma, 16-bit frames by a fixed scale from their bit depth (given, or found in the first
/// 16-bit frame `loader` reads and then kept for every later frame of the command). The frame
/// limits of `microfid_io::sequence` apply (file size, pixels; a truncated JPEG is an
/// error); see `docs/reliability.md`.
pub fn load_gray(loader: &mut FrameLoader, path: &Path) -> anyhow::Result<GrayImage> {
    let bytes = microfid_io::sequence::read_frame_file(path)?;
    let img = microfid_io::sequence::decode_image(&bytes, &path.display().to_string())?;
    loader
        .convert(&img)
        .with_context(|| format!("cannot convert {} to gray", path.display()))
}

/// A progress bar on stderr, shown only when stderr is a terminal and there is enough work
/// (more than a few items) for it to help; hidden otherwise.
pub fn progress_bar(len: u64, what: &str) -> ProgressBar {
    if len < 4 || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    let style = ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({eta} left)")
        .map(|s| s.progress_chars("=> "))
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_message(what.to_string());
    bar
}

/// Expands the frame arguments the same way in every command: an argument naming an existing
/// file is kept, anything else with glob characters (`*`, `?`, `[`) is expanded (sorted; an
/// error when nothing matches), so a quoted `'frames/*.png'` works where a shell did not
/// expand it; `-` is kept as is.
pub fn expand_frames(args: &[String]) -> anyhow::Result<Vec<String>> {
    let mut out = Vec::new();
    for a in args {
        if a == "-" || Path::new(a).exists() || !a.contains(['*', '?', '[']) {
            out.push(a.clone());
            continue;
        }
        let mut matched: Vec<String> = glob::glob(a)
            .with_context(|| format!("bad glob pattern `{a}`"))?
            .filter_map(Result::ok)
            .map(|p| p.display().to_string())
            .collect();
        if matched.is_empty() {
            bail!("no frame matches `{a}`");
        }
        matched.sort();
        out.extend(matched);
    }
    Ok(out)
}

/// [`expand_frames`] for image paths.
pub fn expand_paths(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    Ok(expand_frames(&names)?
        .into_iter()
        .map(PathBuf::from)
        .collect())
}

/// Warns on stderr when plots will be drawn without text (no TrueType font found).
pub fn warn_without_font() {
    if !microfid_viz::font_available() {
        eprintln!("microfid: warning: no font found (set MICROFID_FONT): plot drawn without text");
    }
}
