//! Monitoring many markers relative to a reference marker (the paper's section 5).
//!
//! Every marker's position and rotation are expressed in the reference marker's own frame
//! (`marker-spec.md`: origin at its origin corner, X and Y along its edges, cell units 0..6
//! over the marker, Z out of the face), so the result does not depend on where the microscope
//! looks or how it is turned. In-plane, the reference marker's image corners tell the map
//! between its plane and the image: either its full homography (exact under perspective) or
//! the affine fit of its four corners (exact under a microscope's weak perspective, and much
//! less noisy far from the reference, since a homography's perspective terms estimated from one
//! small marker grow quadratically with distance).

use microfid_detect::Detection;
use microfid_detect::cells::CELL_SQUARE;
use microfid_detect::codec::SIDE_CELLS;
use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

use microfid_camera::CameraModel;
use microfid_pose::{relative_pose, solve_square_marker};

use crate::geometry::Affine2;
use crate::tracker::TrackEvent;

/// How the image is mapped back into the reference marker's plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InPlaneModel {
    /// The reference marker's homography.
    Homography,
    /// The affine fit of the reference marker's four corners (default).
    #[default]
    Affine,
}

/// Image → reference-marker-plane map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlaneMap {
    /// Inverse homography (image pixels → cell units).
    Homography(nalgebra::Matrix3<f64>),
    /// Inverse affine map.
    Affine(Affine2),
}

impl PlaneMap {
    /// The map for `reference`, or `None` when its corners are degenerate.
    pub fn new(reference: &Detection, model: InPlaneModel) -> Option<Self> {
        match model {
            InPlaneModel::Homography => reference.homography.try_inverse().map(Self::Homography),
            InPlaneModel::Affine => {
                let cells = CELL_SQUARE;
                Affine2::fit_affine(&cells, &reference.corners)
                    .ok()
                    .and_then(|a| a.inverse())
                    .map(Self::Affine)
            }
        }
    }

    /// Maps an image point into the reference plane (cell units).
    pub fn apply(&self, p: &Point2<f64>) -> Option<Point2<f64>> {
        match self {
            Self::Affine(a) => Some(a.apply(p)),
            Self::Homography(h) => {
                microfid_camera::dehomogenize(&(h * nalgebra::Vector3::new(p.x, p.y, 1.0)))
            }
        }
    }
}

/// One marker's in-plane position and rotation relative to the reference marker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct RelativeInPlane {
    /// The marker's ID.
    pub id: u16,
    /// The marker's centre in the reference marker's frame, cell units (the reference's own
    /// centre is (3, 3)).
    pub position_cells: [f64; 2],
    /// The same in physical units (`marker_size / 6` per cell), when the marker size is known.
    pub position: Option<[f64; 2]>,
    /// The angle of the marker's X axis in the reference frame, degrees counter-clockwise seen
    /// face-on, in (−180, 180].
    pub rotation_deg: f64,
    /// The marker's centre on the image, pixels.
    pub image_center: [f64; 2],
}

/// Expresses `marker` in the frame of the reference marker (map from [`PlaneMap::new`]).
/// `marker_size` is the outer side of the markers in physical units, if known.
pub fn relative_in_plane(
    map: &PlaneMap,
    marker: &Detection,
    marker_size: Option<f64>,
) -> Option<RelativeInPlane> {
    let c = map.apply(&marker.center)?;
    let k: Vec<Point2<f64>> = marker
        .corners
        .iter()
        .map(|p| map.apply(p))
        .collect::<Option<_>>()?;
    // The X direction from the two X edges plus the two Y edges turned 90° clockwise (the
    // plane frame is right-handed, so Y is X turned counter-clockwise).
    let cw = |v: Vector2<f64>| Vector2::new(v.y, -v.x);
    let x = (k[1] - k[0]) + (k[2] - k[3]) + cw(k[3] - k[0]) + cw(k[2] - k[1]);
    let mut rotation_deg = x.y.atan2(x.x).to_degrees();
    if rotation_deg <= -180.0 {
        rotation_deg += 360.0;
    }
    Some(RelativeInPlane {
        id: marker.id,
        position_cells: [c.x, c.y],
        position: marker_size.map(|s| [c.x * s / SIDE_CELLS, c.y * s / SIDE_CELLS]),
        rotation_deg,
        image_center: [marker.center.x, marker.center.y],
    })
}

/// A marker's full pose relative to the reference marker (needs a calibrated camera and the
/// marker size): `T_ref←marker = T_cam←ref⁻¹ · T_cam←marker`, each from planar PnP (IPPE,
/// the better of its two solutions).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct RelativePose {
    /// Rotation marker → reference, OpenCV rotation vector, radians.
    pub rvec: [f64; 3],
    /// The marker's origin in the reference marker's frame, marker-size unit.
    pub tvec: [f64; 3],
    /// RMS reprojection error of the marker's own PnP solution, pixels.
    pub reprojection_error_px: f64,
    /// Whether either single-marker PnP was ambiguous (the two IPPE solutions fit almost
    /// equally well: the tilt sign is then uncertain, common for small markers).
    pub ambiguous: bool,
}

/// The full 6-DoF pose of `marker` relative to `reference` (corners through `camera`, markers
/// of outer side `side`); `None` when either PnP fails.
pub fn relative_pose_6dof(
    camera: &CameraModel,
    side: f64,
    reference: &Detection,
    marker: &Detection,
) -> Option<RelativePose> {
    let r = solve_square_marker(camera, side, &reference.corners).ok()?;
    let m = solve_square_marker(camera, side, &marker.corners).ok()?;
    let rel = relative_pose(&r.best.pose, &m.best.pose);
    let (rv, tv) = (rel.rvec(), rel.tvec());
    Some(RelativePose {
        rvec: [rv.x, rv.y, rv.z],
        tvec: [tv.x, tv.y, tv.z],
        reprojection_error_px: m.best.rms_error_px,
        ambiguous: r.is_ambiguous(AMBIGUITY_RATIO) || m.is_ambiguous(AMBIGUITY_RATIO),
    })
}

/// Alternative-to-best reprojection error ratio below which a PnP solution is flagged
/// ambiguous.
pub const AMBIGUITY_RATIO: f64 = 1.5;

/// What to compute for each frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MonitorOptions {
    /// The reference marker's ID (the paper uses ID 1).
    pub reference: u16,
    /// How the image is mapped into the reference plane.
    pub model: InPlaneModel,
    /// The markers' outer side and its unit's symbol (e.g. `(30.0, "um")`), for physical
    /// positions.
    pub marker_size: Option<(f64, String)>,
    /// A calibrated camera: adds the 6-DoF relative pose (needs `marker_size`).
    pub camera: Option<CameraModel>,
}

/// One monitoring message: everything known about one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct MonitorRecord {
    /// Frame index in the sequence (0-based).
    pub index: usize,
    /// Frame name (file name, or `stdin#N`).
    pub frame: String,
    /// Frame time, seconds (see `sequence` for the precedence of time sources).
    pub time: Option<f64>,
    /// The reference marker's ID.
    pub reference: u16,
    /// Whether the reference marker was seen (otherwise `markers` is empty).
    pub reference_seen: bool,
    /// Unit of `position` (`cells` without a marker size).
    pub unit: String,
    /// Every other marker seen, relative to the reference.
    pub markers: Vec<MonitoredMarker>,
    /// IDs seen in the frame, the reference included.
    pub markers_seen: Vec<u16>,
    /// Track events of this frame.
    pub events: Vec<TrackEvent>,
}

/// One message of `microfid monitor`: a frame's record and how long it took, or why the
/// frame gave none.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum MonitorLine {
    /// A processed frame.
    Frame {
        /// Everything known about the frame.
        #[serde(flatten)]
        record: MonitorRecord,
        /// From the frame's arrival to this message, milliseconds.
        latency_ms: f64,
        /// UDP datagrams dropped before this one (only in datagrams, when they may be
        /// dropped).
        #[serde(skip_serializing_if = "Option::is_none")]
        udp_dropped: Option<u64>,
    },
    /// A frame that could not be processed.
    Error {
        /// Frame name.
        frame: String,
        /// Frame index in the sequence (0-based).
        index: usize,
        /// Why, in words.
        error: String,
    },
}

/// One marker in a [`MonitorRecord`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MonitoredMarker {
    /// In-plane position and rotation in the reference frame.
    #[serde(flatten)]
    pub in_plane: RelativeInPlane,
    /// Full relative pose, with a calibration.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose: Option<RelativePose>,
}

/// Builds a frame's record from its detections.
pub fn monitor_record(
    index: usize,
    frame: String,
    time: Option<f64>,
    detections: &[Detection],
    options: &MonitorOptions,
    events: Vec<TrackEvent>,
) -> MonitorRecord {
    let reference = detections.iter().find(|d| d.id == options.reference);
    let map = reference.and_then(|r| PlaneMap::new(r, options.model));
    let size = options.marker_size.as_ref().map(|(s, _)| *s);
    let markers = match (map, reference) {
        (Some(m), Some(r)) => detections
            .iter()
            .filter(|d| d.id != options.reference)
            .filter_map(|d| {
                let in_plane = relative_in_plane(&m, d, size)?;
                let pose = options
                    .camera
                    .as_ref()
                    .zip(size)
                    .and_then(|(cam, s)| relative_pose_6dof(cam, s, r, d));
                Some(MonitoredMarker { in_plane, pose })
            })
            .collect(),
        _ => Vec::new(),
    };
    MonitorRecord {
        index,
        frame,
        time,
        reference: options.reference,
        reference_seen: map.is_some(),
        unit: options
            .marker_size
            .as_ref()
            .map_or_else(|| "cells".to_owned(), |(_, u)| u.clone()),
        markers,
        markers_seen: detections.iter().map(|d| d.id).collect(),
        events,
    }
}

impl MonitorRecord {
    /// The record as one human line: index, time (s), latency (ms), the reference, and per
    /// marker its position (in `unit`, else cells) and rotation, then the track events.
    pub fn human_line(&self, time: f64, latency_ms: f64) -> String {
        let mut text = format!(
            "{:>5} t={time:.3}s {latency_ms:.1}ms ref {}:",
            self.index, self.reference
        );
        if !self.reference_seen {
            text.push_str(" not seen");
        }
        for m in &self.markers {
            let p = m.in_plane.position.unwrap_or(m.in_plane.position_cells);
            text.push_str(&format!(
                " [{} ({:.3}, {:.3}) {} {:.2}°]",
                m.in_plane.id, p[0], p[1], self.unit, m.in_plane.rotation_deg
            ));
        }
        for e in &self.events {
            text.push_str(&format!(" {{{} {}}}", e.id, e.kind));
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::detection;
    use nalgebra::Matrix3;

    /// Turns a detection by `deg` counter-clockwise on screen about its centre.
    fn turned(d: &Detection, deg: f64) -> Detection {
        let (s, c) = deg.to_radians().sin_cos();
        // Counter-clockwise on screen (y down) is the matrix [c s; −s c].
        let r = nalgebra::Matrix2::new(c, s, -s, c);
        let t = d.center.coords - r * d.center.coords;
        let h = Matrix3::new(
            r[(0, 0)],
            r[(0, 1)],
            t.x,
            r[(1, 0)],
            r[(1, 1)],
            t.y,
            0.0,
            0.0,
            1.0,
        );
        let mut out = d.clone();
        out.corners = d.corners.map(|p| Point2::from(r * p.coords + t));
        out.homography = h * d.homography;
        out
    }

    #[test]
    fn positions_and_rotations_in_the_reference_frame() {
        // Reference 1: origin (100, 300), 60 px side → 10 px per cell, Y up on screen.
        let r = detection(1, 100.0, 300.0, 60.0);
        let m = turned(&detection(16, 200.0, 200.0, 60.0), 30.0);
        for model in [InPlaneModel::Affine, InPlaneModel::Homography] {
            let map = PlaneMap::new(&r, model).unwrap();
            let rel = relative_in_plane(&map, &m, Some(30.0)).unwrap();
            // m's centre (230, 170) is 13 cells right and 13 cells up of r's origin.
            assert!((rel.position_cells[0] - 13.0).abs() < 1e-9, "{rel:?}");
            assert!((rel.position_cells[1] - 13.0).abs() < 1e-9);
            assert!((rel.position.unwrap()[0] - 65.0).abs() < 1e-9);
            assert!(
                (rel.rotation_deg - 30.0).abs() < 1e-9,
                "{}",
                rel.rotation_deg
            );
        }
        let own =
            relative_in_plane(&PlaneMap::new(&r, InPlaneModel::Affine).unwrap(), &r, None).unwrap();
        assert!((own.position_cells[0] - 3.0).abs() < 1e-12 && own.rotation_deg.abs() < 1e-9);
        let upside = turned(&m, 150.0);
        let map = PlaneMap::new(&r, InPlaneModel::Affine).unwrap();
        assert!(
            (relative_in_plane(&map, &upside, None).unwrap().rotation_deg - 180.0).abs() < 1e-9
        );
    }

    #[test]
    fn record_without_reference_is_empty() {
        let dets = vec![
            detection(16, 10.0, 100.0, 60.0),
            detection(1, 200.0, 100.0, 60.0),
        ];
        let mut opts = MonitorOptions {
            reference: 1,
            model: InPlaneModel::Affine,
            marker_size: None,
            camera: None,
        };
        let rec = monitor_record(3, "f".into(), Some(0.3), &dets, &opts, vec![]);
        assert!(rec.reference_seen);
        assert_eq!(rec.markers.len(), 1);
        assert!(rec.markers[0].pose.is_none());
        assert_eq!(rec.unit, "cells");
        opts.reference = 5;
        let rec = monitor_record(3, "f".into(), None, &dets, &opts, vec![]);
        assert!(!rec.reference_seen && rec.markers.is_empty());
        assert_eq!(rec.markers_seen, vec![16, 1]);
    }

    #[test]
    fn six_dof_pose_of_coplanar_markers_from_a_calibrated_camera() {
        // Two markers side by side on one face-on plane 2000 px away: the relative pose is a
        // pure translation along the reference's X axis (cell size 10 px = 5 um → side 30 um,
        // 0.5 um per pixel at the plane).
        let camera = CameraModel::pinhole(2000.0, 2000.0, 320.0, 240.0);
        let r = detection(1, 100.0, 300.0, 60.0);
        let m = detection(16, 250.0, 300.0, 60.0);
        let p = relative_pose_6dof(&camera, 30.0, &r, &m).unwrap();
        assert!((p.tvec[0] - 75.0).abs() < 1e-6, "{p:?}");
        assert!(p.tvec[1].abs() < 1e-6 && p.tvec[2].abs() < 1e-6);
        assert!(p.rvec.iter().all(|v| v.abs() < 1e-6));
        let opts = MonitorOptions {
            reference: 1,
            model: InPlaneModel::Homography,
            marker_size: Some((30.0, "um".into())),
            camera: Some(camera),
        };
        let rec = monitor_record(0, "f".into(), None, &[r, m], &opts, vec![]);
        let pos = rec.markers[0].in_plane.position.unwrap();
        assert!((pos[0] - (75.0 + 15.0)).abs() < 1e-9 && (pos[1] - 15.0).abs() < 1e-9);
        assert!(rec.markers[0].pose.is_some());
    }
}
