//! The pictures of `microfid calibrate --report DIR`: residual arrows on every used view, a
//! coverage map of all corners, and `report.json` with the arrow scale.

use std::path::Path;

use anyhow::Context;
use image::{GrayImage, Rgb, RgbImage};
use microfid_calib::{ViewSet, ViewSetCalibration};
use nalgebra::Point2;
use serde_json::json;

/// Residual arrows per used view (on the image, from `images`, indexed like the views given)
/// and a coverage map of all corners, into `dir`.
pub fn write_report(
    dir: &Path,
    set: &ViewSet,
    cal: &ViewSetCalibration,
    images: &[Option<GrayImage>],
) -> anyhow::Result<()> {
    let (result, used) = (&cal.result, &cal.used);
    let views = set.used_points();
    let found = set.views();
    use imageproc::drawing::{draw_hollow_circle_mut, draw_hollow_rect_mut, draw_line_segment_mut};
    use imageproc::rect::Rect;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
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
    for (k, &i) in used.iter().enumerate() {
        let Some(Some(gray)) = images.get(i) else {
            continue;
        };
        let mut rgb = RgbImage::from_fn(w, h, |x, y| {
            let g = gray.get_pixel(x, y)[0] / 2 + 64;
            Rgb([g, g, g])
        });
        for (p, e) in views[k].image.iter().zip(&result.residuals[k]) {
            let a = (p.x as f32, p.y as f32);
            let b = ((p.x + scale * e.x) as f32, (p.y + scale * e.y) as f32);
            draw_hollow_circle_mut(
                &mut rgb,
                (p.x.round() as i32, p.y.round() as i32),
                2,
                Rgb([0, 200, 0]),
            );
            draw_line_segment_mut(&mut rgb, a, b, Rgb([255, 40, 40]));
        }
        let stem = Path::new(&found[i].0)
            .file_stem()
            .map_or_else(|| format!("view{i}"), |s| s.to_string_lossy().into_owned());
        let path = dir.join(format!("residuals_{stem}.png"));
        rgb.save(&path)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let mut cov = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    for gx in 1..4 {
        let x = (f64::from(w) * f64::from(gx) / 4.0) as f32;
        draw_line_segment_mut(&mut cov, (x, 0.0), (x, h as f32), Rgb([200, 200, 200]));
        let y = (f64::from(h) * f64::from(gx) / 4.0) as f32;
        draw_line_segment_mut(&mut cov, (0.0, y), (w as f32, y), Rgb([200, 200, 200]));
    }
    let palette = [
        [230, 25, 75],
        [60, 180, 75],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 160, 160],
        [240, 50, 230],
        [128, 128, 0],
    ];
    for (k, v) in views.iter().enumerate() {
        let c = palette[k % palette.len()];
        for p in &v.image {
            let r = Rect::at(p.x.round() as i32 - 1, p.y.round() as i32 - 1).of_size(3, 3);
            draw_hollow_rect_mut(&mut cov, r, Rgb(c));
        }
        draw_outline(&mut cov, &v.image, Rgb(c));
    }
    let path = dir.join("coverage.png");
    cov.save(&path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    // What the pictures show, in numbers (the arrows have no legend).
    let index = json!({
        "coverage": "coverage.png",
        "residual_arrow_scale": scale,
        "residual_arrow_scale_note": "arrow length in image pixels per pixel of residual (projected − observed)",
        "max_residual_px": max_res,
        "views": used.iter().enumerate().map(|(k, &i)| {
            let stem = Path::new(&found[i].0)
                .file_stem()
                .map_or_else(|| format!("view{i}"), |s| s.to_string_lossy().into_owned());
            json!({
                "image": found[i].0,
                "picture": format!("residuals_{stem}.png"),
                "rms": result.view_rms.get(k),
            })
        }).collect::<Vec<_>>(),
    });
    let path = dir.join("report.json");
    std::fs::write(&path, serde_json::to_string_pretty(&index)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Joins consecutive points (board rows) lightly so the views can be told apart.
fn draw_outline(img: &mut RgbImage, pts: &[Point2<f64>], c: Rgb<u8>) {
    let faded = Rgb([c[0] / 2 + 127, c[1] / 2 + 127, c[2] / 2 + 127]);
    for pair in pts.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if (b - a).norm() < 0.25 * f64::from(img.width()) {
            imageproc::drawing::draw_line_segment_mut(
                img,
                (a.x as f32, a.y as f32),
                (b.x as f32, b.y as f32),
                faded,
            );
        }
    }
}
