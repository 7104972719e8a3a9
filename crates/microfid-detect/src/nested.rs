//! Markers nested inside another candidate: a dark marker etched into a gold pad, a gold
//! marker at the bottom of a cavity ringed by gold.
//!
//! The threshold's outer contours stop at the first boundary: inside a bright pad, the dark
//! marker is a component nested in a hole of the pad's dark surroundings, which the outer
//! contours (OpenCV's `RETR_EXTERNAL`) never reach, and tracing every hole (`RETR_LIST`)
//! costs far more than it finds. Instead, a candidate that failed to decode and looks like a
//! host (a quad of one colour whose interior has a good share of the other) is searched again
//! for the other printing: its box is cut out of the (smoothed) frame and thresholded and
//! traced on its own, so that the marker's border is an outer contour there. The search is
//! bounded: [`MAX_HOST_CHECKS`] candidates checked and [`MAX_NESTED_SEARCHES`] hosts searched
//! a frame, at most the frame's area in all.

use image::GrayImage;
use microfid_pose::apply_homography;
use microfid_subpix::bilinear;
use nalgebra::Point2;

use crate::cells::{GRID_CHECK_MIN_CELL_PX, cell_homography};
use crate::quad::Quad;
use crate::{DetectorConfig, Polarity, Region};

/// Smallest host side, as a multiple of the smallest marker side it may hold (the larger of
/// [`DetectorConfig::min_side_px`] and 6 × [`NESTED_MIN_CELL_PX`]): a quiet zone of one cell
/// around it (8 cells over 6).
pub const NESTED_HOST_MIN_SIDE_FACTOR: f64 = 8.0 / 6.0;

/// Most hosts searched a frame (larger first); the others count as
/// [`FrameStats::budget_skipped`](crate::FrameStats::budget_skipped).
pub const MAX_NESTED_SEARCHES: usize = 32;

/// Most candidates checked a frame for whether they look like a host (the largest first);
/// the check samples about 140 points.
pub const MAX_HOST_CHECKS: usize = 4 * MAX_NESTED_SEARCHES;

/// Smallest share of the host's interior (cell coordinates 1 to 5 of its 6 × 6 square) that
/// must be nearer the colour outside the host than the host's own: a dark marker on a pad
/// covers about half of it; a bare pad or trench none.
pub const NESTED_MIN_INTERIOR_SHARE: f64 = 0.2;

/// Depth (cells of the host's 6 × 6 square) of the rings sampled just inside and just
/// outside the host's outline for its own level and its surroundings'.
const RING_DEPTH_CELLS: f64 = 0.4;

/// Samples a side on each ring.
const RING_SAMPLES: usize = 7;

/// Samples an axis over the interior.
const INTERIOR_SAMPLES: usize = 9;

/// Whether the candidate `quad` of printing `polarity` (its outline's colour) looks like a
/// host of a marker of the other printing: at least [`NESTED_HOST_MIN_SIDE_FACTOR`] times the
/// smallest marker side it may hold, its inner ring differing from its outer ring by at least
/// [`DetectorConfig::min_cell_contrast`] in its printing's direction, and at least
/// [`NESTED_MIN_INTERIOR_SHARE`] of its interior nearer the outer level than the inner.
/// Touching candidates (an open side) are not hosts.
pub fn looks_like_host(
    image: &GrayImage,
    quad: &Quad,
    polarity: Polarity,
    config: &DetectorConfig,
) -> bool {
    let smallest_marker = config.min_side_px.max(6.0 * NESTED_MIN_CELL_PX);
    if quad.open_side.is_some() || quad.min_side() < NESTED_HOST_MIN_SIDE_FACTOR * smallest_marker {
        return false;
    }
    let Ok(h) = cell_homography(&quad.corners) else {
        return false;
    };
    let (w, ht) = (f64::from(image.width()), f64::from(image.height()));
    let sample = |u: f64, v: f64| {
        let p = apply_homography(&h, &Point2::new(u, v)).ok()?;
        (p.x >= 0.0 && p.y >= 0.0 && p.x <= w - 1.0 && p.y <= ht - 1.0)
            .then(|| bilinear(image, p.x, p.y))
    };
    // Mean over the ring at `d` cells outside the outline (negative: inside).
    let ring = |d: f64| -> Option<f64> {
        let (lo, hi) = (-d, 6.0 + d);
        let mut sum = 0.0;
        for i in 0..RING_SAMPLES {
            let t = 6.0 * (i as f64 + 0.5) / RING_SAMPLES as f64;
            sum += sample(t, lo)? + sample(hi, t)? + sample(t, hi)? + sample(lo, t)?;
        }
        Some(sum / (4 * RING_SAMPLES) as f64)
    };
    let (Some(inner), Some(outer)) = (ring(-RING_DEPTH_CELLS), ring(RING_DEPTH_CELLS)) else {
        return false;
    };
    let sign = if polarity == Polarity::Bright {
        1.0
    } else {
        -1.0
    };
    let contrast = sign * (inner - outer);
    if contrast < config.min_cell_contrast {
        return false;
    }
    let mid = 0.5 * (inner + outer);
    let mut other = 0usize;
    for j in 0..INTERIOR_SAMPLES {
        for i in 0..INTERIOR_SAMPLES {
            let step = 4.0 / (INTERIOR_SAMPLES - 1) as f64;
            let (u, v) = (1.0 + step * i as f64, 1.0 + step * j as f64);
            match sample(u, v) {
                Some(s) if sign * (s - mid) < 0.0 => other += 1,
                Some(_) => {}
                None => return false,
            }
        }
    }
    other as f64 >= NESTED_MIN_INTERIOR_SHARE * (INTERIOR_SAMPLES * INTERIOR_SAMPLES) as f64
}

/// Smallest mean cell (pixels; 18 px markers) of a candidate found inside a host: the grid
/// check's floor ([`GRID_CHECK_MIN_CELL_PX`]). Smaller nested candidates are dropped, since
/// nothing there tells a marker from a bordered 5 × 5 or 7 × 7 grid: on the MEMS-die frames
/// with 9–20 px markers, 3 dark lookalike grids of 12–16 px on pads (of 40 frames) read as
/// markers with this floor set to 0.
pub const NESTED_MIN_CELL_PX: f64 = GRID_CHECK_MIN_CELL_PX;

/// Smallest distance (pixels) of a nested candidate's corner from its host's box: the box
/// is pulled in from the host's edge ([`search_region`]), and a 10 px marker on a pad of 1.5
/// cells lies under 2.5 px inside it, closer than the frame's
/// [`DetectorConfig::min_border_distance_px`].
pub const NESTED_MIN_BORDER_DISTANCE_PX: f64 = 1.0;

/// The configuration for the candidates inside a host's box: `config` with
/// [`NESTED_MIN_BORDER_DISTANCE_PX`] as the border distance where that is smaller.
pub fn nested_config(config: &DetectorConfig) -> DetectorConfig {
    DetectorConfig {
        min_border_distance_px: config
            .min_border_distance_px
            .min(NESTED_MIN_BORDER_DISTANCE_PX),
        ..config.clone()
    }
}

/// The box searched inside a host: the bounding box of its outline, pulled in by 4 % of its
/// side (at least a pixel) so that the host's own edge stays out of it where the host is not
/// tilted, clipped to the `width × height` frame.
pub fn search_region(quad: &Quad, width: u32, height: u32) -> Option<Region> {
    let inset = (0.04 * quad.mean_side()).max(1.0);
    let xs = quad.corners.map(|c| c.x);
    let ys = quad.corners.map(|c| c.y);
    let (x0, x1) = (
        xs.iter().copied().fold(f64::INFINITY, f64::min) + inset,
        xs.iter().copied().fold(f64::NEG_INFINITY, f64::max) - inset,
    );
    let (y0, y1) = (
        ys.iter().copied().fold(f64::INFINITY, f64::min) + inset,
        ys.iter().copied().fold(f64::NEG_INFINITY, f64::max) - inset,
    );
    Region::covering(x0, y0, x1, y1, width, height).filter(|r| r.width >= 8 && r.height >= 8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    fn quad(x0: f64, y0: f64, s: f64) -> Quad {
        let corners = [
            Point2::new(x0, y0),
            Point2::new(x0 + s, y0),
            Point2::new(x0 + s, y0 + s),
            Point2::new(x0, y0 + s),
        ];
        Quad {
            corners,
            perimeter: 4.0 * s,
            open_side: None,
            hidden_depths: None,
        }
    }

    /// A bright 60 px pad at (20, 20) on a dark ground, with a dark 36 px square inside or
    /// not.
    fn pad(with_dark_inside: bool) -> GrayImage {
        GrayImage::from_fn(100, 100, |x, y| {
            let inside = |a: u32, b: u32| (a..b).contains(&x) && (a..b).contains(&y);
            Luma([if with_dark_inside && inside(32, 68) {
                40
            } else if inside(20, 80) {
                200
            } else {
                50
            }])
        })
    }

    #[test]
    fn a_pad_with_a_dark_square_is_a_host_and_a_bare_pad_is_not() {
        let cfg = DetectorConfig::default();
        let q = quad(20.0, 20.0, 59.0);
        assert!(looks_like_host(&pad(true), &q, Polarity::Bright, &cfg));
        assert!(!looks_like_host(&pad(false), &q, Polarity::Bright, &cfg));
        // The wrong printing: the pad is not darker than its surroundings.
        assert!(!looks_like_host(&pad(true), &q, Polarity::Dark, &cfg));
        // Too small to hold a nested marker of the smallest side (18 px).
        let tiny = quad(20.0, 20.0, 22.0);
        assert!(!looks_like_host(&pad(true), &tiny, Polarity::Bright, &cfg));
    }

    #[test]
    fn the_region_is_the_box_pulled_in_and_clipped() {
        let r = search_region(&quad(20.0, 20.0, 50.0), 100, 100).unwrap();
        assert_eq!((r.x, r.y), (22, 22));
        assert!(r.x + r.width <= 70 && r.y + r.height <= 70);
        let clipped = search_region(&quad(-30.0, 10.0, 50.0), 100, 100).unwrap();
        assert_eq!(clipped.x, 0);
        assert!(search_region(&quad(1.0, 1.0, 6.0), 100, 100).is_none());
    }
}
