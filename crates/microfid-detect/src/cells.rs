//! Unwarping a candidate to the 6 × 6 grid and reading each cell (paper section 3.3).
//!
//! The paper samples 2 × 2 pixels per cell; here every cell is averaged over its inner area
//! (the central [`INNER_FRACTION`] of the cell on each axis, away from the blurred cell
//! edges) with bilinear samples mapped through the candidate's homography, and the S/D decision
//! uses a per-marker threshold between the two cell classes.

use image::GrayImage;
use microfid_subpix::bilinear;
use nalgebra::{Matrix3, Vector3};

/// Fraction of a cell's side, centred, that is averaged when reading the cell.
pub const INNER_FRACTION: f64 = 0.6;

/// Mean grey level of every cell of a candidate, in image order: `means[row][col]` where `col`
/// runs along the candidate's first edge (corner 0 → corner 1) and `row` along its last edge
/// (corner 0 → corner 3), both 0..6.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellMeans {
    /// Mean grey level per cell, in grey levels (0..=255).
    pub means: [[f64; 6]; 6],
}

/// The two-class reading of a candidate's cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellReading {
    /// `true` where the cell is brighter than the marker's threshold, in the layout of
    /// [`CellMeans::means`].
    pub bright: [[bool; 6]; 6],
    /// The per-marker threshold, in grey levels.
    pub threshold: f64,
    /// Mean of the bright class minus mean of the dark class, in grey levels.
    pub contrast: f64,
    /// Smallest |mean − threshold| over all cells relative to half the contrast, in [0, 1].
    pub confidence: f64,
}

/// Averages every cell over its inner area.
///
/// `h` maps cell coordinates `(u, v, 1)` (0..=6 over the outer square, `u` along the first edge,
/// `v` along the last) to homogeneous image pixels. `samples_per_axis` bilinear samples per
/// cell and axis are taken (≥ 1). Returns `None` when a sample maps to infinity.
pub fn sample_cells(
    image: &GrayImage,
    h: &Matrix3<f64>,
    samples_per_axis: usize,
) -> Option<CellMeans> {
    let n = samples_per_axis.max(1);
    let mut means = [[0.0; 6]; 6];
    let step = INNER_FRACTION / n as f64;
    let start = 0.5 - INNER_FRACTION / 2.0 + step / 2.0;
    for (row, means_row) in means.iter_mut().enumerate() {
        for (col, mean) in means_row.iter_mut().enumerate() {
            let mut sum = 0.0;
            for sy in 0..n {
                let v = row as f64 + start + step * sy as f64;
                for sx in 0..n {
                    let u = col as f64 + start + step * sx as f64;
                    let p = h * Vector3::new(u, v, 1.0);
                    if p.z.abs() < 1e-12 {
                        return None;
                    }
                    sum += bilinear(image, p.x / p.z, p.y / p.z);
                }
            }
            *mean = sum / (n * n) as f64;
        }
    }
    Some(CellMeans { means })
}

/// Splits the 36 cell means into a bright and a dark class with Otsu's criterion (the split of
/// the sorted values that maximises the between-class variance) and places the threshold midway
/// between the class means.
pub fn classify(cells: &CellMeans) -> CellReading {
    let mut values = [0.0f64; 36];
    for (k, v) in cells.means.iter().flatten().enumerate() {
        values[k] = *v;
    }
    values.sort_by(f64::total_cmp);
    let total: f64 = values.iter().sum();
    let mut best = (f64::NEG_INFINITY, 18usize);
    let mut low_sum = 0.0;
    for split in 1..36 {
        low_sum += values[split - 1];
        let n_low = split as f64;
        let n_high = (36 - split) as f64;
        let m_low = low_sum / n_low;
        let m_high = (total - low_sum) / n_high;
        let between = n_low * n_high * (m_high - m_low) * (m_high - m_low);
        if between > best.0 {
            best = (between, split);
        }
    }
    let split = best.1;
    let m_low = values[..split].iter().sum::<f64>() / split as f64;
    let m_high = values[split..].iter().sum::<f64>() / (36 - split) as f64;
    let threshold = 0.5 * (m_low + m_high);
    let contrast = m_high - m_low;
    let half = (0.5 * contrast).max(1e-9);
    let mut bright = [[false; 6]; 6];
    let mut confidence = 1.0f64;
    for (row, bright_row) in bright.iter_mut().enumerate() {
        for (col, b) in bright_row.iter_mut().enumerate() {
            let v = cells.means[row][col];
            *b = v > threshold;
            confidence = confidence.min((v - threshold).abs() / half);
        }
    }
    CellReading {
        bright,
        threshold,
        contrast,
        confidence: confidence.clamp(0.0, 1.0),
    }
}

/// Re-reads the cells with a model of the blur's cross-talk between neighbouring cells.
///
/// On small markers (2–3 px cells) blur pulls an isolated cell's mean well towards its
/// neighbours' colour, so one threshold for all cells (as in [`classify`]) misreads isolated
/// cells. This fits, by least squares over the 36 cells, the linear model
/// `mean = a + b·own + c·(bright 4-neighbours) + d·(bright diagonal neighbours)` to the current
/// labels (cells outside the marker are ground, the colour opposite to the border:
/// `border_bright` says which), then relabels every cell to whichever colour the model
/// predicts closer given its neighbours' labels, and repeats until nothing changes (at most
/// four rounds). Starts from `first` (usually [`classify`]'s reading) and returns it unchanged
/// when the fit is degenerate (the own-colour weight `b` must dominate the neighbours').
///
/// The returned confidence is the smallest margin over the cells: how much closer the chosen
/// colour's prediction is than the other's, relative to `b`, in [0, 1].
pub fn equalize(cells: &CellMeans, first: &CellReading, border_bright: bool) -> CellReading {
    let ground = !border_bright;
    let mut labels = first.bright;
    let label_at = |labels: &[[bool; 6]; 6], r: i32, c: i32| -> bool {
        if (0..6).contains(&r) && (0..6).contains(&c) {
            labels[r as usize][c as usize]
        } else {
            ground
        }
    };
    let neighbours = |labels: &[[bool; 6]; 6], r: usize, c: usize| -> (f64, f64) {
        let (r, c) = (r as i32, c as i32);
        let n4 = [(r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)]
            .iter()
            .filter(|&&(y, x)| label_at(labels, y, x))
            .count();
        let n8 = [
            (r - 1, c - 1),
            (r - 1, c + 1),
            (r + 1, c - 1),
            (r + 1, c + 1),
        ]
        .iter()
        .filter(|&&(y, x)| label_at(labels, y, x))
        .count();
        (n4 as f64, n8 as f64)
    };
    let mut fit = None;
    for _ in 0..4 {
        let mut ata = nalgebra::Matrix4::<f64>::zeros();
        let mut atb = nalgebra::Vector4::<f64>::zeros();
        for r in 0..6 {
            for c in 0..6 {
                let (n4, n8) = neighbours(&labels, r, c);
                let x = nalgebra::Vector4::new(1.0, f64::from(u8::from(labels[r][c])), n4, n8);
                ata += x * x.transpose();
                atb += x * cells.means[r][c];
            }
        }
        let Some(coef) = ata.lu().solve(&atb) else {
            return *first;
        };
        // Physical sanity: the cell's own colour outweighs all its neighbours together.
        if !(coef[1] > 0.0 && coef[1] > 4.0 * coef[2].abs() + 4.0 * coef[3].abs() - coef[1]) {
            return *first;
        }
        fit = Some(coef);
        let mut next = labels;
        for (r, next_row) in next.iter_mut().enumerate() {
            for (c, n) in next_row.iter_mut().enumerate() {
                let (n4, n8) = neighbours(&labels, r, c);
                let dark = coef[0] + coef[2] * n4 + coef[3] * n8;
                let m = cells.means[r][c];
                *n = (m - dark - coef[1]).abs() < (m - dark).abs();
            }
        }
        if next == labels {
            break;
        }
        labels = next;
    }
    let Some(coef) = fit else {
        return *first;
    };
    let mut confidence = 1.0f64;
    for (r, row) in labels.iter().enumerate() {
        for (c, &b) in row.iter().enumerate() {
            let (n4, n8) = neighbours(&labels, r, c);
            let dark = coef[0] + coef[2] * n4 + coef[3] * n8;
            let m = cells.means[r][c];
            let (own, other) = if b {
                ((m - dark - coef[1]).abs(), (m - dark).abs())
            } else {
                ((m - dark).abs(), (m - dark - coef[1]).abs())
            };
            confidence = confidence.min((other - own) / coef[1]);
        }
    }
    CellReading {
        bright: labels,
        threshold: first.threshold,
        contrast: first.contrast,
        confidence: confidence.clamp(0.0, 1.0),
    }
}

/// How clearly the ground just outside a candidate differs from its border, edge by edge.
///
/// For each of the four edges, averages a band outside the outer square (from 0.15 to 0.5 cell
/// off the edge, over the middle 4 cells of its length) and compares it with the mean of the
/// border cells along that edge. Returns the smallest step over the four edges in the direction
/// `border_bright` predicts (border brighter than the ground when `true`), divided by the
/// reading's contrast: about 1 for a real marker on its ground, ≤ 0 where an "edge" has the
/// border's colour on both sides. `None` when a sample maps to infinity.
pub fn ground_contrast(
    image: &GrayImage,
    h: &Matrix3<f64>,
    cells: &CellMeans,
    reading: &CellReading,
    border_bright: bool,
) -> Option<f64> {
    const N: usize = 12;
    let sign = if border_bright { 1.0 } else { -1.0 };
    let contrast = reading.contrast.max(1e-9);
    let mut worst = f64::INFINITY;
    for edge in 0..4 {
        let mut ground = 0.0;
        let mut border = 0.0;
        for k in 0..N {
            let along = 1.0 + 4.0 * (k as f64 + 0.5) / N as f64;
            for off in [0.15, 0.325, 0.5] {
                let (u, v) = match edge {
                    0 => (along, -off),
                    1 => (6.0 + off, along),
                    2 => (along, 6.0 + off),
                    _ => (-off, along),
                };
                let p = h * Vector3::new(u, v, 1.0);
                if p.z.abs() < 1e-12 {
                    return None;
                }
                ground += bilinear(image, p.x / p.z, p.y / p.z);
            }
        }
        ground /= (3 * N) as f64;
        for i in 1..5 {
            border += match edge {
                0 => cells.means[0][i],
                1 => cells.means[i][5],
                2 => cells.means[5][i],
                _ => cells.means[i][0],
            };
        }
        border /= 4.0;
        worst = worst.min(sign * (border - ground) / contrast);
    }
    Some(worst)
}

/// How many bilinear samples per cell axis suit a cell of `cell_px` pixels: about one per pixel
/// of the inner area, between 2 and 6.
pub fn samples_for_cell(cell_px: f64) -> usize {
    let n = (cell_px * INNER_FRACTION).round();
    if n.is_finite() {
        (n as usize).clamp(2, 6)
    } else {
        2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_and_classifies_a_checker_of_cells() {
        // 6 × 6 cells of 10 px: bright where (row + col) is even.
        let img = GrayImage::from_fn(60, 60, |x, y| {
            if ((x / 10) + (y / 10)) % 2 == 0 {
                image::Luma([200])
            } else {
                image::Luma([40])
            }
        });
        // Cell (u, v) -> pixel: the outer square spans pixel edges -0.5 .. 59.5.
        let h = Matrix3::new(10.0, 0.0, -0.5, 0.0, 10.0, -0.5, 0.0, 0.0, 1.0);
        let cells = sample_cells(&img, &h, 4).unwrap();
        let reading = classify(&cells);
        for row in 0..6 {
            for col in 0..6 {
                assert_eq!(reading.bright[row][col], (row + col) % 2 == 0);
            }
        }
        assert!((reading.contrast - 160.0).abs() < 1e-9);
        assert!((reading.confidence - 1.0).abs() < 1e-9);
    }

    /// Cell means of a blurred marker: each cell's mean is its own colour plus a share of its
    /// neighbours' (ground outside the marker is dark).
    fn blurred(bright: &[[bool; 6]; 6]) -> CellMeans {
        let at = |r: i32, c: i32| -> f64 {
            if (0..6).contains(&r) && (0..6).contains(&c) && bright[r as usize][c as usize] {
                1.0
            } else {
                0.0
            }
        };
        let mut means = [[0.0; 6]; 6];
        for (r, row) in means.iter_mut().enumerate() {
            for (c, m) in row.iter_mut().enumerate() {
                let (r, c) = (r as i32, c as i32);
                let n4 = at(r - 1, c) + at(r + 1, c) + at(r, c - 1) + at(r, c + 1);
                let n8 = at(r - 1, c - 1) + at(r - 1, c + 1) + at(r + 1, c - 1) + at(r + 1, c + 1);
                *m = 60.0 + 70.0 * at(r, c) + 14.0 * n4 + 4.0 * n8;
            }
        }
        CellMeans { means }
    }

    #[test]
    fn equalize_reads_cells_that_one_threshold_misreads() {
        let mut misread_by_otsu = 0;
        for id in [0u16, 2, 20, 77, 1000, 1365, 2047] {
            let truth = microfid_codec::encode(id).unwrap().to_array();
            let cells = blurred(&truth);
            let first = classify(&cells);
            misread_by_otsu += usize::from(first.bright != truth);
            let eq = equalize(&cells, &first, true);
            assert_eq!(eq.bright, truth, "id {id}");
            assert!(eq.confidence > 0.9, "id {id}: confidence {}", eq.confidence);
        }
        // The model is strong enough that a single threshold fails on some of these.
        assert!(misread_by_otsu > 0);
    }
}
