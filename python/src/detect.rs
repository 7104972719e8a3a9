//! `microfid.Detector` and `microfid.Marker`.

use std::time::Instant;

use image::GrayImage;
use microfid_detect::{
    Detection, Detector, DetectorConfig, Polarity, PolarityMode, Smoothing, ThresholdMean,
};
use nalgebra::Point2;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::frame::frame_to_gray;
use crate::{MicrofidError, to_py_err};

/// The detector's parameter names, as `Detector(**config)` takes them (the fields of
/// `DetectorConfig`).
pub const CONFIG_KEYS: [&str; 18] = [
    "polarity",
    "smoothing",
    "threshold_block_size",
    "threshold_mean",
    "threshold_offset",
    "polygon_epsilon_rate",
    "min_side_px",
    "max_perimeter_rate",
    "min_border_distance_px",
    "max_area_mismatch",
    "max_center_offset",
    "touching_candidates",
    "refine_corners",
    "min_cell_contrast",
    "border_tolerance",
    "min_ground_contrast",
    "min_confidence",
    "parallel",
];

fn bad(name: &str, reason: impl std::fmt::Display) -> PyErr {
    MicrofidError::new_err(format!("invalid detector parameter `{name}`: {reason}"))
}

fn parse_polarity(s: &str) -> PyResult<PolarityMode> {
    match s.to_ascii_lowercase().as_str() {
        "auto" => Ok(PolarityMode::Auto),
        "bright" => Ok(PolarityMode::Bright),
        "dark" => Ok(PolarityMode::Dark),
        other => Err(bad(
            "polarity",
            format!("`{other}` is not auto, bright or dark"),
        )),
    }
}

fn parse_threshold_mean(s: &str) -> PyResult<ThresholdMean> {
    match s.to_ascii_lowercase().as_str() {
        "binned" => Ok(ThresholdMean::Binned),
        "exact" => Ok(ThresholdMean::Exact),
        other => Err(bad(
            "threshold_mean",
            format!("`{other}` is not binned or exact"),
        )),
    }
}

fn threshold_mean_name(m: ThresholdMean) -> &'static str {
    match m {
        ThresholdMean::Binned => "binned",
        ThresholdMean::Exact => "exact",
    }
}

fn polarity_mode_name(p: PolarityMode) -> &'static str {
    match p {
        PolarityMode::Auto => "auto",
        PolarityMode::Bright => "bright",
        PolarityMode::Dark => "dark",
    }
}

/// Parses `auto`, `auto:MIN_NOISE`, `none`, `box`, `box:SIZE`, `gaussian:SIGMA`.
fn parse_smoothing(s: &str) -> PyResult<Smoothing> {
    let s = s.trim().to_ascii_lowercase();
    let (kind, arg) = match s.split_once(':') {
        Some((k, a)) => (k.trim(), Some(a.trim())),
        None => (s.as_str(), None),
    };
    let num = |a: &str| {
        a.parse::<f64>()
            .map_err(|_| bad("smoothing", format!("`{a}` is not a number")))
    };
    Ok(match (kind, arg) {
        ("auto", None) => Smoothing::default(),
        ("auto", Some(a)) => Smoothing::Auto {
            min_noise: num(a)? as f32,
        },
        ("none", None) => Smoothing::None,
        ("box", None) => Smoothing::Box { size: 3 },
        ("box", Some(a)) => Smoothing::Box {
            size: a
                .parse::<u32>()
                .map_err(|_| bad("smoothing", format!("box size `{a}` is not an integer")))?,
        },
        ("gaussian", Some(a)) => Smoothing::Gaussian {
            sigma: num(a)? as f32,
        },
        _ => {
            return Err(bad(
                "smoothing",
                format!("`{s}` is not auto, auto:MIN_NOISE, none, box, box:SIZE or gaussian:SIGMA"),
            ));
        }
    })
}

fn smoothing_name(s: Smoothing) -> String {
    match s {
        Smoothing::Auto { min_noise } => format!("auto:{min_noise}"),
        Smoothing::None => "none".to_owned(),
        Smoothing::Box { size } => format!("box:{size}"),
        Smoothing::Gaussian { sigma } => format!("gaussian:{sigma}"),
    }
}

/// Builds a validated [`DetectorConfig`] from keyword arguments (defaults for the others).
///
/// # Errors
/// `TypeError` for an unknown name, [`MicrofidError`] for a value of the wrong type or out of
/// range (the library's message).
pub fn config_from_kwargs(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<DetectorConfig> {
    let mut c = DetectorConfig::default();
    if let Some(kwargs) = kwargs {
        for (key, value) in kwargs.iter() {
            let key: String = key.extract()?;
            macro_rules! get {
                ($t:ty) => {
                    value.extract::<$t>().map_err(|e| bad(&key, e))?
                };
            }
            match key.as_str() {
                "polarity" => c.polarity = parse_polarity(&get!(String))?,
                "smoothing" => c.smoothing = parse_smoothing(&get!(String))?,
                "threshold_block_size" => c.threshold_block_size = get!(u32),
                "threshold_mean" => c.threshold_mean = parse_threshold_mean(&get!(String))?,
                "threshold_offset" => c.threshold_offset = get!(f64),
                "polygon_epsilon_rate" => c.polygon_epsilon_rate = get!(f64),
                "min_side_px" => c.min_side_px = get!(f64),
                "max_perimeter_rate" => c.max_perimeter_rate = get!(f64),
                "min_border_distance_px" => c.min_border_distance_px = get!(f64),
                "max_area_mismatch" => c.max_area_mismatch = get!(f64),
                "max_center_offset" => c.max_center_offset = get!(f64),
                "touching_candidates" => c.touching_candidates = get!(bool),
                "refine_corners" => c.refine_corners = get!(bool),
                "min_cell_contrast" => c.min_cell_contrast = get!(f64),
                "border_tolerance" => c.border_tolerance = get!(u8),
                "min_ground_contrast" => c.min_ground_contrast = get!(f64),
                "min_confidence" => c.min_confidence = get!(f64),
                "parallel" => c.parallel = get!(bool),
                other => {
                    return Err(PyTypeError::new_err(format!(
                        "Detector() got an unexpected keyword argument '{other}' (known: {})",
                        CONFIG_KEYS.join(", ")
                    )));
                }
            }
        }
    }
    c.validate().map_err(to_py_err)?;
    Ok(c)
}

/// A [`DetectorConfig`] as a dict of the keyword arguments that rebuild it.
pub fn config_to_dict<'py>(py: Python<'py>, c: &DetectorConfig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("polarity", polarity_mode_name(c.polarity))?;
    d.set_item("smoothing", smoothing_name(c.smoothing))?;
    d.set_item("threshold_block_size", c.threshold_block_size)?;
    d.set_item("threshold_mean", threshold_mean_name(c.threshold_mean))?;
    d.set_item("threshold_offset", c.threshold_offset)?;
    d.set_item("polygon_epsilon_rate", c.polygon_epsilon_rate)?;
    d.set_item("min_side_px", c.min_side_px)?;
    d.set_item("max_perimeter_rate", c.max_perimeter_rate)?;
    d.set_item("min_border_distance_px", c.min_border_distance_px)?;
    d.set_item("max_area_mismatch", c.max_area_mismatch)?;
    d.set_item("max_center_offset", c.max_center_offset)?;
    d.set_item("touching_candidates", c.touching_candidates)?;
    d.set_item("refine_corners", c.refine_corners)?;
    d.set_item("min_cell_contrast", c.min_cell_contrast)?;
    d.set_item("border_tolerance", c.border_tolerance)?;
    d.set_item("min_ground_contrast", c.min_ground_contrast)?;
    d.set_item("min_confidence", c.min_confidence)?;
    d.set_item("parallel", c.parallel)?;
    Ok(d)
}

/// `microfid.Detector(**config)`: finds markers in frames; keeps its buffers from frame to
/// frame.
#[pyclass(module = "microfid", name = "Detector")]
pub struct PyDetector {
    detector: Detector,
    gray: GrayImage,
    found: Vec<Detection>,
}

impl PyDetector {
    /// The configuration the detector was built with.
    pub fn config(&self) -> &DetectorConfig {
        self.detector.config()
    }
}

#[pymethods]
impl PyDetector {
    /// A detector with `DetectorConfig`'s defaults, changed by the keyword arguments.
    #[new]
    #[pyo3(signature = (**config))]
    fn new(config: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let config = config_from_kwargs(config)?;
        Ok(Self {
            detector: Detector::new(config).map_err(to_py_err)?,
            gray: GrayImage::new(0, 0),
            found: Vec::new(),
        })
    }

    /// Detects the markers in a 2-D `uint8` or `uint16` numpy array (the GIL is released
    /// while detecting).
    fn detect(&mut self, py: Python<'_>, frame: &Bound<'_, PyAny>) -> PyResult<Vec<PyMarker>> {
        frame_to_gray(frame, &mut self.gray)?;
        let Self {
            detector,
            gray,
            found,
        } = self;
        py.detach(|| detector.detect_into(gray, found));
        Ok(self.found.iter().cloned().map(PyMarker::from).collect())
    }

    /// Benchmark baseline (`python/bench.py`): runs `Detector::detect` `repeats` times in Rust
    /// on the frame of the last `detect` call (already converted, same buffers) and returns
    /// the seconds of each run. Not part of the stable API.
    fn _rust_detect_seconds(&mut self, py: Python<'_>, repeats: usize) -> Vec<f64> {
        let Self {
            detector,
            gray,
            found,
        } = self;
        py.detach(|| {
            (0..repeats)
                .map(|_| {
                    let t = Instant::now();
                    detector.detect_into(gray, found);
                    std::hint::black_box(&found);
                    t.elapsed().as_secs_f64()
                })
                .collect()
        })
    }

    /// The parameters, as a dict of `Detector(**config)` keyword arguments.
    #[getter(config)]
    fn config_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config_to_dict(py, self.detector.config())
    }

    fn __repr__(&self) -> String {
        let c = self.detector.config();
        format!(
            "Detector(polarity='{}', smoothing='{}', threshold_block_size={}, threshold_offset={}, ...)",
            polarity_mode_name(c.polarity),
            smoothing_name(c.smoothing),
            c.threshold_block_size,
            c.threshold_offset
        )
    }
}

/// `microfid.Marker`: one decoded marker (the CLI contract's fields).
#[pyclass(module = "microfid", name = "Marker", frozen)]
#[derive(Clone)]
pub struct PyMarker {
    /// The library's detection.
    pub inner: Detection,
}

impl From<Detection> for PyMarker {
    fn from(inner: Detection) -> Self {
        Self { inner }
    }
}

/// Points as an `(n, 2)` float64 numpy array.
pub fn points_array<'py>(py: Python<'py>, pts: &[Point2<f64>]) -> Bound<'py, PyArray2<f64>> {
    let mut a = Array2::<f64>::zeros((pts.len(), 2));
    for (mut row, p) in a.rows_mut().into_iter().zip(pts) {
        row[0] = p.x;
        row[1] = p.y;
    }
    a.into_pyarray(py)
}

/// A 3 × 3 matrix as a float64 numpy array.
pub fn matrix3_array<'py>(
    py: Python<'py>,
    m: &nalgebra::Matrix3<f64>,
) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((3, 3), |(r, c)| m[(r, c)]).into_pyarray(py)
}

/// A slice as a float64 numpy vector.
pub fn vector_array<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    Array1::from(v.to_vec()).into_pyarray(py)
}

#[pymethods]
impl PyMarker {
    /// The marker's ID, 0..=2047.
    #[getter]
    fn id(&self) -> u16 {
        self.inner.id
    }

    /// The four outer corners, `(4, 2)` float64, origin first, counter-clockwise seen face-on.
    #[getter]
    fn corners<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        points_array(py, &self.inner.corners)
    }

    /// The image of the marker's centre (cell point (3, 3)), `(2,)` float64.
    #[getter]
    fn center<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_array(py, &[self.inner.center.x, self.inner.center.y])
    }

    /// Turned by `rotation × 90°` counter-clockwise on screen from upright (0..=3).
    #[getter]
    fn rotation(&self) -> u8 {
        self.inner.rotation
    }

    /// How clearly the cells separated, in [0, 1].
    #[getter]
    fn confidence(&self) -> f64 {
        self.inner.confidence
    }

    /// `"bright"` (bright border on a dark ground) or `"dark"`.
    #[getter]
    fn polarity(&self) -> &'static str {
        match self.inner.polarity {
            Polarity::Bright => "bright",
            Polarity::Dark => "dark",
        }
    }

    /// Cell coordinates (0..=6) → image pixels, 3 × 3 float64, `H[2, 2] = 1`.
    #[getter]
    fn homography<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix3_array(py, &self.inner.homography)
    }

    /// The side a structure of the border's colour touches, as a dict (`side`: 0–3 in the
    /// corner order, side `k` from corner `k` to `k + 1`; `covered`: the share of it left out
    /// of the fit; `placed_by_inner_edge`), or `None` for a marker standing free.
    #[getter]
    fn touching<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.inner
            .touching
            .map(|t| {
                let d = PyDict::new(py);
                d.set_item("side", t.side)?;
                d.set_item("covered", t.covered)?;
                d.set_item("placed_by_inner_edge", t.placed_by_inner_edge)?;
                Ok(d)
            })
            .transpose()
    }

    /// The side an occluder hides, as a dict (`side`: 0–3 as for `touching`, its two corners
    /// extrapolated; `cells`: how many cells were hidden and recovered by the code), or
    /// `None` for a marker whose cells were all read.
    #[getter]
    fn hidden<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.inner
            .hidden
            .map(|h| {
                let d = PyDict::new(py);
                d.set_item("side", h.side)?;
                d.set_item("cells", h.cells)?;
                Ok(d)
            })
            .transpose()
    }

    /// Mean side length on the image, pixels.
    #[getter]
    fn side_px(&self) -> f64 {
        self.inner.side_px()
    }

    /// Maps a point in cell units to image pixels (`None` at the horizon).
    fn cell_to_image(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        self.inner.cell_to_image(u, v).map(|p| (p.x, p.y))
    }

    /// The contract's JSON object (`id`, `corners`, `center`, `rotation`, `confidence`,
    /// `polarity`, `touching` for a marker touching a structure, `hidden` for one partly
    /// hidden) at full precision.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let c: Vec<[f64; 2]> = self.inner.corners.iter().map(|p| [p.x, p.y]).collect();
        d.set_item("id", self.inner.id)?;
        d.set_item("corners", c)?;
        d.set_item("center", [self.inner.center.x, self.inner.center.y])?;
        d.set_item("rotation", self.inner.rotation)?;
        d.set_item("confidence", self.inner.confidence)?;
        d.set_item("polarity", self.polarity())?;
        if let Some(t) = self.touching(py)? {
            d.set_item("touching", t)?;
        }
        if let Some(h) = self.hidden(py)? {
            d.set_item("hidden", h)?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Marker(id={}, center=({:.3}, {:.3}), rotation={}, confidence={:.3}, polarity='{}')",
            self.inner.id,
            self.inner.center.x,
            self.inner.center.y,
            self.inner.rotation,
            self.inner.confidence,
            self.polarity()
        )
    }
}
