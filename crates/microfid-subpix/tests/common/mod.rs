//! Test-only ground-truth images: polygons rendered by exact pixel-area coverage, Gaussian
//! blur, deterministic Gaussian noise, 8-bit quantisation. Shared by the tests, the
//! `accuracy` example and the criterion bench (`#[path]` include).

#![allow(dead_code, clippy::unwrap_used)]

use image::{GrayImage, Luma};
use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng, rngs::StdRng};
use rand_distr::Normal;

/// A convex polygon (pixels, OpenCV convention) painted with one grey level.
pub struct Shape {
    pub poly: Vec<Point2<f64>>,
    pub value: f64,
}

/// Rendering conditions.
#[derive(Clone, Copy, Debug)]
pub struct Conditions {
    pub background: f64,
    pub blur_sigma: f64,
    pub noise_sigma: f64,
    pub seed: u64,
}

/// Area of the part of convex `poly` inside the pixel centred at `(px, py)`.
pub fn pixel_coverage(poly: &[Point2<f64>], px: f64, py: f64) -> f64 {
    let mut pts: Vec<Point2<f64>> = poly.to_vec();
    // Clip against the four half-planes of the pixel square (Sutherland-Hodgman).
    let planes = [
        (Vector2::new(1.0, 0.0), px - 0.5),
        (Vector2::new(-1.0, 0.0), -(px + 0.5)),
        (Vector2::new(0.0, 1.0), py - 0.5),
        (Vector2::new(0.0, -1.0), -(py + 0.5)),
    ];
    for (n, c) in planes {
        if pts.is_empty() {
            return 0.0;
        }
        let mut out = Vec::with_capacity(pts.len() + 2);
        for i in 0..pts.len() {
            let a = pts[i];
            let b = pts[(i + 1) % pts.len()];
            let da = n.dot(&a.coords) - c;
            let db = n.dot(&b.coords) - c;
            if da >= 0.0 {
                out.push(a);
            }
            if (da >= 0.0) != (db >= 0.0) {
                let t = da / (da - db);
                out.push(a + (b - a) * t);
            }
        }
        pts = out;
    }
    let mut area = 0.0;
    for i in 0..pts.len() {
        let a = pts[i];
        let b = pts[(i + 1) % pts.len()];
        area += a.x * b.y - a.y * b.x;
    }
    (0.5 * area).abs()
}

/// Paints the shapes in order (later ones on top) by exact area coverage, in f64.
pub fn paint(width: u32, height: u32, shapes: &[Shape], background: f64) -> Vec<f64> {
    let (w, h) = (width as usize, height as usize);
    let mut img = vec![background; w * h];
    for s in shapes {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in &s.poly {
            x0 = x0.min(p.x);
            y0 = y0.min(p.y);
            x1 = x1.max(p.x);
            y1 = y1.max(p.y);
        }
        let xa = (x0 - 1.0).floor().max(0.0) as usize;
        let ya = (y0 - 1.0).floor().max(0.0) as usize;
        let xb = ((x1 + 1.0).ceil() as usize).min(w - 1);
        let yb = ((y1 + 1.0).ceil() as usize).min(h - 1);
        for y in ya..=yb {
            for x in xa..=xb {
                let c = pixel_coverage(&s.poly, x as f64, y as f64);
                if c > 0.0 {
                    let v = &mut img[y * w + x];
                    *v = *v * (1.0 - c) + s.value * c;
                }
            }
        }
    }
    img
}

/// Separable Gaussian blur (kernel radius ceil(4 sigma), replicated border).
pub fn blur(img: &[f64], width: u32, height: u32, sigma: f64) -> Vec<f64> {
    if sigma <= 0.0 {
        return img.to_vec();
    }
    let (w, h) = (width as i64, height as i64);
    let r = (4.0 * sigma).ceil() as i64;
    let mut k: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    let mut tmp = vec![0.0; img.len()];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let xx = (x + i as i64 - r).clamp(0, w - 1);
                acc += kv * img[(y * w + xx) as usize];
            }
            tmp[(y * w + x) as usize] = acc;
        }
    }
    let mut out = vec![0.0; img.len()];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let yy = (y + i as i64 - r).clamp(0, h - 1);
                acc += kv * tmp[(yy * w + x) as usize];
            }
            out[(y * w + x) as usize] = acc;
        }
    }
    out
}

/// Renders shapes under the given conditions into an 8-bit image.
pub fn render(width: u32, height: u32, shapes: &[Shape], cond: Conditions) -> GrayImage {
    let img = paint(width, height, shapes, cond.background);
    let img = blur(&img, width, height, cond.blur_sigma);
    let mut rng = StdRng::seed_from_u64(cond.seed);
    let noise = Normal::new(0.0, cond.noise_sigma.max(1e-12)).unwrap();
    GrayImage::from_fn(width, height, |x, y| {
        let mut v = img[(y * width + x) as usize];
        if cond.noise_sigma > 0.0 {
            v += rng.sample(noise);
        }
        Luma([v.round().clamp(0.0, 255.0) as u8])
    })
}

/// A pose of a square marker on the image: centre, side (pixels), in-plane rotation
/// (radians) and a perspective tilt (a homography term; 0 = fronto-parallel).
#[derive(Clone, Copy, Debug)]
pub struct Pose {
    pub centre: Point2<f64>,
    pub side: f64,
    pub angle: f64,
    /// Projective coefficients `(gx, gy)` in units of 1 / side: `w = 1 + gx u + gy v`
    /// for marker-plane coordinates `(u, v)` in `[-0.5, 0.5]`.
    pub tilt: (f64, f64),
}

impl Pose {
    /// Image position of marker-plane point `(u, v)`, `u, v` in `[0, 1]` across the square
    /// (`(0, 0)` is the first corner).
    pub fn map(&self, u: f64, v: f64) -> Point2<f64> {
        let (uc, vc) = (u - 0.5, v - 0.5);
        let w = 1.0 + self.tilt.0 * uc + self.tilt.1 * vc;
        let (x, y) = (uc * self.side / w, vc * self.side / w);
        let (s, c) = self.angle.sin_cos();
        Point2::new(self.centre.x + c * x - s * y, self.centre.y + s * x + c * y)
    }

    /// The four corners `(0,0), (1,0), (1,1), (0,1)` mapped.
    pub fn corners(&self) -> [Point2<f64>; 4] {
        [
            self.map(0.0, 0.0),
            self.map(1.0, 0.0),
            self.map(1.0, 1.0),
            self.map(0.0, 1.0),
        ]
    }

    /// A 6 x 6 marker-like pattern: the square in `border` grey, with the interior cells in
    /// `border` or `other` grey by `cells[j][i]` (true = other); returns shapes to paint.
    pub fn marker(&self, border: f64, other: f64, cells: &[[bool; 4]; 4]) -> Vec<Shape> {
        let mut shapes = vec![Shape {
            poly: self.corners().to_vec(),
            value: border,
        }];
        for (j, row) in cells.iter().enumerate() {
            for (i, &d) in row.iter().enumerate() {
                if d {
                    let (u0, v0) = ((i + 1) as f64 / 6.0, (j + 1) as f64 / 6.0);
                    let (u1, v1) = (u0 + 1.0 / 6.0, v0 + 1.0 / 6.0);
                    let poly = vec![
                        self.map(u0, v0),
                        self.map(u1, v0),
                        self.map(u1, v1),
                        self.map(u0, v1),
                    ];
                    shapes.push(Shape { poly, value: other });
                }
            }
        }
        shapes
    }
}

/// Deterministic pseudo-random poses of a square of `side` px centred in a
/// `size × size` image: sub-pixel centre offsets, rotations in [-35°, 35°], tilts up to
/// `max_tilt`.
pub fn poses(n: usize, side: f64, size: u32, max_tilt: f64, seed: u64) -> Vec<Pose> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| Pose {
            centre: Point2::new(
                f64::from(size) / 2.0 + rng.random_range(-1.0..1.0),
                f64::from(size) / 2.0 + rng.random_range(-1.0..1.0),
            ),
            side,
            angle: rng.random_range(-35f64..35.0).to_radians(),
            tilt: (
                rng.random_range(-1.0..1.0) * max_tilt,
                rng.random_range(-1.0..1.0) * max_tilt,
            ),
        })
        .collect()
}

/// Corners perturbed by up to `amp` px in each coordinate, as a contour-based detector would
/// deliver them.
pub fn perturb(c: &[Point2<f64>; 4], amp: f64, seed: u64) -> [Point2<f64>; 4] {
    let mut rng = StdRng::seed_from_u64(seed);
    c.map(|p| {
        Point2::new(
            p.x + rng.random_range(-amp..amp),
            p.y + rng.random_range(-amp..amp),
        )
    })
}

/// Root mean square of corner errors.
pub fn rms(errors: &[f64]) -> f64 {
    (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt()
}

/// Cells with every cell adjacent to the border ring of the `other` colour (the worst case
/// for bias from interior cells) and a few in the middle.
pub const RING_CELLS: [[bool; 4]; 4] = [
    [true, true, true, true],
    [true, false, true, true],
    [true, true, false, true],
    [true, true, true, true],
];

/// No interior cell differs from the border: a plain filled square.
pub const NO_CELLS: [[bool; 4]; 4] = [[false; 4]; 4];
