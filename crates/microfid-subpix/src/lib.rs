//! Subpixel corner refinement for microfid: an OpenCV-compatible `cornerSubPix` and an
//! edge-based refinement of a marker's outer quadrilateral.
//!
//! Coordinates are pixels in the OpenCV convention: the centre of the top-left pixel is
//! `(0, 0)`, x to the right, y down; the top-left pixel covers `[-0.5, 0.5]²`. Images are
//! `image::GrayImage`, points `nalgebra::Point2<f64>`.
//!
//! * [`corner_sub_pix`] / [`CornerSubPix`]: OpenCV's gradient-orthogonality iteration,
//!   matching `cv2.cornerSubPix` (4.12) to well under 0.01 px on the committed reference data
//!   (`testdata/opencv/subpix/`). Best on X-corners (chessboards).
//! * [`refine_quad`]: fits straight lines to the four edges of a quad and intersects them.
//!   This is the **recommended** refiner for marker corners: on L-shaped corners (the outer
//!   corners of a square) `cornerSubPix` is pulled towards the inside of the square by the
//!   blurred corner tip, while edge fitting uses only the straight middle of each edge. See
//!   the README for measured numbers.

mod corner;
mod error;
mod interp;
mod line;
mod normal;
mod quad;
mod quadmodel;

/// Re-exported so callers need no direct `nalgebra` dependency for points.
pub use nalgebra::Point2;

pub use corner::{
    CornerRefinement, CornerStatus, CornerSubPix, MAX_ITERATIONS, TermCriteria, corner_sub_pix,
};
pub use error::SubpixError;
pub use interp::{bilinear, rect_sub_pix};
pub use line::{Line, fit_line_tls};
pub use normal::{MAX_RHO, NormalGrid, Wedge, bivariate_cdf, normal_cdf, normal_pdf_and_cdf};
pub use quad::{
    EdgeFit, LEVEL_SEGMENT_PX, MIN_CELL_FOR_LEVEL_SEGMENTS_PX, Polarity, QuadRefineParams,
    RefinedQuad, locate_step, refine_quad, refine_quad_with_fixed_side,
};
