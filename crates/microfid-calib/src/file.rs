//! The calibration file: what `microfid calibrate --output` writes and `detect --calib` reads.
//!
//! JSON with the fields of the CLI contract (`image_size`, `camera_matrix`, `dist_coeffs`,
//! `rms`, `std_devs`, `views`) plus optional extras. Only `image_size`, `camera_matrix` and
//! `dist_coeffs` are required when reading, so a hand-written file works too. Also writes
//! OpenCV `FileStorage` YAML (`camera_matrix`, `distortion_coefficients`).

use std::path::Path;

use microfid_camera::CameraModel;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::error::CalibError;
use crate::solver::{
    CalibWarning, CalibrationFlags, CalibrationResult, IntrinsicStdDevs, StopReason,
};

/// One input image's line in the calibration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewReport {
    /// The image as given (path or name).
    pub image: String,
    /// Whether the view took part in the calibration.
    pub used: bool,
    /// RMS reprojection error of the view, pixels (used views).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms: Option<f64>,
    /// Why the view was not used (e.g. `board not found`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Board → camera rotation vector (used views).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rvec: Option<[f64; 3]>,
    /// Board → camera translation, in `unit` (used views).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tvec: Option<[f64; 3]>,
    /// Number of correspondences (used views).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub points: Option<usize>,
}

impl ViewReport {
    /// A view that could not be used.
    pub fn unused(image: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            image: image.into(),
            used: false,
            rms: None,
            reason: Some(reason.into()),
            rvec: None,
            tvec: None,
            points: None,
        }
    }
}

/// A camera calibration as stored on disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// `[width, height]`, pixels.
    pub image_size: [u32; 2],
    /// OpenCV's camera matrix `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`, pixels.
    pub camera_matrix: [[f64; 3]; 3],
    /// OpenCV's `[k1, k2, p1, p2, k3]` (4 values are accepted when reading).
    pub dist_coeffs: Vec<f64>,
    /// RMS reprojection error, pixels (OpenCV's definition).
    #[serde(default)]
    pub rms: f64,
    /// Standard deviations of the parameters.
    #[serde(default)]
    pub std_devs: IntrinsicStdDevs,
    /// Every input image, in the order given.
    #[serde(default)]
    pub views: Vec<ViewReport>,
    /// Length unit of the target (hence of `tvec`), e.g. `mm`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    /// The model flags used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flags: Option<CalibrationFlags>,
    /// LM iterations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations: Option<usize>,
    /// Why LM stopped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_reason: Option<StopReason>,
    /// Warnings about poorly determined parameters, as text.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// The same warnings, machine-readable.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warning_details: Vec<CalibWarning>,
}

impl Calibration {
    /// From a solver result. `used_images` names the views of `result` in order; `views` of the
    /// returned value lists them as used (insert unused images with [`ViewReport::unused`]).
    pub fn from_result(
        result: &CalibrationResult,
        used_images: &[String],
        flags: CalibrationFlags,
    ) -> Self {
        let k = result.camera.camera_matrix();
        let views = result
            .poses
            .iter()
            .enumerate()
            .map(|(i, pose)| {
                let (r, t) = (pose.rvec(), pose.tvec());
                ViewReport {
                    image: used_images
                        .get(i)
                        .cloned()
                        .unwrap_or_else(|| format!("view{i}")),
                    used: true,
                    rms: result.view_rms.get(i).copied(),
                    reason: None,
                    rvec: Some([r.x, r.y, r.z]),
                    tvec: Some([t.x, t.y, t.z]),
                    points: result.residuals.get(i).map(Vec::len),
                }
            })
            .collect();
        Self {
            image_size: [result.image_size.0, result.image_size.1],
            camera_matrix: [
                [k[(0, 0)], k[(0, 1)], k[(0, 2)]],
                [k[(1, 0)], k[(1, 1)], k[(1, 2)]],
                [k[(2, 0)], k[(2, 1)], k[(2, 2)]],
            ],
            dist_coeffs: result.camera.dist_coeffs().to_vec(),
            rms: result.rms,
            std_devs: result.std_devs,
            views,
            unit: None,
            flags: Some(flags),
            iterations: Some(result.iterations),
            stop_reason: Some(result.stop_reason),
            warnings: result.warnings.iter().map(ToString::to_string).collect(),
            warning_details: result.warnings.clone(),
        }
    }

    /// The calibration of a camera known exactly (a rendered scene's, or one measured
    /// elsewhere): `camera` at `image_size` (`[width, height]`, pixels), with no views, a
    /// zero RMS and no standard deviations, in length `unit` if given.
    #[must_use]
    pub fn from_camera(camera: &CameraModel, image_size: [u32; 2], unit: Option<String>) -> Self {
        let k = camera.camera_matrix();
        Self {
            image_size,
            camera_matrix: [
                [k[(0, 0)], k[(0, 1)], k[(0, 2)]],
                [k[(1, 0)], k[(1, 1)], k[(1, 2)]],
                [k[(2, 0)], k[(2, 1)], k[(2, 2)]],
            ],
            dist_coeffs: camera.dist_coeffs().to_vec(),
            rms: 0.0,
            std_devs: IntrinsicStdDevs::default(),
            views: Vec::new(),
            unit,
            flags: None,
            iterations: None,
            stop_reason: None,
            warnings: Vec::new(),
            warning_details: Vec::new(),
        }
    }

    /// The camera model (validates the matrix and coefficients).
    pub fn camera(&self) -> Result<CameraModel, CalibError> {
        let m = self.camera_matrix;
        let k = Matrix3::new(
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
        );
        Ok(CameraModel::from_camera_matrix(&k, &self.dist_coeffs)?)
    }

    /// Largest focal length accepted in a calibration file, pixels: beyond it poses lose
    /// every significant digit (the camera would need a sensor kilometres from the lens).
    pub const MAX_FOCAL_PX: f64 = 1e8;

    /// Checks what the camera model does not: an image size (both sides 1 to 65 535 px), the
    /// principal point inside the image, and finite focal lengths in `(0, MAX_FOCAL_PX]`.
    pub fn validate(&self) -> Result<(), CalibError> {
        let [w, h] = self.image_size;
        if w == 0 || h == 0 || w > 65_535 || h > 65_535 {
            return Err(CalibError::File(format!(
                "image_size [{w}, {h}] must be two sides of 1 to 65535 pixels"
            )));
        }
        let k = self.camera_matrix;
        for (name, f) in [("fx", k[0][0]), ("fy", k[1][1])] {
            if !(f.is_finite() && f > 0.0 && f <= Self::MAX_FOCAL_PX) {
                return Err(CalibError::File(format!(
                    "focal length {name} = {f} px is outside (0, {:e}] px",
                    Self::MAX_FOCAL_PX
                )));
            }
        }
        let (cx, cy) = (k[0][2], k[1][2]);
        let inside =
            |v: f64, side: u32| v.is_finite() && (-0.5..=f64::from(side) - 0.5).contains(&v);
        if !inside(cx, w) || !inside(cy, h) {
            return Err(CalibError::File(format!(
                "principal point ({cx}, {cy}) is outside the {w} × {h} image"
            )));
        }
        if self.dist_coeffs.iter().any(|d| !d.is_finite()) {
            return Err(CalibError::File(
                "dist_coeffs must be finite numbers".into(),
            ));
        }
        Ok(())
    }

    /// Parses the JSON file format (and validates it: [`Calibration::validate`] and the
    /// camera model).
    pub fn from_json_str(text: &str) -> Result<Self, CalibError> {
        let c: Self = serde_json::from_str(text).map_err(|e| CalibError::File(e.to_string()))?;
        c.validate()?;
        c.camera()?;
        Ok(c)
    }

    /// Pretty JSON.
    pub fn to_json_string(&self) -> Result<String, CalibError> {
        serde_json::to_string_pretty(self).map_err(|e| CalibError::File(e.to_string()))
    }

    /// Reads a calibration file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, CalibError> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p)
            .map_err(|e| CalibError::File(format!("{}: {e}", p.display())))?;
        Self::from_json_str(&text).map_err(|e| {
            let why = match e {
                CalibError::File(m) => m,
                other => other.to_string(),
            };
            CalibError::File(format!("{}: {why}", p.display()))
        })
    }

    /// Writes a calibration file (pretty JSON).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), CalibError> {
        let p = path.as_ref();
        std::fs::write(p, self.to_json_string()? + "\n")
            .map_err(|e| CalibError::File(format!("{}: {e}", p.display())))
    }

    /// OpenCV `FileStorage` YAML with `image_width`, `image_height`, `camera_matrix` and
    /// `distortion_coefficients` (`!!opencv-matrix`, doubles) and `avg_reprojection_error`.
    pub fn to_opencv_yaml(&self) -> String {
        let num = |v: f64| format!("{v:.17e}");
        let k: Vec<String> = self
            .camera_matrix
            .iter()
            .flatten()
            .map(|&v| num(v))
            .collect();
        let d: Vec<String> = self.dist_coeffs.iter().map(|&v| num(v)).collect();
        format!(
            "%YAML:1.0\n---\nimage_width: {}\nimage_height: {}\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {} ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: {}\n   dt: d\n   data: [ {} ]\navg_reprojection_error: {}\n",
            self.image_size[0],
            self.image_size[1],
            k.join(", "),
            d.len(),
            d.join(", "),
            num(self.rms)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_camera_round_trips() {
        let k = Matrix3::new(2000.0, 0.0, 799.5, 0.0, 2001.0, 599.5, 0.0, 0.0, 1.0);
        let cam = CameraModel::from_camera_matrix(&k, &[-0.2, 0.05, 1e-4, -2e-4, 0.01]).unwrap();
        let c = Calibration::from_camera(&cam, [1600, 1200], Some("um".into()));
        c.validate().unwrap();
        assert_eq!(c.camera().unwrap(), cam);
        assert!(c.views.is_empty() && c.rms == 0.0);
        let again = Calibration::from_json_str(&c.to_json_string().unwrap()).unwrap();
        assert_eq!(again, c);
    }

    #[test]
    fn minimal_file_round_trips() {
        let text = r#"{"image_size": [640, 480], "camera_matrix": [[500, 0, 320], [0, 501, 240], [0, 0, 1]],
                       "dist_coeffs": [-0.1, 0.01, 0, 0]}"#;
        let c = Calibration::from_json_str(text).unwrap();
        let cam = c.camera().unwrap();
        assert_eq!(cam.intrinsics.fy, 501.0);
        assert_eq!(cam.distortion.k1, -0.1);
        let again = Calibration::from_json_str(&c.to_json_string().unwrap()).unwrap();
        assert_eq!(again, c);
        let yaml = c.to_opencv_yaml();
        assert!(yaml.contains("camera_matrix: !!opencv-matrix") && yaml.contains("cols: 4"));
        assert!(Calibration::from_json_str(r#"{"image_size": [1, 1], "camera_matrix": [[0,0,0],[0,0,0],[0,0,1]], "dist_coeffs": []}"#).is_err());
    }
}
