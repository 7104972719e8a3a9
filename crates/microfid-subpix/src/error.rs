//! The error type of this crate.

/// Everything that can go wrong in `microfid-subpix`.
///
/// Coordinates in the variants are pixels in the OpenCV convention (pixel centres at integer
/// coordinates, x right, y down).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SubpixError {
    /// A parameter is out of its valid range (the message says which and why).
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Why it was rejected.
        reason: String,
    },
    /// The image is smaller than the search window needs (OpenCV requires at least
    /// `2 * half + 5` pixels in each direction).
    #[error("image {width}x{height} is too small for a {win_w}x{win_h} window")]
    ImageTooSmall {
        /// Image width in pixels.
        width: u32,
        /// Image height in pixels.
        height: u32,
        /// Full window width (`2 * half_w + 1`).
        win_w: u32,
        /// Full window height (`2 * half_h + 1`).
        win_h: u32,
    },
    /// A point (a corner or a quad vertex) has a NaN or infinite coordinate.
    #[error("point {index} is not finite ({x}, {y})")]
    NonFinite {
        /// Index of the offending point in the input slice / quad.
        index: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
    },
    /// A start point lies outside the image (after rounding to the nearest pixel, as OpenCV
    /// tests it).
    #[error("point {index} ({x}, {y}) is outside the image")]
    OutsideImage {
        /// Index of the offending point.
        index: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
    },
    /// The samples needed to refine an edge of a quad would fall outside the image: the quad is
    /// too close to the image border for the requested sampling range.
    #[error("edge {edge} is too close to the image border for the sampling range")]
    TooCloseToBorder {
        /// Index of the edge (edge `i` runs from corner `i` to corner `i + 1`).
        edge: usize,
    },
    /// The quad cannot be refined: it is self-intersecting, not convex, or too small.
    #[error("degenerate quad: {reason}")]
    DegenerateQuad {
        /// What is wrong with it.
        reason: &'static str,
    },
    /// Two neighbouring fitted edge lines are (nearly) parallel, so their corner is undefined.
    #[error("edges {first} and {second} are parallel; no corner intersection")]
    ParallelEdges {
        /// The first edge index.
        first: usize,
        /// The second edge index.
        second: usize,
    },
    /// An edge had too few usable profile samples (no edge found, too little contrast, or
    /// samples rejected as outliers).
    #[error("edge {edge}: only {found} usable samples, need {needed}")]
    TooFewEdgeSamples {
        /// Index of the edge.
        edge: usize,
        /// Usable samples found.
        found: usize,
        /// Minimum required ([`crate::QuadRefineParams::min_samples`]).
        needed: usize,
    },
    /// The refined corners moved farther from the input than the sampling range allows: the
    /// input was not near a real edge, or the fit followed a different edge.
    #[error("refinement moved corner {corner} by {shift:.2} px, more than the limit {limit:.2} px")]
    Diverged {
        /// Index of the corner.
        corner: usize,
        /// How far it moved, in pixels.
        shift: f64,
        /// The limit, in pixels.
        limit: f64,
    },
    /// The open side ([`crate::QuadRefineParams::open_side`]) is covered from outside over
    /// so much of its length that its line cannot be fitted.
    #[error("edge {edge} is covered from outside: only {visible_px:.1} px of it are visible")]
    HiddenEdge {
        /// Index of the edge.
        edge: usize,
        /// Length of the edge left uncovered, in pixels.
        visible_px: f64,
    },
}
