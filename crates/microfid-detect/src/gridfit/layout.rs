//! Which pixels the pattern fit samples, and the level piece of each (module docs of
//! [`super`]).

use image::GrayImage;

use super::model::Lines;
use super::{BAND_PX, BAND_SIGMAS, Frame, GVec, MAX_SAMPLES, MIN_PIECE_SAMPLES, PIECE_PX, Pattern};

/// Cell boundaries `u = i` (`i ∈ 0..=6`) between rows `j ∈ 0..6`, then `v = j` between
/// columns `i ∈ 0..6`: the candidates for pattern edges.
const EDGES: usize = 2 * 7 * 6;

/// Fewest samples of a fit.
const MIN_SAMPLES: usize = 64;

/// The pattern's edges (cell boundaries between cells of different colour), their pieces and
/// the sampling of the band around them.
#[derive(Debug, Clone)]
pub(super) struct Layout {
    /// Per edge slot: its first piece and number of pieces (0: not an edge).
    first: [u32; EDGES],
    count: [u32; EDGES],
    /// Per edge slot: its length on the image, pixels.
    len_px: [f64; EDGES],
    /// Number of level pieces.
    pub(super) pieces: usize,
    /// Half-width of the sampled band, pixels.
    band: f64,
    /// Sampling lattice: pixel `(x, y)` is sampled when `(x + step_y · y) mod modulus == 0`.
    modulus: i64,
    step_y: i64,
}

/// Index of the edge slot on `u = i` between `v = j` and `j + 1` (`along_v == false`), or on
/// `v = j` between `u = i` and `i + 1` (`along_v`); `None` outside the grid.
fn slot(along_v: bool, i: i32, j: i32) -> Option<usize> {
    let (a, b) = if along_v { (j, i) } else { (i, j) };
    if !((0..=6).contains(&a) && (0..6).contains(&b)) {
        return None;
    }
    Some(usize::from(along_v) * 42 + (a * 6 + b) as usize)
}

impl Layout {
    /// The layout of `pattern` at the starting parameters `theta0` (blur `sigma` pixels).
    pub(super) fn new(frame: &Frame, theta0: &GVec, pattern: &Pattern, sigma: f64) -> Option<Self> {
        let h = frame.homography_of(theta0)?;
        let at = |u: f64, v: f64| {
            let p = h * nalgebra::Vector3::new(u, v, 1.0);
            nalgebra::Point2::new(p.x / p.z, p.y / p.z)
        };
        let mut len_px = [0.0; EDGES];
        let mut total = 0.0;
        for along_v in [false, true] {
            for a in 0..=6 {
                for b in 0..6 {
                    let (i, j) = if along_v { (b, a) } else { (a, b) };
                    let (before, after, end) = if along_v {
                        (pattern.at(i, j - 1), pattern.at(i, j), (i + 1, j))
                    } else {
                        (pattern.at(i - 1, j), pattern.at(i, j), (i, j + 1))
                    };
                    let s = slot(along_v, i, j)?;
                    if before != after {
                        let l = (at(f64::from(end.0), f64::from(end.1))
                            - at(f64::from(i), f64::from(j)))
                        .norm();
                        len_px[s] = l;
                        total += l;
                    }
                }
            }
        }
        let band = BAND_SIGMAS * sigma + BAND_PX;
        let estimate = 2.0 * band * total;
        // Larger markers would need subsampling, which costs the fit more precision than the
        // pattern's extra edges win (measured: 200 px markers at a third of their band pixels
        // came out 0.017 px RMS against the edge model's 0.015): they keep the edge model's
        // corners, which are good there, and the cost stays bounded.
        if !(estimate.is_finite() && estimate <= MAX_SAMPLES as f64) {
            return None;
        }
        let modulus = (estimate / MAX_SAMPLES as f64).ceil().max(1.0);
        let piece_px = PIECE_PX.max(MIN_PIECE_SAMPLES * modulus / (2.0 * band));
        let mut first = [0; EDGES];
        let mut count = [0; EDGES];
        let mut pieces = 0u32;
        for s in 0..EDGES {
            if len_px[s] > 0.0 {
                let n = (len_px[s] / piece_px).round().max(1.0) as u32;
                first[s] = pieces;
                count[s] = n;
                pieces += n;
            }
        }
        let modulus = modulus as i64;
        Some(Self {
            first,
            count,
            len_px,
            pieces: pieces as usize,
            band,
            modulus,
            step_y: (modulus as f64).sqrt().ceil() as i64,
        })
    }

    /// The nearest edge of the normalised pixel with cell coordinates `(u, v)` within the
    /// band: its piece and the position `t ∈ [−1, 1]` along the piece.
    fn nearest(&self, lines: &Lines, (x, y): (f64, f64), (u, v): (f64, f64)) -> Option<(u32, f64)> {
        let (i0, j0) = (u.floor() as i32, v.floor() as i32);
        let mut best: Option<(f64, usize, f64)> = None;
        for along_v in [false, true] {
            // Lines near the pixel across the family, segments near it along the family.
            let (across, along, pos) = if along_v { (j0, i0, u) } else { (i0, j0, v) };
            for k in across - 1..=across + 2 {
                let Some(d) = lines.distance(along_v, k, x, y) else {
                    continue;
                };
                for m in along - 1..=along + 1 {
                    let (i, j) = if along_v { (m, k) } else { (k, m) };
                    let Some(s) = slot(along_v, i, j) else {
                        continue;
                    };
                    if self.count[s] == 0 {
                        continue;
                    }
                    let f = pos - f64::from(m);
                    let over = (-f).max(f - 1.0).max(0.0) * self.len_px[s];
                    let dist = d.hypot(over);
                    if best.is_none_or(|b| dist < b.0) {
                        best = Some((dist, s, f.clamp(0.0, 1.0)));
                    }
                }
            }
        }
        let (dist, s, f) = best?;
        if dist > self.band {
            return None;
        }
        let n = f64::from(self.count[s]);
        let k = (f * n).floor().min(n - 1.0);
        Some((self.first[s] + k as u32, 2.0 * (f * n - k) - 1.0))
    }
}

/// One sampled pixel.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sample {
    /// Normalised coordinates.
    pub(super) x: f64,
    pub(super) y: f64,
    /// Grey level.
    pub(super) value: f64,
    /// Its cell at the starting geometry.
    pub(super) i0: i32,
    pub(super) j0: i32,
    /// Its level piece and position along it (−1..1).
    pub(super) piece: u32,
    pub(super) t: f64,
}

/// Pixel `(px, py)` of `image` as a sample, if it lies within the band of the layout at the
/// starting parameters `theta0` (whose `lines` are given).
fn sample_at(
    image: &GrayImage,
    frame: &Frame,
    lines: &Lines,
    layout: &Layout,
    theta0: &GVec,
    px: i64,
    py: i64,
) -> Option<Sample> {
    let (x, y) = frame.normalise(px as f64, py as f64);
    let w = theta0[6] * x + theta0[7] * y + 1.0;
    if w <= 1e-9 {
        return None;
    }
    let u = (theta0[0] * x + theta0[1] * y + theta0[2]) / w;
    let v = (theta0[3] * x + theta0[4] * y + theta0[5]) / w;
    if !((-1.0..7.0).contains(&u) && (-1.0..7.0).contains(&v)) {
        return None;
    }
    let (piece, t) = layout.nearest(lines, (x, y), (u, v))?;
    let value = f64::from(image.get_pixel(u32::try_from(px).ok()?, u32::try_from(py).ok()?)[0]);
    Some(Sample {
        x,
        y,
        value,
        i0: u.floor() as i32,
        j0: v.floor() as i32,
        piece,
        t,
    })
}

/// The sampled pixels of one fit.
#[derive(Debug, Clone)]
pub(super) struct Samples(pub(super) Vec<Sample>);

impl Samples {
    /// The pixels of `image` within the layout's band around the pattern's edges, on its
    /// lattice; `None` when there are too few (too small, or mostly outside the image).
    pub(super) fn collect(
        image: &GrayImage,
        frame: &Frame,
        theta0: &GVec,
        layout: &Layout,
    ) -> Option<Self> {
        let lines = Lines::new(theta0, frame.s)?;
        let h = frame.homography_of(theta0)?;
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for c in super::corners_of(&h)? {
            (x0, y0, x1, y1) = (x0.min(c.x), y0.min(c.y), x1.max(c.x), y1.max(c.y));
        }
        let m = layout.band + 1.0;
        let (w, ht) = (i64::from(image.width()), i64::from(image.height()));
        let xs = ((x0 - m).floor() as i64).max(0)..=((x1 + m).ceil() as i64).min(w - 1);
        let ys = ((y0 - m).floor() as i64).max(0)..=((y1 + m).ceil() as i64).min(ht - 1);
        let mut out = Vec::with_capacity(MAX_SAMPLES + MAX_SAMPLES / 4);
        for py in ys {
            let offset = (-(layout.step_y * py)).rem_euclid(layout.modulus);
            let mut px = *xs.start() + (offset - xs.start()).rem_euclid(layout.modulus);
            while px <= *xs.end() {
                if let Some(sample) = sample_at(image, frame, &lines, layout, theta0, px, py) {
                    out.push(sample);
                }
                px += layout.modulus;
            }
        }
        (out.len() >= MIN_SAMPLES).then_some(Self(out))
    }

    /// Number of samples.
    pub(super) fn len(&self) -> usize {
        self.0.len()
    }
}
