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
    spec_of_side(rng, k, 30.0..90.0)
}

/// A marker of `side` px (tilt ≤ 30°, blur 0.8, noise 2), bright for even `k`, dark for odd.
fn spec_of_side(rng: &mut StdRng, k: usize, side: std::ops::Range<f64>) -> SingleMarker {
    SingleMarker {
        id: rng.random_range(0..=2047),
        side_px: rng.random_range(side),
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

/// Renders `count` grids (grid `k` of `cells(k)` × `cells(k)` cells, `sides` px, the rest
/// as [`spec_of_side`]) from `seed` and lists every reading of one as a marker.
fn grids_read(
    seed: u64,
    count: usize,
    cells: impl Fn(usize) -> usize,
    sides: std::ops::Range<f64>,
) -> Vec<String> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    let mut read = Vec::new();
    for k in 0..count {
        let n = cells(k);
        let spec = spec_of_side(&mut rng, k, sides.clone());
        let image = grid_frame(n, &spec, &mut rng);
        for d in detector.detect(&image) {
            read.push(format!(
                "{n} x {n} grid #{k} ({:.0} px) read as ID {}",
                spec.side_px, d.id
            ));
        }
    }
    read
}

#[test]
fn grids_of_other_sizes_are_not_markers() {
    let read = grids_read(14, 45, |k| [5, 7, 8][k % 3], 30.0..90.0);
    assert!(read.is_empty(), "{}", read.join("\n"));
}

/// Under 30 px (cells under 5 px as a 6 × 6 candidate) only the coarser 5 × 5 grid is
/// compared, at the cell cores. With that comparison disabled (`GRID_CHECK_MIN_CELL_PX` set
/// above 5) 2 of these 60 grids (23 and 29 px) read as markers; with it 1 still does (#47, 29 px, an interior of two bright blobs: its
/// refined quad is a trapezoid 27 px wide at the top and 31 px at the bottom, through which
/// neither grid fits). Not yet zero: the limit is documented in docs/accuracy.md.
#[test]
fn small_five_by_five_grids_are_not_markers() {
    let read = grids_read(16, 60, |_| 5, 19.0..30.0);
    assert!(read.len() <= 1, "{}", read.join("\n"));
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
