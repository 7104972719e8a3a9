//! The MEMS-die preset: frame sizes, determinism, placement rules (markers inside the frame,
//! apart from each other and from the lookalikes), situations and hidden fractions, and
//! parameter errors.

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use microfid_codec::Polarity;
use microfid_synth::presets::{DieTruth, LookalikeKind, MemsDie, Microscope, Situation};
use microfid_synth::{GroundTruth, SynthError};

/// Whether two convex polygons (image corners) overlap, by the separating-axis test; `gap`
/// pixels of separation count as overlap.
fn polygons_overlap(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4], gap: f64) -> bool {
    for poly in [a, b] {
        for k in 0..4 {
            let (p, q) = (poly[k], poly[(k + 1) % 4]);
            let n = [q[1] - p[1], p[0] - q[0]];
            let len = n[0].hypot(n[1]);
            let proj = |pts: &[[f64; 2]; 4]| {
                pts.iter()
                    .map(|v| (v[0] * n[0] + v[1] * n[1]) / len)
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                        (lo.min(x), hi.max(x))
                    })
            };
            let ((a0, a1), (b0, b1)) = (proj(a), proj(b));
            if a1 + gap < b0 || b1 + gap < a0 {
                return false;
            }
        }
    }
    true
}

/// The checks every frame must pass; returns nothing, panics with the frame's seed.
fn check_frame(spec: &MemsDie, truth: &GroundTruth, die: &DieTruth) {
    let seed = spec.seed;
    let (w, h) = (f64::from(truth.width), f64::from(truth.height));
    assert_eq!(truth.markers.len(), spec.markers, "seed {seed}");
    assert_eq!(die.markers.len(), spec.markers, "seed {seed}");
    assert_eq!(
        die.lookalikes.len(),
        spec.grids + spec.chessboards,
        "seed {seed}"
    );
    assert!(die.tilt_deg >= 0.0 && die.tilt_deg <= spec.max_tilt_deg);
    let mut ids: Vec<u16> = die.markers.iter().map(|m| m.id).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), spec.markers, "seed {seed}: repeated IDs");
    for (t, m) in truth.markers.iter().zip(&die.markers) {
        assert_eq!(t.id, m.id, "seed {seed}: truth order");
        assert_eq!(t.polarity, m.polarity);
        assert!(t.in_image && t.facing, "seed {seed}: marker {}", m.id);
        for c in t.corners {
            assert!(c[0] >= 0.0 && c[1] >= 0.0 && c[0] <= w - 1.0 && c[1] <= h - 1.0);
        }
        // The side on the image is the one drawn, up to the tilt's foreshortening.
        let edges: f64 = (0..4)
            .map(|k| {
                let (p, q) = (t.corners[k], t.corners[(k + 1) % 4]);
                (q[0] - p[0]).hypot(q[1] - p[1])
            })
            .sum();
        let side = edges / 4.0;
        assert!(
            (side / m.side_px - 1.0).abs() < 0.02,
            "{side} vs {}",
            m.side_px
        );
        assert!(m.side_px >= spec.side_px[0] && m.side_px <= spec.side_px[1]);
        match m.situation {
            Situation::Free => assert!(m.touching.is_none() && m.hidden == 0.0),
            Situation::Touching => {
                assert!(m.touching.is_some_and(|e| e < 4) && m.hidden == 0.0);
            }
            Situation::Occluded => {
                assert!(m.touching.is_none());
                let [lo, hi] = spec.hidden;
                assert!(
                    m.hidden >= lo - 1e-9 && m.hidden <= hi + 1e-9,
                    "seed {seed}: marker {} hides {}",
                    m.id,
                    m.hidden
                );
            }
        }
    }
    // Apart on the image: markers from markers and from lookalikes, lookalikes from each other.
    let squares: Vec<[[f64; 2]; 4]> = truth
        .markers
        .iter()
        .map(|t| t.corners)
        .chain(die.lookalikes.iter().map(|l| l.corners))
        .collect();
    for (i, a) in squares.iter().enumerate() {
        for b in &squares[i + 1..] {
            assert!(
                !polygons_overlap(a, b, 2.0),
                "seed {seed}: {a:?} meets {b:?}"
            );
        }
    }
    for l in &die.lookalikes {
        for c in l.corners {
            assert!(c[0] >= 0.0 && c[1] >= 0.0 && c[0] <= w - 1.0 && c[1] <= h - 1.0);
        }
    }
}

#[test]
fn renders_at_both_frame_sizes() {
    // Rendering time grows with the number of objects: the full default layout is checked
    // (without rendering) over many seeds below; here fewer lookalikes and structures keep the
    // debug-build test fast. The second frame is seen through a flat microscope.
    for (width, height, seed, microscope) in [
        (1024, 768, 1, Microscope::bright_field()),
        (1280, 960, 2, Microscope::flat()),
    ] {
        let spec = MemsDie {
            width,
            height,
            seed,
            grids: 3,
            chessboards: 1,
            structures: 12,
            dust: 10,
            scratches: 2,
            microscope,
            ..MemsDie::default()
        };
        let frame = spec.render().unwrap();
        assert_eq!((frame.image.width, frame.image.height), (width, height));
        check_frame(&spec, &frame.truth, &frame.die);
        assert!(
            frame.die.structures >= 8,
            "{} structures",
            frame.die.structures
        );
        // A busy image: far from flat.
        let img = frame.image.to_gray8();
        let (lo, hi) = img
            .pixels()
            .fold((255, 0), |(lo, hi), p| (lo.min(p.0[0]), hi.max(p.0[0])));
        assert!(lo < 40 && hi > 180, "levels {lo}..{hi}");
    }
}

#[test]
fn layouts_follow_the_rules_over_many_seeds() {
    let mut situations = [0usize; 3];
    let mut polarities = [0usize; 2];
    let mut kinds = [0usize; 4];
    for seed in 0..12 {
        let spec = MemsDie {
            seed,
            width: if seed % 2 == 0 { 1024 } else { 1280 },
            height: if seed % 2 == 0 { 768 } else { 960 },
            ..MemsDie::default()
        };
        let (scene, die) = spec.scene().unwrap();
        check_frame(&spec, &scene.ground_truth().unwrap(), &die);
        for m in &die.markers {
            situations[m.situation as usize] += 1;
            polarities[usize::from(m.polarity == Polarity::Dark)] += 1;
        }
        for l in &die.lookalikes {
            kinds[match l.kind {
                LookalikeKind::Grid { n: 5 } => 0,
                LookalikeKind::Grid { n: 7 } => 1,
                LookalikeKind::Grid { n: 8 } => 2,
                LookalikeKind::Grid { n } => panic!("grid of {n}"),
                LookalikeKind::Chessboard { .. } => 3,
            }] += 1;
        }
    }
    assert!(situations.iter().all(|&n| n > 10), "{situations:?}");
    assert!(polarities.iter().all(|&n| n > 20), "{polarities:?}");
    assert!(kinds.iter().all(|&n| n > 0), "{kinds:?}");
}

#[test]
fn the_same_seed_gives_the_same_frame() {
    // The full layout: same scene and truth for a seed, another for another seed.
    let spec = MemsDie {
        seed: 7,
        ..MemsDie::default()
    };
    let (scene, die) = spec.scene().unwrap();
    assert_eq!((scene.clone(), die.clone()), spec.scene().unwrap());
    let other = MemsDie { seed: 8, ..spec }.scene().unwrap();
    assert_ne!(scene, other.0);
    assert_ne!(die, other.1);
    // And the same pixels, noise and textures included (a small frame, to stay fast).
    let small = MemsDie {
        width: 256,
        height: 192,
        markers: 3,
        grids: 2,
        chessboards: 1,
        structures: 8,
        seed: 7,
        ..MemsDie::default()
    };
    assert_eq!(small.render().unwrap(), small.render().unwrap());
}

#[test]
fn all_occluded_markers_hide_the_requested_range() {
    let spec = MemsDie {
        situations: microfid_synth::presets::Situations {
            free: 0.0,
            touching: 0.0,
            occluded: 1.0,
        },
        hidden: [0.2, 0.3],
        seed: 4,
        ..MemsDie::default()
    };
    let (scene, die) = spec.scene().unwrap();
    check_frame(&spec, &scene.ground_truth().unwrap(), &die);
    assert!(
        die.markers
            .iter()
            .all(|m| m.situation == Situation::Occluded)
    );
}

#[test]
fn the_preset_round_trips_through_json() {
    let spec = MemsDie {
        seed: 3,
        dark_fraction: 1.0,
        ..MemsDie::default()
    };
    let json = serde_json::to_string(&spec).unwrap();
    let back: MemsDie = serde_json::from_str(&json).unwrap();
    assert_eq!(back, spec);
    let partial: MemsDie = serde_json::from_str(r#"{"width": 1280, "height": 960}"#).unwrap();
    assert_eq!(partial.markers, MemsDie::default().markers);
    assert!(serde_json::from_str::<MemsDie>(r#"{"widht": 1280}"#).is_err());
    let (_, die) = spec.scene().unwrap();
    // The truth is JSON too (floats round-trip to within serde_json's parsing precision).
    let truth = serde_json::to_string(&die).unwrap();
    let back: DieTruth = serde_json::from_str(&truth).unwrap();
    assert_eq!(back.markers.len(), die.markers.len());
    for (a, b) in back.markers.iter().zip(&die.markers) {
        assert_eq!(
            (a.id, a.situation, a.touching),
            (b.id, b.situation, b.touching)
        );
        assert!((a.hidden - b.hidden).abs() < 1e-12);
    }
    assert_eq!(back.lookalikes.len(), die.lookalikes.len());
}

#[test]
fn invalid_parameters_are_errors() {
    let base = MemsDie::default();
    let bad = [
        MemsDie {
            width: 0,
            ..base.clone()
        },
        MemsDie {
            max_tilt_deg: 31.0,
            ..base.clone()
        },
        MemsDie {
            max_tilt_deg: f64::NAN,
            ..base.clone()
        },
        MemsDie {
            max_rotation_deg: 1e308,
            ..base.clone()
        },
        MemsDie {
            side_px: [0.0, 10.0],
            ..base.clone()
        },
        MemsDie {
            side_px: [30.0, 20.0],
            ..base.clone()
        },
        MemsDie {
            side_px: [20.0, f64::INFINITY],
            ..base.clone()
        },
        MemsDie {
            markers: 2049,
            ..base.clone()
        },
        MemsDie {
            dark_fraction: 1.5,
            ..base.clone()
        },
        MemsDie {
            situations: microfid_synth::presets::Situations {
                free: 0.0,
                touching: 0.0,
                occluded: 0.0,
            },
            ..base.clone()
        },
        MemsDie {
            situations: microfid_synth::presets::Situations {
                free: -1.0,
                ..Default::default()
            },
            ..base.clone()
        },
        MemsDie {
            hidden: [0.0, 0.4],
            ..base.clone()
        },
        MemsDie {
            hidden: [0.3, 0.2],
            ..base.clone()
        },
        MemsDie {
            hidden: [0.1, 0.6],
            ..base.clone()
        },
        MemsDie {
            structures: 10_001,
            ..base.clone()
        },
        MemsDie {
            blur: -1.0,
            ..base.clone()
        },
        MemsDie {
            noise: f64::NAN,
            ..base.clone()
        },
    ];
    for spec in &bad {
        let err = spec.scene().unwrap_err();
        assert!(
            matches!(
                err,
                SynthError::InvalidParameter { .. } | SynthError::InvalidImageSize { .. }
            ),
            "{spec:?}: {err}"
        );
        assert!(spec.render().is_err());
    }
    // Too many markers for the frame: a placement error, not a hang or a panic.
    let crowded = MemsDie {
        width: 200,
        height: 150,
        markers: 40,
        side_px: [60.0, 80.0],
        ..base.clone()
    };
    assert!(matches!(crowded.scene(), Err(SynthError::Placement(_))));
    // A frame too small for one marker.
    let tiny = MemsDie {
        width: 8,
        height: 8,
        ..base
    };
    assert!(matches!(tiny.scene(), Err(SynthError::Placement(_))));
}
