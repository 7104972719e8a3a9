//! The pictures of a calibration (`microfid calibrate --report DIR`): residual arrows on every
//! used view, a coverage map of all corners, and `report.json` with the arrow scale.

use std::path::Path;

use crate::{Result, io_error, save_rgb};
use image::{GrayImage, Rgb, RgbImage};
use imageproc::drawing::{draw_hollow_circle_mut, draw_hollow_rect_mut, draw_line_segment_mut};
use imageproc::rect::Rect;
use microfid_calib::{ViewPoints, ViewSet, ViewSetCalibration};
use nalgebra::{Point2, Vector2};
use serde::Serialize;

/// Colours of the views on the coverage map, in turn.
const PALETTE: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 180, 75],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 160, 160],
    [240, 50, 230],
    [128, 128, 0],
];

/// `report.json`: what the pictures show, in numbers (the arrows have no legend).
#[derive(Debug, Serialize)]
struct ReportIndex {
    coverage: &'static str,
    residual_arrow_scale: f64,
    residual_arrow_scale_note: &'static str,
    max_residual_px: f64,
    views: Vec<ReportView>,
}

/// One used view in `report.json`.
#[derive(Debug, Serialize)]
struct ReportView {
    image: String,
    picture: String,
    rms: Option<f64>,
}

/// Residual arrows per used view (`residuals_STEM.png`, drawn on the view's image from
/// `images`, indexed like the views given; a view without an image gets no picture), a
/// coverage map of all corners (`coverage.png`) and `report.json`, into `dir` (created).
pub fn write_report(
    dir: &Path,
    set: &ViewSet,
    cal: &ViewSetCalibration,
    images: &[Option<GrayImage>],
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let result = &cal.result;
    let (views, names) = (set.used_points(), set.views());
    let (w, h) = result.image_size;
    // One scale for every view: the largest residual becomes 5 % of the image diagonal.
    let max_res = result
        .residuals
        .iter()
        .flatten()
        .map(|e| e.norm())
        .fold(0.0, f64::max)
        .max(1e-9);
    let scale = 0.05 * f64::from(w).hypot(f64::from(h)) / max_res;
    let mut index = ReportIndex {
        coverage: "coverage.png",
        residual_arrow_scale: scale,
        residual_arrow_scale_note: "arrow length in image pixels per pixel of residual (projected − observed)",
        max_residual_px: max_res,
        views: Vec::new(),
    };
    for (k, &i) in cal.used.iter().enumerate() {
        let picture = picture_name(&names[i].0, i);
        if let Some(Some(gray)) = images.get(i) {
            let rgb = residual_picture(gray, &views[k], &result.residuals[k], scale);
            save_rgb(&rgb, &dir.join(&picture))?;
        }
        index.views.push(ReportView {
            image: names[i].0.clone(),
            picture,
            rms: result.view_rms.get(k).copied(),
        });
    }
    save_rgb(&coverage_picture(w, h, &views), &dir.join("coverage.png"))?;
    let path = dir.join("report.json");
    std::fs::write(&path, serde_json::to_string_pretty(&index)? + "\n").map_err(io_error(&path))
}

/// `residuals_STEM.png` for the view named `name` (the `i`-th given).
fn picture_name(name: &str, i: usize) -> String {
    let stem = Path::new(name)
        .file_stem()
        .map_or_else(|| format!("view{i}"), |s| s.to_string_lossy().into_owned());
    format!("residuals_{stem}.png")
}

/// The view, dimmed, with each corner circled and its residual drawn `scale` times longer.
fn residual_picture(
    gray: &GrayImage,
    view: &ViewPoints,
    residuals: &[Vector2<f64>],
    scale: f64,
) -> RgbImage {
    let mut rgb = RgbImage::from_fn(gray.width(), gray.height(), |x, y| {
        let g = gray.get_pixel(x, y)[0] / 2 + 64;
        Rgb([g, g, g])
    });
    for (p, e) in view.image.iter().zip(residuals) {
        let a = (p.x as f32, p.y as f32);
        let b = ((p.x + scale * e.x) as f32, (p.y + scale * e.y) as f32);
        let centre = (p.x.round() as i32, p.y.round() as i32);
        draw_hollow_circle_mut(&mut rgb, centre, 2, Rgb([0, 200, 0]));
        draw_line_segment_mut(&mut rgb, a, b, Rgb([255, 40, 40]));
    }
    rgb
}

/// Every view's corners on a white `w × h` picture with a 4 × 4 grid, one colour a view.
fn coverage_picture(w: u32, h: u32, views: &[ViewPoints]) -> RgbImage {
    let mut cov = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let grid = Rgb([200, 200, 200]);
    for gx in 1..4 {
        let x = (f64::from(w) * f64::from(gx) / 4.0) as f32;
        draw_line_segment_mut(&mut cov, (x, 0.0), (x, h as f32), grid);
        let y = (f64::from(h) * f64::from(gx) / 4.0) as f32;
        draw_line_segment_mut(&mut cov, (0.0, y), (w as f32, y), grid);
    }
    for (k, v) in views.iter().enumerate() {
        let c = Rgb(PALETTE[k % PALETTE.len()]);
        for p in &v.image {
            let r = Rect::at(p.x.round() as i32 - 1, p.y.round() as i32 - 1).of_size(3, 3);
            draw_hollow_rect_mut(&mut cov, r, c);
        }
        draw_outline(&mut cov, &v.image, c);
    }
    cov
}

/// Joins consecutive points (board rows) lightly so the views can be told apart.
fn draw_outline(img: &mut RgbImage, pts: &[Point2<f64>], c: Rgb<u8>) {
    let faded = Rgb([c[0] / 2 + 127, c[1] / 2 + 127, c[2] / 2 + 127]);
    for pair in pts.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if (b - a).norm() < 0.25 * f64::from(img.width()) {
            draw_line_segment_mut(
                img,
                (a.x as f32, a.y as f32),
                (b.x as f32, b.y as f32),
                faded,
            );
        }
    }
}
