//! Suzuki–Abe border following with hierarchy, and Douglas–Peucker simplification of closed
//! contours, both bit-compatible with OpenCV 4.x.
//!
//! * [`ContourTracer`] — `cv2.findContours`: 8-connected border following (Suzuki & Abe 1985)
//!   on a binary [`image::GrayImage`] (nonzero = foreground) in the retrieval modes
//!   [`RetrievalMode::External`], [`RetrievalMode::List`], [`RetrievalMode::CComp`],
//!   [`RetrievalMode::Tree`] and the point storage methods [`ApproxMethod::None`] and
//!   [`ApproxMethod::Simple`]. The tracer owns its label buffer and output contours and reuses
//!   them frame after frame.
//! * [`approx_poly_dp`] — `cv2.approxPolyDP`, including OpenCV's closed-contour handling
//!   (so a traced square gives four vertices); [`approx_poly_dp_f64`] for `[f64; 2]` points.
//! * Helpers for quad candidates: [`arc_length`], [`signed_area`], [`is_convex`],
//!   [`bounding_rect`].
//!
//! # Conventions (identical to OpenCV)
//!
//! * Pixel coordinates: the centre of the top-left pixel is (0, 0), x right, y down
//!   ([`Point`] has `i32` fields like `cv::Point`).
//! * The image is surrounded by a virtual one-pixel background frame (OpenCV 4 pads with
//!   zeros), so foreground touching the image edge has an outer border through the edge pixels.
//! * Each border starts at the pixel where the raster scan met it: for an outer border its
//!   first pixel in raster order, for a hole the foreground pixel left of the first background
//!   pixel of the hole. Outer borders run counter-clockwise on screen (the first step goes
//!   down/left), holes clockwise; consecutive points are 8-neighbours with
//!   [`ApproxMethod::None`].
//! * Output order is OpenCV's: a depth-first walk of the border tree in which the most
//!   recently found sibling comes first (in [`RetrievalMode::List`] this is reverse raster
//!   order). [`Contour::hierarchy`] gives OpenCV's `[next, previous, first_child, parent]` row.
//!
//! # Why not `imageproc::contours::find_contours`
//!
//! imageproc 0.27 has a Suzuki–Abe implementation, evaluated for this crate; it is not used
//! because (measured, see `benches/benches/contour.rs` and the tests in
//! `tests/imageproc_comparison.rs`):
//!
//! * **Not OpenCV-compatible at the image edge.** It does not pad the image: a pixel in
//!   column 0 never starts an outer border, so a component touching the left edge is reported
//!   as a parentless *hole* starting at its first pixel with background on the right.
//!   Away from the edge it finds the same borders with the same point sequences, but in
//!   discovery order (OpenCV lists later siblings first), without `CHAIN_APPROX_SIMPLE`, the
//!   EXTERNAL/CCOMP modes or sibling/child links.
//! * **Slower and allocating.** It allocates an `i32` label image per call, rotates a
//!   `VecDeque` at every border step and reads pixels through `get_pixel`; this crate keeps a
//!   reusable byte label buffer, skips background runs eight pixels at a time and follows
//!   borders with precomputed index offsets. On 640 × 480 to 2592 × 1944 synthetic frames it is
//!   several times faster (numbers in the README).
//!
//! Likewise `imageproc::geometry::approximate_polygon_dp` is the textbook open-curve algorithm
//! (`closed` only drops the repeated last point): it always keeps the first point of the list
//! as a vertex, so a square whose border list starts in the middle of a side comes out with
//! five vertices, it panics for `epsilon <= 0` or an empty curve, recurses (stack depth grows
//! with the contour length) and has neither OpenCV's initial far-pair split nor its clean-up
//! pass.
//!
//! # Label scheme
//!
//! The tracer emulates OpenCV's 8-bit labels (7-bit border numbers that wrap after 126
//! borders, resolved with bounding boxes and re-tracing exactly as OpenCV does), so even the
//! hierarchy of images with thousands of borders matches OpenCV.

mod approx;
mod error;
mod geometry;
mod tracer;
mod types;

pub use approx::{approx_poly_dp, approx_poly_dp_f64, approx_poly_dp_into};
pub use error::ContourError;
pub use geometry::{arc_length, bounding_rect, is_convex, signed_area};
pub use tracer::{ContourTracer, find_contours};
pub use types::{ApproxMethod, Contour, Point, Rect, RetrievalMode, opencv_hierarchy};
