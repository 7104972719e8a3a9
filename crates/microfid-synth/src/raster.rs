//! Area sampling: a coarse pass at pixel corners finds the pixels that straddle an edge; those
//! get exact analytic coverage (or `n × n` supersampling), the others the mean of their four
//! corner samples.

use microfid_camera::CameraModel;
use rayon::prelude::*;

use crate::prim::{Label, Piece, Prim, Rect};
use crate::scene::{Sampling, SamplingMode};

/// Label of a point that sees nothing (ray misses every plane or cannot be back-projected).
const NOTHING: u32 = u32::MAX;

/// A convex polygon with at most 12 vertices (a quad clipped by four half-planes has ≤ 8).
#[derive(Clone, Copy)]
struct Poly {
    pts: [[f64; 2]; 12],
    n: usize,
}

impl Poly {
    fn from_quad(q: &[[f64; 2]; 4]) -> Self {
        let mut pts = [[0.0; 2]; 12];
        pts[..4].copy_from_slice(q);
        Self { pts, n: 4 }
    }

    fn as_slice(&self) -> &[[f64; 2]] {
        &self.pts[..self.n]
    }

    /// Clips against the half-plane `s · p[axis] >= s · c` (Sutherland–Hodgman).
    fn clip(&self, axis: usize, c: f64, s: f64) -> Self {
        let mut out = Self {
            pts: [[0.0; 2]; 12],
            n: 0,
        };
        if self.n == 0 {
            return out;
        }
        let inside = |p: &[f64; 2]| s * (p[axis] - c) >= 0.0;
        for k in 0..self.n {
            let a = self.pts[k];
            let b = self.pts[(k + 1) % self.n];
            let (ia, ib) = (inside(&a), inside(&b));
            if ia && out.n < 12 {
                out.pts[out.n] = a;
                out.n += 1;
            }
            if ia != ib && out.n < 12 {
                let t = (c - a[axis]) / (b[axis] - a[axis]);
                out.pts[out.n] = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                out.n += 1;
            }
        }
        out
    }

    fn clip_rect(&self, r: &Rect) -> Self {
        self.clip(0, r.u0, 1.0)
            .clip(0, r.u1, -1.0)
            .clip(1, r.v0, 1.0)
            .clip(1, r.v1, -1.0)
    }
}

/// Absolute shoelace area.
fn area(pts: &[[f64; 2]]) -> f64 {
    let n = pts.len();
    let mut a = 0.0;
    for k in 0..n {
        let p = pts[k];
        let q = pts[(k + 1) % n];
        a += p[0] * q[1] - q[0] * p[1];
    }
    0.5 * a.abs()
}

fn bbox(pts: &[[f64; 2]]) -> Rect {
    let mut r = Rect {
        u0: f64::INFINITY,
        v0: f64::INFINITY,
        u1: f64::NEG_INFINITY,
        v1: f64::NEG_INFINITY,
    };
    for p in pts {
        r.u0 = r.u0.min(p[0]);
        r.u1 = r.u1.max(p[0]);
        r.v0 = r.v0.min(p[1]);
        r.v1 = r.v1.max(p[1]);
    }
    r
}

/// The topmost primitive seen along the ray `q`: `(label, shaded value)`.
fn sample_ray(prims: &[Prim], x: f64, y: f64, q: Option<[f64; 2]>) -> (u32, f64) {
    let Some(q) = q else { return (NOTHING, 0.0) };
    for (index, prim) in prims.iter().enumerate().rev() {
        if !prim.may_cover(x, y) {
            continue;
        }
        if let Some(uv) = prim.intersect(q)
            && prim.covers(uv)
        {
            let (label, level, material): (Label, f64, _) = prim.region(uv);
            return (
                ((index as u32) << 1) | u32::from(label),
                prim.shade(uv, level, material),
            );
        }
    }
    (NOTHING, 0.0)
}

/// Ideal normalised coordinates of a pixel position, or `None` where undistortion fails.
fn ray(camera: &CameraModel, x: f64, y: f64) -> Option<[f64; 2]> {
    camera
        .pixel_to_normalized(nalgebra::Point2::new(x, y))
        .ok()
        .map(|p| [p.x, p.y])
}

/// Renders the ideal radiance (grey levels, before illumination, blur and noise), row-major.
pub(crate) fn render(
    prims: &[Prim],
    camera: &CameraModel,
    width: usize,
    height: usize,
    sampling: &Sampling,
) -> Vec<f64> {
    let gw = width + 1;
    // Coarse pass: rays, labels and values at every pixel corner (x − 0.5, y − 0.5).
    let grid: Vec<(Option<[f64; 2]>, u32, f64)> = (0..=height)
        .into_par_iter()
        .flat_map_iter(|gy| {
            (0..gw).map(move |gx| {
                let (x, y) = (gx as f64 - 0.5, gy as f64 - 0.5);
                let q = ray(camera, x, y);
                let (label, value) = sample_ray(prims, x, y, q);
                (q, label, value)
            })
        })
        .collect();
    // Pixels whose four corners disagree, dilated by one pixel.
    let mut edge = vec![!sampling.adaptive; width * height];
    if sampling.adaptive {
        let raw: Vec<bool> = (0..width * height)
            .into_par_iter()
            .map(|k| {
                let (x, y) = (k % width, k / width);
                let l = [
                    grid[y * gw + x].1,
                    grid[y * gw + x + 1].1,
                    grid[(y + 1) * gw + x].1,
                    grid[(y + 1) * gw + x + 1].1,
                ];
                l.iter().any(|&v| v != l[0] || v == NOTHING)
            })
            .collect();
        for y in 0..height {
            for x in 0..width {
                if raw[y * width + x] {
                    for yy in y.saturating_sub(1)..(y + 2).min(height) {
                        for xx in x.saturating_sub(1)..(x + 2).min(width) {
                            edge[yy * width + xx] = true;
                        }
                    }
                }
            }
        }
    }
    let n = sampling.n.max(1) as usize;
    let mut out = vec![0.0; width * height];
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let mut pieces = Vec::with_capacity(64);
        for (x, px) in row.iter_mut().enumerate() {
            let c = [
                grid[y * gw + x],
                grid[y * gw + x + 1],
                grid[(y + 1) * gw + x + 1],
                grid[(y + 1) * gw + x],
            ];
            if !edge[y * width + x] {
                *px = 0.25 * (c[0].2 + c[1].2 + c[2].2 + c[3].2);
                continue;
            }
            let analytic = match (sampling.mode, c[0].0, c[1].0, c[2].0, c[3].0) {
                (SamplingMode::Analytic, Some(a), Some(b), Some(cc), Some(d)) => {
                    analytic_pixel(prims, x as f64, y as f64, &[a, b, cc, d], &mut pieces)
                }
                _ => None,
            };
            *px = analytic.unwrap_or_else(|| supersample(prims, camera, x as f64, y as f64, n));
        }
    });
    out
}

/// The mean of `n × n` point samples at the centres of the pixel's sub-cells.
pub(crate) fn supersample(prims: &[Prim], camera: &CameraModel, x: f64, y: f64, n: usize) -> f64 {
    let mut sum = 0.0;
    let step = 1.0 / n as f64;
    for j in 0..n {
        let sy = y - 0.5 + (j as f64 + 0.5) * step;
        for i in 0..n {
            let sx = x - 0.5 + (i as f64 + 0.5) * step;
            sum += sample_ray(prims, sx, sy, ray(camera, sx, sy)).1;
        }
    }
    sum / (n * n) as f64
}

/// Coverage of primitive `prim` over the pixel footprint `foot` (plane coordinates) whose
/// image has normalised area `an`, restricted to `clip` (the support) if given: returns
/// `(Σ fraction × shaded level, Σ fraction)`.
fn integrate(
    prim: &Prim,
    foot: &Poly,
    an: f64,
    clip: Option<&Rect>,
    pieces: &mut Vec<Piece>,
) -> (f64, f64) {
    let foot = match clip {
        Some(r) => foot.clip_rect(r),
        None => *foot,
    };
    if foot.n < 3 {
        return (0.0, 0.0);
    }
    pieces.clear();
    prim.pieces(&bbox(foot.as_slice()), pieces);
    let (mut value, mut cover) = (0.0, 0.0);
    for piece in pieces.iter() {
        let poly = foot.clip_rect(&piece.rect);
        if poly.n < 3 {
            continue;
        }
        let mut img = [[0.0; 2]; 12];
        let mut centroid = [0.0; 2];
        for (k, p) in poly.as_slice().iter().enumerate() {
            img[k] = prim.to_normalized(*p);
            centroid[0] += p[0];
            centroid[1] += p[1];
        }
        let frac = area(&img[..poly.n]) / an;
        let inv = 1.0 / poly.n as f64;
        let shaded = prim.shade(
            [centroid[0] * inv, centroid[1] * inv],
            piece.level,
            piece.material,
        );
        value += frac * shaded;
        cover += frac;
    }
    (value, cover)
}

/// Exact area coverage of one pixel whose corners have ideal normalised coordinates `q`
/// (clockwise on screen from the top-left). `None` when two primitives' outlines cross the
/// pixel (the caller supersamples) or a corner ray misses a plane.
fn analytic_pixel(
    prims: &[Prim],
    x: f64,
    y: f64,
    q: &[[f64; 2]; 4],
    pieces: &mut Vec<Piece>,
) -> Option<f64> {
    let an = area(q);
    if an.is_nan() || an <= 0.0 {
        return None;
    }
    let mut top: Option<(f64, f64)> = None;
    for prim in prims.iter().rev() {
        if let Some(b) = prim.bounds
            && (x + 0.5 < b[0] || x - 0.5 > b[2] || y + 0.5 < b[1] || y - 0.5 > b[3])
        {
            continue;
        }
        let mut o = [[0.0; 2]; 4];
        for (k, p) in q.iter().enumerate() {
            o[k] = prim.intersect(*p)?;
        }
        let foot = Poly::from_quad(&o);
        let full = match &prim.support {
            None => true,
            Some(s) => {
                if o.iter().all(|p| s.contains(*p)) {
                    true
                } else if !bbox(&o).overlaps(s) {
                    continue;
                } else {
                    false
                }
            }
        };
        if full {
            let (value, _) = integrate(prim, &foot, an, None, pieces);
            return Some(match top {
                Some((tv, tc)) => tv + (1.0 - tc).max(0.0) * value,
                None => value,
            });
        }
        let (value, cover) = integrate(prim, &foot, an, prim.support.as_ref(), pieces);
        if cover <= 0.0 {
            continue;
        }
        if top.is_some() {
            return None;
        }
        top = Some((value, cover));
    }
    top.map(|(v, _)| v)
}
