//! The displacement sensor (`microfid.DisplacementSensor`) and the monitor
//! (`microfid.Monitor`): objects that take frames one at a time (`update`) or run over an
//! iterable of frames (`run`, an iterator of results). Both track markers from frame to
//! frame with `microfid_track::Tracker` (windowed search, events), exactly as
//! `microfid displacement` / `microfid monitor` do.

use image::GrayImage;
use microfid_detect::{Detector, DetectorConfig};
use microfid_track::monitor::monitor_record;
use microfid_track::{
    Axis, DisplacementConfig, DisplacementSensor, EventKind, InPlaneModel, MonitorOptions,
    MonitorRecord, PlaneModel, TrackEvent, Tracker, TrackerConfig,
};
use pyo3::prelude::*;
use pyo3::types::PyIterator;

use crate::calib::camera_from;
use crate::detect::{PyDetector, PyMarker};
use crate::frame::frame_to_gray;
use crate::{MicrofidError, to_py_err};

/// Micrometres per unit for the length units the sensor accepts.
fn um_per_unit(unit: &str) -> PyResult<f64> {
    Ok(match unit {
        "nm" => 1e-3,
        "um" | "µm" => 1.0,
        "mm" => 1e3,
        "cm" => 1e4,
        "m" => 1e6,
        other => {
            return Err(MicrofidError::new_err(format!(
                "unit `{other}` is not nm, um, mm, cm or m"
            )));
        }
    })
}

fn tracker_for(
    detector: Option<PyRef<'_, PyDetector>>,
    windowed: bool,
) -> PyResult<Tracker<Detector>> {
    let config: DetectorConfig = detector.map(|d| d.config().clone()).unwrap_or_default();
    let detector = Detector::new(config).map_err(to_py_err)?;
    Tracker::new(
        detector,
        TrackerConfig {
            windowed,
            ..TrackerConfig::default()
        },
    )
    .map_err(to_py_err)
}

/// `microfid.TrackEvent`: a marker acquired, dropped or reacquired in a frame.
#[pyclass(module = "microfid", name = "TrackEvent", frozen, get_all)]
#[derive(Clone)]
pub struct PyTrackEvent {
    /// Frame index (0-based).
    pub frame: usize,
    /// Marker ID.
    pub id: u16,
    /// `"acquired"`, `"dropped"` or `"reacquired"`.
    pub event: &'static str,
    /// Frames the marker was missing (reacquired only).
    pub missed_frames: Option<usize>,
}

impl From<&TrackEvent> for PyTrackEvent {
    fn from(e: &TrackEvent) -> Self {
        let (event, missed_frames) = match e.kind {
            EventKind::Acquired => ("acquired", None),
            EventKind::Dropped => ("dropped", None),
            EventKind::Reacquired { missed_frames } => ("reacquired", Some(missed_frames)),
        };
        Self {
            frame: e.frame,
            id: e.id,
            event,
            missed_frames,
        }
    }
}

#[pymethods]
impl PyTrackEvent {
    fn __repr__(&self) -> String {
        format!(
            "TrackEvent(frame={}, id={}, event='{}')",
            self.frame, self.id, self.event
        )
    }
}

/// `microfid.DisplacementSample`: one frame's measurement (the contract's displacement line).
#[pyclass(module = "microfid", name = "DisplacementSample", frozen, get_all)]
#[derive(Clone)]
pub struct PyDisplacementSample {
    /// Frame index (0-based, counted by the sensor).
    pub index: usize,
    /// The frame's name, if given.
    pub frame: Option<String>,
    /// Displacement of the moving marker since the reference frame, in `unit`; `None` when a
    /// needed marker is missing or the frame had an error.
    pub displacement: Option<f64>,
    /// The length unit of `displacement`.
    pub unit: String,
    /// The frame's calibration, µm per pixel (from the two fixed markers).
    pub scale_um_per_px: Option<f64>,
    /// The moving marker's centre in the plane frame (origin B, x along B → C), `unit`.
    pub position: Option<(f64, f64)>,
    /// IDs seen in the frame.
    pub markers_seen: Vec<u16>,
    /// Needed markers not seen.
    pub missing: Vec<u16>,
    /// RMS residual of the template fit, pixels.
    pub fit_residual_px: Option<f64>,
    /// B–C distance on the image, pixels.
    pub reference_distance_px: Option<f64>,
    /// Track events of this frame.
    pub events: Vec<PyTrackEvent>,
    /// The library's error for this frame (e.g. B and C collapsing), else `None`.
    pub error: Option<String>,
    /// The markers tracked in this frame.
    pub markers: Vec<PyMarker>,
}

#[pymethods]
impl PyDisplacementSample {
    fn __repr__(&self) -> String {
        format!(
            "DisplacementSample(index={}, displacement={}, unit='{}', missing={:?})",
            self.index,
            self.displacement
                .map_or_else(|| "None".to_owned(), |d| format!("{d:.6}")),
            self.unit,
            self.missing
        )
    }
}

/// `microfid.DisplacementSensor`: the paper's self-calibrated linear displacement sensor.
#[pyclass(module = "microfid", name = "DisplacementSensor")]
pub struct PyDisplacementSensor {
    tracker: Tracker<Detector>,
    sensor: DisplacementSensor,
    gray: GrayImage,
    index: usize,
    unit: String,
    um_per_unit: f64,
}

impl PyDisplacementSensor {
    fn update_impl(
        &mut self,
        py: Python<'_>,
        frame: &Bound<'_, PyAny>,
        name: Option<String>,
    ) -> PyResult<PyDisplacementSample> {
        frame_to_gray(frame, &mut self.gray)?;
        let index = self.index;
        self.index += 1;
        let Self {
            tracker,
            sensor,
            gray,
            ..
        } = self;
        let (tracked, measured) = py.detach(|| {
            let tracked = tracker.process(gray);
            let measured = sensor.measure(index, &tracked.detections);
            (tracked, measured)
        });
        let mut markers_seen: Vec<u16> = tracked.detections.iter().map(|d| d.id).collect();
        markers_seen.sort_unstable();
        let mut sample = PyDisplacementSample {
            index,
            frame: name,
            displacement: None,
            unit: self.unit.clone(),
            scale_um_per_px: None,
            position: None,
            markers_seen,
            missing: Vec::new(),
            fit_residual_px: None,
            reference_distance_px: None,
            events: tracked.events.iter().map(PyTrackEvent::from).collect(),
            error: None,
            markers: tracked
                .detections
                .iter()
                .cloned()
                .map(PyMarker::from)
                .collect(),
        };
        match measured {
            Ok(s) => {
                sample.displacement = s.displacement;
                sample.scale_um_per_px = s.scale.map(|v| v * self.um_per_unit);
                sample.position = s.position.map(|[x, y]| (x, y));
                sample.missing = s.missing;
                sample.fit_residual_px = s.fit_residual_px;
                sample.reference_distance_px = s.reference_distance_px;
            }
            Err(e) => sample.error = Some(e.to_string()),
        }
        Ok(sample)
    }
}

#[pymethods]
impl PyDisplacementSensor {
    /// `reference=(B, C)`: the fixed markers, `reference_distance` apart (in `unit`);
    /// `moving`: the marker on the moving part. `axis`: `"bc"`, `"x"`, `"y"` or an angle in
    /// degrees; `model`: `"similarity"` or `"affine"`; `detector`: a `Detector` whose
    /// parameters to use; `windowed=False` searches every frame whole.
    #[new]
    #[pyo3(signature = (reference, reference_distance, moving, *, unit="um", axis="bc", model="similarity", marker_size=None, windowed=true, detector=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        reference: (u16, u16),
        reference_distance: f64,
        moving: u16,
        unit: &str,
        axis: &str,
        model: &str,
        marker_size: Option<f64>,
        windowed: bool,
        detector: Option<PyRef<'_, PyDetector>>,
    ) -> PyResult<Self> {
        let um_per_unit = um_per_unit(unit)?;
        let mut config =
            DisplacementConfig::new(reference.0, reference.1, moving, reference_distance);
        config.axis = axis.parse::<Axis>().map_err(to_py_err)?;
        config.model = match model.to_ascii_lowercase().as_str() {
            "similarity" => PlaneModel::Similarity,
            "affine" => PlaneModel::Affine,
            other => {
                return Err(MicrofidError::new_err(format!(
                    "model `{other}` is not similarity or affine"
                )));
            }
        };
        config.marker_size = marker_size;
        Ok(Self {
            tracker: tracker_for(detector, windowed)?,
            sensor: DisplacementSensor::new(config).map_err(to_py_err)?,
            gray: GrayImage::new(0, 0),
            index: 0,
            unit: unit.to_owned(),
            um_per_unit,
        })
    }

    /// Measures the next frame (a 2-D `uint8`/`uint16` array). A missing marker or a
    /// degenerate reference is reported in the sample (`missing`, `error`), not raised; a bad
    /// frame raises.
    #[pyo3(signature = (frame, name=None))]
    fn update(
        &mut self,
        py: Python<'_>,
        frame: &Bound<'_, PyAny>,
        name: Option<String>,
    ) -> PyResult<PyDisplacementSample> {
        self.update_impl(py, frame, name)
    }

    /// An iterator of samples, one per frame of `frames` (any iterable of arrays), measured
    /// as they are drawn.
    fn run(slf: Bound<'_, Self>, frames: &Bound<'_, PyAny>) -> PyResult<PyDisplacementIter> {
        Ok(PyDisplacementIter {
            sensor: slf.unbind(),
            frames: frames.try_iter()?.unbind(),
        })
    }

    /// Frames measured so far.
    #[getter]
    fn frames_seen(&self) -> usize {
        self.index
    }
}

/// The iterator returned by `DisplacementSensor.run`.
#[pyclass(module = "microfid", name = "DisplacementIter")]
pub struct PyDisplacementIter {
    sensor: Py<PyDisplacementSensor>,
    frames: Py<PyIterator>,
}

#[pymethods]
impl PyDisplacementIter {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__(&self, py: Python<'_>) -> PyResult<Option<PyDisplacementSample>> {
        let mut frames = self.frames.bind(py).clone();
        match frames.next() {
            None => Ok(None),
            Some(frame) => {
                let frame = frame?;
                let mut sensor = self.sensor.bind(py).try_borrow_mut()?;
                sensor.update_impl(py, &frame, None).map(Some)
            }
        }
    }
}

/// `microfid.RelativePose`: a marker's 6-DoF pose in the reference marker's frame.
#[pyclass(module = "microfid", name = "RelativePose", frozen, get_all)]
#[derive(Clone)]
pub struct PyRelativePose {
    /// Rotation vector (OpenCV's convention).
    pub rvec: (f64, f64, f64),
    /// Translation, marker-size unit.
    pub tvec: (f64, f64, f64),
    /// Worse of the two markers' RMS reprojection errors, pixels.
    pub reprojection_error_px: f64,
    /// Whether either marker's PnP was ambiguous.
    pub ambiguous: bool,
}

/// `microfid.MonitoredMarker`: one marker relative to the reference marker.
#[pyclass(module = "microfid", name = "MonitoredMarker", frozen, get_all)]
#[derive(Clone)]
pub struct PyMonitoredMarker {
    /// Marker ID.
    pub id: u16,
    /// Centre in the reference marker's frame, cell units.
    pub position_cells: (f64, f64),
    /// The same in the marker-size unit, with `marker_size`.
    pub position: Option<(f64, f64)>,
    /// Angle of the marker's X axis in the reference frame, degrees CCW, (−180, 180].
    pub rotation_deg: f64,
    /// Centre on the image, pixels.
    pub image_center: (f64, f64),
    /// 6-DoF relative pose, with a calibration and a marker size.
    pub pose: Option<PyRelativePose>,
}

#[pymethods]
impl PyMonitoredMarker {
    fn __repr__(&self) -> String {
        format!(
            "MonitoredMarker(id={}, position_cells=({:.4}, {:.4}), rotation_deg={:.4})",
            self.id, self.position_cells.0, self.position_cells.1, self.rotation_deg
        )
    }
}

/// `microfid.MonitorRecord`: one monitor message (the contract's fields).
#[pyclass(module = "microfid", name = "MonitorRecord", frozen, get_all)]
#[derive(Clone)]
pub struct PyMonitorRecord {
    /// Frame index (0-based).
    pub index: usize,
    /// Frame name (given, or `frame#N`).
    pub frame: String,
    /// Frame time, seconds, if given.
    pub time: Option<f64>,
    /// The reference marker's ID.
    pub reference: u16,
    /// Whether the reference marker was seen.
    pub reference_seen: bool,
    /// Unit of `position` (`cells` without a marker size).
    pub unit: String,
    /// Every other marker seen.
    pub markers: Vec<PyMonitoredMarker>,
    /// IDs seen, the reference included.
    pub markers_seen: Vec<u16>,
    /// Track events of this frame.
    pub events: Vec<PyTrackEvent>,
}

impl From<MonitorRecord> for PyMonitorRecord {
    fn from(r: MonitorRecord) -> Self {
        let pair = |a: [f64; 2]| (a[0], a[1]);
        Self {
            index: r.index,
            frame: r.frame,
            time: r.time,
            reference: r.reference,
            reference_seen: r.reference_seen,
            unit: r.unit,
            markers: r
                .markers
                .iter()
                .map(|m| PyMonitoredMarker {
                    id: m.in_plane.id,
                    position_cells: pair(m.in_plane.position_cells),
                    position: m.in_plane.position.map(pair),
                    rotation_deg: m.in_plane.rotation_deg,
                    image_center: pair(m.in_plane.image_center),
                    pose: m.pose.as_ref().map(|p| PyRelativePose {
                        rvec: (p.rvec[0], p.rvec[1], p.rvec[2]),
                        tvec: (p.tvec[0], p.tvec[1], p.tvec[2]),
                        reprojection_error_px: p.reprojection_error_px,
                        ambiguous: p.ambiguous,
                    }),
                })
                .collect(),
            markers_seen: r.markers_seen,
            events: r.events.iter().map(PyTrackEvent::from).collect(),
        }
    }
}

#[pymethods]
impl PyMonitorRecord {
    fn __repr__(&self) -> String {
        format!(
            "MonitorRecord(index={}, reference_seen={}, markers_seen={:?})",
            self.index, self.reference_seen, self.markers_seen
        )
    }
}

/// `microfid.Monitor`: every marker's position relative to a reference marker, frame by frame.
#[pyclass(module = "microfid", name = "Monitor")]
pub struct PyMonitor {
    tracker: Tracker<Detector>,
    options: MonitorOptions,
    gray: GrayImage,
    index: usize,
}

impl PyMonitor {
    fn update_impl(
        &mut self,
        py: Python<'_>,
        frame: &Bound<'_, PyAny>,
        time: Option<f64>,
        name: Option<String>,
    ) -> PyResult<PyMonitorRecord> {
        frame_to_gray(frame, &mut self.gray)?;
        let index = self.index;
        self.index += 1;
        let name = name.unwrap_or_else(|| format!("frame#{index}"));
        let Self {
            tracker,
            options,
            gray,
            ..
        } = self;
        let record = py.detach(|| {
            let tracked = tracker.process(gray);
            monitor_record(
                index,
                name,
                time,
                &tracked.detections,
                options,
                tracked.events,
            )
        });
        Ok(record.into())
    }
}

#[pymethods]
impl PyMonitor {
    /// `reference`: the reference marker's ID. `marker_size` (in `unit`) adds physical
    /// positions; with `K` and `dist` too, 6-DoF poses. `in_plane`: `"affine"` or
    /// `"homography"`.
    #[new]
    #[pyo3(signature = (reference, *, marker_size=None, unit="um", in_plane="affine", K=None, dist=None, windowed=true, detector=None))]
    #[allow(clippy::too_many_arguments, non_snake_case)]
    fn new(
        reference: u16,
        marker_size: Option<f64>,
        unit: &str,
        in_plane: &str,
        K: Option<Vec<Vec<f64>>>,
        dist: Option<Vec<f64>>,
        windowed: bool,
        detector: Option<PyRef<'_, PyDetector>>,
    ) -> PyResult<Self> {
        let model = match in_plane.to_ascii_lowercase().as_str() {
            "affine" => InPlaneModel::Affine,
            "homography" => InPlaneModel::Homography,
            other => {
                return Err(MicrofidError::new_err(format!(
                    "in_plane `{other}` is not affine or homography"
                )));
            }
        };
        if let Some(s) = marker_size
            && !(s.is_finite() && s > 0.0)
        {
            return Err(MicrofidError::new_err(format!(
                "marker_size must be positive, got {s}"
            )));
        }
        let camera = match (K, dist) {
            (Some(k), d) => {
                if marker_size.is_none() {
                    return Err(MicrofidError::new_err(
                        "a pose needs marker_size as well as K",
                    ));
                }
                Some(camera_from(&k, &d.unwrap_or_default())?)
            }
            (None, Some(_)) => return Err(MicrofidError::new_err("dist given without K")),
            (None, None) => None,
        };
        Ok(Self {
            tracker: tracker_for(detector, windowed)?,
            options: MonitorOptions {
                reference,
                model,
                marker_size: marker_size.map(|s| (s, unit.to_owned())),
                camera,
            },
            gray: GrayImage::new(0, 0),
            index: 0,
        })
    }

    /// The record of the next frame (a 2-D `uint8`/`uint16` array).
    #[pyo3(signature = (frame, time=None, name=None))]
    fn update(
        &mut self,
        py: Python<'_>,
        frame: &Bound<'_, PyAny>,
        time: Option<f64>,
        name: Option<String>,
    ) -> PyResult<PyMonitorRecord> {
        self.update_impl(py, frame, time, name)
    }

    /// An iterator of records, one per frame of `frames` (any iterable of arrays).
    fn run(slf: Bound<'_, Self>, frames: &Bound<'_, PyAny>) -> PyResult<PyMonitorIter> {
        Ok(PyMonitorIter {
            monitor: slf.unbind(),
            frames: frames.try_iter()?.unbind(),
        })
    }

    /// Frames processed so far.
    #[getter]
    fn frames_seen(&self) -> usize {
        self.index
    }
}

/// The iterator returned by `Monitor.run`.
#[pyclass(module = "microfid", name = "MonitorIter")]
pub struct PyMonitorIter {
    monitor: Py<PyMonitor>,
    frames: Py<PyIterator>,
}

#[pymethods]
impl PyMonitorIter {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__(&self, py: Python<'_>) -> PyResult<Option<PyMonitorRecord>> {
        let mut frames = self.frames.bind(py).clone();
        match frames.next() {
            None => Ok(None),
            Some(frame) => {
                let frame = frame?;
                let mut monitor = self.monitor.bind(py).try_borrow_mut()?;
                monitor.update_impl(py, &frame, None, None).map(Some)
            }
        }
    }
}
