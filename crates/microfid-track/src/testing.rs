//! Test support (feature `test-support`, and this crate's own unit tests): exact synthetic
//! detections, a scripted [`MarkerDetector`] and the frames it reads, so that tracking can be
//! tested without images of real markers. `microfid-io` uses them for its offline tests.

use image::GrayImage;
use microfid_detect::{Detection, Polarity};
use nalgebra::{Matrix3, Point2};

use crate::tracker::MarkerDetector;
use microfid_detect::Region;

/// An exact axis-aligned detection: marker `id` with its origin at `(x, y)` (bottom-left on
/// screen), side `side` px, face-on and upright (cell v up = image y down).
pub fn detection(id: u16, x: f64, y: f64, side: f64) -> Detection {
    let c = side / microfid_detect::codec::SIDE_CELLS;
    let homography = Matrix3::new(c, 0.0, x, 0.0, -c, y, 0.0, 0.0, 1.0);
    let at = |u: f64, v: f64| Point2::new(x + c * u, y - c * v);
    Detection::new(
        id,
        [at(0.0, 0.0), at(6.0, 0.0), at(6.0, 6.0), at(0.0, 6.0)],
        at(3.0, 3.0),
        0,
        1.0,
        Polarity::Bright,
        homography,
    )
}

/// A scripted detector: frame `i` (a [`frame`]) contains `scenes[i]`; records every call.
#[derive(Debug, Clone, Default)]
pub struct Scripted {
    /// The detections of each frame, by frame index.
    pub scenes: Vec<Vec<Detection>>,
    /// Every call: the frame index and the searched region (`None`: the whole frame).
    pub calls: Vec<(usize, Option<Region>)>,
}

impl Scripted {
    fn inside(d: &Detection, r: &Region) -> bool {
        d.corners.iter().all(|c| {
            c.x >= f64::from(r.x)
                && c.y >= f64::from(r.y)
                && c.x <= f64::from(r.x + r.width)
                && c.y <= f64::from(r.y + r.height)
        })
    }
}

impl MarkerDetector for Scripted {
    fn detect_full(&mut self, image: &GrayImage) -> Vec<Detection> {
        let f = image.get_pixel(0, 0).0[0] as usize;
        self.calls.push((f, None));
        self.scenes[f].clone()
    }
    fn detect_region(&mut self, image: &GrayImage, region: Region) -> Vec<Detection> {
        let f = image.get_pixel(0, 0).0[0] as usize;
        self.calls.push((f, Some(region)));
        self.scenes[f]
            .iter()
            .filter(|d| Self::inside(d, &region))
            .cloned()
            .collect()
    }
}

/// A 400 × 300 frame whose first pixel holds its index (for the scripted detector).
pub fn frame(i: usize) -> GrayImage {
    let mut img = GrayImage::new(400, 300);
    img.put_pixel(0, 0, image::Luma([i as u8]));
    img
}
