//! Marker-board correspondences: a sheet written by `microfid marker` (its `LAYOUT.json`) and
//! the markers detected in one image give one calibration view.
//!
//! Each detected marker whose ID is on the sheet contributes its four corners (origin first,
//! counter-clockwise seen face-on, `marker-spec.md`) matched to the sheet-frame corners of
//! [`microfid_artwork::Layout::marker_corners`]; partial views (some markers hidden or not
//! detected) work. The interface is the minimal `(id, corners)` pair so it does not depend on
//! the detector's types.

use microfid_artwork::Layout;
use nalgebra::{Point2, Point3};

use crate::solver::ViewPoints;

/// One detected marker: its ID and its four image corners (pixels, OpenCV convention) in the
/// marker spec's order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerObservation {
    /// Marker ID.
    pub id: u16,
    /// Corners: origin first, counter-clockwise seen face-on.
    pub corners: [Point2<f64>; 4],
}

/// The correspondences of one view, and the IDs that were ignored.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MarkerBoardView {
    /// Object points (sheet frame, layout unit, `z = 0`) and image points.
    pub points: ViewPoints,
    /// IDs used, in the order of their correspondences (4 per ID).
    pub ids: Vec<u16>,
    /// IDs detected but not on the sheet.
    pub unknown_ids: Vec<u16>,
    /// IDs detected more than once (all their detections are dropped: ambiguous).
    pub duplicate_ids: Vec<u16>,
}

/// Builds a view from a layout and the markers detected in one image (see the module docs).
pub fn marker_board_view(layout: &Layout, observations: &[MarkerObservation]) -> MarkerBoardView {
    let mut view = MarkerBoardView::default();
    for (k, obs) in observations.iter().enumerate() {
        let repeated = observations
            .iter()
            .enumerate()
            .any(|(j, o)| j != k && o.id == obs.id);
        if repeated {
            if !view.duplicate_ids.contains(&obs.id) {
                view.duplicate_ids.push(obs.id);
            }
            continue;
        }
        let Ok(corners) = layout.marker_corners(obs.id) else {
            view.unknown_ids.push(obs.id);
            continue;
        };
        if obs
            .corners
            .iter()
            .any(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            view.unknown_ids.push(obs.id);
            continue;
        }
        view.ids.push(obs.id);
        for (o, p) in corners.iter().zip(&obs.corners) {
            view.points.object.push(Point3::new(o[0], o[1], o[2]));
            view.points.image.push(*p);
        }
    }
    view
}
