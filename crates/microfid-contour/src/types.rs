//! Point, rectangle, contour and mode types.

/// An integer pixel position, OpenCV convention: the centre of the top-left pixel is (0, 0),
/// `x` grows to the right and `y` grows downwards. Same memory layout as `cv::Point`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub struct Point {
    /// Column (pixels, to the right).
    pub x: i32,
    /// Row (pixels, downwards).
    pub y: i32,
}

impl Point {
    /// Creates a point from its column `x` and row `y`.
    #[must_use]
    pub const fn new(x: i32, y: i32) -> Self {
        Self { x, y }
    }
}

/// An axis-aligned integer rectangle with `cv::Rect` semantics: it covers the pixels
/// `x ..= x + width - 1` and `y ..= y + height - 1` (so a single pixel has width and height 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Rect {
    /// Left-most column (pixels).
    pub x: i32,
    /// Top-most row (pixels).
    pub y: i32,
    /// Number of columns covered (pixels).
    pub width: i32,
    /// Number of rows covered (pixels).
    pub height: i32,
}

/// Which contours to retrieve and how to link them; the same choices as OpenCV's
/// `cv::RetrievalModes`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum RetrievalMode {
    /// `RETR_EXTERNAL`: only the outer borders of the outermost components; no hierarchy links
    /// other than next/previous.
    External,
    /// `RETR_LIST`: every border (outer and hole), all at the top level, no parent links.
    #[default]
    List,
    /// `RETR_CCOMP`: two levels: outer borders at the top, each hole a child of the outer border
    /// of its component (components inside holes are again at the top level).
    CComp,
    /// `RETR_TREE`: the full nesting tree of outer and hole borders.
    Tree,
}

/// How border points are stored; the same choices as OpenCV's `CHAIN_APPROX_NONE` and
/// `CHAIN_APPROX_SIMPLE`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ApproxMethod {
    /// `CHAIN_APPROX_NONE`: every border pixel, 8-connected consecutive points.
    #[default]
    None,
    /// `CHAIN_APPROX_SIMPLE`: only the pixels where the chain-code direction changes (end points
    /// of horizontal, vertical and diagonal runs).
    Simple,
}

/// One border found by [`crate::ContourTracer`], with OpenCV's hierarchy links.
///
/// Indices (`next`, `prev`, `first_child`, `parent`) refer to positions in the slice returned
/// by the same trace call, exactly as the four columns of OpenCV's `hierarchy` array
/// (`None` there is `-1`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Contour {
    /// The border pixels, starting at the border-following start pixel (the first pixel of the
    /// border in raster order for outer borders; for holes the pixel left of the first
    /// background pixel of the hole). Outer borders run counter-clockwise as seen on screen
    /// (y down), hole borders clockwise, exactly as OpenCV.
    pub points: Vec<Point>,
    /// `true` for a hole border (between a component and a background region it encloses),
    /// `false` for an outer border.
    pub is_hole: bool,
    /// The enclosing contour (hierarchy column 3), `None` at the top level and always `None`
    /// in [`RetrievalMode::List`] and [`RetrievalMode::External`].
    pub parent: Option<usize>,
    /// The first child (hierarchy column 2).
    pub first_child: Option<usize>,
    /// The next contour at the same level with the same parent (hierarchy column 0).
    pub next: Option<usize>,
    /// The previous contour at the same level with the same parent (hierarchy column 1).
    pub prev: Option<usize>,
    /// Bounding box of all border pixels (`cv::boundingRect` of the border pixels).
    pub bbox: Rect,
}

impl Contour {
    /// This contour's row of OpenCV's hierarchy array: `[next, previous, first_child, parent]`,
    /// with `-1` for "none".
    #[must_use]
    pub fn hierarchy(&self) -> [i32; 4] {
        [self.next, self.prev, self.first_child, self.parent].map(to_cv_index)
    }
}

fn to_cv_index(i: Option<usize>) -> i32 {
    i.and_then(|v| i32::try_from(v).ok()).unwrap_or(-1)
}

/// OpenCV's hierarchy array for a list of contours: one `[next, previous, first_child, parent]`
/// row per contour, `-1` for "none" (what `cv2.findContours` returns as `hierarchy[0]`).
#[must_use]
pub fn opencv_hierarchy(contours: &[Contour]) -> Vec<[i32; 4]> {
    contours.iter().map(Contour::hierarchy).collect()
}
