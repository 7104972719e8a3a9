//! Corner accuracy of `refine_quad` and `corner_sub_pix` on exact ground truth.
//!
//! Marker-like quads (6 x 6 cells) rendered by exact pixel-area coverage, Gaussian blur, noise
//! and 8-bit quantisation; start corners perturbed by U(-1, 1) px. Prints the RMS and maximum
//! corner error per condition.
//!
//! Run: `cargo run --release -p microfid-subpix --example corner_accuracy`
#![allow(clippy::unwrap_used)] // Test/measurement code: a failure should panic loudly.

#[path = "../tests/common/mod.rs"]
mod common;

use common::{Conditions, NO_CELLS, RING_CELLS, perturb, poses, render, rms};
use microfid_subpix::{CornerSubPix, QuadRefineParams, TermCriteria, refine_quad};

fn main() {
    let n = 30;
    println!(
        "{:>5} {:>4} {:>5} {:>5} {:>6} {:>5} | {:>17} | {:>17} | {:>17} | {:>17}",
        "side",
        "blur",
        "noise",
        "tilt",
        "pol",
        "cells",
        "model rms/max",
        "profile rms/max",
        "csp(w) rms/max",
        "csp(5) rms/max"
    );
    for &side in &[30.0f64, 60.0, 120.0] {
        for &(blur, noise) in &[(1.0, 0.0), (1.0, 4.0), (1.5, 4.0), (0.7, 2.0)] {
            for &tilt in &[0.0, 0.3] {
                for &(pol, cells) in &[("bright", false), ("bright", true), ("dark", true)] {
                    let (fg, bg) = if pol == "bright" {
                        (200.0, 50.0)
                    } else {
                        (50.0, 200.0)
                    };
                    let cell = side / 6.0;
                    let size = (side * 1.8 + 24.0).round() as u32;
                    let params = QuadRefineParams::for_cell_size(cell);
                    let params_prof = QuadRefineParams::profiles_only(cell);
                    let win = ((0.8 * cell).round() as u32).clamp(2, 10);
                    let csp =
                        CornerSubPix::new((win, win), None, TermCriteria::new(30, 0.001)).unwrap();
                    let csp5 =
                        CornerSubPix::new((5, 5), None, TermCriteria::new(30, 0.001)).unwrap();
                    let (mut e_edge, mut e_prof, mut e_csp, mut e_csp5) =
                        (vec![], vec![], vec![], vec![]);
                    let mut failures = 0;
                    for (k, pose) in poses(n, side, size, tilt, 7 + side as u64)
                        .iter()
                        .enumerate()
                    {
                        let shapes =
                            pose.marker(fg, bg, if cells { &RING_CELLS } else { &NO_CELLS });
                        let cond = Conditions {
                            background: bg,
                            blur_sigma: blur,
                            noise_sigma: noise,
                            seed: 1000 + k as u64,
                        };
                        let img = render(size, size, &shapes, cond);
                        let truth = pose.corners();
                        let start = perturb(&truth, 1.0, 99 + k as u64);
                        match refine_quad(&img, &start, &params) {
                            Ok(r) => e_edge
                                .extend(r.corners.iter().zip(&truth).map(|(a, b)| (a - b).norm())),
                            Err(_) => failures += 1,
                        }
                        match refine_quad(&img, &start, &params_prof) {
                            Ok(r) => e_prof
                                .extend(r.corners.iter().zip(&truth).map(|(a, b)| (a - b).norm())),
                            Err(_) => failures += 1,
                        }
                        for (s, t) in start.iter().zip(&truth) {
                            e_csp.push((csp.refine_point(&img, *s).unwrap().point - t).norm());
                            e_csp5.push((csp5.refine_point(&img, *s).unwrap().point - t).norm());
                        }
                    }
                    let max = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
                    println!(
                        "{side:>5} {blur:>4} {noise:>5} {tilt:>5} {pol:>6} {:>5} | {:>8.4} {:>8.4} | {:>8.4} {:>8.4} | {:>8.4} {:>8.4} | {:>8.4} {:>8.4}{}",
                        if cells { "ring" } else { "none" },
                        rms(&e_edge),
                        max(&e_edge),
                        rms(&e_prof),
                        max(&e_prof),
                        rms(&e_csp),
                        max(&e_csp),
                        rms(&e_csp5),
                        max(&e_csp5),
                        if failures > 0 {
                            format!("  ({failures} edge failures)")
                        } else {
                            String::new()
                        }
                    );
                }
            }
        }
    }
    println!(
        "csp(w): cornerSubPix with half window round(0.8 * cell) clamped to 2..=10; csp(5): half window 5"
    );
}
