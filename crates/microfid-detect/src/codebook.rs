//! Reading a small, blurred candidate as a whole: the codeword that best explains its pixels.
//!
//! Thresholding cells one by one throws away what the code knows: only 2048 IDs × 4 rotations
//! are valid patterns, and under blur a cell's pixels also carry its neighbours' colours.
//! [`match_codeword`] scores every valid pattern against the pixels through the blurred-cell
//! model of [`CellSystem`]: pattern `s` predicts `y ≈ g + (m − g)·A·s` (ground level `g`, metal
//! level `m`, both fitted per pattern), and the best pattern is the one whose prediction leaves
//! the smallest squared residual. Under Gaussian noise that is the maximum-likelihood pattern.
//!
//! Two numbers decide whether to believe it, both in units of a variance σ̂²: the noise's,
//! estimated from the free 37-level fit of [`CellSystem::solve`], plus the model's own error
//! ([`MODEL_ERROR`] of the contrast):
//! - the **gap**: how much worse the runner-up pattern fits. Twice the log-likelihood ratio of
//!   the two; a gap of 30 makes the runner-up e⁻¹⁵ times as likely.
//! - the **excess**: how much worse the best pattern fits than the free fit, which may give
//!   every cell any level. A marker leaves about the 35 degrees of freedom the pattern takes
//!   away; a textured patch that no valid pattern explains leaves far more.

use std::sync::OnceLock;

use microfid_codec::{GRID_SIZE, ImageCells, Polarity, Rotation, encode, image_cells};

use crate::cells::{CellSystem, FIT_UNKNOWNS};

/// One valid pattern in candidate (image) order: bit `4·(row − 1) + (col − 1)` of `interior`
/// is set where interior cell `(row, col)` is S (the border's colour).
#[derive(Debug, Clone, Copy)]
struct Codeword {
    interior: u16,
}

/// Every ID in every rotation (8192 patterns), built once.
fn codewords() -> &'static [Codeword] {
    static TABLE: OnceLock<Vec<Codeword>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let mut table = Vec::with_capacity(8192);
        for id in 0..=microfid_codec::MAX_ID {
            let Ok(grid) = encode(id) else { continue };
            for rotation in Rotation::ALL {
                // With a bright border, "bright" is S.
                let cells = image_cells(&grid, rotation, Polarity::Bright);
                let mut interior = 0u16;
                for k in 0..16 {
                    if cells[1 + k / 4][1 + k % 4] {
                        interior |= 1 << k;
                    }
                }
                table.push(Codeword { interior });
            }
        }
        table
    })
}

/// The unknown of [`CellSystem`] of interior bit `k`.
fn interior_unknown(k: usize) -> usize {
    let (row, col) = (1 + k / 4, 1 + k % 4);
    1 + 6 * row + col
}

/// The unknowns of [`CellSystem`] of the 20 border cells.
fn border_unknowns() -> [usize; 20] {
    let mut out = [0; 20];
    let cells = (0..GRID_SIZE)
        .flat_map(|r| (0..GRID_SIZE).map(move |c| (r, c)))
        .filter(|&(r, c)| r == 0 || r == 5 || c == 0 || c == 5);
    for (o, (r, c)) in out.iter_mut().zip(cells) {
        *o = 1 + 6 * r + c;
    }
    out
}

/// The best-fitting valid pattern of a candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CodewordMatch {
    /// The pattern in image order, `true` where the cell is bright (as
    /// [`crate::cells::CellReading::bright`]).
    pub bright: ImageCells<bool>,
    /// Fitted metal level minus ground level, grey levels (positive for a bright border).
    pub contrast: f64,
    /// Fitted ground level, grey levels.
    pub ground: f64,
    /// Residual increase from the best to the second-best pattern, in units of σ̂².
    pub gap: f64,
    /// Residual increase from the free 37-level fit to the best pattern, in units of σ̂².
    pub excess: f64,
    /// The σ both numbers are in units of, grey levels: the noise estimated from the free fit
    /// and [`MODEL_ERROR`] of the contrast, in quadrature.
    pub noise: f64,
}

/// The model's error as a share of the marker's contrast, added (in quadrature) to the noise
/// when judging a match: about what the separable PSF leaves on markers tilted by 40° at true
/// corners.
pub const MODEL_ERROR: f64 = 0.02;

/// Smallest [`CodewordMatch::gap`] of a trusted match. Chosen on the rendered conditions of
/// the `decode_bound` example (14–20 px, blur σ 1–1.5, noise σ 4–8, contrast 40–140) and the
/// clutter frames of the `accuracy` example: wrong matches on markers had gaps up to 13.3 (when
/// not caught by the excess), the one match on marker-free texture in 1000 clutter frames
/// 20.6; correct matches a median of 45.
pub const MIN_GAP: f64 = 25.0;
/// Largest [`CodewordMatch::excess`] of a trusted match: 95 % of correct matches in the same
/// runs stayed under 47 (a χ² of about 35 degrees of freedom plus model error); one wrong match
/// with a gap of 36 had 89.
pub const MAX_EXCESS: f64 = 60.0;

/// Largest [`CodewordMatch::excess`] of a trusted match as a share of its gap, for matches
/// whose excess is over [`MAX_EXCESS`]. Both grow with the contrast² over the noise when the
/// model is the same small share off on every marker (the separable PSF on markers tilted by
/// 33–60° under σ 1.5 px blur): there, unambiguous matches (gaps 640–1570) had excesses of
/// 60–340, at most 0.35 of the gap; candidates on marker-free texture with a gap ≥ 25 had
/// excesses of at least 1.7 times it (1000 clutter frames of the `accuracy` example), the wrong
/// match on a marker above 2.4 times.
pub const MAX_EXCESS_PER_GAP: f64 = 0.5;

impl CodewordMatch {
    /// Whether the match is clear enough to be read as a marker: a gap of at least
    /// [`MIN_GAP`], and an excess of at most [`MAX_EXCESS`] or, for a larger one, of at most
    /// [`MAX_EXCESS_PER_GAP`] of the gap.
    #[must_use]
    pub fn is_trusted(&self) -> bool {
        self.gap >= MIN_GAP
            && (self.excess <= MAX_EXCESS || self.excess <= MAX_EXCESS_PER_GAP * self.gap)
    }
}

/// Scores all 8192 valid patterns of a candidate whose border has `polarity`, and returns the
/// best with its gap and excess (see the module docs). `None` when the system is degenerate or
/// no pattern has the border's polarity.
///
/// Cost: the 16 × 16 interior block and the linear terms are folded into 8-bit tables, so each
/// pattern costs about twenty additions and table lookups (timing: not measured on its own).
/// Hot loop (8192 patterns per small candidate): the tables and the scan stay in one function.
#[must_use]
pub fn match_codeword(system: &CellSystem, polarity: Polarity) -> Option<CodewordMatch> {
    let n = system.pixels as f64;
    let g = &system.ata;
    let b = &system.atb;
    // Weight of every unknown (A·1 is the all-ones pixel vector).
    let weight: [f64; FIT_UNKNOWNS] = std::array::from_fn(|k| g.row(k).sum());
    let border = border_unknowns();
    let interior: [usize; 16] = std::array::from_fn(interior_unknown);
    // s = border + interior bits: sᵀGs, wᵀs and bᵀs split into constant, linear and
    // quadratic parts.
    let q_border: f64 = border
        .iter()
        .map(|&i| border.iter().map(|&j| g[(i, j)]).sum::<f64>())
        .sum();
    let cross: [f64; 16] =
        std::array::from_fn(|k| border.iter().map(|&j| g[(interior[k], j)]).sum());
    let w_border: f64 = border.iter().map(|&i| weight[i]).sum();
    let t_border: f64 = border.iter().map(|&i| b[i]).sum();
    // Per half (bits 0–7, 8–15) and byte value: the quadratic form within the half plus the
    // linear terms, and for each bit of the low half its coupling with a high byte.
    // Built incrementally: a byte's entry is that of the byte without its lowest set bit plus
    // that bit's terms (no allocation; 2 × 255 + 8 × 255 steps).
    let half = |lo: usize| -> [(f64, f64, f64); 256] {
        let mut table = [(0.0, 0.0, 0.0); 256];
        for v in 1..256usize {
            let k = lo + v.trailing_zeros() as usize;
            let rest = v & (v - 1);
            let (q, w, t) = table[rest];
            let gk = |j: usize| g[(interior[k], interior[j])];
            let coupled: f64 = (0..8)
                .filter(|j| rest >> j & 1 == 1)
                .map(|j| gk(lo + j))
                .sum();
            table[v] = (
                q + gk(k) + 2.0 * coupled + 2.0 * cross[k],
                w + weight[interior[k]],
                t + b[interior[k]],
            );
        }
        table
    };
    let low = half(0);
    let high = half(8);
    let coupling: [[f64; 256]; 8] = std::array::from_fn(|i| {
        let mut table = [0.0; 256];
        for v in 1..256usize {
            let k = v.trailing_zeros() as usize;
            table[v] = table[v & (v - 1)] + g[(interior[i], interior[8 + k])];
        }
        table
    });
    let mean_y = system.y_sum / n;
    let sign = if polarity == Polarity::Bright {
        1.0
    } else {
        -1.0
    };
    // Explained variance cov²/var of the best and second-best patterns.
    let (mut best, mut second) = ((f64::NEG_INFINITY, 0usize, 0.0, 0.0), f64::NEG_INFINITY);
    for (index, cw) in codewords().iter().enumerate() {
        let (lo, hi) = ((cw.interior & 0xff) as usize, (cw.interior >> 8) as usize);
        let (ql, wl, tl) = low[lo];
        let (qh, wh, th) = high[hi];
        // Without a branch per bit: the bits are random, and mispredicted branches cost more
        // than the eight multiplications.
        let mut coupled = 0.0;
        for (i, table) in coupling.iter().enumerate() {
            coupled += f64::from((lo >> i & 1) as u8) * table[hi];
        }
        let q = q_border + ql + qh + 2.0 * coupled;
        let w = w_border + wl + wh;
        let t = t_border + tl + th;
        // Fit y ≈ g·1 + (m − g)·u with u = A·s: var(u) and cov(u, y), times n.
        let var = q - w * w / n;
        let cov = t - w * mean_y;
        if var.is_nan() || var <= 1e-12 || sign * cov <= 0.0 {
            continue;
        }
        let explained = cov * cov / var;
        if explained > best.0 {
            second = best.0;
            best = (explained, index, cov / var, w / n);
        } else if explained > second {
            second = explained;
        }
    }
    if !best.0.is_finite() {
        return None;
    }
    // Noise from the free fit: yᵀy − θᵀAᵀy over n − 37 degrees of freedom.
    let free = system.solve_levels()?;
    let free_residual = (system.yy - free.dot(b)).max(0.0);
    let dof = (n - FIT_UNKNOWNS as f64).max(1.0);
    // The variance that judges both numbers: the noise plus the model's own error, a share of
    // the contrast (the separable PSF, the fixed pixel set), so that a sharp, low-noise marker
    // is not rejected for residuals the noise would hide.
    let noise_var = (free_residual / dof).max(1e-6) + (MODEL_ERROR * best.2).powi(2);
    let best_residual = system.yy - n * mean_y * mean_y - best.0;
    let gap = if second.is_finite() {
        (best.0 - second) / noise_var
    } else {
        f64::INFINITY
    };
    let interior_bits = codewords()[best.1].interior;
    let mut bright = [[polarity.is_bright(true); GRID_SIZE]; GRID_SIZE];
    for k in 0..16 {
        let s = interior_bits >> k & 1 == 1;
        bright[1 + k / 4][1 + k % 4] = polarity.is_bright(s);
    }
    Some(CodewordMatch {
        bright,
        contrast: best.2,
        ground: mean_y - best.2 * best.3,
        gap,
        excess: (best_residual - free_residual).max(0.0) / noise_var,
        noise: noise_var.sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cells::{CELL_SQUARE, CellSystem};
    use image::GrayImage;
    use microfid_codec::{DecodeOptions, clockwise_on_screen, decode};
    use microfid_pose::homography_dlt;
    use microfid_synth::presets::SingleMarker;
    use nalgebra::Point2;

    #[test]
    fn trust_needs_a_gap_and_an_excess_small_in_itself_or_next_to_the_gap() {
        let m = |gap, excess| CodewordMatch {
            bright: [[true; GRID_SIZE]; GRID_SIZE],
            contrast: 100.0,
            ground: 50.0,
            gap,
            excess,
            noise: 4.0,
        };
        assert!(m(MIN_GAP, MAX_EXCESS).is_trusted());
        assert!(!m(MIN_GAP - 0.1, 0.0).is_trusted());
        assert!(!m(100.0, MAX_EXCESS + 1.0).is_trusted());
        // Large gap: the excess may reach MAX_EXCESS_PER_GAP of it.
        assert!(m(900.0, 300.0).is_trusted());
        assert!(!m(900.0, 460.0).is_trusted());
    }

    #[test]
    fn table_holds_every_id_in_every_rotation_once() {
        let table = codewords();
        assert_eq!(table.len(), 8192);
        let mut seen: Vec<u16> = table.iter().map(|c| c.interior).collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), 8192, "two (ID, rotation) pairs share a pattern");
    }

    /// 14 px markers (cells of 2.3 px) under blur σ 1.3 and noise σ 3, both polarities, read at
    /// their true corners: every one matches its own ID, clearly.
    #[test]
    fn reads_small_blurred_markers_at_their_true_corners() {
        for (k, id) in [5u16, 178, 697, 1043, 1562, 2047].into_iter().enumerate() {
            let polarity = if k % 2 == 0 {
                Polarity::Bright
            } else {
                Polarity::Dark
            };
            let spec = SingleMarker {
                id,
                side_px: 14.0,
                rotation_deg: 37.0 * k as f64,
                tilt_deg: 10.0 * k as f64,
                offset_px: [0.3, -0.2],
                blur: 1.3,
                noise: 3.0,
                seed: k as u64,
                polarity,
                microscope: microfid_synth::presets::Microscope::flat(),
                ..SingleMarker::default()
            };
            let rendered = spec.scene().and_then(|s| s.render()).unwrap();
            // The detector's candidate order is clockwise on screen (the truth's is not).
            let corners = clockwise_on_screen(rendered.truth.markers[0].corners)
                .map(|p| Point2::new(p[0], p[1]));
            let h = homography_dlt(&CELL_SQUARE, &corners).unwrap();
            let sigma = (1.3f64 * 1.3 + 1.0 / 12.0).sqrt();
            let image = rendered.image.to_gray8();
            let system = CellSystem::build(&image, &h, sigma).unwrap();
            let m = match_codeword(&system, polarity).unwrap();
            assert!(
                m.is_trusted(),
                "id {id}: gap {:.1}, excess {:.1}",
                m.gap,
                m.excess
            );
            let options = DecodeOptions {
                polarity: Some(polarity),
                max_border_errors: 0,
            };
            assert_eq!(decode(&m.bright, &options).unwrap().id, id);
            // Noise 3 plus 2 % of the contrast (140): about 4.1.
            assert!((m.noise - 4.1).abs() < 1.0, "noise estimate {:.2}", m.noise);
            assert!(m.contrast.abs() > 100.0, "contrast {:.1}", m.contrast);
        }
    }

    /// Quads drawn on marker-free pixels (a flat ground with noise, a smooth ramp, a
    /// checkerboard of 2 px squares) have no trusted match.
    #[test]
    fn finds_no_trusted_match_where_there_is_no_marker() {
        let mut state = 12345u64;
        let mut noise = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) % 17) as f64 - 8.0
        };
        let flat = GrayImage::from_fn(48, 48, |_, _| image::Luma([(100.0 + noise()) as u8]));
        let ramp = GrayImage::from_fn(48, 48, |x, y| image::Luma([(60 + 2 * x + y) as u8]));
        let checks = GrayImage::from_fn(48, 48, |x, y| {
            image::Luma([if (x / 2 + y / 2) % 2 == 0 { 60 } else { 200 }])
        });
        let corners = [(17.3, 16.8), (31.2, 17.5), (30.6, 31.4), (16.9, 30.7)]
            .map(|(x, y)| Point2::new(x, y));
        let h = homography_dlt(&CELL_SQUARE, &corners).unwrap();
        for (name, image) in [("flat", &flat), ("ramp", &ramp), ("checks", &checks)] {
            let system = CellSystem::build(image, &h, 1.2).unwrap();
            for polarity in [Polarity::Bright, Polarity::Dark] {
                if let Some(m) = match_codeword(&system, polarity) {
                    assert!(
                        !m.is_trusted(),
                        "{name}, {polarity:?}: gap {:.1}, excess {:.1}",
                        m.gap,
                        m.excess
                    );
                }
            }
        }
    }
}
