//! The C API of microfid: a detector, a tracker and the displacement sensor behind plain C
//! functions, for camera software written in C, C++ or anything with a C FFI.
//!
//! The header `include/microfid.h` is generated from this file by cbindgen
//! (`crates/microfid-capi/check-header.sh` checks that the committed one is current); the
//! functions are documented there and in `docs/c-api.md`.
//!
//! Conventions of every function:
//!
//! * It returns a [`MicrofidStatus`]; on failure, [`microfid_last_error_message`] says why
//!   (per thread, until the next failing call on that thread).
//! * A null pointer where an object is required gives [`MicrofidStatus::NullPointer`], never a
//!   crash; a panic inside the library is caught and reported as [`MicrofidStatus::Panic`]
//!   (it never unwinds into C).
//! * Objects (`MicrofidDetector`, `MicrofidTracker`, `MicrofidDisplacement`, `MicrofidImage`) are
//!   created by a `*_new` / `*_load` function and released by the matching `*_free`, which
//!   accepts null. An object may be used from one thread at a time.
//! * Pixel buffers are borrowed for the duration of the call only: rows of `width` pixels,
//!   `stride_bytes` apart (≥ the row's size), 8-bit or 16-bit (native byte order, no alignment
//!   required). 16-bit buffers are mapped to 8 bits by the rule of
//!   [`microfid_threshold::frame`]: a fixed scale from the bit depth — the config's
//!   `bit_depth`, or (0) the effective depth of the first 16-bit frame the object sees, kept
//!   for all later frames.
//! * Coordinates are pixels, OpenCV's convention (the centre of the top-left pixel is (0, 0));
//!   corners are origin first, counter-clockwise seen face-on (`marker-spec.md`). Field names
//!   are those of `microfid detect --json` (`cli-contract.md`).

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};

use image::{DynamicImage, GrayImage, ImageBuffer, Luma};
use microfid_detect::{Detection, Detector, DetectorConfig, Polarity, PolarityMode, Smoothing};
use microfid_threshold::{FrameError, FrameLoader};
use microfid_track::{DisplacementConfig, DisplacementSensor, Tracker, TrackerConfig};

/// What a call did. `MICROFID_STATUS_OK` (0) is success; every other value is an error whose
/// message [`microfid_last_error_message`] gives.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MicrofidStatus {
    /// Success.
    Ok = 0,
    /// A required pointer argument was null.
    NullPointer = 1,
    /// An argument is out of range (size, stride, index, bit depth, enum value, IDs).
    InvalidArgument = 2,
    /// The detector or sensor configuration was rejected.
    InvalidConfig = 3,
    /// A file could not be read.
    Io = 4,
    /// A file is not a decodable image, or its pixels cannot be converted.
    Decode = 5,
    /// The displacement sensor failed on a frame (degenerate reference or fit).
    Measurement = 6,
    /// The library panicked (a bug: please report it); the object may be left unusable.
    Panic = 7,
}

/// `MicrofidConfig::polarity`: look for both printings in one pass.
pub const MICROFID_POLARITY_AUTO: u32 = 0;
/// `MicrofidConfig::polarity` and `MicrofidMarker::polarity`: a bright border on a dark ground
/// (gold on silicon).
pub const MICROFID_POLARITY_BRIGHT: u32 = 1;
/// `MicrofidConfig::polarity` and `MicrofidMarker::polarity`: a dark border on a bright ground
/// (ink on paper).
pub const MICROFID_POLARITY_DARK: u32 = 2;

/// `MicrofidConfig::smoothing`: a 3 × 3 box filter on frames whose estimated noise is at least
/// 3 grey levels, none on quieter ones (the default).
pub const MICROFID_SMOOTHING_AUTO: u32 = 0;
/// `MicrofidConfig::smoothing`: no smoothing.
pub const MICROFID_SMOOTHING_NONE: u32 = 1;
/// `MicrofidConfig::smoothing`: a Gaussian blur of `smoothing_sigma` pixels.
pub const MICROFID_SMOOTHING_GAUSSIAN: u32 = 2;

/// Detector parameters. Start from [`microfid_config_default`] and change fields; the defaults
/// are those of the `microfid` CLI and of `DetectorConfig::default()`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MicrofidConfig {
    /// `MICROFID_POLARITY_AUTO`, `_BRIGHT` or `_DARK`.
    pub polarity: u32,
    /// `MICROFID_SMOOTHING_AUTO`, `_NONE` or `_GAUSSIAN`.
    pub smoothing: u32,
    /// Gaussian σ in pixels (> 0) when `smoothing` is `MICROFID_SMOOTHING_GAUSSIAN`.
    pub smoothing_sigma: f32,
    /// Adaptive-threshold block size, odd, pixels (≥ 3).
    pub threshold_block_size: u32,
    /// How far (grey levels) marker pixels stand out from their local mean.
    pub threshold_offset: f64,
    /// Smallest marker side worth decoding, pixels.
    pub min_side_px: f64,
    /// Smallest cell-reading confidence of a reported marker, in [0, 1].
    pub min_confidence: f64,
    /// Refine corners to subpixel accuracy (1) or not (0).
    pub refine_corners: bool,
    /// Use several threads inside a frame (1) or not (0).
    pub parallel: bool,
    /// Bit depth of 16-bit buffers, 1..=16; 0: the effective depth (8, 10, 12, 14 or 16, hot
    /// pixels ignored) of the first 16-bit frame, kept for all later ones.
    pub bit_depth: u32,
}

/// One marker, with the field names of `microfid detect --json`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MicrofidMarker {
    /// The marker's ID, 0..=2047.
    pub id: u16,
    /// `MICROFID_POLARITY_BRIGHT` or `MICROFID_POLARITY_DARK`: the border colour it was found
    /// with.
    pub polarity: u32,
    /// The four outer corners `[x, y]`, pixels: origin first, counter-clockwise seen face-on.
    pub corners: [[f64; 2]; 4],
    /// The image of the marker's centre (cell point (3, 3)) `[x, y]`, pixels.
    pub center: [f64; 2],
    /// The marker appears turned by `rotation × 90°` counter-clockwise from upright (0..=3).
    pub rotation: u8,
    /// How clearly the cells separated, in [0, 1].
    pub confidence: f64,
    /// The side (0..=3; side `k` runs from `corners[k]` to `corners[k + 1]`) that a structure
    /// of the border's colour touches (a gold trace or pad against a gold marker), or -1 when
    /// the marker's outline was a quadrilateral (`touching` of `microfid detect --json`).
    pub touching_side: i32,
    /// Share (0–1) of that side covered by the structure and left out of the corner fit; 0
    /// without one.
    pub touching_covered: f64,
    /// 1 when that side was placed by the inner edge of the border (more than half of it
    /// covered; its two corners are less precise), 0 otherwise.
    pub touching_placed_by_inner_edge: bool,
    /// The side (0..=3, as `touching_side`) an occluder hides (a probe tip or gripper jaw),
    /// when the marker was read from its visible cells (its two corners on that side are
    /// extrapolated, `hidden` of `microfid detect --json`), or -1.
    pub hidden_side: i32,
    /// How many of the 36 cells were hidden and recovered by the code; 0 without an occluder.
    pub hidden_cells: u8,
}

/// One frame's displacement measurement (the paper's self-calibrated sensor).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MicrofidDisplacementSample {
    /// 1 when `displacement` is valid (A, B and C all seen), 0 otherwise.
    pub valid: bool,
    /// A's displacement since the reference frame along the axis, in the unit of the reference
    /// distance (NaN when not valid).
    pub displacement: f64,
    /// The frame's calibration, unit per pixel (NaN unless B and C were both seen).
    pub scale: f64,
    /// RMS residual of the template fit, pixels (NaN when not fitted).
    pub fit_residual_px: f64,
    /// How many of A, B, C were not seen.
    pub missing_count: u32,
    /// The IDs not seen (the first `missing_count` entries).
    pub missing: [u16; 3],
}

/// A marker detector with its buffers and the results of its last frame.
pub struct MicrofidDetector {
    detector: Detector,
    frames: FrameBuffer,
    markers: Vec<Detection>,
}

/// A tracker: a detector searching near where each marker was, frame after frame.
pub struct MicrofidTracker {
    tracker: Tracker<Detector>,
    frames: FrameBuffer,
    markers: Vec<Detection>,
}

/// The displacement sensor: two fixed markers B, C at a known distance, a moving marker A.
pub struct MicrofidDisplacement {
    sensor: DisplacementSensor,
    frames_measured: usize,
}

/// An 8-bit grey image loaded from a file by the library's frame loader.
pub struct MicrofidImage {
    image: GrayImage,
}

// ---------------------------------------------------------------------------------------------
// Errors and the panic guard.

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// An error on its way to C: a status and a message.
struct Failure(MicrofidStatus, String);

impl Failure {
    fn null(what: &str) -> Self {
        Failure(MicrofidStatus::NullPointer, format!("`{what}` is null"))
    }
    fn arg(message: impl Into<String>) -> Self {
        Failure(MicrofidStatus::InvalidArgument, message.into())
    }
}

impl From<FrameError> for Failure {
    fn from(e: FrameError) -> Self {
        let status = match e {
            FrameError::Io { .. } => MicrofidStatus::Io,
            FrameError::InvalidBitDepth(_) => MicrofidStatus::InvalidArgument,
            _ => MicrofidStatus::Decode,
        };
        Failure(status, e.to_string())
    }
}

fn set_last_error(message: &str) {
    let c = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|slot| *slot.borrow_mut() = c);
}

/// Runs `body`, turning its error or panic into a status and the thread's last message.
fn guard(body: impl FnOnce() -> Result<(), Failure>) -> MicrofidStatus {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => MicrofidStatus::Ok,
        Ok(Err(Failure(status, message))) => {
            set_last_error(&message);
            status
        }
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_last_error(&format!("internal error (panic): {what}"));
            MicrofidStatus::Panic
        }
    }
}

/// The message of the last failed call on this thread ("" if none): a NUL-terminated UTF-8
/// string owned by the library, valid until the next failing call on the same thread.
#[unsafe(no_mangle)]
pub extern "C" fn microfid_last_error_message() -> *const c_char {
    LAST_ERROR.with(|slot| slot.borrow().as_ptr())
}

/// The library's version, e.g. "0.1.0" (a static NUL-terminated string).
#[unsafe(no_mangle)]
pub extern "C" fn microfid_version() -> *const c_char {
    static VERSION: &CStr =
        match CStr::from_bytes_with_nul(concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes()) {
            Ok(v) => v,
            Err(_) => c"unknown",
        };
    VERSION.as_ptr()
}

// ---------------------------------------------------------------------------------------------
// Configuration.

/// The default configuration (that of the CLI and `DetectorConfig::default()`).
#[unsafe(no_mangle)]
pub extern "C" fn microfid_config_default() -> MicrofidConfig {
    let d = DetectorConfig::default();
    MicrofidConfig {
        polarity: MICROFID_POLARITY_AUTO,
        smoothing: MICROFID_SMOOTHING_AUTO,
        smoothing_sigma: 1.0,
        threshold_block_size: d.threshold_block_size,
        threshold_offset: d.threshold_offset,
        min_side_px: d.min_side_px,
        min_confidence: d.min_confidence,
        refine_corners: d.refine_corners,
        parallel: d.parallel,
        bit_depth: 0,
    }
}

/// The Rust configuration and frame loader of a C configuration.
fn from_c(c: &MicrofidConfig) -> Result<(DetectorConfig, FrameLoader), Failure> {
    let polarity = match c.polarity {
        MICROFID_POLARITY_AUTO => PolarityMode::Auto,
        MICROFID_POLARITY_BRIGHT => PolarityMode::Bright,
        MICROFID_POLARITY_DARK => PolarityMode::Dark,
        other => return Err(Failure::arg(format!("polarity {other} is not 0, 1 or 2"))),
    };
    let smoothing = match c.smoothing {
        MICROFID_SMOOTHING_AUTO => Smoothing::default(),
        MICROFID_SMOOTHING_NONE => Smoothing::None,
        MICROFID_SMOOTHING_GAUSSIAN => Smoothing::Gaussian {
            sigma: c.smoothing_sigma,
        },
        other => return Err(Failure::arg(format!("smoothing {other} is not 0, 1 or 2"))),
    };
    let d = DetectorConfig {
        polarity,
        smoothing,
        threshold_block_size: c.threshold_block_size,
        threshold_offset: c.threshold_offset,
        min_side_px: c.min_side_px,
        min_confidence: c.min_confidence,
        refine_corners: c.refine_corners,
        parallel: c.parallel,
        ..DetectorConfig::default()
    };
    let bits = match c.bit_depth {
        0 => None,
        b @ 1..=16 => Some(b as u8),
        other => return Err(Failure::arg(format!("bit_depth {other} is not in 0..=16"))),
    };
    Ok((d, FrameLoader::with_optional_bit_depth(bits)?))
}

fn new_detector(c: &MicrofidConfig) -> Result<(Detector, FrameLoader), Failure> {
    let (config, loader) = from_c(c)?;
    let detector =
        Detector::new(config).map_err(|e| Failure(MicrofidStatus::InvalidConfig, e.to_string()))?;
    Ok((detector, loader))
}

// ---------------------------------------------------------------------------------------------
// Borrowed pixel buffers.

/// A frame's reusable 8-bit copy and the 16-bit mapping of its sequence.
struct FrameBuffer {
    loader: FrameLoader,
    gray: GrayImage,
}

impl FrameBuffer {
    fn new(loader: FrameLoader) -> Self {
        Self {
            loader,
            gray: GrayImage::new(0, 0),
        }
    }

    /// Copies a borrowed buffer of `bytes_per_pixel` (1 or 2) into `self.gray`.
    ///
    /// # Safety
    /// `data` must be null or point to at least `stride * (height - 1) + width * bpp` readable
    /// bytes that stay unchanged during the call.
    unsafe fn fill(
        &mut self,
        data: *const u8,
        width: u32,
        height: u32,
        stride: usize,
        bytes_per_pixel: usize,
    ) -> Result<&GrayImage, Failure> {
        if data.is_null() {
            return Err(Failure::null("data"));
        }
        if width == 0 || height == 0 {
            return Err(Failure::arg(format!(
                "the frame is empty ({width} × {height})"
            )));
        }
        let row = (width as usize)
            .checked_mul(bytes_per_pixel)
            .ok_or_else(|| Failure::arg("width is too large"))?;
        if stride < row {
            return Err(Failure::arg(format!(
                "stride_bytes {stride} is smaller than a row ({row} bytes)"
            )));
        }
        let len = stride
            .checked_mul(height as usize - 1)
            .and_then(|n| n.checked_add(row))
            .filter(|&n| n <= isize::MAX as usize)
            .ok_or_else(|| Failure::arg("the frame is too large"))?;
        // SAFETY: `data` is non-null and, by this function's contract, points to `len` readable
        // bytes (the last row needs only `row` bytes, which is what `len` counts) that are not
        // written during the call; `len` ≤ isize::MAX was checked; u8 has no alignment needs.
        let bytes = unsafe { std::slice::from_raw_parts(data, len) };
        let rows = (0..height as usize).map(|y| &bytes[y * stride..y * stride + row]);
        if bytes_per_pixel == 1 {
            if self.gray.dimensions() != (width, height) {
                self.gray = GrayImage::new(width, height);
            }
            let out: &mut [u8] = &mut self.gray;
            for (dst, src) in out.chunks_exact_mut(width as usize).zip(rows) {
                dst.copy_from_slice(src);
            }
        } else {
            let mut values = Vec::with_capacity(width as usize * height as usize);
            for src in rows {
                values.extend(
                    src.chunks_exact(2)
                        .map(|p| u16::from_ne_bytes([p[0], p[1]])),
                );
            }
            let img = ImageBuffer::<Luma<u16>, _>::from_raw(width, height, values)
                .ok_or_else(|| Failure::arg("frame size mismatch"))?;
            self.gray = self
                .loader
                .convert(&DynamicImage::ImageLuma16(img))
                .map_err(|e| Failure(MicrofidStatus::Decode, e.to_string()))?;
        }
        Ok(&self.gray)
    }
}

/// Writes `value` through `out` when it is not null.
///
/// # Safety
/// `out` must be null or valid for a write of `T`.
unsafe fn write_opt<T>(out: *mut T, value: T) {
    if !out.is_null() {
        // SAFETY: non-null and, by the caller's contract, valid for writes of `T`.
        unsafe { out.write(value) };
    }
}

fn marker_of(d: &Detection) -> MicrofidMarker {
    MicrofidMarker {
        id: d.id,
        polarity: match d.polarity {
            Polarity::Bright => MICROFID_POLARITY_BRIGHT,
            Polarity::Dark => MICROFID_POLARITY_DARK,
        },
        corners: d.corners.map(|p| [p.x, p.y]),
        center: [d.center.x, d.center.y],
        rotation: d.rotation,
        confidence: d.confidence,
        touching_side: d.touching.map_or(-1, |t| i32::from(t.side)),
        touching_covered: d.touching.map_or(0.0, |t| t.covered),
        touching_placed_by_inner_edge: d.touching.is_some_and(|t| t.placed_by_inner_edge),
        hidden_side: d.hidden.map_or(-1, |h| i32::from(h.side)),
        hidden_cells: d.hidden.map_or(0, |h| h.cells),
    }
}

/// Copies marker `index` of `markers` to `out`.
///
/// # Safety
/// `out` must be null or valid for a write of a `MicrofidMarker`.
unsafe fn get_marker(
    markers: &[Detection],
    index: usize,
    out: *mut MicrofidMarker,
) -> Result<(), Failure> {
    if out.is_null() {
        return Err(Failure::null("out"));
    }
    let d = markers.get(index).ok_or_else(|| {
        Failure::arg(format!(
            "marker index {index} is out of range ({} markers)",
            markers.len()
        ))
    })?;
    // SAFETY: `out` is non-null and valid for writes by this function's contract.
    unsafe { out.write(marker_of(d)) };
    Ok(())
}

/// Turns a `*const T` argument into a reference or a null-pointer failure.
///
/// # Safety
/// `p` must be null or point to a valid `T` not mutated during the returned borrow.
unsafe fn as_ref<'a, T>(p: *const T, what: &str) -> Result<&'a T, Failure> {
    // SAFETY: by the caller's contract, `p` is null (→ None) or valid for reads.
    unsafe { p.as_ref() }.ok_or_else(|| Failure::null(what))
}

/// Turns a `*mut T` argument into a unique reference or a null-pointer failure.
///
/// # Safety
/// `p` must be null or point to a valid `T` that nothing else accesses during the borrow.
unsafe fn as_mut<'a, T>(p: *mut T, what: &str) -> Result<&'a mut T, Failure> {
    // SAFETY: by the caller's contract, `p` is null (→ None) or valid and unaliased.
    unsafe { p.as_mut() }.ok_or_else(|| Failure::null(what))
}

/// Moves `value` to the heap and hands its ownership to C through `out`.
///
/// # Safety
/// `out` must be non-null and valid for a write of a pointer (checked non-null by callers).
unsafe fn give<T>(out: *mut *mut T, value: T) {
    // SAFETY: the caller checked `out` is non-null; it is valid for writes by contract.
    unsafe { out.write(Box::into_raw(Box::new(value))) };
}

/// Frees an object created by `give` (null is accepted).
///
/// # Safety
/// `p` must be null or a pointer from `give` not freed before.
unsafe fn take<T>(p: *mut T) {
    if !p.is_null() {
        // SAFETY: `p` came from `Box::into_raw` in `give` and is freed only once (contract).
        drop(unsafe { Box::from_raw(p) });
    }
}

// ---------------------------------------------------------------------------------------------
// Detector.

/// Creates a detector. `config` null means the defaults. On success `*out` owns the detector;
/// free it with [`microfid_detector_free`].
///
/// # Safety
/// `config` must be null or point to a valid `MicrofidConfig`; `out` must be null or valid for
/// a write of a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_detector_new(
    config: *const MicrofidConfig,
    out: *mut *mut MicrofidDetector,
) -> MicrofidStatus {
    guard(|| {
        if out.is_null() {
            return Err(Failure::null("out"));
        }
        // SAFETY: `config` is null or valid by this function's contract.
        let config = unsafe { config.as_ref() }
            .copied()
            .unwrap_or_else(|| microfid_config_default());
        let (detector, loader) = new_detector(&config)?;
        let value = MicrofidDetector {
            detector,
            frames: FrameBuffer::new(loader),
            markers: Vec::new(),
        };
        // SAFETY: `out` is non-null (checked above) and valid for writes by contract.
        unsafe { give(out, value) };
        Ok(())
    })
}

/// Frees a detector (null is accepted).
///
/// # Safety
/// `detector` must be null or a pointer from [`microfid_detector_new`] not freed before.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_detector_free(detector: *mut MicrofidDetector) {
    // SAFETY: forwarded contract: null or a live pointer from `microfid_detector_new`.
    let _ = catch_unwind(AssertUnwindSafe(|| unsafe { take(detector) }));
}

/// Detects markers on an 8-bit grey frame: `height` rows of `width` bytes, `stride_bytes`
/// apart. The results replace the previous frame's; `*count` (if not null) receives their
/// number. Read them with [`microfid_detector_marker`].
///
/// # Safety
/// `detector` must be null or a live detector used by no other thread; `data` must be null or
/// point to `stride_bytes * (height - 1) + width` readable bytes; `count` null or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_detect_u8(
    detector: *mut MicrofidDetector,
    data: *const u8,
    width: u32,
    height: u32,
    stride_bytes: usize,
    count: *mut usize,
) -> MicrofidStatus {
    // SAFETY: forwarded contract (`bytes_per_pixel` = 1 matches the documented buffer size).
    unsafe { detect_any(detector, data, width, height, stride_bytes, 1, count) }
}

/// Detects markers on a 16-bit grey frame (native byte order, any alignment): `height` rows
/// of `width` values, `stride_bytes` apart. Mapped to 8 bits by the config's `bit_depth` (0:
/// the first 16-bit frame's effective depth, kept). Otherwise as [`microfid_detect_u8`].
///
/// # Safety
/// As [`microfid_detect_u8`], with `stride_bytes * (height - 1) + 2 * width` readable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_detect_u16(
    detector: *mut MicrofidDetector,
    data: *const u16,
    width: u32,
    height: u32,
    stride_bytes: usize,
    count: *mut usize,
) -> MicrofidStatus {
    // SAFETY: forwarded contract (`bytes_per_pixel` = 2 matches the documented buffer size).
    unsafe { detect_any(detector, data.cast(), width, height, stride_bytes, 2, count) }
}

/// # Safety
/// As [`microfid_detect_u8`] with `bpp`-byte pixels.
unsafe fn detect_any(
    detector: *mut MicrofidDetector,
    data: *const u8,
    width: u32,
    height: u32,
    stride: usize,
    bpp: usize,
    count: *mut usize,
) -> MicrofidStatus {
    guard(|| {
        // SAFETY: `detector` is null or live and unshared (contract).
        let det = unsafe { as_mut(detector, "detector") }?;
        det.markers.clear();
        // SAFETY: `data` covers the frame (contract).
        let gray = unsafe { det.frames.fill(data, width, height, stride, bpp) }?;
        det.markers = det.detector.detect(gray);
        // SAFETY: `count` is null or writable (contract).
        unsafe { write_opt(count, det.markers.len()) };
        Ok(())
    })
}

/// The number of markers found in the detector's last frame (0 for a null detector).
///
/// # Safety
/// `detector` must be null or a live detector.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_detector_count(detector: *const MicrofidDetector) -> usize {
    // SAFETY: null or live (contract).
    unsafe { detector.as_ref() }.map_or(0, |d| d.markers.len())
}

/// Copies marker `index` (0-based, in the detector's order) of the last frame to `*out`.
///
/// # Safety
/// `detector` must be null or a live detector; `out` null or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_detector_marker(
    detector: *const MicrofidDetector,
    index: usize,
    out: *mut MicrofidMarker,
) -> MicrofidStatus {
    guard(|| {
        // SAFETY: null or live (contract).
        let det = unsafe { as_ref(detector, "detector") }?;
        // SAFETY: `out` null or writable (contract).
        unsafe { get_marker(&det.markers, index, out) }
    })
}

// ---------------------------------------------------------------------------------------------
// Tracker.

/// Creates a tracker (a detector searching near each marker's predicted position, with the
/// default tracker parameters of `microfid displacement`). `config` null means the defaults.
///
/// # Safety
/// As [`microfid_detector_new`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_tracker_new(
    config: *const MicrofidConfig,
    out: *mut *mut MicrofidTracker,
) -> MicrofidStatus {
    guard(|| {
        if out.is_null() {
            return Err(Failure::null("out"));
        }
        // SAFETY: `config` is null or valid (contract).
        let config = unsafe { config.as_ref() }
            .copied()
            .unwrap_or_else(|| microfid_config_default());
        let (detector, loader) = new_detector(&config)?;
        let tracker = Tracker::new(detector, TrackerConfig::default())
            .map_err(|e| Failure(MicrofidStatus::InvalidConfig, e.to_string()))?;
        let value = MicrofidTracker {
            tracker,
            frames: FrameBuffer::new(loader),
            markers: Vec::new(),
        };
        // SAFETY: `out` is non-null (checked) and writable (contract).
        unsafe { give(out, value) };
        Ok(())
    })
}

/// Frees a tracker (null is accepted).
///
/// # Safety
/// `tracker` must be null or a pointer from [`microfid_tracker_new`] not freed before.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_tracker_free(tracker: *mut MicrofidTracker) {
    // SAFETY: forwarded contract.
    let _ = catch_unwind(AssertUnwindSafe(|| unsafe { take(tracker) }));
}

/// Tracks the next 8-bit frame of the sequence; `*count` (if not null) receives the number of
/// markers (one per ID, in ID order). Buffer layout as [`microfid_detect_u8`].
///
/// # Safety
/// As [`microfid_detect_u8`], with a live tracker.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_tracker_process_u8(
    tracker: *mut MicrofidTracker,
    data: *const u8,
    width: u32,
    height: u32,
    stride_bytes: usize,
    count: *mut usize,
) -> MicrofidStatus {
    // SAFETY: forwarded contract (1-byte pixels).
    unsafe { track_any(tracker, data, width, height, stride_bytes, 1, count) }
}

/// Tracks the next 16-bit frame of the sequence (layout and mapping as
/// [`microfid_detect_u16`]).
///
/// # Safety
/// As [`microfid_detect_u16`], with a live tracker.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_tracker_process_u16(
    tracker: *mut MicrofidTracker,
    data: *const u16,
    width: u32,
    height: u32,
    stride_bytes: usize,
    count: *mut usize,
) -> MicrofidStatus {
    // SAFETY: forwarded contract (2-byte pixels).
    unsafe { track_any(tracker, data.cast(), width, height, stride_bytes, 2, count) }
}

/// # Safety
/// As [`microfid_tracker_process_u8`] with `bpp`-byte pixels.
unsafe fn track_any(
    tracker: *mut MicrofidTracker,
    data: *const u8,
    width: u32,
    height: u32,
    stride: usize,
    bpp: usize,
    count: *mut usize,
) -> MicrofidStatus {
    guard(|| {
        // SAFETY: null or live and unshared (contract).
        let t = unsafe { as_mut(tracker, "tracker") }?;
        t.markers.clear();
        // SAFETY: `data` covers the frame (contract).
        let gray = unsafe { t.frames.fill(data, width, height, stride, bpp) }?;
        t.markers = t.tracker.process(gray).detections;
        // SAFETY: `count` null or writable (contract).
        unsafe { write_opt(count, t.markers.len()) };
        Ok(())
    })
}

/// The number of markers of the tracker's last frame (0 for a null tracker).
///
/// # Safety
/// `tracker` must be null or a live tracker.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_tracker_count(tracker: *const MicrofidTracker) -> usize {
    // SAFETY: null or live (contract).
    unsafe { tracker.as_ref() }.map_or(0, |t| t.markers.len())
}

/// Copies marker `index` (0-based, in ID order) of the tracker's last frame to `*out`.
///
/// # Safety
/// `tracker` must be null or a live tracker; `out` null or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_tracker_marker(
    tracker: *const MicrofidTracker,
    index: usize,
    out: *mut MicrofidMarker,
) -> MicrofidStatus {
    guard(|| {
        // SAFETY: null or live (contract).
        let t = unsafe { as_ref(tracker, "tracker") }?;
        // SAFETY: `out` null or writable (contract).
        unsafe { get_marker(&t.markers, index, out) }
    })
}

// ---------------------------------------------------------------------------------------------
// Displacement sensor.

/// Creates the displacement sensor of `microfid displacement`: fixed markers `b` and `c`,
/// `reference_distance` apart centre to centre (any unit: the displacement comes out in it),
/// moving marker `a`, measured along B → C, similarity fit.
///
/// # Safety
/// `out` must be null or valid for a write of a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_displacement_new(
    b: u16,
    c: u16,
    a: u16,
    reference_distance: f64,
    out: *mut *mut MicrofidDisplacement,
) -> MicrofidStatus {
    guard(|| {
        if out.is_null() {
            return Err(Failure::null("out"));
        }
        let sensor = DisplacementSensor::new(DisplacementConfig::new(b, c, a, reference_distance))
            .map_err(|e| Failure(MicrofidStatus::InvalidConfig, e.to_string()))?;
        let value = MicrofidDisplacement {
            sensor,
            frames_measured: 0,
        };
        // SAFETY: `out` is non-null (checked) and writable (contract).
        unsafe { give(out, value) };
        Ok(())
    })
}

/// Frees a displacement sensor (null is accepted).
///
/// # Safety
/// `sensor` must be null or a pointer from [`microfid_displacement_new`] not freed before.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_displacement_free(sensor: *mut MicrofidDisplacement) {
    // SAFETY: forwarded contract.
    let _ = catch_unwind(AssertUnwindSafe(|| unsafe { take(sensor) }));
}

/// Measures the tracker's last frame. A missing marker is not an error (`valid` = 0 and the
/// IDs in `missing`); the first frame with A, B and C becomes the reference (displacement 0).
///
/// # Safety
/// `sensor` and `tracker` must be null or live objects; `out` null or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_displacement_measure(
    sensor: *mut MicrofidDisplacement,
    tracker: *const MicrofidTracker,
    out: *mut MicrofidDisplacementSample,
) -> MicrofidStatus {
    guard(|| {
        // SAFETY: null or live and unshared (contract).
        let s = unsafe { as_mut(sensor, "sensor") }?;
        // SAFETY: null or live (contract).
        let t = unsafe { as_ref(tracker, "tracker") }?;
        if out.is_null() {
            return Err(Failure::null("out"));
        }
        let index = s.frames_measured;
        s.frames_measured += 1;
        let sample = s
            .sensor
            .measure(index, &t.markers)
            .map_err(|e| Failure(MicrofidStatus::Measurement, e.to_string()))?;
        let mut missing = [0u16; 3];
        for (slot, id) in missing.iter_mut().zip(&sample.missing) {
            *slot = *id;
        }
        let value = MicrofidDisplacementSample {
            valid: sample.displacement.is_some(),
            displacement: sample.displacement.unwrap_or(f64::NAN),
            scale: sample.scale.unwrap_or(f64::NAN),
            fit_residual_px: sample.fit_residual_px.unwrap_or(f64::NAN),
            missing_count: sample.missing.len().min(3) as u32,
            missing,
        };
        // SAFETY: `out` is non-null (checked) and writable (contract).
        unsafe { out.write(value) };
        Ok(())
    })
}

// ---------------------------------------------------------------------------------------------
// Images from files.

/// Loads an image file (PNG, JPEG, TIFF, PGM/PPM; 8- or 16-bit, gray or colour) as 8-bit grey
/// by the library's frame rule — the loader of the `microfid` CLI — with `bit_depth` for
/// 16-bit files (0: the file's effective depth). Free it with [`microfid_image_free`].
///
/// # Safety
/// `path` must be null or a NUL-terminated string; `out` null or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_image_load(
    path: *const c_char,
    bit_depth: u32,
    out: *mut *mut MicrofidImage,
) -> MicrofidStatus {
    guard(|| {
        if path.is_null() {
            return Err(Failure::null("path"));
        }
        if out.is_null() {
            return Err(Failure::null("out"));
        }
        // SAFETY: `path` is non-null and NUL-terminated (contract).
        let path = unsafe { CStr::from_ptr(path) };
        let path = path
            .to_str()
            .map_err(|_| Failure::arg("path is not UTF-8"))?;
        let bits = match bit_depth {
            0 => None,
            b @ 1..=16 => Some(b as u8),
            other => return Err(Failure::arg(format!("bit_depth {other} is not in 0..=16"))),
        };
        let image = FrameLoader::with_optional_bit_depth(bits)?.load(path)?;
        // SAFETY: `out` is non-null (checked) and writable (contract).
        unsafe { give(out, MicrofidImage { image }) };
        Ok(())
    })
}

/// Frees an image (null is accepted).
///
/// # Safety
/// `image` must be null or a pointer from [`microfid_image_load`] not freed before.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_image_free(image: *mut MicrofidImage) {
    // SAFETY: forwarded contract.
    let _ = catch_unwind(AssertUnwindSafe(|| unsafe { take(image) }));
}

/// The image's width in pixels (0 for null).
///
/// # Safety
/// `image` must be null or a live image.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_image_width(image: *const MicrofidImage) -> u32 {
    // SAFETY: null or live (contract).
    unsafe { image.as_ref() }.map_or(0, |i| i.image.width())
}

/// The image's height in pixels (0 for null).
///
/// # Safety
/// `image` must be null or a live image.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_image_height(image: *const MicrofidImage) -> u32 {
    // SAFETY: null or live (contract).
    unsafe { image.as_ref() }.map_or(0, |i| i.image.height())
}

/// The image's pixels: `height` rows of `width` bytes, no padding (stride = width), owned by
/// the image (null for a null image).
///
/// # Safety
/// `image` must be null or a live image; the pointer is valid until the image is freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn microfid_image_data(image: *const MicrofidImage) -> *const u8 {
    // SAFETY: null or live (contract).
    unsafe { image.as_ref() }.map_or(std::ptr::null(), |i| i.image.as_raw().as_ptr())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_marker_carries_its_touching_side_or_minus_one() {
        let corners = [0.0, 1.0, 2.0, 3.0].map(|x| nalgebra::Point2::new(10.0 * x, 5.0));
        let h = nalgebra::Matrix3::identity();
        let mut d = Detection::new(7, corners, corners[0], 1, 0.9, Polarity::Bright, h);
        let free = marker_of(&d);
        assert_eq!((free.touching_side, free.touching_covered), (-1, 0.0));
        assert!(!free.touching_placed_by_inner_edge);
        d.touching = Some(microfid_detect::TouchingSide {
            side: 2,
            covered: 0.75,
            placed_by_inner_edge: true,
        });
        let touched = marker_of(&d);
        assert_eq!((touched.touching_side, touched.touching_covered), (2, 0.75));
        assert!(touched.touching_placed_by_inner_edge);
        assert_eq!((touched.hidden_side, touched.hidden_cells), (-1, 0));
        d.hidden = Some(microfid_detect::HiddenSide { side: 3, cells: 7 });
        let hidden = marker_of(&d);
        assert_eq!((hidden.hidden_side, hidden.hidden_cells), (3, 7));
    }

    fn last_error() -> String {
        // SAFETY: the library's message is a valid NUL-terminated string.
        unsafe { CStr::from_ptr(microfid_last_error_message()) }
            .to_string_lossy()
            .into_owned()
    }

    #[test]
    #[allow(clippy::multiple_unsafe_ops_per_block)]
    fn null_and_range_checks() {
        let mut det: *mut MicrofidDetector = std::ptr::null_mut();
        // SAFETY: every pointer passed is null, a live object of the library, or a local.
        unsafe {
            assert_eq!(
                microfid_detector_new(std::ptr::null(), std::ptr::null_mut()),
                MicrofidStatus::NullPointer
            );
            assert!(last_error().contains("out"));
            let mut bad = microfid_config_default();
            bad.threshold_block_size = 4;
            assert_eq!(
                microfid_detector_new(&bad, &mut det),
                MicrofidStatus::InvalidConfig
            );
            assert!(det.is_null());
            bad = microfid_config_default();
            bad.polarity = 9;
            assert_eq!(
                microfid_detector_new(&bad, &mut det),
                MicrofidStatus::InvalidArgument
            );
            assert_eq!(
                microfid_detector_new(std::ptr::null(), &mut det),
                MicrofidStatus::Ok
            );
            assert!(!det.is_null());
            let buf = [0u8; 12];
            let mut n = 99usize;
            assert_eq!(
                microfid_detect_u8(det, std::ptr::null(), 4, 3, 4, &mut n),
                MicrofidStatus::NullPointer
            );
            assert_eq!(
                microfid_detect_u8(det, buf.as_ptr(), 4, 3, 3, &mut n),
                MicrofidStatus::InvalidArgument
            );
            assert!(last_error().contains("stride"));
            assert_eq!(
                microfid_detect_u8(det, buf.as_ptr(), 4, 3, 4, &mut n),
                MicrofidStatus::Ok
            );
            assert_eq!(n, 0);
            let mut m = MicrofidMarker::default();
            assert_eq!(
                microfid_detector_marker(det, 0, &mut m),
                MicrofidStatus::InvalidArgument
            );
            assert!(last_error().contains("out of range"));
            assert_eq!(microfid_detector_count(std::ptr::null()), 0);
            microfid_detector_free(det);
            microfid_detector_free(std::ptr::null_mut());
            let mut img: *mut MicrofidImage = std::ptr::null_mut();
            assert_eq!(
                microfid_image_load(c"/nonexistent.png".as_ptr(), 0, &mut img),
                MicrofidStatus::Io
            );
            assert!(last_error().contains("/nonexistent.png"));
        }
    }
}
