//! What the detector reports for each marker.

use nalgebra::{Matrix3, Point2};
use serde::{Deserialize, Serialize};

/// Which colour a marker's border has (the codec's type, written `"bright"` or `"dark"`).
pub use microfid_codec::Polarity;

/// One decoded marker in an image.
///
/// All coordinates are pixels in OpenCV's convention: the centre of the top-left pixel is
/// (0, 0), x to the right, y down.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct Detection {
    /// The marker's ID, 0..=2047 (`marker-spec.md`).
    pub id: u16,
    /// The four outer corners, origin first, then the images of (6,0), (6,6), (0,6) in cell
    /// units: counter-clockwise seen face-on (`marker-spec.md`).
    pub corners: [Point2<f64>; 4],
    /// The image of the marker's centre, the point (3, 3) in cell units, through the
    /// homography (not the mean of the corners, which is biased under perspective).
    pub center: Point2<f64>,
    /// The marker appears turned by `rotation × 90°` counter-clockwise on screen from upright
    /// (0..=3, `marker-spec.md`).
    pub rotation: u8,
    /// How clearly the cells separated into S and D, in [0, 1]: the smallest distance of any
    /// cell's mean from the marker's threshold, relative to half the S–D contrast. 1 means every
    /// cell sits exactly on its class level; near 0 means at least one cell was marginal.
    pub confidence: f64,
    /// The border colour the marker was found with.
    pub polarity: Polarity,
    /// The homography that maps marker cell coordinates `(u, v, 1)` (u along X, v along Y,
    /// both 0..=6 over the outer square) to homogeneous image pixels, normalised so that
    /// `H[(2, 2)] = 1`.
    pub homography: Matrix3<f64>,
    /// The side a structure of the border's colour touches (a gold trace or pad against a
    /// gold marker), when the marker was found through its outline's other three sides
    /// ([`DetectorConfig::touching_candidates`](crate::DetectorConfig)); `None` when its
    /// outline was a quadrilateral (a marker standing free, or one that a thin trace touches
    /// without changing the outline's shape much).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub touching: Option<TouchingSide>,
    /// The side an occluder (a probe tip or gripper jaw, darker than the ground) covers, when
    /// the marker was read from its visible cells alone ([`crate::occluded`]); `None` when
    /// every cell was read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hidden: Option<HiddenSide>,
}

/// How a marker partly hidden by an occluder was read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HiddenSide {
    /// The side the occluder covers, in the spec's corner order: side `k` runs from
    /// `corners[k]` to `corners[k + 1]`. Its two corners are extrapolated, not fitted: the
    /// neighbouring sides are fitted to the image and made as long as the visible cells' pitch
    /// says (`occluded::fit_hidden_side`); they are less precise than the others (0.5–0.6 px
    /// RMS on the die frames of docs/accuracy.md, against a few hundredths).
    pub side: u8,
    /// How many of the 36 cells were hidden and left to the code
    /// (`microfid_codec::decode_with_erasures`): the visible cells fit this marker and no
    /// other.
    pub cells: u8,
}

/// How a marker touching a structure on one side was fitted.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TouchingSide {
    /// The side, in the spec's corner order: side `k` runs from `corners[k]` to
    /// `corners[k + 1]`.
    pub side: u8,
    /// Share (0–1) of that side's outer edge covered by the structure and left out of the
    /// corner fit.
    pub covered: f64,
    /// Whether the side was placed by the cell boundaries inside it (the inner edge of the
    /// border and the next one in; more than half of the side covered) instead of by what is
    /// left of its outer edge. The two corners on it are then
    /// less precise than the others (`docs/accuracy.md`).
    pub placed_by_inner_edge: bool,
}

impl Detection {
    /// A detection from its parts, for scripted detectors, tests and adapters of other
    /// detectors (the [`Detector`](crate::Detector) builds its own). `Detection` is
    /// `#[non_exhaustive]`: fields may be added, so it cannot be built by a struct literal
    /// outside this crate.
    pub fn new(
        id: u16,
        corners: [Point2<f64>; 4],
        center: Point2<f64>,
        rotation: u8,
        confidence: f64,
        polarity: Polarity,
        homography: Matrix3<f64>,
    ) -> Self {
        Self {
            id,
            corners,
            center,
            rotation,
            confidence,
            polarity,
            homography,
            touching: None,
            hidden: None,
        }
    }

    /// Maps a point in marker cell units (0..=6 on each axis) to image pixels.
    ///
    /// Returns `None` when the point maps to infinity (behind the homography's horizon).
    pub fn cell_to_image(&self, u: f64, v: f64) -> Option<Point2<f64>> {
        microfid_pose::dehomogenize(&(self.homography * nalgebra::Vector3::new(u, v, 1.0)))
    }

    /// The mean side length of the marker on the image, in pixels.
    pub fn side_px(&self) -> f64 {
        (0..4)
            .map(|i| (self.corners[(i + 1) % 4] - self.corners[i]).norm())
            .sum::<f64>()
            / 4.0
    }
}
