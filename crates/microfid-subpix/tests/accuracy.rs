//! Ground-truth accuracy of the quad refiners on exactly rendered marker-like quads
//! (exact pixel-area coverage, Gaussian blur, Gaussian noise, 8-bit quantisation).
//! The full table is printed by `cargo run --release -p microfid-subpix --example corner_accuracy`.
#![allow(clippy::unwrap_used)] // Test/measurement code: a failure should panic loudly.

mod common;

use common::{Conditions, NO_CELLS, RING_CELLS, perturb, poses, render, rms};
use microfid_subpix::{CornerSubPix, Polarity, QuadRefineParams, TermCriteria, refine_quad};

struct Run {
    edge: Vec<f64>,
    csp: Vec<f64>,
    polarities: Vec<Polarity>,
    blur: Vec<f64>,
    contrast: Vec<f64>,
    residual: Vec<f64>,
    samples: Vec<usize>,
}

/// Refines `n` random 60 px (unless given) marker poses; start corners off by U(-1, 1) px.
fn run(
    n: usize,
    side: f64,
    bright: bool,
    cells: &[[bool; 4]; 4],
    blur: f64,
    noise: f64,
    params: QuadRefineParams,
) -> Run {
    let (fg, bg) = if bright { (200.0, 50.0) } else { (50.0, 200.0) };
    let size = (side * 1.8 + 24.0).round() as u32;
    let csp = CornerSubPix::new((5, 5), None, TermCriteria::new(30, 0.001)).unwrap();
    let mut r = Run {
        edge: vec![],
        csp: vec![],
        polarities: vec![],
        blur: vec![],
        contrast: vec![],
        residual: vec![],
        samples: vec![],
    };
    for (k, pose) in poses(n, side, size, 0.3, 42).iter().enumerate() {
        let cond = Conditions {
            background: bg,
            blur_sigma: blur,
            noise_sigma: noise,
            seed: k as u64,
        };
        let img = render(size, size, &pose.marker(fg, bg, cells), cond);
        let truth = pose.corners();
        let start = perturb(&truth, 1.0, 500 + k as u64);
        let q = refine_quad(&img, &start, &params).unwrap();
        r.edge
            .extend(q.corners.iter().zip(&truth).map(|(a, b)| (a - b).norm()));
        r.polarities.push(q.polarity);
        for e in &q.edges {
            r.blur.extend(e.blur_sigma);
            r.contrast.push(e.contrast);
            r.residual.push(e.rms_residual);
            r.samples.push(e.samples);
        }
        for (s, t) in start.iter().zip(&truth) {
            r.csp
                .push((csp.refine_point(&img, *s).unwrap().point - t).norm());
        }
    }
    r
}

#[test]
fn edge_model_is_accurate_without_noise() {
    let r = run(
        6,
        60.0,
        true,
        &RING_CELLS,
        1.0,
        0.0,
        QuadRefineParams::for_cell_size(10.0),
    );
    let e = rms(&r.edge);
    println!("60 px, blur 1, noise 0, tilt <= 0.3: edge-model RMS {e:.4} px");
    assert!(e < 0.02, "RMS {e}");
    // Effective blur: optics (1.0) plus pixel integration (1/12 px^2).
    for b in &r.blur {
        assert!((b - (1.0f64 + 1.0 / 12.0).sqrt()).abs() < 0.15, "blur {b}");
    }
    for c in &r.contrast {
        assert!((c - 150.0).abs() < 15.0, "contrast {c}");
    }
    assert!(r.residual.iter().all(|&v| v < 0.1), "{:?}", r.residual);
    // ~16 profiles per edge (45 px between the corner margins, one every 3 px): most kept.
    assert!(r.samples.iter().all(|&s| s >= 12), "{:?}", r.samples);
}

#[test]
fn edge_model_is_accurate_with_noise_both_polarities() {
    let params = QuadRefineParams::for_cell_size(10.0);
    for bright in [true, false] {
        let r = run(8, 60.0, bright, &RING_CELLS, 1.0, 4.0, params);
        let e = rms(&r.edge);
        println!("60 px, blur 1, noise 4, bright {bright}: edge-model RMS {e:.4} px");
        assert!(e < 0.06, "RMS {e}");
        let want = if bright {
            Polarity::Bright
        } else {
            Polarity::Dark
        };
        assert!(r.polarities.iter().all(|&p| p == want));
    }
}

#[test]
fn profile_only_refinement_is_accurate_too() {
    let params = QuadRefineParams::profiles_only(10.0);
    let r = run(6, 60.0, false, &RING_CELLS, 1.0, 0.0, params);
    let e = rms(&r.edge);
    println!("profile-only, 60 px, blur 1, noise 0: RMS {e:.4} px");
    assert!(e < 0.03, "RMS {e}");
    assert!(r.blur.is_empty());
}

#[test]
fn edge_refinement_beats_corner_sub_pix_on_l_corners() {
    let r = run(
        6,
        60.0,
        true,
        &NO_CELLS,
        1.0,
        2.0,
        QuadRefineParams::for_cell_size(10.0),
    );
    let (e, c) = (rms(&r.edge), rms(&r.csp));
    println!("60 px, blur 1, noise 2: edge-model RMS {e:.4} px, cornerSubPix(5x5) RMS {c:.4} px");
    // cornerSubPix is pulled into the square by the rounded, blurred corner tip.
    assert!(c > 0.1, "cornerSubPix RMS {c}");
    assert!(e < c / 3.0, "edge {e} vs cornerSubPix {c}");
}

#[test]
fn small_markers_still_refine() {
    let r = run(
        6,
        30.0,
        true,
        &RING_CELLS,
        0.7,
        2.0,
        QuadRefineParams::for_cell_size(5.0),
    );
    let e = rms(&r.edge);
    println!("30 px, blur 0.7, noise 2: edge-model RMS {e:.4} px");
    assert!(e < 0.06, "RMS {e}");
}
