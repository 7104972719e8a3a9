//! Pictures of microfid's results, for a person who would rather look than read.
//!
//! - [`mod@overlay`]: each detected marker's outline, ID and in-plane axes drawn on its frame, and
//!   with a calibrated camera its 3-D pose axes (X green, Y red, Z blue, as in the paper's
//!   Fig. 2);
//! - [`plot`]: PNG line plots (displacement against time, jitter against the number of
//!   averaged markers, Allan deviations);
//! - [`calib_report`]: residual arrows on every calibration view and a coverage map of all
//!   corners, with `report.json`.
//!
//! Pixel coordinates follow OpenCV's convention (centre of the top-left pixel at (0, 0)).
//! Every writer returns a [`VizError`] naming the file; nothing is printed.

pub mod calib_report;
pub mod overlay;
pub mod plot;

use std::path::{Path, PathBuf};

use image::RgbImage;

pub use calib_report::write_report;
pub use overlay::{draw_axes, draw_detection, overlay};
pub use plot::{displacement_plot, font_available, line_plot, stability_plots};

/// Why a picture could not be written.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// A file or folder could not be created or written.
    #[error("cannot write {}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A picture could not be encoded or saved.
    #[error("cannot write {}", path.display())]
    Image {
        /// The picture's file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: image::ImageError,
    },
    /// The plotting library failed (its errors carry only text).
    #[error("plot {}: {message}", path.display())]
    Plot {
        /// The plot's file.
        path: PathBuf,
        /// The plotting library's message.
        message: String,
    },
    /// No finite point (positive, on log axes) to plot.
    #[error("nothing to plot in {}", .0.display())]
    Empty(PathBuf),
    /// A JSON index could not be serialised.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// Result of this crate's writers.
pub type Result<T> = std::result::Result<T, VizError>;

/// The I/O error of `path`.
fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> VizError + '_ {
    move |source| VizError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Saves `img` as PNG (format from the extension) at `path`, creating its folder.
pub fn save_rgb(img: &RgbImage, path: &Path) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io_error(parent))?;
    }
    img.save(path).map_err(|source| VizError::Image {
        path: path.to_owned(),
        source,
    })
}
