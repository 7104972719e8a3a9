//! The per-frame budget of expensive work (docs/reliability.md): a frame full of marker-like
//! squares costs a bounded amount of work, says so in `FrameStats::budget_skipped`, and the
//! same with and without rayon.
// Test helpers panic on failure: that is how a test fails.
#![allow(clippy::unwrap_used)]

use image::{GrayImage, Luma};
use microfid_detect::{Detector, DetectorConfig};

/// Bright 14 px squares on a 16 px pitch, each a 6 × 6 grid with a bright border and a
/// pseudo-random interior (as `microfid_benches::square_field_frame`).
fn square_field(width: u32, height: u32) -> GrayImage {
    let mut state = 7u64;
    let mut img = GrayImage::from_pixel(width, height, Luma([60]));
    let mut y0 = 1;
    while y0 + 14 < height {
        let mut x0 = 1;
        while x0 + 14 < width {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            for dy in 0..14 {
                for dx in 0..14 {
                    let (cx, cy) = (dx * 6 / 14, dy * 6 / 14);
                    let border = cx == 0 || cy == 0 || cx == 5 || cy == 5;
                    let bit = (cy - cy.min(1)) * 4 + (cx - cx.min(1));
                    let bright = border || (state >> (bit % 64)) & 1 == 1;
                    img.put_pixel(x0 + dx, y0 + dy, Luma([if bright { 200 } else { 60 }]));
                }
            }
            x0 += 16;
        }
        y0 += 16;
    }
    img
}

#[test]
fn a_field_of_marker_like_squares_is_cut_by_the_budget() {
    let field = square_field(320, 240);
    let config = DetectorConfig {
        parallel: false,
        max_pattern_fits_per_frame: 8,
        ..DetectorConfig::default()
    };
    let mut d = Detector::new(config.clone()).unwrap();
    let found = d.detect(&field);
    let s = d.stats();
    assert!(s.quads > 200, "{s:?}");
    assert_eq!(
        s.refined, 8,
        "only the budget's candidates are examined: {s:?}"
    );
    assert_eq!(s.budget_skipped, s.quads - 8, "{s:?}");
    // Deterministic, and the same on the rayon pool.
    let mut p = Detector::new(DetectorConfig {
        parallel: true,
        ..config
    })
    .unwrap();
    assert_eq!(p.detect(&field), found);
    assert_eq!(p.stats().budget_skipped, s.budget_skipped);
}

#[test]
fn ordinary_frames_are_not_cut() {
    let mut img = GrayImage::from_pixel(200, 200, Luma([60]));
    for y in 40..160 {
        for x in 40..160 {
            img.put_pixel(x, y, Luma([200]));
        }
    }
    let mut d = Detector::new(DetectorConfig::default()).unwrap();
    d.detect(&img);
    assert_eq!(d.stats().budget_skipped, 0);
}
