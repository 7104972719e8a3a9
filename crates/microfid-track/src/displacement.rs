//! The paper's self-calibrated linear displacement sensor (sections 4.1–4.2).
//!
//! Two markers `B` and `C` sit on the fixed frame of the device at a known centre-to-centre
//! distance `D`; marker `A` sits on the moving part. In every frame the sensor
//!
//! 1. fits a planar transform (similarity by default, or affine) from a **template** — the
//!    eight outer corners of `B` and `C` in the device plane, in the unit of `D` — to their
//!    eight detected image corners, by least squares. The fit's scale is the frame's
//!    calibration (unit per pixel): a change of magnification, a rotation or a shift of the
//!    whole device changes the fit, not the measurement;
//! 2. maps `A`'s centre (the image of its cell point (3, 3), from all four corners) back into
//!    the device plane through the inverse fit;
//! 3. reports `A`'s motion since the reference frame, projected on the measurement axis.
//!
//! The **template** is built once, in the reference frame (the first frame in which `A`, `B`
//! and `C` are all seen): the plane frame has its origin at `B`'s centre and its x axis along
//! `B → C`, with `C`'s centre at `(D, 0)`; each marker is an ideal square at its measured
//! centre and in-plane orientation, of side `--marker-size` when given, else of the side
//! measured in that frame (`D × side_px / |BC|_px`). Only `D` is needed: the B–C distance
//! fixes the scale; the marker side only shapes the template (its weight in the fit's scale is
//! about `(side / D)²`, so an approximate side is harmless).
//!
//! Plane coordinates keep the image's handedness (x along `B → C`, y 90° clockwise from it on
//! screen), so angles given on screen mean the same thing in the plane.

use microfid_detect::Detection;
use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrackError};
use crate::geometry::{Affine2, PlaneModel, unit};
use crate::tracker::{TrackEvent, TrackedFrame};

/// The direction along which the displacement is measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Axis {
    /// Along `B → C` (the default; unbiased by a tilt of the device along that line).
    ReferenceLine,
    /// Along the image's +x axis (to the right), as it lay in the reference frame.
    ImageX,
    /// Along the image's +y axis (down), as it lay in the reference frame.
    ImageY,
    /// At this many degrees counter-clockwise on screen from the image's +x axis, as it lay in
    /// the reference frame.
    ImageAngle(f64),
}

impl std::str::FromStr for Axis {
    type Err = TrackError;

    /// Parses `bc`, `x`, `y` or an angle in degrees (`30`, `-12.5`).
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "bc" => Ok(Self::ReferenceLine),
            "x" => Ok(Self::ImageX),
            "y" => Ok(Self::ImageY),
            other => match other.trim_end_matches("deg").parse::<f64>() {
                Ok(a) if a.is_finite() => Ok(Self::ImageAngle(a)),
                _ => Err(TrackError::InvalidParameter {
                    name: "axis",
                    message: format!("`{s}` is not bc, x, y or an angle in degrees"),
                }),
            },
        }
    }
}

/// Parameters of the displacement sensor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DisplacementConfig {
    /// First fixed marker `B` (the origin of the displacement).
    pub b: u16,
    /// Second fixed marker `C`.
    pub c: u16,
    /// The moving marker `A`.
    pub a: u16,
    /// True centre-to-centre distance of `B` and `C`, in the output unit (e.g. µm).
    pub reference_distance: f64,
    /// Outer side of the markers, in the output unit, if known.
    pub marker_size: Option<f64>,
    /// Measurement axis.
    pub axis: Axis,
    /// Transform fitted from the template to the image.
    pub model: PlaneModel,
}

impl DisplacementConfig {
    /// The paper's layout: `B`, `C` `distance` apart, `A` moving, along `B → C`, similarity.
    pub fn new(b: u16, c: u16, a: u16, distance: f64) -> Self {
        Self {
            b,
            c,
            a,
            reference_distance: distance,
            marker_size: None,
            axis: Axis::ReferenceLine,
            model: PlaneModel::Similarity,
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.b == self.c || self.a == self.b || self.a == self.c {
            return Err(TrackError::InvalidParameter {
                name: "markers",
                message: format!(
                    "moving {} and references {}, {} must be three different IDs",
                    self.a, self.b, self.c
                ),
            });
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.reference_distance) {
            return Err(TrackError::InvalidParameter {
                name: "reference_distance",
                message: format!("{} must be positive", self.reference_distance),
            });
        }
        if self.marker_size.is_some_and(|s| !positive(s)) {
            return Err(TrackError::InvalidParameter {
                name: "marker_size",
                message: "must be positive".into(),
            });
        }
        if let Axis::ImageAngle(a) = self.axis
            && !a.is_finite()
        {
            return Err(TrackError::InvalidParameter {
                name: "axis",
                message: "angle must be finite".into(),
            });
        }
        Ok(())
    }
}

/// The sensor's state fixed in the reference frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Index (as given to [`DisplacementSensor::measure`]) of the reference frame.
    pub frame: usize,
    /// Template: `B`'s four corners then `C`'s, in plane coordinates (output unit).
    pub template: [Point2<f64>; 8],
    /// Unit measurement axis in plane coordinates.
    pub axis: Vector2<f64>,
    /// `A`'s centre in plane coordinates in the reference frame.
    pub a0: Point2<f64>,
}

/// One frame's measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct DisplacementSample {
    /// `A`'s displacement since the reference frame along the axis, in the output unit;
    /// `None` when a needed marker is missing.
    pub displacement: Option<f64>,
    /// The frame's calibration, output unit per pixel (from `B` and `C` alone; present
    /// whenever both are seen).
    pub scale: Option<f64>,
    /// `A`'s centre in plane coordinates (origin `B`, x along `B → C`), output unit.
    pub position: Option<[f64; 2]>,
    /// The needed markers not seen in this frame.
    pub missing: Vec<u16>,
    /// RMS residual of the template fit, pixels (how well the 8 corners agree).
    pub fit_residual_px: Option<f64>,
    /// Centre-to-centre distance of `B` and `C` on the image, pixels.
    pub reference_distance_px: Option<f64>,
}

/// The output unit of a displacement run: its symbol and its size in micrometres (for the
/// scale, which is always printed in µm per pixel).
#[derive(Debug, Clone, PartialEq)]
pub struct OutputUnit {
    /// The unit's symbol as printed (`um`, `mm`, …).
    pub symbol: String,
    /// Micrometres in one unit (1 for µm, 1000 for mm).
    pub micrometres: f64,
}

/// A frame handed to [`DisplacementSensor::line`]: where it is in the sequence and what the
/// tracker made of it.
#[derive(Debug, Clone, Copy)]
pub struct FrameResult<'a> {
    /// The frame's name (its file).
    pub name: &'a str,
    /// Index in the sequence, 0-based.
    pub index: usize,
    /// Time, seconds, if known.
    pub time: Option<f64>,
    /// The tracked frame, or why the frame could not be processed.
    pub tracked: std::result::Result<&'a TrackedFrame, &'a str>,
    /// Something about the frame the user should know (e.g. its size differs).
    pub warning: Option<&'a str>,
}

/// One line of `microfid displacement --json` (`cli-contract.md`): a frame's measurement, or
/// why there is none.
///
/// `displacement` is `null` when a needed marker is missing (listed in `missing`) or the
/// frame failed (`error`); such frames are left out of the [`Summary`](crate::Summary).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[non_exhaustive]
pub struct DisplacementLine {
    /// The frame's name.
    pub frame: String,
    /// Index in the sequence, 0-based.
    pub index: usize,
    /// `A`'s displacement since the reference frame along the axis, in `unit`.
    pub displacement: Option<f64>,
    /// The unit of every length of the line.
    pub unit: String,
    /// The frame's calibration from `B` and `C`, µm per pixel.
    pub scale_um_per_px: Option<f64>,
    /// IDs detected in the frame, ascending.
    pub markers_seen: Vec<u16>,
    /// Time, seconds, if known.
    pub time: Option<f64>,
    /// The needed markers not seen (absent when none).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub missing: Vec<u16>,
    /// `A`'s centre in plane coordinates (origin `B`, x along `B → C`), in `unit`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 2]>,
    /// RMS residual of the template fit, pixels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fit_residual_px: Option<f64>,
    /// Why the frame gave no measurement (unreadable, a degenerate reference, …).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// A warning about the frame.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
    /// Markers acquired, dropped or reacquired in this frame.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<TrackEvent>,
}

/// `-` for a missing value, else the value with `decimals` decimals (the human table).
fn cell(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "-".to_owned(), |v| format!("{v:.decimals$}"))
}

/// A CSV field, quoted when it holds a comma, a quote or a line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

impl DisplacementLine {
    /// The header of the human table whose rows [`DisplacementLine::table_row`] gives.
    pub fn table_header(unit: &str) -> String {
        let displ = format!("displ_{unit}");
        format!(
            "{:>6}  {:>10}  {displ:>14}  {:>10}  {:<12} frame",
            "index", "time_s", "um/px", "markers"
        )
    }

    /// The line as a row of the human table: index, time, displacement, scale, IDs seen,
    /// frame, and notes (missing markers, error, warning, track events after the first frame).
    pub fn table_row(&self) -> String {
        let t = self.time.map_or_else(String::new, |t| format!("{t:.3}"));
        let ids: Vec<String> = self.markers_seen.iter().map(u16::to_string).collect();
        let mut note = String::new();
        if !self.missing.is_empty() {
            note = format!(" (missing {:?})", self.missing);
        }
        if let Some(e) = &self.error {
            note.push_str(&format!(" (error: {e})"));
        }
        if let Some(w) = &self.warning {
            note.push_str(&format!(" (warning: {w})"));
        }
        for e in &self.events {
            // Every marker is "acquired" in the first frame: not worth a note.
            if !matches!(e.kind, crate::EventKind::Acquired) || self.index > 0 {
                note.push_str(&format!(" ({} {})", e.id, e.kind));
            }
        }
        format!(
            "{:>6}  {t:>10}  {:>14}  {:>10}  {:<12} {}{note}",
            self.index,
            cell(self.displacement, 4),
            cell(self.scale_um_per_px, 5),
            ids.join(","),
            self.frame
        )
    }

    /// The CSV header of [`DisplacementLine::csv_row`]:
    /// `index,frame,time_s,displacement_UNIT,scale_um_per_px,missing`.
    pub fn csv_header(unit: &str) -> String {
        format!("index,frame,time_s,displacement_{unit},scale_um_per_px,missing")
    }

    /// The line as a CSV row (empty fields for missing values; missing IDs space-separated).
    pub fn csv_row(&self) -> String {
        let opt = |v: Option<f64>| v.map_or_else(String::new, |v| v.to_string());
        let missing: Vec<String> = self.missing.iter().map(u16::to_string).collect();
        format!(
            "{},{},{},{},{},{}",
            self.index,
            csv_field(&self.frame),
            opt(self.time),
            opt(self.displacement),
            opt(self.scale_um_per_px),
            missing.join(" ")
        )
    }
}

/// The displacement sensor: feed it each frame's detections in order.
#[derive(Debug, Clone)]
pub struct DisplacementSensor {
    config: DisplacementConfig,
    reference: Option<Reference>,
}

/// Below this B–C image distance (pixels) the scale is considered undefined.
pub const MIN_REFERENCE_DISTANCE_PX: f64 = 1.0;

impl DisplacementSensor {
    /// A sensor with no reference frame yet.
    pub fn new(config: DisplacementConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            reference: None,
        })
    }

    /// The parameters.
    pub fn config(&self) -> &DisplacementConfig {
        &self.config
    }

    /// The reference frame's state, once a frame with all three markers was seen.
    pub fn reference(&self) -> Option<&Reference> {
        self.reference.as_ref()
    }

    /// Measures one tracked frame into its output line (lengths in `unit`).
    pub fn line(&mut self, frame: FrameResult<'_>, unit: &OutputUnit) -> DisplacementLine {
        let mut line = DisplacementLine {
            frame: frame.name.to_owned(),
            index: frame.index,
            displacement: None,
            unit: unit.symbol.clone(),
            scale_um_per_px: None,
            markers_seen: Vec::new(),
            time: frame.time,
            missing: Vec::new(),
            position: None,
            fit_residual_px: None,
            error: None,
            warning: frame.warning.map(str::to_owned),
            events: Vec::new(),
        };
        let tracked = match frame.tracked {
            Ok(t) => t,
            Err(e) => {
                line.error = Some(e.to_owned());
                return line;
            }
        };
        line.markers_seen = tracked.detections.iter().map(|d| d.id).collect();
        line.events.clone_from(&tracked.events);
        match self.measure(frame.index, &tracked.detections) {
            Ok(s) => {
                line.displacement = s.displacement;
                line.scale_um_per_px = s.scale.map(|k| k * unit.micrometres);
                line.missing = s.missing;
                line.position = s.position;
                line.fit_residual_px = s.fit_residual_px;
            }
            Err(e) => line.error = Some(e.to_string()),
        }
        line
    }

    /// Measures one frame (`index` is only recorded for the reference frame).
    ///
    /// A missing marker is not an error: the sample lists it in `missing`. `B` and `C`
    /// collapsing onto each other on the image is an error
    /// ([`TrackError::DegenerateReference`]); so is a degenerate fit.
    pub fn measure(
        &mut self,
        index: usize,
        detections: &[Detection],
    ) -> Result<DisplacementSample> {
        let cfg = self.config;
        // A needed ID seen twice (a second physical marker with that ID, or a misread) would
        // make the measurement depend on which one comes first: refuse the frame instead.
        for id in [cfg.a, cfg.b, cfg.c] {
            let count = detections.iter().filter(|d| d.id == id).count();
            if count > 1 {
                return Err(TrackError::AmbiguousMarker { id, count });
            }
        }
        let find = |id: u16| detections.iter().find(|d| d.id == id);
        let (a, b, c) = (find(cfg.a), find(cfg.b), find(cfg.c));
        let missing: Vec<u16> = [
            (cfg.a, a.is_some()),
            (cfg.b, b.is_some()),
            (cfg.c, c.is_some()),
        ]
        .iter()
        .filter(|(_, seen)| !seen)
        .map(|&(id, _)| id)
        .collect();
        let mut sample = DisplacementSample {
            displacement: None,
            scale: None,
            position: None,
            missing,
            fit_residual_px: None,
            reference_distance_px: None,
        };
        let (Some(b), Some(c)) = (b, c) else {
            return Ok(sample);
        };
        let d_px = (c.center - b.center).norm();
        sample.reference_distance_px = Some(d_px);
        // NaN (from non-finite corners) counts as degenerate too.
        if d_px.is_nan() || d_px < MIN_REFERENCE_DISTANCE_PX {
            return Err(TrackError::DegenerateReference {
                b: cfg.b,
                c: cfg.c,
                distance_px: d_px,
            });
        }
        let image: Vec<Point2<f64>> = b.corners.iter().chain(c.corners.iter()).copied().collect();
        if self.reference.is_none() {
            let Some(a) = a else {
                // Calibrate the scale even before the reference frame.
                sample.scale = Some(cfg.reference_distance / d_px);
                return Ok(sample);
            };
            self.reference = Some(self.make_reference(index, a, b, c, &image)?);
        }
        let Some(reference) = &self.reference else {
            return Ok(sample);
        };
        let fit = Affine2::fit(cfg.model, &reference.template, &image)?;
        sample.scale = Some(1.0 / fit.scale());
        sample.fit_residual_px = Some(fit.rms_residual(&reference.template, &image));
        let Some(a) = a else { return Ok(sample) };
        let inv = fit
            .inverse()
            .ok_or(TrackError::DegenerateFit("singular template fit"))?;
        let p = inv.apply(&a.center);
        sample.position = Some([p.x, p.y]);
        sample.displacement = Some((p - reference.a0).dot(&reference.axis));
        Ok(sample)
    }

    fn make_reference(
        &self,
        index: usize,
        a: &Detection,
        b: &Detection,
        c: &Detection,
        image: &[Point2<f64>],
    ) -> Result<Reference> {
        let cfg = &self.config;
        let bc = c.center - b.center;
        let d_px = bc.norm();
        let k = cfg.reference_distance / d_px; // unit per pixel
        let side_px = match cfg.marker_size {
            Some(s) => s / k,
            None => 0.5 * (b.side_px() + c.side_px()),
        };
        // Image → plane similarity: B's centre to the origin, B → C along +x, scale k.
        let angle = bc.y.atan2(bc.x);
        let (ca, sa) = (angle.cos(), angle.sin());
        let to_plane = Affine2 {
            linear: nalgebra::Matrix2::new(ca, sa, -sa, ca) * k,
            translation: Vector2::zeros(),
        };
        let to_plane = Affine2 {
            translation: -(to_plane.linear * b.center.coords),
            ..to_plane
        };
        let mut template = [Point2::origin(); 8];
        for (m, det) in [b, c].iter().enumerate() {
            for (i, corner) in ideal_square(det, side_px).iter().enumerate() {
                template[4 * m + i] = to_plane.apply(corner);
            }
        }
        let axis_image = match cfg.axis {
            Axis::ReferenceLine => bc / d_px,
            Axis::ImageX => Vector2::new(1.0, 0.0),
            Axis::ImageY => Vector2::new(0.0, 1.0),
            // Counter-clockwise on screen is towards −y in image coordinates.
            Axis::ImageAngle(deg) => {
                let u = unit(deg.to_radians());
                Vector2::new(u.x, -u.y)
            }
        };
        let axis = to_plane.apply_vector(&axis_image).normalize();
        let fit = Affine2::fit(cfg.model, &template, image)?;
        let inv = fit
            .inverse()
            .ok_or(TrackError::DegenerateFit("singular template fit"))?;
        Ok(Reference {
            frame: index,
            template,
            axis,
            a0: inv.apply(&a.center),
        })
    }
}

/// The marker's outer corners as an ideal square of side `side_px` at its detected centre and
/// in-plane orientation (the image handedness of face-on markers: Y is X turned 90°
/// counter-clockwise on screen).
fn ideal_square(d: &Detection, side_px: f64) -> [Point2<f64>; 4] {
    let k = &d.corners;
    // X direction from the two X edges, plus the two Y edges turned 90° clockwise on screen.
    let turn = |v: Vector2<f64>| Vector2::new(-v.y, v.x);
    let x = (k[1] - k[0]) + (k[2] - k[3]) + turn(k[3] - k[0]) + turn(k[2] - k[1]);
    let x = if x.norm() > 0.0 {
        x.normalize()
    } else {
        Vector2::new(1.0, 0.0)
    };
    let y = Vector2::new(x.y, -x.x);
    let h = side_px / 2.0;
    [(-h, -h), (h, -h), (h, h), (-h, h)].map(|(u, v)| d.center + x * u + y * v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::detection;
    use nalgebra::Matrix3;

    /// Applies an image-space affine map to a detection (corners, centre, homography).
    fn warp(d: &Detection, m: &Affine2) -> Detection {
        let h = Matrix3::new(
            m.linear[(0, 0)],
            m.linear[(0, 1)],
            m.translation.x,
            m.linear[(1, 0)],
            m.linear[(1, 1)],
            m.translation.y,
            0.0,
            0.0,
            1.0,
        );
        let mut out = d.clone();
        out.corners = d.corners.map(|c| m.apply(&c));
        out.center = m.apply(&d.center);
        out.homography = h * d.homography;
        out
    }

    /// B at x = 100, C 330 px to its right, A moving by `shift` px along x: 0.74 µm/px.
    fn scene(shift: f64) -> Vec<Detection> {
        vec![
            detection(7, 100.0, 300.0, 40.0),
            detection(8, 430.0, 300.0, 40.0),
            detection(3, 150.0 + shift, 200.0, 40.0),
        ]
    }

    fn config() -> DisplacementConfig {
        DisplacementConfig::new(7, 8, 3, 330.0 * 0.74)
    }

    fn tracked(index: usize, detections: Vec<Detection>) -> TrackedFrame {
        TrackedFrame {
            index,
            detections,
            events: Vec::new(),
            full_search: true,
        }
    }

    #[test]
    fn lines_carry_the_measurement_the_gaps_and_the_errors() {
        let mut s = DisplacementSensor::new(config()).unwrap();
        let mm = OutputUnit {
            symbol: "mm".into(),
            micrometres: 1000.0,
        };
        let frame = |index, tracked| FrameResult {
            name: "f.png",
            index,
            time: Some(index as f64 / 30.0),
            tracked,
            warning: None,
        };
        let first = tracked(0, scene(0.0));
        let line = s.line(frame(0, Ok(&first)), &mm);
        assert_eq!(line.displacement, Some(0.0));
        assert_eq!(line.unit, "mm");
        // 330 × 0.74 "mm" over 330 px is 0.74 mm/px = 740 µm/px.
        assert!((line.scale_um_per_px.unwrap() - 740.0).abs() < 1e-9);
        assert_eq!(line.markers_seen, vec![7, 8, 3]);
        assert!(line.missing.is_empty() && line.error.is_none());

        let mut without_a = scene(2.0);
        without_a.retain(|d| d.id != 3);
        let second = tracked(1, without_a);
        let line = s.line(frame(1, Ok(&second)), &mm);
        assert_eq!((line.displacement, line.missing.clone()), (None, vec![3]));
        assert!(
            line.scale_um_per_px.is_some(),
            "B and C still give the scale"
        );

        let line = s.line(frame(2, Err("cannot decode")), &mm);
        assert_eq!(line.error.as_deref(), Some("cannot decode"));
        assert_eq!((line.displacement, line.index), (None, 2));
        let json = serde_json::to_value(&line).unwrap();
        assert!(json["displacement"].is_null() && json.get("missing").is_none());
    }

    #[test]
    fn exact_motion_is_measured_in_physical_units() {
        let mut s = DisplacementSensor::new(config()).unwrap();
        let first = s.measure(0, &scene(0.0)).unwrap();
        assert_eq!(first.displacement, Some(0.0));
        assert!((first.scale.unwrap() - 0.74).abs() < 1e-12);
        for shift in [1.0, 12.5, 23.96] {
            let m = s.measure(1, &scene(shift)).unwrap();
            assert!(
                (m.displacement.unwrap() - shift * 0.74).abs() < 1e-9,
                "{m:?}"
            );
            assert!(m.fit_residual_px.unwrap() < 1e-9);
        }
    }

    #[test]
    fn a_needed_marker_seen_twice_is_an_error_not_a_guess() {
        let mut s = DisplacementSensor::new(config()).unwrap();
        s.measure(0, &scene(0.0)).unwrap();
        let mut twice = scene(5.0);
        // A second marker 3 at another place (e.g. 53 px away: 39 µm at 0.74 µm/px).
        twice.insert(0, detection(3, 203.0, 200.0, 40.0));
        let err = s.measure(1, &twice).unwrap_err();
        assert!(
            matches!(err, TrackError::AmbiguousMarker { id: 3, count: 2 }),
            "{err}"
        );
        // An unneeded marker seen twice does not matter.
        let mut other = scene(5.0);
        other.push(detection(99, 500.0, 100.0, 40.0));
        other.push(detection(99, 560.0, 100.0, 40.0));
        assert!(s.measure(2, &other).unwrap().displacement.is_some());
    }

    #[test]
    fn magnification_rotation_and_shift_of_the_whole_view_do_not_bias() {
        let mut s = DisplacementSensor::new(config()).unwrap();
        s.measure(0, &scene(0.0)).unwrap();
        let (ang, zoom) = (0.3f64, 1.37);
        let view = Affine2 {
            linear: nalgebra::Matrix2::new(ang.cos(), -ang.sin(), ang.sin(), ang.cos()) * zoom,
            translation: Vector2::new(40.0, -25.0),
        };
        let moved: Vec<Detection> = scene(10.0).iter().map(|d| warp(d, &view)).collect();
        let m = s.measure(1, &moved).unwrap();
        assert!((m.displacement.unwrap() - 7.4).abs() < 1e-9, "{m:?}");
        assert!((m.scale.unwrap() - 0.74 / zoom).abs() < 1e-9);
    }

    #[test]
    fn affine_model_removes_foreshortening_along_an_oblique_axis() {
        // A tilt about the B–C line compresses y by cos(10°); motion along image y.
        let mut cfg = config();
        cfg.axis = Axis::ImageY;
        cfg.marker_size = Some(40.0 * 0.74);
        let tilt = Affine2 {
            linear: nalgebra::Matrix2::new(1.0, 0.0, 0.0, 10f64.to_radians().cos()),
            translation: Vector2::new(0.0, 30.0),
        };
        let down = |dy: f64| {
            let mut s = scene(0.0);
            s[2] = detection(3, 150.0, 200.0 + dy, 40.0);
            s
        };
        for (model, expect_exact) in [(PlaneModel::Affine, true), (PlaneModel::Similarity, false)] {
            let mut s = DisplacementSensor::new(DisplacementConfig { model, ..cfg }).unwrap();
            s.measure(0, &down(0.0)).unwrap();
            let tilted: Vec<Detection> = down(20.0).iter().map(|d| warp(d, &tilt)).collect();
            let m = s.measure(1, &tilted).unwrap().displacement.unwrap();
            let err = (m - 20.0 * 0.74).abs();
            assert_eq!(err < 1e-6, expect_exact, "{model:?}: {m}");
        }
    }

    #[test]
    fn axis_choice_projects_the_motion() {
        let mut cfg = config();
        cfg.axis = "90".parse().unwrap(); // up on screen
        let mut s = DisplacementSensor::new(cfg).unwrap();
        s.measure(0, &scene(0.0)).unwrap();
        let mut up = scene(0.0);
        up[2] = detection(3, 150.0, 190.0, 40.0); // 10 px up
        let m = s.measure(1, &up).unwrap();
        assert!((m.displacement.unwrap() - 7.4).abs() < 1e-9);
        assert_eq!("bc".parse::<Axis>().unwrap(), Axis::ReferenceLine);
        assert_eq!("X".parse::<Axis>().unwrap(), Axis::ImageX);
        assert!("sideways".parse::<Axis>().is_err());
    }

    #[test]
    fn missing_markers_and_degenerate_references() {
        let mut s = DisplacementSensor::new(config()).unwrap();
        let mut only_bc = scene(0.0);
        only_bc.pop();
        let m = s.measure(0, &only_bc).unwrap();
        assert_eq!(m.displacement, None);
        assert_eq!(m.missing, vec![3]);
        assert!(m.scale.is_some(), "B and C still calibrate the scale");
        assert!(s.reference().is_none());
        s.measure(1, &scene(0.0)).unwrap();
        assert_eq!(s.reference().unwrap().frame, 1);
        let m = s.measure(2, &scene(5.0)[2..]).unwrap();
        assert_eq!(m.missing, vec![7, 8]);
        let collapsed = vec![
            detection(7, 100.0, 300.0, 40.0),
            detection(8, 100.0, 300.0, 40.0),
            detection(3, 150.0, 200.0, 40.0),
        ];
        assert!(matches!(
            s.measure(3, &collapsed),
            Err(TrackError::DegenerateReference { .. })
        ));
        // The bad frame leaves the sensor usable: the next frame is measured as before.
        let m = s.measure(4, &scene(5.0)).unwrap();
        assert!((m.displacement.unwrap() - 5.0 * 0.74).abs() < 1e-9, "{m:?}");
        assert!(m.missing.is_empty());
        assert!(DisplacementSensor::new(DisplacementConfig::new(1, 1, 2, 5.0)).is_err());
        assert!(DisplacementSensor::new(DisplacementConfig::new(1, 2, 3, -5.0)).is_err());
    }
}
