//! Chessboard calibration (`microfid.calibrate_chessboard`, `microfid.Calibration`) and
//! marker pose (`microfid.estimate_pose`, `microfid.Pose`).

use microfid_calib::{
    Calibration, CalibrationFlags, CalibrationOptions, CalibrationResult, ChessboardConfig,
    ChessboardSpec, ViewPoints, calibrate,
};
use microfid_camera::frame::Marker;
use microfid_camera::{CameraModel, Pose};
use microfid_pose::{PoseSolution, solve_square_marker};
use nalgebra::{Matrix3, Point2};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::detect::{PyMarker, matrix3_array, points_array, vector_array};
use crate::frame::frame_to_new_gray;
use crate::{MicrofidError, to_py_err};

/// Finds the `cols × rows` inner corners of a chessboard in a frame: `(cols·rows, 2)` float64
/// in OpenCV's order, or `None` when the board is not found.
#[pyfunction]
pub fn find_chessboard<'py>(
    py: Python<'py>,
    frame: &Bound<'py, PyAny>,
    cols: usize,
    rows: usize,
) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
    let gray = frame_to_new_gray(frame)?;
    let spec = ChessboardSpec::new(cols, rows, 1.0).map_err(to_py_err)?;
    let config = ChessboardConfig::default();
    let found = py.detach(|| microfid_calib::find_chessboard(&gray, &spec, &config));
    Ok(found.ok().map(|c| points_array(py, &c)))
}

/// `microfid.CalibrationView`: what became of one frame given to the calibration.
#[pyclass(module = "microfid", name = "CalibrationView", frozen, get_all)]
#[derive(Clone)]
pub struct PyCalibrationView {
    /// Position of the frame in the input.
    pub index: usize,
    /// Whether the board was found and the view used.
    pub used: bool,
    /// RMS reprojection error of this view, pixels (used views).
    pub rms: Option<f64>,
    /// Why the view was not used.
    pub reason: Option<String>,
}

#[pymethods]
impl PyCalibrationView {
    fn __repr__(&self) -> String {
        match (&self.rms, &self.reason) {
            (Some(r), _) => format!(
                "CalibrationView(index={}, used=True, rms={r:.4})",
                self.index
            ),
            (_, Some(why)) => format!(
                "CalibrationView(index={}, used=False, reason={why:?})",
                self.index
            ),
            _ => format!("CalibrationView(index={}, used={})", self.index, self.used),
        }
    }
}

/// `microfid.Calibration`: a calibrated camera, OpenCV-compatible.
#[pyclass(module = "microfid", name = "Calibration", frozen)]
pub struct PyCalibration {
    result: CalibrationResult,
    views: Vec<PyCalibrationView>,
    flags: CalibrationFlags,
}

#[pymethods]
impl PyCalibration {
    /// The camera matrix `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`, 3 × 3 float64.
    #[getter(K)]
    fn k<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix3_array(py, &self.result.camera.camera_matrix())
    }

    /// The contract's name of `K`.
    #[getter]
    fn camera_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.k(py)
    }

    /// OpenCV's `distCoeffs` `(k1, k2, p1, p2, k3)`, float64.
    #[getter]
    fn dist<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_array(py, &self.result.camera.dist_coeffs())
    }

    /// The contract's name of `dist`.
    #[getter]
    fn dist_coeffs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.dist(py)
    }

    /// RMS reprojection error over all points, pixels (OpenCV's definition).
    #[getter]
    fn rms(&self) -> f64 {
        self.result.rms
    }

    /// `(width, height)`, pixels.
    #[getter]
    fn image_size(&self) -> (u32, u32) {
        self.result.image_size
    }

    /// One entry per input frame, in order.
    #[getter]
    fn views(&self) -> Vec<PyCalibrationView> {
        self.views.clone()
    }

    /// Standard deviations of `fx, fy, cx, cy, k1, k2, p1, p2, k3`.
    #[getter]
    fn std_devs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.result.std_devs;
        let d = PyDict::new(py);
        for (k, v) in [
            ("fx", s.fx),
            ("fy", s.fy),
            ("cx", s.cx),
            ("cy", s.cy),
            ("k1", s.k1),
            ("k2", s.k2),
            ("p1", s.p1),
            ("p2", s.p2),
            ("k3", s.k3),
        ] {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    /// The calibration file `microfid calibrate --output` writes (and `detect --calib`
    /// reads), as a JSON string; frames are named `frame0`, `frame1`, ...
    fn to_json(&self) -> PyResult<String> {
        let names: Vec<String> = self
            .views
            .iter()
            .filter(|v| v.used)
            .map(|v| format!("frame{}", v.index))
            .collect();
        Calibration::from_result(&self.result, &names, self.flags)
            .to_json_string()
            .map_err(to_py_err)
    }

    fn __repr__(&self) -> String {
        let k = self.result.camera.camera_matrix();
        format!(
            "Calibration(fx={:.3}, fy={:.3}, cx={:.3}, cy={:.3}, rms={:.4}, views={}/{})",
            k[(0, 0)],
            k[(1, 1)],
            k[(0, 2)],
            k[(1, 2)],
            self.result.rms,
            self.views.iter().filter(|v| v.used).count(),
            self.views.len()
        )
    }
}

/// Calibrates a camera from chessboard views (`cols × rows` inner corners, `square` the
/// side of one square in any length unit). Frames where the board is not found are listed
/// in `views` as unused. Model flags as OpenCV's `CALIB_*`.
#[pyfunction]
#[pyo3(signature = (frames, cols, rows, square, *, fix_aspect_ratio=false, fix_principal_point=false, zero_tangent_dist=false, fix_k1=false, fix_k2=false, fix_k3=false))]
#[allow(clippy::too_many_arguments)]
pub fn calibrate_chessboard(
    py: Python<'_>,
    frames: &Bound<'_, PyAny>,
    cols: usize,
    rows: usize,
    square: f64,
    fix_aspect_ratio: bool,
    fix_principal_point: bool,
    zero_tangent_dist: bool,
    fix_k1: bool,
    fix_k2: bool,
    fix_k3: bool,
) -> PyResult<PyCalibration> {
    let spec = ChessboardSpec::new(cols, rows, square).map_err(to_py_err)?;
    let config = ChessboardConfig::default();
    let mut size: Option<(u32, u32)> = None;
    let mut views = Vec::new();
    let mut points = Vec::new();
    for (index, frame) in frames.try_iter()?.enumerate() {
        let gray = frame_to_new_gray(&frame?)?;
        let dims = gray.dimensions();
        match size {
            None => size = Some(dims),
            Some(s) if s != dims => {
                return Err(MicrofidError::new_err(format!(
                    "frame {index} is {} × {} but the first frame is {} × {}",
                    dims.0, dims.1, s.0, s.1
                )));
            }
            Some(_) => {}
        }
        match py.detach(|| microfid_calib::find_chessboard(&gray, &spec, &config)) {
            Ok(corners) => {
                points.push(ViewPoints {
                    object: spec.object_points(),
                    image: corners,
                });
                views.push(PyCalibrationView {
                    index,
                    used: true,
                    rms: None,
                    reason: None,
                });
            }
            Err(e) => views.push(PyCalibrationView {
                index,
                used: false,
                rms: None,
                reason: Some(format!("board not found ({e})")),
            }),
        }
    }
    let size = size.ok_or_else(|| MicrofidError::new_err("no frames given"))?;
    let flags = CalibrationFlags {
        fix_aspect_ratio,
        fix_principal_point,
        zero_tangent_dist,
        fix_k1,
        fix_k2,
        fix_k3,
        ..CalibrationFlags::default()
    };
    solve(py, points, views, size, flags)
}

/// Runs the solver on the usable views and fills in their RMS.
fn solve(
    py: Python<'_>,
    points: Vec<ViewPoints>,
    mut views: Vec<PyCalibrationView>,
    size: (u32, u32),
    flags: CalibrationFlags,
) -> PyResult<PyCalibration> {
    let options = CalibrationOptions {
        flags,
        ..CalibrationOptions::default()
    };
    let result = py
        .detach(|| calibrate(&points, size, &options))
        .map_err(|e| {
            MicrofidError::new_err(format!(
                "calibration failed ({} of {} views usable): {e}",
                points.len(),
                views.len()
            ))
        })?;
    let mut rms = result.view_rms.iter();
    for v in views.iter_mut().filter(|v| v.used) {
        v.rms = rms.next().copied();
    }
    Ok(PyCalibration {
        result,
        views,
        flags,
    })
}

/// Rows of `n` numbers from a sequence of sequences (an `(m, n)` array).
fn rows_of(obj: &Bound<'_, PyAny>, n: usize, what: &str) -> PyResult<Vec<Vec<f64>>> {
    let rows: Vec<Vec<f64>> = obj
        .extract()
        .map_err(|_| MicrofidError::new_err(format!("{what} must be an (N, {n}) array")))?;
    if let Some(bad) = rows.iter().find(|r| r.len() != n) {
        return Err(MicrofidError::new_err(format!(
            "{what} must be an (N, {n}) array, got a row of {}",
            bad.len()
        )));
    }
    Ok(rows)
}

/// Calibrates a camera from point correspondences, as `cv2.calibrateCamera`: per view, the
/// board's `(N, 3)` object points (`z = 0`) and the `(N, 2)` pixels they were seen at;
/// `image_size = (width, height)`. Model flags as OpenCV's `CALIB_*`.
#[pyfunction]
#[pyo3(signature = (object_points, image_points, image_size, *, fix_aspect_ratio=false, fix_principal_point=false, zero_tangent_dist=false, fix_k1=false, fix_k2=false, fix_k3=false))]
#[allow(clippy::too_many_arguments)]
pub fn calibrate_points(
    py: Python<'_>,
    object_points: Vec<Bound<'_, PyAny>>,
    image_points: Vec<Bound<'_, PyAny>>,
    image_size: (u32, u32),
    fix_aspect_ratio: bool,
    fix_principal_point: bool,
    zero_tangent_dist: bool,
    fix_k1: bool,
    fix_k2: bool,
    fix_k3: bool,
) -> PyResult<PyCalibration> {
    if object_points.len() != image_points.len() {
        return Err(MicrofidError::new_err(format!(
            "{} object point views but {} image point views",
            object_points.len(),
            image_points.len()
        )));
    }
    let mut points = Vec::with_capacity(object_points.len());
    for (o, i) in object_points.iter().zip(&image_points) {
        let object = rows_of(o, 3, "object points")?
            .into_iter()
            .map(|r| nalgebra::Point3::new(r[0], r[1], r[2]))
            .collect();
        let image = rows_of(i, 2, "image points")?
            .into_iter()
            .map(|r| Point2::new(r[0], r[1]))
            .collect();
        points.push(ViewPoints { object, image });
    }
    let views = (0..points.len())
        .map(|index| PyCalibrationView {
            index,
            used: true,
            rms: None,
            reason: None,
        })
        .collect();
    let flags = CalibrationFlags {
        fix_aspect_ratio,
        fix_principal_point,
        zero_tangent_dist,
        fix_k1,
        fix_k2,
        fix_k3,
        ..CalibrationFlags::default()
    };
    solve(py, points, views, image_size, flags)
}

/// `microfid.PoseSolution`: one pose of a marker, marker frame → camera frame.
#[pyclass(module = "microfid", name = "PoseSolution", frozen)]
#[derive(Clone)]
pub struct PyPoseSolution {
    pose: Pose<Marker, microfid_camera::frame::Camera>,
    rms_error_px: f64,
}

impl From<&PoseSolution<Marker>> for PyPoseSolution {
    fn from(s: &PoseSolution<Marker>) -> Self {
        Self {
            pose: s.pose,
            rms_error_px: s.rms_error_px,
        }
    }
}

#[pymethods]
impl PyPoseSolution {
    /// OpenCV's rotation vector, `(3,)` float64.
    #[getter]
    fn rvec<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_array(py, self.pose.rvec().as_slice())
    }

    /// Translation in the marker size's unit, `(3,)` float64.
    #[getter]
    fn tvec<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_array(py, self.pose.tvec().as_slice())
    }

    /// The rotation matrix, 3 × 3 float64.
    #[getter]
    fn rotation_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix3_array(py, self.pose.rotation().matrix())
    }

    /// RMS reprojection error of the four corners, pixels.
    #[getter]
    fn reprojection_error_px(&self) -> f64 {
        self.rms_error_px
    }

    fn __repr__(&self) -> String {
        let (r, t) = (self.pose.rvec(), self.pose.tvec());
        format!(
            "PoseSolution(rvec=[{:.6}, {:.6}, {:.6}], tvec=[{:.6}, {:.6}, {:.6}], reprojection_error_px={:.4})",
            r.x, r.y, r.z, t.x, t.y, t.z, self.rms_error_px
        )
    }
}

/// `microfid.Pose`: both IPPE solutions of a marker's pose (the contract's `pose`).
#[pyclass(module = "microfid", name = "Pose", frozen)]
pub struct PyPose {
    best: PyPoseSolution,
    alternative: Option<PyPoseSolution>,
    error_ratio: f64,
}

#[pymethods]
impl PyPose {
    /// The solution with the lower reprojection error.
    #[getter]
    fn best(&self) -> PyPoseSolution {
        self.best.clone()
    }

    /// The other IPPE solution, unless both coincide.
    #[getter]
    fn alternative(&self) -> Option<PyPoseSolution> {
        self.alternative.clone()
    }

    /// `best.rvec`.
    #[getter]
    fn rvec<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.best.rvec(py)
    }

    /// `best.tvec`.
    #[getter]
    fn tvec<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.best.tvec(py)
    }

    /// `best.reprojection_error_px`.
    #[getter]
    fn reprojection_error_px(&self) -> f64 {
        self.best.rms_error_px
    }

    /// `alternative.reprojection_error_px / best.reprojection_error_px` (≥ 1; `None` when
    /// infinite).
    #[getter]
    fn error_ratio(&self) -> Option<f64> {
        self.error_ratio.is_finite().then_some(self.error_ratio)
    }

    fn __repr__(&self) -> String {
        format!(
            "Pose(best={}, alternative={})",
            self.best.__repr__(),
            self.alternative
                .as_ref()
                .map_or_else(|| "None".to_owned(), PyPoseSolution::__repr__)
        )
    }
}

/// A camera model from an OpenCV `K` (3 × 3) and `dist` (4, 5 or more coefficients, or
/// empty).
pub fn camera_from(k: &[Vec<f64>], dist: &[f64]) -> PyResult<CameraModel> {
    if k.len() != 3 || k.iter().any(|r| r.len() != 3) {
        return Err(MicrofidError::new_err("K must be a 3 × 3 matrix"));
    }
    let m = Matrix3::from_fn(|r, c| k[r][c]);
    CameraModel::from_camera_matrix(&m, dist).map_err(to_py_err)
}

/// Four corners from a `Marker` or anything shaped `(4, 2)`.
fn corners_from(obj: &Bound<'_, PyAny>) -> PyResult<[Point2<f64>; 4]> {
    if let Ok(m) = obj.cast::<PyMarker>() {
        return Ok(m.get().inner.corners);
    }
    let rows: Vec<Vec<f64>> = obj
        .extract()
        .map_err(|_| MicrofidError::new_err("corners must be a Marker or a (4, 2) array"))?;
    if rows.len() != 4 || rows.iter().any(|r| r.len() != 2) {
        return Err(MicrofidError::new_err(format!(
            "corners must be 4 × 2, got {} row(s)",
            rows.len()
        )));
    }
    Ok([0, 1, 2, 3].map(|i| Point2::new(rows[i][0], rows[i][1])))
}

/// The pose of a square marker of side `marker_size` (any unit: `tvec` comes out in it) from
/// its corners (a `Marker` or a `(4, 2)` array in the contract's order), with OpenCV's `K`
/// and `dist`.
#[pyfunction]
#[pyo3(signature = (marker, K, dist, marker_size))]
#[allow(non_snake_case)]
pub fn estimate_pose(
    marker: &Bound<'_, PyAny>,
    K: Vec<Vec<f64>>,
    dist: Vec<f64>,
    marker_size: f64,
) -> PyResult<PyPose> {
    let corners = corners_from(marker)?;
    let camera = camera_from(&K, &dist)?;
    let p = solve_square_marker(&camera, marker_size, &corners).map_err(to_py_err)?;
    Ok(PyPose {
        best: (&p.best).into(),
        alternative: p.alternative.as_ref().map(PyPoseSolution::from),
        error_ratio: p.error_ratio,
    })
}
