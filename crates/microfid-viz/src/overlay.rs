//! Overlay pictures: each marker's outline, ID, origin and axes drawn on the frame.
//!
//! Colours follow the paper's Fig. 2: X green, Y red, Z blue. Digits are drawn with a small
//! built-in bitmap font so that no font file is needed.

use image::GrayImage;
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_line_segment_mut};
use microfid_camera::CameraModel;
use microfid_camera::frame::Marker;
use microfid_detect::Detection;
use microfid_pose::PlanarPose;
use nalgebra::{Point2, Point3};

/// What [`overlay`] needs to draw 3-D axes: the camera, the marker side (in the unit of the
/// poses' translations) and one pose per detection, in the detections' order.
#[derive(Debug, Clone, Copy)]
pub struct PoseAxes<'a> {
    /// The calibrated camera the poses were solved with.
    pub camera: &'a CameraModel,
    /// The markers' outer side, in the unit of the poses' translations.
    pub side: f64,
    /// One pose per detection.
    pub poses: &'a [PlanarPose<Marker>],
}

/// The frame in colour with every detection drawn ([`draw_detection`]) and, given poses, each
/// marker's 3-D axes ([`draw_axes`]).
pub fn overlay(gray: &GrayImage, found: &[Detection], axes: Option<PoseAxes<'_>>) -> RgbImage {
    // Straight from the grey pixels (a `DynamicImage` would first copy the whole frame).
    let mut rgb = RgbImage::from_fn(gray.width(), gray.height(), |x, y| {
        let g = gray.get_pixel(x, y)[0];
        Rgb([g, g, g])
    });
    for (k, d) in found.iter().enumerate() {
        draw_detection(&mut rgb, d);
        if let Some((a, p)) = axes.and_then(|a| Some((a, a.poses.get(k)?))) {
            draw_axes(&mut rgb, a.camera, a.side, d, p);
        }
    }
    rgb
}

/// Outline colour.
const OUTLINE: Rgb<u8> = Rgb([255, 200, 0]);
/// X axis colour (green, as in the paper).
pub const X_AXIS: Rgb<u8> = Rgb([0, 220, 0]);
/// Y axis colour (red, as in the paper).
pub const Y_AXIS: Rgb<u8> = Rgb([230, 0, 0]);
/// Z axis colour (blue, as in the paper).
pub const Z_AXIS: Rgb<u8> = Rgb([40, 90, 255]);
/// Label colour.
const LABEL: Rgb<u8> = Rgb([0, 255, 255]);

/// 3 × 5 bitmaps of the digits 0–9, one row per entry, bit 2 = left column.
const DIGITS: [[u8; 5]; 10] = [
    [0b111, 0b101, 0b101, 0b101, 0b111],
    [0b010, 0b110, 0b010, 0b010, 0b111],
    [0b111, 0b001, 0b111, 0b100, 0b111],
    [0b111, 0b001, 0b111, 0b001, 0b111],
    [0b101, 0b101, 0b111, 0b001, 0b001],
    [0b111, 0b100, 0b111, 0b001, 0b111],
    [0b111, 0b100, 0b111, 0b101, 0b111],
    [0b111, 0b001, 0b010, 0b010, 0b010],
    [0b111, 0b101, 0b111, 0b101, 0b111],
    [0b111, 0b101, 0b111, 0b001, 0b111],
];

/// Draws a thick line segment (pixel coordinates, OpenCV convention).
pub fn thick_line(img: &mut RgbImage, a: Point2<f64>, b: Point2<f64>, width: f64, colour: Rgb<u8>) {
    let d = b - a;
    let len = d.norm();
    if !len.is_finite() || len < 1e-9 {
        return;
    }
    let n = nalgebra::Vector2::new(-d.y, d.x) / len;
    let half = (width / 2.0).max(0.0);
    let steps = (width.ceil() as i32).max(1);
    for k in 0..steps {
        let off = if steps == 1 {
            0.0
        } else {
            -half + width * f64::from(k) / f64::from(steps - 1)
        };
        let o = n * off;
        draw_line_segment_mut(
            img,
            ((a.x + o.x) as f32, (a.y + o.y) as f32),
            ((b.x + o.x) as f32, (b.y + o.y) as f32),
            colour,
        );
    }
}

/// Draws `text` (digits only; other characters leave a gap) with its top-left at (x, y), each
/// font pixel `scale` image pixels wide.
pub fn draw_digits(img: &mut RgbImage, text: &str, x: i64, y: i64, scale: u32, colour: Rgb<u8>) {
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    let s = i64::from(scale.max(1));
    for (k, ch) in text.chars().enumerate() {
        let Some(d) = ch.to_digit(10) else { continue };
        let glyph = DIGITS[d as usize];
        let gx = x + k as i64 * 4 * s;
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..3 {
                if bits & (0b100 >> col) == 0 {
                    continue;
                }
                for dy in 0..s {
                    for dx in 0..s {
                        let px = gx + col * s + dx;
                        let py = y + row as i64 * s + dy;
                        if (0..w).contains(&px) && (0..h).contains(&py) {
                            img.put_pixel(px as u32, py as u32, colour);
                        }
                    }
                }
            }
        }
    }
}

/// Width in image pixels of `text` drawn by [`draw_digits`] at `scale`.
pub fn digits_width(text: &str, scale: u32) -> i64 {
    let n = text.chars().count() as i64;
    (4 * n - 1).max(0) * i64::from(scale.max(1))
}

/// Draws one detection: outline, in-plane X (green) and Y (red) axes from the origin along the
/// marker's edges (half the side long), a dot on the origin, and the ID at the centre.
pub fn draw_detection(img: &mut RgbImage, det: &Detection) {
    let side = det.side_px();
    let width = (side / 40.0).clamp(1.0, 4.0);
    for i in 0..4 {
        thick_line(
            img,
            det.corners[i],
            det.corners[(i + 1) % 4],
            width,
            OUTLINE,
        );
    }
    let origin = det.corners[0];
    if let (Some(x_end), Some(y_end)) = (det.cell_to_image(3.0, 0.0), det.cell_to_image(0.0, 3.0)) {
        thick_line(img, origin, x_end, width * 1.5, X_AXIS);
        thick_line(img, origin, y_end, width * 1.5, Y_AXIS);
    }
    draw_filled_circle_mut(
        img,
        (origin.x.round() as i32, origin.y.round() as i32),
        (width * 1.5).round() as i32 + 1,
        Y_AXIS,
    );
    let label = det.id.to_string();
    let scale = ((side / 30.0).round() as u32).clamp(1, 6);
    let tw = digits_width(&label, scale);
    draw_digits(
        img,
        &label,
        det.center.x.round() as i64 - tw / 2,
        det.center.y.round() as i64 - i64::from(5 * scale) / 2,
        scale,
        LABEL,
    );
}

/// Draws a marker's pose `p` (solved with `camera` for a marker of outer side `side`) as 3-D
/// axes from its origin, half a side long: X green, Y red, Z blue (out of the face, towards
/// the camera), as in the paper's Fig. 2.
pub fn draw_axes(
    img: &mut RgbImage,
    camera: &CameraModel,
    side: f64,
    d: &Detection,
    p: &PlanarPose<Marker>,
) {
    let s = side * 0.5;
    let pose = &p.best.pose;
    let project = |x: f64, y: f64, z: f64| {
        camera
            .project(&pose.transform_point(&Point3::new(x, y, z)))
            .ok()
    };
    let width = (d.side_px() / 25.0).clamp(1.0, 5.0);
    if let Some(o) = project(0.0, 0.0, 0.0) {
        for (end, colour) in [
            (project(s, 0.0, 0.0), X_AXIS),
            (project(0.0, s, 0.0), Y_AXIS),
            (project(0.0, 0.0, s), Z_AXIS),
        ] {
            if let Some(e) = end {
                thick_line(img, o, e, width, colour);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digits_are_drawn_inside_the_image_only() {
        let mut img = RgbImage::new(20, 10);
        draw_digits(&mut img, "18", 1, 1, 1, LABEL);
        // '1' has its middle column lit on every row.
        assert_eq!(*img.get_pixel(2, 1), LABEL);
        assert_eq!(*img.get_pixel(2, 5), LABEL);
        // Partly outside: no panic.
        draw_digits(&mut img, "8888", 15, 7, 2, LABEL);
        assert_eq!(digits_width("18", 1), 7);
    }
}

#[cfg(test)]
mod overlay_tests {
    use super::*;
    use microfid_detect::{Detector, DetectorConfig};
    use microfid_synth::presets::{Microscope, SingleMarker};

    #[test]
    fn a_detection_is_outlined_where_it_was_found() {
        let frame = SingleMarker {
            id: 77,
            side_px: 80.0,
            microscope: Microscope::flat(),
            ..SingleMarker::default()
        }
        .scene()
        .expect("a valid scene")
        .render()
        .expect("renders");
        let gray = frame.image.to_gray8();
        let found = Detector::new(DetectorConfig::default())
            .expect("default configuration")
            .detect(&gray);
        assert_eq!(found.len(), 1);
        let rgb = overlay(&gray, &found, None);
        assert_eq!(rgb.dimensions(), gray.dimensions());
        // Halfway along the first edge the outline is drawn; the frame stays grey elsewhere.
        let mid = nalgebra::center(&found[0].corners[1], &found[0].corners[2]);
        let near = |p: &Rgb<u8>| p == &OUTLINE;
        let hit = (-1..=1).any(|dy| {
            (-1..=1).any(|dx| {
                let (x, y) = (mid.x.round() as i64 + dx, mid.y.round() as i64 + dy);
                near(rgb.get_pixel(x as u32, y as u32))
            })
        });
        assert!(hit, "no outline at {mid}");
        let far = rgb.get_pixel(2, 2);
        assert_eq!(far[0], far[1]);
        assert_eq!(far[1], far[2]);
    }
}
