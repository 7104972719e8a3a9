//! Shared pieces of the microfid benchmarks: the rendered frames of the detection bench and a
//! criterion measurement of thread CPU time.
//!
//! The detection bench (`benches/detect.rs`), the `bench_frames` example (which writes the same
//! frames as PNG for the OpenCV timing script) and the `stage_times` example (per-stage wall
//! time of the detector) all take their frames from [`detect_frame`], so they time exactly the
//! same pixels; the small-marker frame of both comes from [`small_marker_frame`].

use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use image::GrayImage;
use microfid_synth::presets::MultiMarker;
use microfid_synth::{GroundTruth, SynthError};

/// The detection bench's frames: name, width, height, marker count.
pub const DETECT_FRAMES: [(&str, u32, u32, usize); 5] = [
    ("640x480/1", 640, 480, 1),
    ("1600x1200/1", 1600, 1200, 1),
    ("1600x1200/5", 1600, 1200, 5),
    ("1600x1200/12", 1600, 1200, 12),
    ("2592x1944/5", 2592, 1944, 5),
];

/// The seed of every detection bench frame.
pub const DETECT_SEED: u64 = 5;

/// The preset behind every detection bench frame, for `width × height` with `count` markers:
/// `MultiMarker` with seed [`DETECT_SEED`] and the preset's defaults otherwise (markers of
/// 40–90 px, textured silicon/gold, blur σ 0.8 px, noise σ 2 grey levels).
pub fn detect_preset(width: u32, height: u32, count: usize) -> MultiMarker {
    MultiMarker {
        count,
        width,
        height,
        seed: DETECT_SEED,
        ..MultiMarker::default()
    }
}

/// Renders one detection bench frame (8-bit) with its ground truth.
pub fn detect_frame(
    width: u32,
    height: u32,
    count: usize,
) -> Result<(GrayImage, GroundTruth), SynthError> {
    let rendered = detect_preset(width, height, count).scene()?.render()?;
    Ok((rendered.image.to_gray8(), rendered.truth))
}

/// The small-marker bench frame (`detect/small/1-thread`): 800 × 600, 12 textured markers of
/// 16–24 px, tilt up to 40°, blur σ 1.5, noise σ 8 (seed 4242), 8-bit.
pub fn small_marker_frame() -> Result<GrayImage, SynthError> {
    let spec = MultiMarker {
        count: 12,
        side_px: [16.0, 24.0],
        width: 800,
        height: 600,
        tilt_deg: 40.0,
        blur: 1.5,
        noise: 8.0,
        textured: true,
        seed: 4242,
        ..MultiMarker::default()
    };
    Ok(spec.scene()?.render()?.image.to_gray8())
}

/// A frame full of marker-like squares, the detector's worst case (`docs/reliability.md`):
/// bright 14 px squares on a 16 px pitch over a dark ground (grey 60), each a 6 × 6 grid of
/// 14/6 px cells with a bright border and a random interior (grey 200 or 60, from a fixed
/// xorshift sequence seeded by `seed`). Every square passes the cheap border check, and
/// their cells are small enough for the expensive pattern fit.
pub fn square_field_frame(width: u32, height: u32, seed: u64) -> GrayImage {
    let mut state = seed | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let (side, pitch) = (14u32, 16u32);
    let mut img = GrayImage::from_pixel(width, height, image::Luma([60]));
    let mut y0 = 1;
    while y0 + side < height {
        let mut x0 = 1;
        while x0 + side < width {
            let bits = next();
            for dy in 0..side {
                for dx in 0..side {
                    let (cx, cy) = (dx * 6 / side, dy * 6 / side);
                    let border = cx == 0 || cy == 0 || cx == 5 || cy == 5;
                    let bit = (cy - cy.min(1)) * 4 + (cx - cx.min(1));
                    let bright = border || (bits >> (bit % 64)) & 1 == 1;
                    img.put_pixel(
                        x0 + dx,
                        y0 + dy,
                        image::Luma([if bright { 200 } else { 60 }]),
                    );
                }
            }
            x0 += pitch;
        }
        y0 += pitch;
    }
    img
}

/// Criterion measurement: CPU time consumed by the calling thread
/// (`CLOCK_THREAD_CPUTIME_ID` through the `cpu-time` crate).
///
/// These machines are shared: time the thread spends descheduled is not counted (cache and SMT
/// contention still are). Meaningless for work on other threads (rayon): use wall time there.
pub struct ThreadCpuTime {
    /// Only lends its duration formatter.
    wall: WallTime,
}

impl Default for ThreadCpuTime {
    fn default() -> Self {
        Self { wall: WallTime }
    }
}

impl Measurement for ThreadCpuTime {
    type Intermediate = cpu_time::ThreadTime;
    type Value = Duration;

    fn start(&self) -> Self::Intermediate {
        cpu_time::ThreadTime::now()
    }
    fn end(&self, start: Self::Intermediate) -> Self::Value {
        start.elapsed()
    }
    fn add(&self, v1: &Self::Value, v2: &Self::Value) -> Self::Value {
        *v1 + *v2
    }
    fn zero(&self) -> Self::Value {
        Duration::ZERO
    }
    fn to_f64(&self, value: &Self::Value) -> f64 {
        value.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        self.wall.formatter()
    }
}
