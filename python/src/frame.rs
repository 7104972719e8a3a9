//! numpy frames → the detector's 8-bit [`GrayImage`], and image files → numpy arrays.
//!
//! A frame is a 2-D numpy array of `uint8` or `uint16`, C-contiguous or strided (a crop, a
//! transposed view, every other row, ...). It is copied once into a buffer the caller keeps
//! from frame to frame (no allocation after the first frame of a size): a C-contiguous frame
//! by one `memcpy`, a strided one row by row (each row by `memcpy` when its pixels are
//! adjacent). The copy is also what lets detection run with the GIL released: the detector
//! never reads memory that Python code could change meanwhile.
//!
//! 16-bit frames go through `microfid_threshold::to_gray_into`, the library's one conversion,
//! with [`GRAY16_SCALING`].

use image::{DynamicImage, GrayImage, ImageBuffer, Luma};
use microfid_threshold::{Gray16Scaling, rgb16_to_gray16, to_gray, to_gray_into};
use numpy::ndarray::{Array2, ArrayView2};
use numpy::{IntoPyArray, PyReadonlyArray2, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;

use crate::{MicrofidError, to_py_err};

/// How 16-bit frames are mapped to the detector's 8 bits: the library's one rule
/// ([`Gray16Scaling::Auto`], the default of `microfid_threshold`, the CLI and the trackers): a
/// fixed scale from the frame's effective bit depth (8, 10, 12, 14 or 16, a few hot pixels
/// ignored), so a 12-bit camera's frames use the whole 8-bit range and a frame's content
/// never changes the mapping (unlike `MinMax`). Every 16-bit path of this crate (detection,
/// calibration, the trackers, `to_gray8`) calls [`frame_to_gray`], which uses this constant and
/// nothing else. Each array is mapped by its own depth; a camera's depth does not change from
/// frame to frame.
pub const GRAY16_SCALING: Gray16Scaling = Gray16Scaling::Auto;

/// [`GRAY16_SCALING`]'s name (its `Debug` form, e.g. `Auto`), exported to Python as
/// `microfid.GRAY16_SCALING`.
pub fn gray16_scaling_name() -> String {
    format!("{GRAY16_SCALING:?}")
}

/// Width and height of a 2-D array of shape `(rows, cols)`, checked non-empty and within
/// `u32`.
fn dimensions(shape: &[usize]) -> PyResult<(u32, u32)> {
    let [h, w] = shape else {
        return Err(MicrofidError::new_err(format!(
            "a frame must be a 2-D array (rows, cols), got {} dimension(s)",
            shape.len()
        )));
    };
    if *w == 0 || *h == 0 {
        return Err(MicrofidError::new_err(format!(
            "the frame is empty ({w} × {h})"
        )));
    }
    let w32 = u32::try_from(*w).map_err(|_| MicrofidError::new_err("frame too wide"))?;
    let h32 = u32::try_from(*h).map_err(|_| MicrofidError::new_err("frame too tall"))?;
    Ok((w32, h32))
}

/// Copies a 2-D view row by row into `out` (`rows × cols` values, row-major).
fn copy_rows<T: Copy>(view: ArrayView2<'_, T>, out: &mut [T]) {
    let cols = view.ncols();
    for (dst, row) in out.chunks_exact_mut(cols).zip(view.rows()) {
        match row.as_slice() {
            Some(src) => dst.copy_from_slice(src),
            None => {
                for (d, &s) in dst.iter_mut().zip(row.iter()) {
                    *d = s;
                }
            }
        }
    }
}

/// Copies a numpy frame into `dst` as the detector's 8-bit image (resizing `dst` when the
/// frame's size changed). `uint8` is copied as is; `uint16` goes through
/// `microfid_threshold::to_gray_into` with [`GRAY16_SCALING`].
///
/// # Errors
/// `TypeError` for objects that are not numpy arrays; [`MicrofidError`] for other dtypes,
/// other numbers of dimensions and empty frames.
pub fn frame_to_gray(frame: &Bound<'_, PyAny>, dst: &mut GrayImage) -> PyResult<()> {
    let untyped = frame.cast::<PyUntypedArray>().map_err(|_| {
        let ty = frame
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "?".to_owned());
        PyTypeError::new_err(format!(
            "a frame must be a 2-D numpy array of uint8 or uint16, got {ty}"
        ))
    })?;
    let (w, h) = dimensions(untyped.shape())?;
    if dst.dimensions() != (w, h) {
        *dst = GrayImage::new(w, h);
    }
    // `as_slice` also accepts Fortran-ordered arrays (column-major memory): only a
    // C-contiguous frame is copied in one piece.
    let c_order = untyped.is_c_contiguous();
    if let Ok(a) = frame.extract::<PyReadonlyArray2<'_, u8>>() {
        let out: &mut [u8] = dst;
        match a.as_slice() {
            Ok(src) if c_order => out.copy_from_slice(src),
            _ => copy_rows(a.as_array(), out),
        }
        return Ok(());
    }
    if let Ok(a) = frame.extract::<PyReadonlyArray2<'_, u16>>() {
        let raw = match a.as_slice() {
            Ok(src) if c_order => src.to_vec(),
            _ => {
                let mut v = vec![0_u16; w as usize * h as usize];
                copy_rows(a.as_array(), &mut v);
                v
            }
        };
        let buf = ImageBuffer::<Luma<u16>, Vec<u16>>::from_raw(w, h, raw)
            .ok_or_else(|| MicrofidError::new_err("frame buffer size mismatch"))?;
        return to_gray_into(&DynamicImage::ImageLuma16(buf), GRAY16_SCALING, dst)
            .map_err(to_py_err);
    }
    let dtype = untyped
        .dtype()
        .str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".to_owned());
    Err(MicrofidError::new_err(format!(
        "a frame must be a 2-D array of uint8 or uint16 (native byte order), got dtype {dtype}"
    )))
}

/// A fresh 8-bit image of a numpy frame (see [`frame_to_gray`]).
pub fn frame_to_new_gray(frame: &Bound<'_, PyAny>) -> PyResult<GrayImage> {
    let mut g = GrayImage::new(0, 0);
    frame_to_gray(frame, &mut g)?;
    Ok(g)
}

/// A [`GrayImage`] as a new `(height, width)` `uint8` numpy array.
pub fn gray_to_numpy<'py>(py: Python<'py>, g: GrayImage) -> PyResult<Bound<'py, PyAny>> {
    let (w, h) = g.dimensions();
    let a = Array2::from_shape_vec((h as usize, w as usize), g.into_raw()).map_err(to_py_err)?;
    Ok(a.into_pyarray(py).into_any())
}

/// The 8-bit image the detector sees for `frame`: a `uint8` frame unchanged, a `uint16` frame
/// scaled by the library's 16-bit rule (`microfid.GRAY16_SCALING`).
#[pyfunction]
pub fn to_gray8<'py>(py: Python<'py>, frame: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let g = frame_to_new_gray(frame)?;
    gray_to_numpy(py, g)
}

/// Reads an image file (PNG, JPEG, TIFF, PGM/PPM) as a 2-D numpy array: `uint16` for 16-bit
/// files (colour ones reduced to luma by `microfid_threshold::rgb16_to_gray16`), `uint8`
/// otherwise (colour reduced by `microfid_threshold::to_gray`, OpenCV's weights).
#[pyfunction]
pub fn load_image<'py>(py: Python<'py>, path: std::path::PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let img = py
        .detach(|| image::open(&path))
        .map_err(|e| MicrofidError::new_err(format!("cannot read {}: {e}", path.display())))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let sixteen: Option<Vec<u16>> = match &img {
        DynamicImage::ImageLuma16(b) => Some(b.as_raw().clone()),
        DynamicImage::ImageLumaA16(b) => Some(b.as_raw().chunks_exact(2).map(|p| p[0]).collect()),
        DynamicImage::ImageRgb16(b) => Some(
            b.as_raw()
                .chunks_exact(3)
                .map(|p| rgb16_to_gray16(p[0], p[1], p[2]))
                .collect(),
        ),
        DynamicImage::ImageRgba16(b) => Some(
            b.as_raw()
                .chunks_exact(4)
                .map(|p| rgb16_to_gray16(p[0], p[1], p[2]))
                .collect(),
        ),
        _ => None,
    };
    match sixteen {
        Some(v) => {
            let a = Array2::from_shape_vec((h, w), v).map_err(to_py_err)?;
            Ok(a.into_pyarray(py).into_any())
        }
        None => {
            // 8-bit or float: the library's conversion (the 16-bit scaling is unused here).
            let g = to_gray(&img, Gray16Scaling::default()).map_err(to_py_err)?;
            gray_to_numpy(py, g)
        }
    }
}
