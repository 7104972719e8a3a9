//! Least-squares fit of a blurred straight-edge model to the raw pixels along one edge.
//!
//! Model of the intensity of the pixel centred at `p`:
//! `I(p) = A + (B − A) · Φ(d(p) / σ)`, where `d(p) = n(φ) · (p − p₀) − c` (so the line is
//! `n · p = n · p₀ + c`, with `p₀` the centroid of the fitted pixels) is the signed
//! distance from the edge line (positive outwards), `Φ` the standard normal CDF, `σ` the
//! effective blur (optics plus pixel integration), `A` and `B` the inner and outer grey levels.
//! The five parameters `(φ, c, σ, A, B)` are fitted by Levenberg–Marquardt to every pixel in a
//! band around the edge. Under Gaussian noise this is the maximum-likelihood edge estimate; a
//! model/PSF mismatch that is symmetric about the edge does not move the fitted line.

use image::GrayImage;
use nalgebra::{Matrix5, Point2, Vector2, Vector5};

use crate::line::Line;

/// Result of [`fit_edge_model`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct ModelFit {
    pub line: Line,
    /// Fitted effective blur sigma (pixels).
    pub sigma: f64,
    /// RMS intensity residual (grey levels).
    pub rms: f64,
    /// Fitted step `B − A` (outer minus inner level, grey levels).
    pub step: f64,
}

/// The band of pixels to fit: pixels whose projection on the edge direction `dir` (from
/// `start`) lies in `[s_min, s_max]` and whose signed distance from `init` lies in
/// `[-inner, outer]` (negative inside the quad).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Band {
    pub start: Point2<f64>,
    pub dir: Vector2<f64>,
    pub s_min: f64,
    pub s_max: f64,
    pub inner: f64,
    pub outer: f64,
}

/// Standard normal CDF via Abramowitz–Stegun 7.1.26 for erf (absolute error < 1.5e-7; the
/// error is odd-symmetric, so it does not shift the fitted edge).
fn phi_cdf(z: f64) -> f64 {
    let x = z.abs() * std::f64::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-x * x).exp();
    if z >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

/// Fits the edge model to the pixels of `band`, starting from line `init` (normal pointing
/// outwards), blur `sigma0` and levels `inner0` / `outer0`. Returns `None` when there are
/// too few pixels or the fit does not converge to a sane blur.
pub(crate) fn fit_edge_model(
    image: &GrayImage,
    band: &Band,
    init: &Line,
    sigma0: f64,
    inner0: f64,
    outer0: f64,
) -> Option<ModelFit> {
    let samples = collect_band(image, band, init);
    if samples.len() < 12 {
        return None;
    }
    let n_f = samples.len() as f64;
    let p0 = samples
        .iter()
        .fold(Vector2::zeros(), |acc, s| acc + s.0.coords)
        / n_f;
    let p0 = Point2::from(p0);
    let mut theta = Vector5::new(
        init.normal.y.atan2(init.normal.x),
        -init.signed_distance(&p0),
        sigma0,
        inner0,
        outer0,
    );
    let mut cost = cost_of(&samples, &p0, &theta);
    let mut lambda = 1e-3;
    for _ in 0..30 {
        let (jtj, jtr) = normal_equations(&samples, &p0, &theta);
        let mut accepted = false;
        while lambda < 1e10 {
            let mut a = jtj;
            for i in 0..5 {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-12);
            }
            let Some(delta) = a.cholesky().map(|c| c.solve(&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let cand = theta + delta;
            if !(cand[2] > 0.05 && cand[2] < band.inner.max(band.outer)) {
                lambda *= 10.0;
                continue;
            }
            let c = cost_of(&samples, &p0, &cand);
            if c <= cost {
                let small =
                    delta[1].abs() < 1e-7 && delta[0].abs() * (band.s_max - band.s_min) < 1e-7;
                theta = cand;
                cost = c;
                lambda = (lambda * 0.1).max(1e-9);
                accepted = true;
                if small {
                    return finish(&theta, &p0, cost, n_f);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    finish(&theta, &p0, cost, n_f)
}

fn finish(theta: &Vector5<f64>, p0: &Point2<f64>, cost: f64, n: f64) -> Option<ModelFit> {
    let normal = Vector2::new(theta[0].cos(), theta[0].sin());
    let offset = normal.dot(&p0.coords) + theta[1];
    if !(offset.is_finite() && theta[2].is_finite()) {
        return None;
    }
    Some(ModelFit {
        line: Line { normal, offset },
        sigma: theta[2],
        rms: (cost / n).sqrt(),
        step: theta[4] - theta[3],
    })
}

/// Pixel centres and values of the band.
fn collect_band(image: &GrayImage, band: &Band, init: &Line) -> Vec<(Point2<f64>, f64)> {
    let (w, h) = image.dimensions();
    let nrm = init.normal;
    let mut x0 = f64::INFINITY;
    let mut y0 = f64::INFINITY;
    let mut x1 = f64::NEG_INFINITY;
    let mut y1 = f64::NEG_INFINITY;
    for s in [band.s_min, band.s_max] {
        let on = band.start + band.dir * s;
        // Move onto the initial line first, then across the band.
        let on = on - nrm * init.signed_distance(&on);
        for t in [-band.inner, band.outer] {
            let p = on + nrm * t;
            x0 = x0.min(p.x);
            y0 = y0.min(p.y);
            x1 = x1.max(p.x);
            y1 = y1.max(p.y);
        }
    }
    let xa = x0.ceil().max(0.0) as u32;
    let ya = y0.ceil().max(0.0) as u32;
    let xb = x1.floor().min(f64::from(w) - 1.0);
    let yb = y1.floor().min(f64::from(h) - 1.0);
    let mut out = Vec::new();
    if xb < 0.0 || yb < 0.0 {
        return out;
    }
    let (xb, yb) = (xb as u32, yb as u32);
    for y in ya..=yb {
        for x in xa..=xb {
            let p = Point2::new(f64::from(x), f64::from(y));
            let s = band.dir.dot(&(p - band.start));
            let d = init.signed_distance(&p);
            if s >= band.s_min && s <= band.s_max && d >= -band.inner && d <= band.outer {
                out.push((p, f64::from(image.get_pixel(x, y).0[0])));
            }
        }
    }
    out
}

fn model(p: &Point2<f64>, p0: &Point2<f64>, th: &Vector5<f64>) -> (f64, f64, f64) {
    let (s, c) = th[0].sin_cos();
    let d = c * (p.x - p0.x) + s * (p.y - p0.y) - th[1];
    let z = d / th[2];
    (th[3] + (th[4] - th[3]) * phi_cdf(z), d, z)
}

fn cost_of(samples: &[(Point2<f64>, f64)], p0: &Point2<f64>, th: &Vector5<f64>) -> f64 {
    samples
        .iter()
        .map(|(p, v)| (v - model(p, p0, th).0).powi(2))
        .sum()
}

fn normal_equations(
    samples: &[(Point2<f64>, f64)],
    p0: &Point2<f64>,
    th: &Vector5<f64>,
) -> (Matrix5<f64>, Vector5<f64>) {
    let (s, c) = th[0].sin_cos();
    let inv_sqrt_2pi = 1.0 / (2.0 * std::f64::consts::PI).sqrt();
    let mut jtj = Matrix5::zeros();
    let mut jtr = Vector5::zeros();
    for (p, v) in samples {
        let (m, d, z) = model(p, p0, th);
        let pdf = inv_sqrt_2pi * (-0.5 * z * z).exp();
        let cdf = phi_cdf(z);
        let k = (th[4] - th[3]) * pdf / th[2];
        // d(d)/d(phi) = n'(phi) . (p - p0), n' = (-sin, cos).
        let dd_dphi = -s * (p.x - p0.x) + c * (p.y - p0.y);
        let j = Vector5::new(k * dd_dphi, -k, -k * d / th[2], 1.0 - cdf, cdf);
        jtj += j * j.transpose();
        jtr += j * (v - m);
    }
    (jtj, jtr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phi_cdf_is_accurate_and_symmetric() {
        assert!((phi_cdf(0.0) - 0.5).abs() < 1e-9);
        assert!((phi_cdf(1.0) - 0.841_344_746).abs() < 2e-7);
        assert!((phi_cdf(-2.0) - 0.022_750_132).abs() < 2e-7);
        for z in [0.3, 1.7, 3.2] {
            assert!((phi_cdf(z) + phi_cdf(-z) - 1.0).abs() < 1e-12);
        }
    }
}
