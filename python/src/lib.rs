//! Python bindings of microfid (PyO3 + maturin, abi3): the `microfid._native` extension module.
//!
//! The Python package `microfid` (in `pysrc/microfid/`) re-exports everything defined here:
//!
//! - [`detect::PyDetector`] (`microfid.Detector`) and [`detect::PyMarker`] (`microfid.Marker`):
//!   detection on numpy `uint8` / `uint16` 2-D arrays, C-contiguous or strided.
//! - [`calib`]: chessboard detection, calibration (`K`, `dist`, RMS) and marker pose.
//! - [`track`]: the displacement sensor and the monitor, fed one frame at a time or run over
//!   an iterable of frames.
//! - [`frame`]: the one conversion of numpy frames to the detector's 8-bit image, including
//!   the one place that picks the 16-bit scaling ([`frame::GRAY16_SCALING`]).
//!
//! Every error of the Rust library surfaces as `microfid.MicrofidError` (a `ValueError`)
//! carrying the library's message.

use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pub mod calib;
pub mod detect;
pub mod frame;
pub mod track;

create_exception!(
    microfid,
    MicrofidError,
    PyValueError,
    "An error reported by the microfid Rust library (bad parameter, bad frame, failed calibration...)."
);

/// Wraps any library error as a [`MicrofidError`] with the error's message.
pub(crate) fn to_py_err(e: impl std::fmt::Display) -> PyErr {
    MicrofidError::new_err(e.to_string())
}

/// The `microfid._native` module.
#[pymodule]
#[pyo3(name = "_native")]
fn native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("MicrofidError", py.get_type::<MicrofidError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("GRAY16_SCALING", frame::gray16_scaling_name())?;
    m.add_class::<detect::PyDetector>()?;
    m.add_class::<detect::PyMarker>()?;
    m.add_class::<calib::PyCalibration>()?;
    m.add_class::<calib::PyCalibrationView>()?;
    m.add_class::<calib::PyPose>()?;
    m.add_class::<calib::PyPoseSolution>()?;
    m.add_class::<track::PyTrackEvent>()?;
    m.add_class::<track::PyDisplacementSensor>()?;
    m.add_class::<track::PyDisplacementSample>()?;
    m.add_class::<track::PyDisplacementIter>()?;
    m.add_class::<track::PyMonitor>()?;
    m.add_class::<track::PyMonitorRecord>()?;
    m.add_class::<track::PyMonitoredMarker>()?;
    m.add_class::<track::PyRelativePose>()?;
    m.add_class::<track::PyMonitorIter>()?;
    m.add_function(wrap_pyfunction!(frame::load_image, m)?)?;
    m.add_function(wrap_pyfunction!(frame::to_gray8, m)?)?;
    m.add_function(wrap_pyfunction!(calib::find_chessboard, m)?)?;
    m.add_function(wrap_pyfunction!(calib::calibrate_chessboard, m)?)?;
    m.add_function(wrap_pyfunction!(calib::calibrate_points, m)?)?;
    m.add_function(wrap_pyfunction!(calib::estimate_pose, m)?)?;
    Ok(())
}
