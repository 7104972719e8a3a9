//! How well could any decoder read a marker from one frame? A maximum-likelihood oracle.
//!
//! ```sh
//! cargo run --release -p microfid-detect --example decode_bound               # 200 markers a row
//! cargo run --release -p microfid-detect --example decode_bound -- --markers 1000
//! cargo run --release -p microfid-detect --example decode_bound -- --only 0,4   # some rows
//! ```
//!
//! For each rendering condition this draws markers exactly as the `accuracy` example does (same
//! seeds: the same IDs, tilts, rotations, offsets and noise), and asks an oracle that knows
//! everything except the ID — the exact pose, blur, grey levels and noise σ — which of the 2048
//! IDs at the true rotation best explains the noisy floating-point frame (before 8-bit
//! quantisation). Under the renderer's additive Gaussian noise and equally likely IDs that is
//! the maximum-likelihood decision, the one with the lowest error probability of all
//! decoders; leaving the other three rotations out only removes ways for it to fail. So
//! `1 − oracle error rate` bounds from above the detection rate of every single-frame detector
//! on these markers, this one included. The table also gives the oracle on the average of `k`
//! frames (noise σ / √k, same markers) and the detector's own rate on the same 8-bit frames.
//!
//! A detector that must not misread cannot take every best guess: it abstains when the
//! runner-up is close. The "oracle with gap ≥ 25" columns count the markers the oracle reads
//! right *and* with every other ID's residual at least `MIN_GAP` noise variances above the true
//! one's — the detector's own trust threshold ([`microfid_detect::codebook::MIN_GAP`]), applied
//! to the oracle's perfect knowledge: no detector trusting only such clear readings can find
//! more.
//!
//! How: the renderer is linear in the cell colours (area sampling, then blur, then noise), so
//! the noise-free frames of IDs 0, 1, 2, 4, …, 1024 and 3 give every ID's frame as a sum of
//! per-cell differences (checked against a direct rendering of the true ID; the largest
//! deviation is printed). With `n` the noise and `Δ` the difference between a competitor's
//! frame and the true one, the competitor wins when `|Δ|² < 2⟨n, Δ⟩`, which needs only the
//! 12 × 12 Gram matrix of the per-cell differences and their 12 inner products with `n`.

use std::error::Error;

use microfid_codec::{DecodeOptions, Polarity as CodecPolarity, clockwise_on_screen, decode};
use microfid_detect::cells::{CELL_SQUARE, CellSystem};
use microfid_detect::codebook::{MIN_GAP, match_codeword};
use microfid_detect::{Detector, DetectorConfig};
use microfid_pose::homography_dlt;
use microfid_synth::presets::SingleMarker;
use microfid_synth::{CameraSpec, Scene};
use nalgebra::Point2;
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

/// Frames averaged by the multi-frame columns.
const AVERAGED: [f64; 3] = [2.0, 4.0, 8.0];
/// Side of the rendered crop, pixels (the markers here are at most 28 px plus a 20 px offset).
const CROP: u32 = 128;
/// Per-cell differences: the 11 ID bits and the parity cell.
const CELLS: usize = 12;

mod common;

/// One row: a condition drawn as in the `accuracy` example, its label and seed.
#[derive(Debug, Clone, Copy)]
struct Row {
    label: &'static str,
    condition: common::Condition,
    /// The seed the `accuracy` example uses for this row.
    seed: u64,
}

/// The 12 S/D indicators (ID bits, then "parity cell is S") of an ID.
fn indicators(id: u16) -> SVector<f64, CELLS> {
    let mut s = SVector::<f64, CELLS>::zeros();
    for k in 0..11 {
        s[k] = f64::from((id >> k) & 1);
    }
    s[11] = if id.count_ones().is_multiple_of(2) {
        1.0
    } else {
        0.0
    };
    s
}

/// What one marker gave: whether the oracle erred at noise σ / √k for k = 1 and each of
/// [`AVERAGED`], whether the detector found the true ID, and the linearity check's deviation.
#[derive(Debug, Default, Clone, Copy)]
struct Outcome {
    markers: usize,
    oracle_errors: [usize; 1 + AVERAGED.len()],
    /// Markers the oracle reads right with a gap of at least [`MIN_GAP`] noise variances to
    /// the runner-up, from 1 and from 2 averaged frames.
    oracle_trusted: [usize; 2],
    detector_found: usize,
    detector_wrong: usize,
    reader_correct: usize,
    max_linearity_error: f64,
}

impl Outcome {
    fn merge(mut self, o: Outcome) -> Outcome {
        self.markers += o.markers;
        for (a, b) in self.oracle_errors.iter_mut().zip(o.oracle_errors) {
            *a += b;
        }
        for (a, b) in self.oracle_trusted.iter_mut().zip(o.oracle_trusted) {
            *a += b;
        }
        self.detector_found += o.detector_found;
        self.detector_wrong += o.detector_wrong;
        self.reader_correct += o.reader_correct;
        self.max_linearity_error = self.max_linearity_error.max(o.max_linearity_error);
        self
    }
}

/// Renders `spec` (an ID, pose and noise) into the [`CROP`]² crop around the optical axis.
fn render(spec: &SingleMarker) -> Result<Vec<f64>, Box<dyn Error + Send + Sync>> {
    let mut scene: Scene = spec.scene()?;
    scene.camera = CameraSpec::pinhole(CROP, CROP, 1000.0);
    Ok(scene.render_image()?.data)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn run_marker(
    row: &Row,
    k: usize,
    detector: &mut Detector,
) -> Result<Outcome, Box<dyn Error + Send + Sync>> {
    // The same markers as `accuracy`'s row of the same condition and seed.
    let spec = row.condition.marker(row.seed, k);
    let (id, c) = (spec.id, &row.condition);
    let clean = |id: u16| {
        render(&SingleMarker {
            id,
            noise: 0.0,
            ..spec.clone()
        })
    };
    // Basis: the frame of ID 0 and the per-cell differences.
    let t0 = clean(0)?;
    let diff = |t: Vec<f64>| -> Vec<f64> { t.iter().zip(&t0).map(|(a, b)| a - b).collect() };
    // With Δ_k the change of making cell k S instead of D: ID 2^k (bit k S, parity D) minus
    // ID 0 (parity S) is D_k = Δ_k − Δ_parity, and ID 3 (bits 0, 1 and parity S) minus ID 0 is
    // Δ_0 + Δ_1 = D_0 + D_1 + 2 Δ_parity.
    let bit_minus_parity: Vec<Vec<f64>> = (0..11)
        .map(|b| clean(1 << b).map(diff))
        .collect::<Result<_, _>>()?;
    let three = diff(clean(3)?);
    let parity: Vec<f64> = (0..t0.len())
        .map(|i| 0.5 * (three[i] - bit_minus_parity[0][i] - bit_minus_parity[1][i]))
        .collect();
    let mut deltas: Vec<Vec<f64>> = bit_minus_parity
        .iter()
        .map(|d| d.iter().zip(&parity).map(|(a, p)| a + p).collect())
        .collect();
    deltas.push(parity);
    // Frame of any ID: T(ID) = T(0) + Σ_{k<11} s_k Δ_k + (s_parity − 1) Δ_parity, with s the
    // indicators (ID 0's frame already has its parity cell S).
    let truth_s = indicators(id);
    let model = |s: &SVector<f64, CELLS>| -> Vec<f64> {
        let mut t = t0.clone();
        for (k, d) in deltas.iter().enumerate() {
            let w = s[k] - if k == 11 { 1.0 } else { 0.0 };
            if w != 0.0 {
                t.iter_mut().zip(d).for_each(|(v, x)| *v += w * x);
            }
        }
        t
    };
    let truth_clean = clean(id)?;
    let max_linearity_error = model(&truth_s)
        .iter()
        .zip(&truth_clean)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let noisy = render(&spec)?;
    // The detector's own codeword reader, given the true corners and blur.
    let truth_corners = {
        let mut scene: Scene = spec.scene()?;
        scene.camera = CameraSpec::pinhole(CROP, CROP, 1000.0);
        let t = scene.ground_truth()?;
        let m = t.markers.first().ok_or("no marker in the truth")?;
        clockwise_on_screen(m.corners)
    };
    let noise: Vec<f64> = noisy.iter().zip(&truth_clean).map(|(a, b)| a - b).collect();
    let mut gram = SMatrix::<f64, CELLS, CELLS>::zeros();
    let mut proj = SVector::<f64, CELLS>::zeros();
    for i in 0..CELLS {
        proj[i] = dot(&noise, &deltas[i]);
        for j in i..CELLS {
            let g = dot(&deltas[i], &deltas[j]);
            gram[(i, j)] = g;
            gram[(j, i)] = g;
        }
    }
    // Competitor c wins at noise scale f (n → f·n) when δᵀGδ < 2 f δᵀp, δ = s(c) − s(truth).
    let mut errors = [0usize; 1 + AVERAGED.len()];
    let scales: Vec<f64> = std::iter::once(1.0)
        .chain(AVERAGED.iter().map(|k| 1.0 / k.sqrt()))
        .collect();
    let mut best_margin = f64::INFINITY; // min over competitors of δᵀGδ / (2 δᵀp) where > 0
    // The oracle's gap at noise scale f: the least residual increase of a competitor over the
    // truth, δᵀGδ − f·2δᵀp, in units of the noise variance (f σ)²; 1 and 2 frames.
    let two_frames = 1.0 / 2f64.sqrt();
    let variance = c.noise.max(1e-9).powi(2);
    let mut oracle_gap = [f64::INFINITY; 2];
    for other in 0..=2047u16 {
        if other == id {
            continue;
        }
        let delta = indicators(other) - truth_s;
        let energy = (delta.transpose() * gram * delta)[0];
        let gain = 2.0 * delta.dot(&proj);
        for (g, f) in oracle_gap.iter_mut().zip([1.0, two_frames]) {
            *g = g.min((energy - f * gain) / (f * f * variance));
        }
        if gain > 0.0 {
            best_margin = best_margin.min(energy / gain);
        }
    }
    for (e, f) in errors.iter_mut().zip(&scales) {
        // Some competitor wins at scale f when energy < f · gain, i.e. f > energy / gain.
        *e = usize::from(best_margin < *f);
    }
    let image = microfid_synth::FloatImage {
        width: CROP,
        height: CROP,
        data: noisy,
    }
    .to_gray8();
    let corners = truth_corners.map(|c| Point2::new(c[0], c[1]));
    let sigma = (c.blur * c.blur + 1.0 / 12.0).sqrt();
    let reader_correct = homography_dlt(&CELL_SQUARE, &corners)
        .ok()
        .and_then(|h| CellSystem::build(&image, &h, sigma))
        .and_then(|sys| match_codeword(&sys, c.polarity))
        .filter(|m| m.is_trusted())
        .and_then(|m| {
            decode(
                &m.bright,
                &DecodeOptions {
                    polarity: Some(c.polarity),
                    max_border_errors: 0,
                },
            )
            .ok()
        })
        .is_some_and(|d| d.id == id);
    let found = detector.detect(&image);
    let detector_found = usize::from(found.iter().any(|d| d.id == id));
    let detector_wrong = found.iter().filter(|d| d.id != id).count();
    for d in found.iter().filter(|d| d.id != id) {
        // On stderr, so the table stays clean: what the next investigation needs.
        eprintln!(
            "wrong ID {} (confidence {:.4}, side {:.1} px) on a true ID-{id} marker: {}, marker {k}",
            d.id,
            d.confidence,
            d.side_px(),
            row.label
        );
    }
    Ok(Outcome {
        markers: 1,
        oracle_errors: errors,
        oracle_trusted: oracle_gap.map(|g| usize::from(g >= MIN_GAP)),
        detector_found,
        detector_wrong,
        reader_correct: usize::from(reader_correct),
        max_linearity_error,
    })
}

fn main() -> Result<(), Box<dyn Error + Send + Sync>> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = match args.iter().position(|a| a == "--markers") {
        Some(i) => {
            let v = args.get(i + 1).ok_or("--markers needs a value")?;
            v.parse().map_err(|e| format!("--markers {v:?}: {e}"))?
        }
        None => 200,
    };
    // `--only 0,4`: only these rows (0-based, in the table's order).
    let only: Option<Vec<usize>> = match args.iter().position(|a| a == "--only") {
        Some(i) => {
            let v = args.get(i + 1).ok_or("--only needs a value")?;
            Some(
                v.split(',')
                    .map(|r| r.parse().map_err(|e| format!("--only {v:?}: {e}")))
                    .collect::<Result<_, _>>()?,
            )
        }
        None => None,
    };
    // The hardest condition of the issue (14 px, blur 1.5, noise 8, contrast 40), then with one
    // extreme relaxed at a time (two at once), then each extreme alone at 14 px on the image
    // (the others at the nominal blur 1, noise 4, full contrast), both polarities; seed 6 as in
    // `accuracy`'s hardest rows.
    let hard = |side_on_image, polarity| common::Condition {
        side_px: 14.0,
        blur: 1.5,
        noise: 8.0,
        low_contrast: true,
        side_on_image,
        polarity,
        ..common::Condition::nominal()
    };
    let bright_on_image = hard(true, CodecPolarity::Bright);
    let dark_on_image = hard(true, CodecPolarity::Dark);
    let rows = [
        ("14 px face-on, bright", hard(false, CodecPolarity::Bright)),
        ("14 px face-on, dark", hard(false, CodecPolarity::Dark)),
        ("14 px on the image, bright", bright_on_image),
        ("14 px on the image, dark", dark_on_image),
        (
            "14 px on the image, blur 1.5, noise 8, full contrast, bright",
            common::Condition {
                low_contrast: false,
                ..bright_on_image
            },
        ),
        (
            "14 px on the image, blur 1.5, noise 4, contrast 40, bright",
            common::Condition {
                noise: 4.0,
                ..bright_on_image
            },
        ),
        (
            "14 px on the image, blur 1, noise 8, contrast 40, bright",
            common::Condition {
                blur: 1.0,
                ..bright_on_image
            },
        ),
        (
            "14 px on the image, blur 1.5, noise 4, full contrast, bright",
            common::Condition {
                noise: 4.0,
                low_contrast: false,
                ..bright_on_image
            },
        ),
        (
            "14 px on the image, blur 1, noise 8, full contrast, bright",
            common::Condition {
                blur: 1.0,
                low_contrast: false,
                ..bright_on_image
            },
        ),
        (
            "14 px on the image, blur 1, noise 4, contrast 40, bright",
            common::Condition {
                blur: 1.0,
                noise: 4.0,
                ..bright_on_image
            },
        ),
        (
            "14 px on the image, blur 1.5, noise 4, full contrast, dark",
            common::Condition {
                noise: 4.0,
                low_contrast: false,
                ..dark_on_image
            },
        ),
        (
            "14 px on the image, blur 1, noise 8, full contrast, dark",
            common::Condition {
                blur: 1.0,
                low_contrast: false,
                ..dark_on_image
            },
        ),
        (
            "14 px on the image, blur 1, noise 4, contrast 40, dark",
            common::Condition {
                blur: 1.0,
                noise: 4.0,
                ..dark_on_image
            },
        ),
        (
            "20 px on the image, blur 1.5, noise 8, contrast 40, bright",
            common::Condition {
                side_px: 20.0,
                ..bright_on_image
            },
        ),
    ]
    .map(|(label, condition)| Row {
        label,
        condition,
        seed: 6,
    });
    println!(
        "Tilt 0–60°, {n} markers a row, oracle = maximum-likelihood ID with the pose known.\n"
    );
    println!(
        "| condition | oracle correct, 1 frame | 2 frames | 4 frames | 8 frames | oracle with gap ≥ {MIN_GAP}, 1 frame | 2 frames | codeword reader, true corners | detector found | detector wrong IDs |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut worst_linearity: f64 = 0.0;
    for (ci, row) in rows.iter().enumerate() {
        if only.as_ref().is_some_and(|rows| !rows.contains(&ci)) {
            continue;
        }
        let out = (0..n)
            .into_par_iter()
            .map_init(
                || Detector::new(DetectorConfig::default()).expect("default config is valid"),
                |det, k| run_marker(row, k, det).map_err(|e| e.to_string()),
            )
            .try_reduce(Outcome::default, |a, b| Ok(a.merge(b)))?;
        worst_linearity = worst_linearity.max(out.max_linearity_error);
        let pct = |errors: usize| 100.0 * (1.0 - errors as f64 / out.markers.max(1) as f64);
        println!(
            "| {} | {:.1} % | {:.1} % | {:.1} % | {:.1} % | {:.1} % | {:.1} % | {:.1} % | {:.1} % | {} |",
            row.label,
            pct(out.oracle_errors[0]),
            pct(out.oracle_errors[1]),
            pct(out.oracle_errors[2]),
            pct(out.oracle_errors[3]),
            100.0 * out.oracle_trusted[0] as f64 / out.markers.max(1) as f64,
            100.0 * out.oracle_trusted[1] as f64 / out.markers.max(1) as f64,
            100.0 * out.reader_correct as f64 / out.markers.max(1) as f64,
            100.0 * out.detector_found as f64 / out.markers.max(1) as f64,
            out.detector_wrong,
        );
    }
    println!(
        "\nLinearity check: largest difference between the composed and the rendered frame of \
         the true ID: {worst_linearity:.2e} grey levels."
    );
    Ok(())
}
