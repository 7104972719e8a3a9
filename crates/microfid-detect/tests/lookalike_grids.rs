//! Bordered cell grids of other sizes (5 × 5, 7 × 7, 8 × 8: test structures, perforated
//! plates) are not markers: the detector must not read them as a 6 × 6 marker, whatever their
//! interior, while the real markers rendered the same way are still read.
#![allow(clippy::unwrap_used)] // Tests may unwrap.

use microfid_camera::frame;
use microfid_detect::{Detector, DetectorConfig};
use microfid_synth::presets::{SingleMarker, place_on_plane};
use microfid_synth::{Material, Object, RectObject};
use rand::{Rng, SeedableRng, rngs::StdRng};

/// Side of the rendered grid in scene units (the preset's marker side).
const SIDE: f64 = 48.0;

/// The preset's scene with its marker replaced by an `n × n` grid of the same size and pose:
/// a border of metal cells and a random interior.
fn grid_frame(n: usize, spec: &SingleMarker, rng: &mut StdRng) -> image::GrayImage {
    let mut scene = spec.scene().unwrap();
    let Some(Object::Marker(marker)) = scene.objects.pop() else {
        panic!("the preset's last object is its marker");
    };
    let (metal, ground) = spec.levels.metal_ground(spec.polarity);
    let plane = marker.pose.to_pose::<frame::Board>([0.0, 0.0]).unwrap();
    let cell = SIDE / n as f64;
    let rect = |x: f64, y: f64, w: f64, level: f64, material: Material| {
        Object::Rect(RectObject {
            width: w,
            height: w,
            level,
            material,
            pose: place_on_plane(&plane, x, y, 0.0, [w / 2.0, w / 2.0]),
        })
    };
    scene
        .objects
        .push(rect(0.0, 0.0, SIDE, metal, Material::Metal));
    for row in 1..n - 1 {
        for col in 1..n - 1 {
            if rng.random_bool(0.5) {
                let x = (col as f64 + 0.5) * cell - SIDE / 2.0;
                let y = (row as f64 + 0.5) * cell - SIDE / 2.0;
                scene
                    .objects
                    .push(rect(x, y, cell, ground, Material::Plain));
            }
        }
    }
    scene.render().unwrap().image.to_gray8()
}

fn spec(rng: &mut StdRng, k: usize) -> SingleMarker {
    SingleMarker {
        id: rng.random_range(0..=2047),
        side_px: rng.random_range(30.0..90.0),
        rotation_deg: rng.random_range(0.0..360.0),
        tilt_deg: rng.random_range(0.0..30.0),
        offset_px: [rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5)],
        blur: 0.8,
        noise: 2.0,
        seed: k as u64,
        polarity: if k.is_multiple_of(2) {
            microfid_codec::Polarity::Bright
        } else {
            microfid_codec::Polarity::Dark
        },
        ..SingleMarker::default()
    }
}

#[test]
fn grids_of_other_sizes_are_not_markers() {
    let mut rng = StdRng::seed_from_u64(14);
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    let mut read = Vec::new();
    for k in 0..45 {
        let n = [5, 7, 8][k % 3];
        let spec = spec(&mut rng, k);
        let image = grid_frame(n, &spec, &mut rng);
        for d in detector.detect(&image) {
            read.push(format!("{n} x {n} grid #{k} read as ID {}", d.id));
        }
    }
    assert!(read.is_empty(), "{}", read.join("\n"));
}

#[test]
fn markers_rendered_alike_are_read() {
    let mut rng = StdRng::seed_from_u64(15);
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    let mut missed = Vec::new();
    for k in 0..15 {
        let spec = spec(&mut rng, k);
        let image = spec.scene().unwrap().render().unwrap().image.to_gray8();
        if !detector.detect(&image).iter().any(|d| d.id == spec.id) {
            missed.push(format!(
                "marker #{k} (ID {}, {:.0} px)",
                spec.id, spec.side_px
            ));
        }
    }
    assert!(missed.is_empty(), "missed {}", missed.join(", "));
}
