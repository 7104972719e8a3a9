//! From images to a calibration: the board target searched in every view, and the
//! bookkeeping of which views were used and why the others were not.
//!
//! [`ViewSet`] takes the images one at a time (so a caller can show progress and free each
//! image), refuses a view of another size (one camera, one sensor: another size is another
//! camera, binning or crop, never silently dropped), skips an image given twice (the same
//! pixels would count one view twice and shrink the uncertainties without new information),
//! and keeps every view in the calibration file's list, with the reason when unused.

use std::collections::HashMap;

use image::GrayImage;
use microfid_artwork::Layout;
use microfid_detect::{Detector, DetectorConfig};
use serde::Serialize;

use crate::error::CalibError;
use crate::file::{Calibration, ViewReport};
use crate::markers::{MarkerObservation, marker_board_view};
use crate::solver::{CalibrationOptions, CalibrationResult, ViewPoints, calibrate};
use crate::{ChessboardConfig, ChessboardSpec, find_chessboard};

/// A calibration target and how to find it in an image.
#[derive(Debug)]
pub enum BoardTarget {
    /// A chessboard: its inner corners, refined with cornerSubPix.
    Chessboard {
        /// Inner corners and square side.
        spec: ChessboardSpec,
        /// Search and refinement settings.
        config: ChessboardConfig,
        /// The unit of the square side (`mm`, …), recorded in the calibration.
        unit: String,
    },
    /// A marker sheet written by `microfid marker` (its `LAYOUT.json`), found by the marker
    /// detector: every marker of the sheet seen gives four correspondences.
    Markers {
        /// The sheet.
        layout: Box<Layout>,
        /// The detector that finds its markers.
        detector: Box<Detector>,
    },
}

impl BoardTarget {
    /// A marker sheet, searched with the default detector.
    pub fn markers(layout: Layout) -> Result<Self, CalibError> {
        let detector = Detector::new(DetectorConfig::default())
            .map_err(|e| CalibError::InvalidParameter(format!("detector: {e}")))?;
        Ok(Self::Markers {
            layout: Box::new(layout),
            detector: Box::new(detector),
        })
    }

    /// The unit of the board's lengths (the calibration's unit of translation).
    pub fn unit(&self) -> String {
        match self {
            Self::Chessboard { unit, .. } => unit.clone(),
            Self::Markers { layout, .. } => layout.unit.symbol().to_owned(),
        }
    }

    /// The board's correspondences in one image, or why it was not found (in words).
    pub fn find(&mut self, img: &GrayImage) -> Result<ViewPoints, String> {
        match self {
            Self::Chessboard { spec, config, .. } => find_chessboard(img, spec, config)
                .map(|corners| ViewPoints {
                    object: spec.object_points(),
                    image: corners,
                })
                .map_err(|e| format!("board not found ({e})")),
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
                    Err(format!(
                        "board not found ({} markers of the sheet detected)",
                        view.ids.len()
                    ))
                } else {
                    Ok(view.points)
                }
            }
        }
    }
}

/// What one view gave.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewOutcome {
    /// The board's correspondences.
    Used(ViewPoints),
    /// Not used, and why.
    Unused(String),
}

/// The views of one calibration, in the order given.
#[derive(Debug)]
pub struct ViewSet {
    target: BoardTarget,
    size: Option<(u32, u32)>,
    seen: HashMap<(u32, u32, u64), String>,
    views: Vec<(String, ViewOutcome)>,
}

/// A calibration with the views it came from.
#[derive(Debug, Clone)]
pub struct ViewSetCalibration {
    /// The calibration file's contents; its `views` list every view given, used or not.
    pub calibration: Calibration,
    /// The solver's full result (residuals per used view, iterations, warnings).
    pub result: CalibrationResult,
    /// Indices (into the views given) of the used views, in the order of `result`'s views.
    pub used: Vec<usize>,
}

impl ViewSet {
    /// No views yet.
    pub fn new(target: BoardTarget) -> Self {
        Self {
            target,
            size: None,
            seen: HashMap::new(),
            views: Vec::new(),
        }
    }

    /// Searches `img` (named `name`) for the board and records the outcome.
    ///
    /// # Errors
    /// [`CalibError::MismatchedImageSize`] when `img` is not the size of the first view.
    pub fn add(
        &mut self,
        name: impl Into<String>,
        img: &GrayImage,
    ) -> Result<&ViewOutcome, CalibError> {
        let name = name.into();
        let dims = img.dimensions();
        if let Some(expected) = self.size.filter(|s| *s != dims) {
            return Err(CalibError::MismatchedImageSize {
                index: self.views.len(),
                expected,
                got: dims,
            });
        }
        self.size = Some(dims);
        let key = (dims.0, dims.1, fnv1a(img.as_raw()));
        let outcome = match self.seen.get(&key) {
            Some(first) => ViewOutcome::Unused(format!("the same image as {first}")),
            None => {
                self.seen.insert(key, name.clone());
                match self.target.find(img) {
                    Ok(points) => ViewOutcome::Used(points),
                    Err(reason) => ViewOutcome::Unused(reason),
                }
            }
        };
        self.views.push((name, outcome));
        Ok(&self.views[self.views.len() - 1].1)
    }

    /// Records a view that could not be read.
    pub fn add_unreadable(&mut self, name: impl Into<String>, reason: &str) {
        let outcome = ViewOutcome::Unused(format!("cannot read image: {reason}"));
        self.views.push((name.into(), outcome));
    }

    /// The views' image size, once one image was read.
    pub fn image_size(&self) -> Option<(u32, u32)> {
        self.size
    }

    /// Every view given: its name and outcome.
    pub fn views(&self) -> &[(String, ViewOutcome)] {
        &self.views
    }

    /// How many views gave the board's correspondences.
    pub fn used_count(&self) -> usize {
        self.views
            .iter()
            .filter(|(_, o)| matches!(o, ViewOutcome::Used(_)))
            .count()
    }

    /// The board's correspondences of the used views, in order.
    pub fn used_points(&self) -> Vec<ViewPoints> {
        self.views
            .iter()
            .filter_map(|(_, o)| match o {
                ViewOutcome::Used(p) => Some(p.clone()),
                ViewOutcome::Unused(_) => None,
            })
            .collect()
    }

    /// Calibrates the camera from the used views.
    ///
    /// # Errors
    /// No readable view ([`CalibError::TooFewViews`]), the solver's errors, and a solution
    /// that is not a usable camera ([`Calibration::validate`]).
    pub fn calibrate(
        &self,
        options: &CalibrationOptions,
    ) -> Result<ViewSetCalibration, CalibError> {
        let size = self.size.ok_or(CalibError::TooFewViews {
            usable: 0,
            required: 3,
        })?;
        let used: Vec<usize> = (0..self.views.len())
            .filter(|&i| matches!(self.views[i].1, ViewOutcome::Used(_)))
            .collect();
        let result = calibrate(&self.used_points(), size, options)?;
        let names: Vec<String> = used.iter().map(|&i| self.views[i].0.clone()).collect();
        let mut calibration = Calibration::from_result(&result, &names, options.flags);
        calibration.unit = Some(self.target.unit());
        calibration.validate()?;
        let mut reports = std::mem::take(&mut calibration.views).into_iter();
        calibration.views = self
            .views
            .iter()
            .map(|(name, o)| match o {
                ViewOutcome::Used(_) => reports
                    .next()
                    .unwrap_or_else(|| ViewReport::unused(name.clone(), "internal")),
                ViewOutcome::Unused(reason) => ViewReport::unused(name.clone(), reason.clone()),
            })
            .collect();
        Ok(ViewSetCalibration {
            calibration,
            result,
            used,
        })
    }
}

impl ViewSetCalibration {
    /// What `microfid calibrate --json` prints.
    pub fn record(&self) -> CalibrationRecord<'_> {
        let k = self.result.initial_camera.camera_matrix();
        CalibrationRecord {
            calibration: &self.calibration,
            initial_camera_matrix: [
                [k[(0, 0)], k[(0, 1)], k[(0, 2)]],
                [k[(1, 0)], k[(1, 1)], k[(1, 2)]],
                [k[(2, 0)], k[(2, 1)], k[(2, 2)]],
            ],
        }
    }
}

/// The JSON object of `microfid calibrate --json` (`cli-contract.md`): the calibration file's
/// fields and the closed-form camera matrix the refinement started from.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationRecord<'a> {
    /// The calibration (the file `--output` writes has these fields).
    #[serde(flatten)]
    pub calibration: &'a Calibration,
    /// Zhang's closed-form camera matrix (rows), before Levenberg–Marquardt.
    pub initial_camera_matrix: [[f64; 3]; 3],
}

/// 64-bit FNV-1a hash of the pixels (to find the same image given twice).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

impl std::fmt::Display for ViewSetCalibration {
    /// The human summary (`microfid calibrate` without `--json`): views used, RMS, iterations
    /// and why the solver stopped, each parameter with its standard deviation, then one line
    /// per view (its RMS, or why it was not used). Every line ends in a newline.
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (calib, result) = (&self.calibration, &self.result);
        let (k, s, d) = (calib.camera_matrix, &calib.std_devs, &calib.dist_coeffs);
        let used = calib.views.iter().filter(|v| v.used).count();
        writeln!(
            out,
            "calibrated from {used} of {} views, image {} x {}: rms {:.4} px ({} iterations, {:?})",
            calib.views.len(),
            calib.image_size[0],
            calib.image_size[1],
            calib.rms,
            result.iterations,
            result.stop_reason
        )?;
        let (fx, fy, cx, cy) = (k[0][0], k[1][1], k[0][2], k[1][2]);
        writeln!(
            out,
            "  fx = {fx:.4} ± {:.4}   fy = {fy:.4} ± {:.4} px",
            s.fx, s.fy
        )?;
        writeln!(
            out,
            "  cx = {cx:.4} ± {:.4}   cy = {cy:.4} ± {:.4} px",
            s.cx, s.cy
        )?;
        let dist = |i: usize| d.get(i).copied().unwrap_or(0.0);
        writeln!(
            out,
            "  k1 = {:.6} ± {:.6}   k2 = {:.6} ± {:.6}   k3 = {:.6} ± {:.6}",
            dist(0),
            s.k1,
            dist(1),
            s.k2,
            dist(4),
            s.k3
        )?;
        writeln!(
            out,
            "  p1 = {:.6} ± {:.6}   p2 = {:.6} ± {:.6}",
            dist(2),
            s.p1,
            dist(3),
            s.p2
        )?;
        for v in &calib.views {
            match (v.used, v.rms, &v.reason) {
                (true, Some(rms), _) => writeln!(out, "  {}: rms {rms:.4} px", v.image)?,
                (_, _, Some(reason)) => writeln!(out, "  {}: not used: {reason}", v.image)?,
                _ => writeln!(out, "  {}: not used", v.image)?,
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chessboard() -> BoardTarget {
        BoardTarget::Chessboard {
            spec: ChessboardSpec::new(9, 6, 25.0).unwrap(),
            config: ChessboardConfig::default(),
            unit: "mm".into(),
        }
    }

    #[test]
    fn views_of_another_size_are_refused_and_repeats_skipped() {
        let mut set = ViewSet::new(chessboard());
        let blank = GrayImage::from_pixel(64, 48, image::Luma([128]));
        let first = set.add("a.png", &blank).unwrap().clone();
        assert!(matches!(first, ViewOutcome::Unused(r) if r.starts_with("board not found")));
        let again = set.add("b.png", &blank).unwrap().clone();
        assert_eq!(again, ViewOutcome::Unused("the same image as a.png".into()));
        set.add_unreadable("c.png", "truncated");
        let other = GrayImage::from_pixel(32, 48, image::Luma([128]));
        let err = set.add("d.png", &other).unwrap_err();
        assert!(
            matches!(err, CalibError::MismatchedImageSize { index: 3, .. }),
            "{err}"
        );
        assert_eq!(set.views().len(), 3);
        assert!(set.used_points().is_empty());
        assert!(matches!(
            set.calibrate(&CalibrationOptions::default()),
            Err(CalibError::TooFewViews { usable: 0, .. })
        ));
    }
}
