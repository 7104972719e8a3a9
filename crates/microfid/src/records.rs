//! The typed records of `microfid detect --json` (`cli-contract.md`): one [`ImageLine`] per
//! image, built from the library's [`Detection`]s and, with a calibration and a marker size,
//! their poses.
//!
//! Serializing a record gives exactly the contract's JSON; the command line prints the human
//! report from the same record, so the two cannot disagree. Numbers are rounded where the
//! contract prints them: pixel coordinates to 1e-4 px (far below any corner's precision),
//! rotation and translation vectors to 1e-9, reprojection errors to 1e-6 px, times to 1 µs.
//!
//! Pixel coordinates follow OpenCV (centre of the top-left pixel at (0, 0), x right, y down);
//! corners are origin first, counter-clockwise seen face-on (`marker-spec.md`).

use microfid_calib::{CalibError, Calibration};
use microfid_camera::frame::{Camera, Marker};
use microfid_camera::{CameraModel, Pose};
use microfid_detect::{Detection, HiddenSide, Polarity, TouchingSide};
use microfid_pose::{
    CornerNoise, PlanarPose, PoseError, assess_square_marker, relative_pose, solve_square_marker,
};
use nalgebra::{Point2, Vector3};
use serde::Serialize;

/// Rounds `v` to `digits` decimals (for printing; the records hold what is printed).
pub fn round_to(v: f64, digits: i32) -> f64 {
    let s = 10f64.powi(digits);
    (v * s).round() / s
}

fn point(p: &Point2<f64>) -> [f64; 2] {
    [round_to(p.x, 4), round_to(p.y, 4)]
}

fn vec3(v: &Vector3<f64>) -> [f64; 3] {
    [round_to(v.x, 9), round_to(v.y, 9), round_to(v.z, 9)]
}

/// `None` for a value JSON cannot hold (NaN, ±∞), printed as `null`.
fn finite(v: f64, digits: i32) -> Option<f64> {
    v.is_finite().then(|| round_to(v, digits))
}

/// One line of `microfid detect --json`: an image's markers, or why it could not be read.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ImageLine {
    /// The image was read and searched.
    Image(ImageRecord),
    /// The image could not be read (or its poses not solved).
    Error(ImageError),
}

/// An image that gave no result: `{"image": ..., "error": ...}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageError {
    /// The image as named on the command line.
    pub image: String,
    /// What went wrong, in words.
    pub error: String,
}

/// The markers found in one image.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageRecord {
    /// The image as named on the command line.
    pub image: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Every marker found, in the detector's order.
    pub markers: Vec<MarkerRecord>,
    /// Detection time (and pose, with a calibration), milliseconds; reading the file excluded.
    pub elapsed_ms: f64,
    /// The overlay picture written for this image.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overlay: Option<String>,
    /// Candidates the per-frame budget of expensive work left unexamined (absent when none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub budget_skipped: Option<usize>,
}

impl ImageRecord {
    /// The record of `detections` found in an image of `size` (width, height) in `elapsed_ms`.
    pub fn new(
        image: impl Into<String>,
        size: (u32, u32),
        detections: &[Detection],
        elapsed_ms: f64,
    ) -> Self {
        Self {
            image: image.into(),
            width: size.0,
            height: size.1,
            markers: detections.iter().map(MarkerRecord::from).collect(),
            elapsed_ms: round_to(elapsed_ms, 3),
            overlay: None,
            budget_skipped: None,
        }
    }

    /// The human report of the image (`microfid detect` without `--json`): a line for the
    /// image, one for a spent budget, one per marker (centre, rotation, confidence, and with
    /// poses `tvec` in `tvec_unit`, the marker size's unit). No final newline.
    pub fn human(&self, tvec_unit: Option<&str>) -> String {
        let n = self.markers.len();
        let mut out = format!(
            "{}: {} × {}, {n} marker{} ({:.2} ms)",
            self.image,
            self.width,
            self.height,
            if n == 1 { "" } else { "s" },
            self.elapsed_ms
        );
        if let Some(n) = self.budget_skipped {
            out.push_str(&format!(
                "\n  detection budget spent: {n} candidate(s) not examined"
            ));
        }
        let unit = tvec_unit.unwrap_or("");
        for m in &self.markers {
            out.push_str(&format!(
                "\n  id {:>4}  centre ({:>9.3}, {:>9.3})  rotation {}  confidence {:.2}",
                m.id, m.center[0], m.center[1], m.rotation, m.confidence,
            ));
            if let Some(t) = &m.touching {
                out.push_str(&format!(
                    "  touching on side {} ({:.0} % covered{})",
                    t.side,
                    100.0 * t.covered,
                    if t.placed_by_inner_edge {
                        ", placed by the border's inner edge"
                    } else {
                        ""
                    }
                ));
            }
            if let Some(h) = &m.hidden {
                out.push_str(&format!(
                    "  side {} hidden ({} cells recovered, its corners extrapolated)",
                    h.side, h.cells
                ));
            }
            if let Some(p) = &m.pose {
                let t = p.best.tvec;
                out.push_str(&format!(
                    "  tvec ({:.4}, {:.4}, {:.4}) {unit}  reproj {:.3} px",
                    t[0], t[1], t[2], p.best.reprojection_error_px
                ));
            }
            if let Some(rel) = &m.relative_to_reference {
                let t = rel.tvec;
                out.push_str(&format!(
                    "  relative to {} ({:.4}, {:.4}, {:.4}) {unit}",
                    rel.reference, t[0], t[1], t[2]
                ));
            }
        }
        out
    }
}

/// One marker: the contract's per-marker object.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerRecord {
    /// The marker's ID, 0..=2047.
    pub id: u16,
    /// The four outer corners, pixels, origin first, counter-clockwise seen face-on.
    pub corners: [[f64; 2]; 4],
    /// The image of the marker's centre (the point (3, 3) in cell units), pixels.
    pub center: [f64; 2],
    /// Quarter turns counter-clockwise on screen from upright (0..=3).
    pub rotation: u8,
    /// Decoding confidence, 0 to 1.
    pub confidence: f64,
    /// The border colour the marker was found with.
    pub polarity: Polarity,
    /// The marker's pose in the camera frame (with a calibration and a marker size).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose: Option<PoseRecord>,
    /// The marker's pose in a reference marker's frame (with `--reference`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub relative_to_reference: Option<RelativeRecord>,
    /// The side a structure of the border's colour touches, and how it was fitted (only for
    /// such markers).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub touching: Option<TouchingSide>,
    /// The side an occluder (a probe tip, a gripper jaw) hides and how many cells the code
    /// recovered (only for markers read from their visible cells; the two corners on that
    /// side are extrapolated).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hidden: Option<HiddenSide>,
}

impl From<&Detection> for MarkerRecord {
    fn from(d: &Detection) -> Self {
        Self {
            id: d.id,
            corners: d.corners.map(|p| point(&p)),
            center: point(&d.center),
            rotation: d.rotation,
            confidence: round_to(d.confidence, 4),
            polarity: d.polarity,
            pose: None,
            relative_to_reference: None,
            touching: d.touching.map(|t| TouchingSide {
                covered: round_to(t.covered, 3),
                ..t
            }),
            hidden: d.hidden,
        }
    }
}

/// One pose solution: the marker frame in the camera frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SolutionRecord {
    /// Rotation vector (axis × angle, radians), OpenCV's `rvec`.
    pub rvec: [f64; 3],
    /// Translation of the marker origin, in the marker size's unit.
    pub tvec: [f64; 3],
    /// RMS reprojection distance of the four corners, pixels.
    pub reprojection_error_px: f64,
}

impl SolutionRecord {
    fn new(pose: &Pose<Marker, Camera>, rms_px: f64) -> Self {
        Self {
            rvec: vec3(&pose.rvec()),
            tvec: vec3(&pose.tvec()),
            reprojection_error_px: round_to(rms_px, 6),
        }
    }
}

/// A marker's pose: the better planar solution, the other one, and how clearly they differ.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseRecord {
    /// The solution with the smaller reprojection error.
    #[serde(flatten)]
    pub best: SolutionRecord,
    /// The other planar solution (IPPE's second), when distinct.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alternative: Option<SolutionRecord>,
    /// Reprojection error of the alternative over the best's (`null` without one).
    pub error_ratio: Option<f64>,
    /// Which solution is true, weighed by the detector's corner-noise model (`docs/pose.md`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ambiguity: Option<AmbiguityRecord>,
}

/// The two-solution ambiguity of a planar pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AmbiguityRecord {
    /// Twice the log likelihood ratio of the two solutions (`null` without an alternative).
    pub chi2_gap: Option<f64>,
    /// Probability that the alternative is the true pose.
    pub p_alternative: f64,
    /// The calibrated decision: the best solution is clearly the true one.
    pub clear: bool,
}

/// A marker's pose in a reference marker's frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RelativeRecord {
    /// The reference marker's ID.
    pub reference: u16,
    /// Rotation vector from the reference frame to this marker's, radians.
    pub rvec: [f64; 3],
    /// This marker's origin in the reference frame, in the marker size's unit.
    pub tvec: [f64; 3],
}

/// Why a pose could not be added to a record.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PoseRecordError {
    /// The image is not the size the camera was calibrated for.
    #[error("image is {} × {} but the calibration is for {} × {}", got.0, got.1, expected.0, expected.1)]
    ImageSize {
        /// The calibration's image size.
        expected: (u32, u32),
        /// This image's size.
        got: (u32, u32),
    },
    /// The solver found no pose (with sane inputs it always does: the calibration or the
    /// marker size is wrong).
    #[error(
        "no pose for marker {id} ({source}; marker size {side}): check --calib and --marker-size"
    )]
    NoPose {
        /// The marker.
        id: u16,
        /// The marker side given.
        side: f64,
        /// The solver's error.
        source: PoseError,
    },
    /// The pose is not a finite number.
    #[error(
        "the pose of marker {id} is not a finite number (marker size {side}, focal length \
         {focal_px:e} px): check --calib and --marker-size"
    )]
    NotFinite {
        /// The marker.
        id: u16,
        /// The marker side given.
        side: f64,
        /// The camera's focal length fx, pixels.
        focal_px: f64,
    },
}

/// Solves square markers' poses for a calibrated camera: `detect --calib --marker-size`.
#[derive(Debug, Clone)]
pub struct MarkerPoser {
    camera: CameraModel,
    image_size: Option<(u32, u32)>,
    side: f64,
}

impl MarkerPoser {
    /// A poser for markers of outer side `side` (any unit: `tvec` comes out in it) seen by
    /// `camera`; with `image_size`, images of another size are refused.
    pub fn new(camera: CameraModel, image_size: Option<(u32, u32)>, side: f64) -> Self {
        Self {
            camera,
            image_size,
            side,
        }
    }

    /// A poser from a calibration file's contents (its camera and image size).
    pub fn from_calibration(calib: &Calibration, side: f64) -> Result<Self, CalibError> {
        let camera = calib.camera()?;
        Ok(Self::new(
            camera,
            Some((calib.image_size[0], calib.image_size[1])),
            side,
        ))
    }

    /// The camera.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The marker side, in the user's unit.
    pub fn side(&self) -> f64 {
        self.side
    }

    /// Both planar solutions of one marker.
    pub fn solve(&self, d: &Detection) -> Result<PlanarPose<Marker>, PoseRecordError> {
        let p = solve_square_marker(&self.camera, self.side, &d.corners).map_err(|source| {
            PoseRecordError::NoPose {
                id: d.id,
                side: self.side,
                source,
            }
        })?;
        let ok = |v: Vector3<f64>| v.iter().all(|x| x.is_finite());
        if !(ok(p.best.pose.rvec()) && ok(p.best.pose.tvec()) && p.best.rms_error_px.is_finite()) {
            return Err(PoseRecordError::NotFinite {
                id: d.id,
                side: self.side,
                focal_px: self.camera.camera_matrix()[(0, 0)],
            });
        }
        Ok(p)
    }

    /// Adds every marker's pose to `record` (whose markers are `found`, in order) and, with a
    /// `reference` ID that was found, each other marker's pose relative to it; returns the
    /// poses (one per marker of `found`, for drawing them without solving again).
    ///
    /// A marker without a pose is an error for the whole image, never a silent `null`.
    pub fn annotate(
        &self,
        record: &mut ImageRecord,
        found: &[Detection],
        reference: Option<u16>,
    ) -> Result<Vec<PlanarPose<Marker>>, PoseRecordError> {
        let got = (record.width, record.height);
        if let Some(expected) = self.image_size.filter(|s| *s != got) {
            return Err(PoseRecordError::ImageSize { expected, got });
        }
        let poses = found
            .iter()
            .map(|d| self.solve(d))
            .collect::<Result<Vec<_>, _>>()?;
        let reference_pose = reference.and_then(|id| {
            found
                .iter()
                .zip(&poses)
                .find(|(d, _)| d.id == id)
                .map(|(_, p)| p.best.pose)
        });
        for ((m, p), d) in record.markers.iter_mut().zip(&poses).zip(found) {
            m.pose = Some(self.pose_record(d, p));
            if let (Some(id), Some(r)) = (reference, reference_pose.as_ref())
                && d.id != id
            {
                let rel = relative_pose(r, &p.best.pose);
                m.relative_to_reference = Some(RelativeRecord {
                    reference: id,
                    rvec: vec3(&rel.rvec()),
                    tvec: vec3(&rel.tvec()),
                });
            }
        }
        Ok(poses)
    }

    fn pose_record(&self, d: &Detection, p: &PlanarPose<Marker>) -> PoseRecord {
        let ambiguity = assess_square_marker(
            &self.camera,
            self.side,
            &d.corners,
            p,
            &CornerNoise::microfid_detector(),
        )
        .ok()
        .map(|a| AmbiguityRecord {
            chi2_gap: finite(a.chi2_gap, 3),
            p_alternative: round_to(a.p_alternative(), 6),
            clear: a.is_clear(),
        });
        PoseRecord {
            best: SolutionRecord::new(&p.best.pose, p.best.rms_error_px),
            alternative: p
                .alternative
                .as_ref()
                .map(|a| SolutionRecord::new(&a.pose, a.rms_error_px)),
            error_ratio: finite(p.error_ratio, 3),
            ambiguity,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_lines_have_the_contract_fields() {
        let line = ImageLine::Error(ImageError {
            image: "a.png".into(),
            error: "cannot read".into(),
        });
        let v = serde_json::to_value(&line).unwrap();
        assert_eq!(v["image"], "a.png");
        assert_eq!(v["error"], "cannot read");
        assert_eq!(v.as_object().map(|o| o.len()), Some(2));
    }

    #[test]
    fn a_touching_marker_says_so_and_a_free_one_has_no_touching_field() {
        let corners = [0.0, 1.0, 2.0, 3.0].map(|x| Point2::new(10.0 * x, 5.0));
        let h = nalgebra::Matrix3::identity();
        let mut d = Detection::new(7, corners, corners[0], 1, 0.9, Polarity::Bright, h);
        let free = serde_json::to_value(MarkerRecord::from(&d)).unwrap();
        assert!(free.get("touching").is_none(), "{free}");
        d.touching = Some(TouchingSide {
            side: 3,
            covered: 0.123_456,
            placed_by_inner_edge: false,
        });
        let touched = serde_json::to_value(MarkerRecord::from(&d)).unwrap();
        assert_eq!(touched["touching"]["side"], 3);
        assert_eq!(touched["touching"]["covered"], 0.123);
        assert_eq!(touched["touching"]["placed_by_inner_edge"], false);
    }

    #[test]
    fn a_partly_hidden_marker_says_which_side_and_a_whole_one_has_no_hidden_field() {
        let corners = [0.0, 1.0, 2.0, 3.0].map(|x| Point2::new(10.0 * x, 5.0));
        let h = nalgebra::Matrix3::identity();
        let mut d = Detection::new(7, corners, corners[0], 1, 0.9, Polarity::Bright, h);
        let whole = serde_json::to_value(MarkerRecord::from(&d)).unwrap();
        assert!(whole.get("hidden").is_none(), "{whole}");
        d.hidden = Some(HiddenSide { side: 1, cells: 6 });
        let hidden = serde_json::to_value(MarkerRecord::from(&d)).unwrap();
        assert_eq!(hidden["hidden"]["side"], 1);
        assert_eq!(hidden["hidden"]["cells"], 6);
    }

    #[test]
    fn rounding_keeps_the_printed_digits() {
        assert_eq!(round_to(1.234_56, 4), 1.2346);
        assert_eq!(round_to(-0.000_04, 4), -0.0);
        assert_eq!(finite(f64::NAN, 3), None);
        assert_eq!(finite(f64::INFINITY, 3), None);
    }
}
