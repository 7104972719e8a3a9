//! Poses for `detect --calib CALIB.json --marker-size SIZE`: per-marker planar PnP with both
//! solutions, relative poses to a reference marker, and 3-D axes in overlays.

use std::path::Path;

use anyhow::Context;
use image::RgbImage;
use microfid_camera::frame::Marker;
use microfid_camera::{CameraModel, Pose};
use microfid_detect::Detection;
use microfid_pose::{CornerNoise, PlanarPose, assess_square_marker, solve_square_marker};
use nalgebra::Point3;
use serde_json::{Value, json};

use crate::cmd::detect::round_to;
use crate::overlay::{X_AXIS, Y_AXIS, Z_AXIS, thick_line};
use crate::units::Length;

/// A loaded calibration and the marker side, ready to solve poses.
#[derive(Debug, Clone)]
pub struct PoseEstimator {
    camera: CameraModel,
    image_size: Option<(u32, u32)>,
    side: f64,
}

impl PoseEstimator {
    /// Reads a calibration written by `microfid calibrate --output` and keeps the marker side
    /// in the unit the user gave (so `tvec` comes out in that unit).
    pub fn load(path: &Path, marker_size: Length) -> anyhow::Result<Self> {
        // `Calibration::load` names the file in its errors and checks the image size,
        // the focal lengths and the principal point.
        let calib = microfid_calib::Calibration::load(path)?;
        let camera = calib
            .camera()
            .with_context(|| format!("{}: invalid camera", path.display()))?;
        let image_size = Some((calib.image_size[0], calib.image_size[1]));
        Ok(Self {
            camera,
            image_size,
            side: marker_size.value,
        })
    }

    fn solve(&self, d: &Detection) -> Option<PlanarPose<Marker>> {
        solve_square_marker(&self.camera, self.side, &d.corners).ok()
    }

    /// Adds `pose` (with `alternative`, `error_ratio` and `ambiguity`) to each marker's JSON
    /// and, with a reference ID, `relative_to_reference` (the marker's pose in the reference
    /// marker's frame).
    pub fn annotate(
        &self,
        found: &[Detection],
        markers: &mut [Value],
        reference: Option<u16>,
        image_size: (u32, u32),
    ) -> anyhow::Result<()> {
        if let Some(expected) = self.image_size.filter(|s| *s != image_size) {
            anyhow::bail!(
                "image is {} × {} but the calibration is for {} × {}",
                image_size.0,
                image_size.1,
                expected.0,
                expected.1
            );
        }
        let mut poses: Vec<Option<PlanarPose<Marker>>> = Vec::with_capacity(found.len());
        for d in found {
            // A marker whose pose cannot be solved is an error, not a silent `null`: with
            // sane inputs the solver always finds one, so the calibration or the marker size
            // is wrong.
            let p = solve_square_marker(&self.camera, self.side, &d.corners).map_err(|e| {
                anyhow::anyhow!(
                    "no pose for marker {} ({e}; marker size {}): check --calib and --marker-size",
                    d.id,
                    self.side
                )
            })?;
            poses.push(Some(p));
        }
        for (p, d) in poses.iter().zip(found) {
            if let Some(p) = p {
                let finite = |v: nalgebra::Vector3<f64>| v.iter().all(|x| x.is_finite());
                if !(finite(p.best.pose.rvec())
                    && finite(p.best.pose.tvec())
                    && p.best.rms_error_px.is_finite())
                {
                    anyhow::bail!(
                        "the pose of marker {} is not a finite number (marker size {}, focal \
                         length {:e} px): check --calib and --marker-size",
                        d.id,
                        self.side,
                        self.camera.camera_matrix()[(0, 0)]
                    );
                }
            }
        }
        let reference_pose = reference.and_then(|id| {
            found
                .iter()
                .zip(&poses)
                .find(|(d, _)| d.id == id)
                .and_then(|(_, p)| p.as_ref())
        });
        for ((m, pose), d) in markers.iter_mut().zip(&poses).zip(found) {
            let Some(p) = pose else {
                m["pose"] = Value::Null;
                continue;
            };
            let mut obj = solution_json(&p.best.pose, p.best.rms_error_px);
            if let Some(alt) = &p.alternative {
                obj["alternative"] = solution_json(&alt.pose, alt.rms_error_px);
            }
            obj["error_ratio"] = if p.error_ratio.is_finite() {
                json!(round_to(p.error_ratio, 3))
            } else {
                Value::Null
            };
            // Which IPPE solution is true, weighed by the detector's corner-noise model
            // (`docs/pose.md`): `clear` is the calibrated decision, `chi2_gap` twice the log
            // likelihood ratio (null without a distinct alternative).
            if let Ok(a) = assess_square_marker(
                &self.camera,
                self.side,
                &d.corners,
                p,
                &CornerNoise::microfid_detector(),
            ) {
                obj["ambiguity"] = json!({
                    "chi2_gap": if a.chi2_gap.is_finite() {
                        json!(round_to(a.chi2_gap, 3))
                    } else {
                        Value::Null
                    },
                    "p_alternative": round_to(a.p_alternative(), 6),
                    "clear": a.is_clear(),
                });
            }
            m["pose"] = obj;
            if let (Some(id), Some(r)) = (reference, reference_pose)
                && d.id != id
            {
                let rel: Pose<Marker, Marker> = r.best.pose.inverse() * p.best.pose;
                m["relative_to_reference"] = json!({
                    "reference": id,
                    "rvec": vec3(&rel.rvec()),
                    "tvec": vec3(&rel.tvec()),
                });
            }
        }
        Ok(())
    }

    /// Draws the pose's 3-D axes from the marker origin, half a side long: X green, Y red,
    /// Z blue (out of the face, towards the camera), as in the paper's Fig. 2.
    pub fn draw_axes(&self, img: &mut RgbImage, d: &Detection) {
        let Some(p) = self.solve(d) else { return };
        let s = self.side * 0.5;
        let pose = &p.best.pose;
        let project = |x: f64, y: f64, z: f64| {
            self.camera
                .project(&pose.transform_point(&Point3::new(x, y, z)))
                .ok()
        };
        let width = (d.side_px() / 25.0).clamp(1.0, 5.0);
        if let Some(o) = project(0.0, 0.0, 0.0) {
            for (end, colour) in [
                (project(s, 0.0, 0.0), X_AXIS),
                (project(0.0, s, 0.0), Y_AXIS),
                (project(0.0, 0.0, s), Z_AXIS),
            ] {
                if let Some(e) = end {
                    thick_line(img, o, e, width, colour);
                }
            }
        }
    }
}

fn vec3(v: &nalgebra::Vector3<f64>) -> Value {
    json!([round_to(v.x, 9), round_to(v.y, 9), round_to(v.z, 9)])
}

fn solution_json(pose: &Pose<Marker, microfid_camera::frame::Camera>, err: f64) -> Value {
    json!({
        "rvec": vec3(&pose.rvec()),
        "tvec": vec3(&pose.tvec()),
        "reprojection_error_px": round_to(err, 6),
    })
}
