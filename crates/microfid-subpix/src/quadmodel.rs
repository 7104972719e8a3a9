//! Joint least-squares fit of a blurred quadrilateral to the raw pixels around its boundary.
//!
//! Model of the intensity of the pixel centred at `p`:
//! `I(p) = B + (A − B) · Π₀³ Φ(−dᵢ(p) / σ)`, where `dᵢ(p) = nᵢ(φᵢ) · (p − p₀) − cᵢ` is the signed
//! distance from edge line `i` (positive outwards; `p₀` is the centroid of the fitted pixels),
//! `Φ` the standard normal CDF, `σ` the effective blur (optics plus pixel integration), `A` and
//! `B` the inner and outer grey levels. The eleven parameters `(φ₀, c₀, …, φ₃, c₃, σ, A, B)`
//! are fitted by Levenberg–Marquardt to every pixel of a ring along the whole boundary.
//!
//! Why one joint fit rather than one fit per edge: a per-edge model must skip a margin at each
//! corner, where the neighbouring edge's blur enters its band. The product of the four
//! half-plane CDFs is the exact blurred image of a right-angled corner under a Gaussian PSF
//! (and a close one for the corner angles of tilted markers), so the joint model can use the
//! edges over their full length. The corners are the ends of the fitted segments, where a
//! line fitted to 3/4 of an edge is least certain: using the whole edge lowers the corner
//! error by about a third at the same noise. Under Gaussian noise this is the maximum-likelihood
//! quad. On corners far from a right angle (strong perspective) the product is biased near the
//! tip, so the caller can leave a small disc around each corner out of the ring
//! ([`Ring::corner_exclusion_sq`]).

use image::GrayImage;
use nalgebra::{Point2, SMatrix, SVector, Vector2};

use crate::line::Line;

/// Number of model parameters: `(φ, c)` per edge, then `σ`, `A`, `B`.
const P: usize = 11;
type Mat = SMatrix<f64, P, P>;
type Vector = SVector<f64, P>;
const SIGMA: usize = 8;
const INNER: usize = 9;
const OUTER: usize = 10;

/// Beyond this many σ from an edge its CDF is taken as exactly 0 or 1 and its derivatives as
/// zero (`Φ(−5) ≈ 2.9e-7`, 3e-5 grey levels on a step of 100), which keeps every pixel's
/// Jacobian sparse and most pixels free of exponentials.
const Z_CUTOFF: f64 = 5.0;
/// Largest number of model evaluations of one fit (a converging fit needs 4–6; candidates
/// that are not markers can wander much longer, and are rejected later anyway).
const MAX_EVALUATIONS: usize = 16;
/// The fit stops when the next step would move every line by less than this (pixels, at the
/// ends of its edge): far below the corner accuracy of ~0.01 px.
const STEP_TOLERANCE_PX: f64 = 1e-3;
/// Rings of at least this many pixels start the fit on half of them ([`Pixels::checkerboard`]).
const COARSE_MIN_PIXELS: usize = 1200;
/// The half-ring stage ends when an accepted step moves every line by less than this (pixels).
const COARSE_TOLERANCE_PX: f64 = 0.1;
/// Fewest ring pixels for a fit.
const MIN_PIXELS: usize = 48;

/// Result of [`fit_quad_model`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct QuadModelFit {
    /// The four fitted edge lines, normals pointing out of the quad.
    pub lines: [Line; 4],
    /// Fitted effective blur sigma (pixels).
    pub sigma: f64,
    /// RMS intensity residual of the pixels nearest each edge (grey levels).
    pub edge_rms: [f64; 4],
    /// Fitted step `B − A` (outer minus inner level, grey levels).
    pub step: f64,
}

/// Where to fit: the ring of pixels whose signed distance from the quad (the largest of the
/// four edge distances) lies in `[-inner, outer]`, pixels.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ring {
    /// How far inside the quad the ring reaches.
    pub inner: f64,
    /// How far outside the quad the ring reaches.
    pub outer: f64,
    /// Squared radius (px²) of the disc around each corner left out of the fit.
    pub corner_exclusion_sq: [f64; 4],
}

/// The ring's pixels relative to their centroid, with their values (structure of arrays).
#[derive(Debug, Default)]
struct Pixels {
    x: Vec<f64>,
    y: Vec<f64>,
    v: Vec<f64>,
}

impl Pixels {
    /// Every other pixel in a checkerboard pattern (`x + y` even), same centroid origin.
    fn checkerboard(&self) -> Self {
        let mut out = Self::default();
        let (Some(&x0), Some(&y0)) = (self.x.first(), self.y.first()) else {
            return out;
        };
        for ((&x, &y), &v) in self.x.iter().zip(&self.y).zip(&self.v) {
            // Coordinates are integers minus the (shared) centroid: test the parity of the
            // integer offset from the first pixel, recovered by rounding its magnitude (a cast,
            // not `f64::round`, which is a libm call on baseline x86-64).
            let offset = ((x - x0) + (y - y0)).abs() + 0.5;
            if (offset as i64) % 2 == 0 {
                out.x.push(x);
                out.y.push(y);
                out.v.push(v);
            }
        }
        out
    }
}

/// The standard normal CDF `Φ(z)` (absolute error < 1.5e-7, exactly `Φ(−z) = 1 − Φ(z)`): the
/// blurred image of a straight step edge under a Gaussian PSF, at `z` blur sigmas from it.
#[must_use]
pub fn normal_cdf(z: f64) -> f64 {
    gauss_and_cdf(z).1
}

/// `exp(-z²/2)` and the standard normal CDF `Φ(z)` from one exponential: Abramowitz–Stegun
/// 7.1.26 for erf (absolute error < 1.5e-7, odd-symmetric, so it does not shift a fitted edge)
/// needs `exp(-x²)` with `x = |z|/√2`, which is the Gaussian's own factor.
#[inline(always)]
fn gauss_and_cdf(z: f64) -> (f64, f64) {
    let g = (-0.5 * z * z).exp();
    let x = z.abs() * std::f64::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * g;
    let cdf = if z >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    };
    (g, cdf)
}

/// Fits the quad model starting from `lines` (normals outwards, consecutive edges, corner `i`
/// between lines `i − 1` and `i`), blur `sigma0` and levels `inner0` / `outer0`. Returns `None`
/// when the ring has too few pixels or the fit does not converge to a sane blur.
pub(crate) fn fit_quad_model(
    image: &GrayImage,
    lines: &[Line; 4],
    corners: &[Point2<f64>; 4],
    ring: Ring,
    sigma0: f64,
    inner0: f64,
    outer0: f64,
) -> Option<QuadModelFit> {
    let (p0, px) = collect_ring(image, lines, corners, ring);
    if px.v.len() < MIN_PIXELS {
        return None;
    }
    let mut theta = Vector::zeros();
    for (i, l) in lines.iter().enumerate() {
        theta[2 * i] = l.normal.y.atan2(l.normal.x);
        theta[2 * i + 1] = -l.signed_distance(&p0);
    }
    theta[SIGMA] = sigma0;
    theta[INNER] = inner0;
    theta[OUTER] = outer0;
    let half_length = (0..4)
        .map(|i| 0.5 * (corners[(i + 1) % 4] - corners[i]).norm())
        .fold(0.0, f64::max);
    let sigma_max = ring.inner.max(ring.outer);
    // Large rings start on every other pixel (a checkerboard, so every edge keeps its
    // sampling) and switch to all pixels once the steps are small: the optimum is that of the
    // full ring, reached with about a third fewer full evaluations.
    let coarse = (px.v.len() >= COARSE_MIN_PIXELS).then(|| px.checkerboard());
    let mut active = coarse.as_ref().unwrap_or(&px);
    let mut here = evaluate(active, &theta);
    let mut lambda = 1e-3;
    for _ in 1..MAX_EVALUATIONS {
        let mut a = here.jtj;
        for i in 0..P {
            a[(i, i)] += lambda * here.jtj[(i, i)].max(1e-12);
        }
        let Some(delta) = a.cholesky().map(|c| c.solve(&here.jtr)) else {
            lambda *= 10.0;
            continue;
        };
        let cand = theta + delta;
        if !(cand[SIGMA] > 0.05 && cand[SIGMA] < sigma_max) {
            lambda *= 10.0;
            continue;
        }
        let moved = (0..4)
            .map(|i| delta[2 * i + 1].abs() + delta[2 * i].abs() * half_length)
            .fold(0.0, f64::max);
        let full = std::ptr::eq(active, &px);
        if full && moved < STEP_TOLERANCE_PX {
            // Converged: a step this small is taken without evaluating it, which saves one
            // full evaluation per fit. Near the minimum the Gauss–Newton model is exact to far
            // below the tolerance, and a damped step this small cannot move a line by more.
            theta = cand;
            break;
        }
        let there = evaluate(active, &cand);
        if there.cost > here.cost {
            lambda *= 10.0;
            if lambda > 1e10 {
                break;
            }
            continue;
        }
        theta = cand;
        here = there;
        lambda = (lambda * 0.1).max(1e-9);
        if !full && moved < COARSE_TOLERANCE_PX {
            active = &px;
            here = evaluate(active, &theta);
        }
    }
    finish(&px, &theta, &p0)
}

fn line_of(theta: &Vector, i: usize, p0: &Point2<f64>) -> Line {
    let normal = Vector2::new(theta[2 * i].cos(), theta[2 * i].sin());
    Line {
        normal,
        offset: normal.dot(&p0.coords) + theta[2 * i + 1],
    }
}

fn finish(px: &Pixels, theta: &Vector, p0: &Point2<f64>) -> Option<QuadModelFit> {
    let lines = [0, 1, 2, 3].map(|i| line_of(theta, i, p0));
    if !(lines.iter().all(|l| l.offset.is_finite()) && theta[SIGMA].is_finite()) {
        return None;
    }
    // Per-edge residuals: each pixel belongs to its nearest edge (largest distance).
    let model = Model::new(theta);
    let mut sum = [0.0; 4];
    let mut count = [0usize; 4];
    for ((&x, &y), &v) in px.x.iter().zip(&px.y).zip(&px.v) {
        let (m, d) = model.value(x, y);
        let nearest = (0..4).fold(0, |b, i| if d[i] > d[b] { i } else { b });
        sum[nearest] += (v - m).powi(2);
        count[nearest] += 1;
    }
    let edge_rms = [0, 1, 2, 3].map(|i| (sum[i] / count[i].max(1) as f64).sqrt());
    Some(QuadModelFit {
        lines,
        sigma: theta[SIGMA],
        edge_rms,
        step: theta[OUTER] - theta[INNER],
    })
}

/// The model at one parameter vector, with the lines' normals evaluated once.
struct Model {
    /// `(cos φᵢ, sin φᵢ, cᵢ)` per edge.
    lines: [(f64, f64, f64); 4],
    inv_sigma: f64,
    inner: f64,
    outer: f64,
}

impl Model {
    fn new(theta: &Vector) -> Self {
        Self {
            lines: std::array::from_fn(|i| {
                let (s, c) = theta[2 * i].sin_cos();
                (c, s, theta[2 * i + 1])
            }),
            inv_sigma: 1.0 / theta[SIGMA],
            inner: theta[INNER],
            outer: theta[OUTER],
        }
    }

    /// The value at `(x, y)` (relative to `p₀`) and the four edge distances. Beyond
    /// [`Z_CUTOFF`] σ from an edge its factor is taken as exactly 0 or 1, as in [`evaluate`].
    fn value(&self, x: f64, y: f64) -> (f64, [f64; 4]) {
        let mut u = 1.0;
        let mut d = [0.0; 4];
        for (di, &(c, s, off)) in d.iter_mut().zip(&self.lines) {
            *di = c * x + s * y - off;
            let z = *di * self.inv_sigma;
            if z > Z_CUTOFF {
                u = 0.0;
            } else if z >= -Z_CUTOFF {
                u *= 1.0 - gauss_and_cdf(z).1;
            }
        }
        (self.outer + (self.inner - self.outer) * u, d)
    }
}

/// The centroid of the ring's pixel centres and the pixels relative to it.
///
/// The ring is the convex region `{all dᵢ ≤ outer}` minus the convex region
/// `{all dᵢ < −inner}`; on every row each is an interval of x, found from the four half-planes,
/// so only ring pixels are visited.
fn collect_ring(
    image: &GrayImage,
    lines: &[Line; 4],
    corners: &[Point2<f64>; 4],
    ring: Ring,
) -> (Point2<f64>, Pixels) {
    let (w, h) = image.dimensions();
    let mut px = Pixels::default();
    let (y0, y1) = corners
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), c| (a.min(c.y), b.max(c.y)));
    let ya = (y0 - ring.outer).ceil().max(0.0);
    let yb = (y1 + ring.outer).floor().min(f64::from(h) - 1.0);
    let x_max = f64::from(w) - 1.0;
    if !(ya <= yb && x_max >= 0.0) {
        return (Point2::origin(), px);
    }
    let raw = image.as_raw();
    let stride = w as usize;
    let (ya, yb) = (ya as u32, yb as u32);
    for y in ya..=yb {
        let yf = f64::from(y);
        let Some((oa, ob)) = row_interval(lines, yf, ring.outer) else {
            continue;
        };
        let xa = oa.ceil().max(0.0);
        let xb = ob.floor().min(x_max);
        if xa > xb {
            continue;
        }
        // Pixels strictly inside the inner polygon are skipped (open interval).
        let hole = row_interval(lines, yf, -ring.inner);
        for x in xa as u32..=xb as u32 {
            let xf = f64::from(x);
            if let Some((ia, ib)) = hole
                && xf > ia
                && xf < ib
            {
                continue;
            }
            if corners
                .iter()
                .zip(&ring.corner_exclusion_sq)
                .any(|(c, &r2)| (c.x - xf).powi(2) + (c.y - yf).powi(2) < r2)
            {
                continue;
            }
            px.x.push(xf);
            px.y.push(yf);
            px.v.push(f64::from(raw[y as usize * stride + x as usize]));
        }
    }
    let n = px.v.len().max(1) as f64;
    let p0 = Point2::new(px.x.iter().sum::<f64>() / n, px.y.iter().sum::<f64>() / n);
    px.x.iter_mut().for_each(|x| *x -= p0.x);
    px.y.iter_mut().for_each(|y| *y -= p0.y);
    (p0, px)
}

/// The x interval of row `y` where every line's signed distance is at most `t`, or `None`.
fn row_interval(lines: &[Line; 4], y: f64, t: f64) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for l in lines {
        // n.x · x + n.y · y − offset ≤ t
        let rhs = t + l.offset - l.normal.y * y;
        if l.normal.x > 1e-12 {
            hi = hi.min(rhs / l.normal.x);
        } else if l.normal.x < -1e-12 {
            lo = lo.max(rhs / l.normal.x);
        } else if rhs < 0.0 {
            return None;
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// The sum of squared residuals at one parameter vector and the Gauss–Newton normal equations.
struct Evaluation {
    cost: f64,
    jtj: Mat,
    jtr: Vector,
}

/// Cost and normal equations over the ring, in one pass. Each pixel's Jacobian row is sparse
/// (only the edges within [`Z_CUTOFF`] σ of it have non-zero derivatives): pixels near no edge
/// only inform the two levels and are summed as such; for the others only the non-zero entries
/// are accumulated.
fn evaluate(px: &Pixels, th: &Vector) -> Evaluation {
    let Model {
        lines,
        inv_sigma,
        inner: a,
        outer: b,
    } = Model::new(th);
    // pdf(z) = g / √(2π); dI/dd_i = −k0 · g_i · Π_{j≠i} q_j.
    let k0 = (a - b) * inv_sigma / (2.0 * std::f64::consts::PI).sqrt();
    // Upper triangle of JᵀJ, row-major over the full P × P.
    let mut m = [0.0_f64; P * P];
    let mut r = [0.0_f64; P];
    let mut cost = 0.0;
    // Pixels near exactly one edge: per edge, the upper triangle (15) of the 5 × 5 block of
    // (φᵢ, cᵢ, σ, A, B) and its 5 entries of Jᵀr.
    let mut single = [([0.0_f64; 15], [0.0_f64; 5]); 4];
    // Level-only pixels: counts and residual sums inside (u = 1) and outside (u = 0).
    let (mut n_in, mut n_out, mut r_in, mut r_out) = (0.0, 0.0, 0.0, 0.0);
    for ((&x, &y), &v) in px.x.iter().zip(&px.y).zip(&px.v) {
        let mut q = [1.0_f64; 4];
        let mut g = [0.0_f64; 4];
        let mut z = [0.0_f64; 4];
        let mut active = [false; 4];
        let mut n_active = 0;
        let mut last_active = 0;
        let mut outside = false;
        for (i, &(c, s, off)) in lines.iter().enumerate() {
            let zi = (c * x + s * y - off) * inv_sigma;
            if zi > Z_CUTOFF {
                outside = true;
            } else if zi >= -Z_CUTOFF {
                let (gi, cdf) = gauss_and_cdf(zi);
                q[i] = 1.0 - cdf;
                g[i] = gi;
                z[i] = zi;
                active[i] = true;
                n_active += 1;
                last_active = i;
            }
        }
        if outside || n_active == 0 {
            // Far outside one edge (u = 0) or deep inside all of them (u = 1).
            if outside {
                let res = v - b;
                cost += res * res;
                n_out += 1.0;
                r_out += res;
            } else {
                let res = v - a;
                cost += res * res;
                n_in += 1.0;
                r_in += res;
            }
            continue;
        }
        let u = q[0] * q[1] * q[2] * q[3];
        let res = v - (b + (a - b) * u);
        cost += res * res;
        if n_active == 1 {
            // The common case away from the corners: one edge, a dense 5-entry row
            // (φᵢ, cᵢ, σ, A, B) accumulated into that edge's own block.
            let i = last_active;
            let (c, s, _) = lines[i];
            let di = -k0 * g[i];
            let row = [di * (c * y - s * x), -di, -di * z[i], u, 1.0 - u];
            let blk = &mut single[i];
            let mut k = 0;
            for (rr, &vr) in row.iter().enumerate() {
                blk.1[rr] += vr * res;
                for &vc in &row[rr..] {
                    blk.0[k] += vr * vc;
                    k += 1;
                }
            }
            continue;
        }
        let mut idx = [0usize; P];
        let mut val = [0.0_f64; P];
        let mut n = 0;
        let mut dsigma = 0.0;
        for i in 0..4 {
            if !active[i] {
                continue;
            }
            let others = q[(i + 1) % 4] * q[(i + 2) % 4] * q[(i + 3) % 4];
            let di = -k0 * g[i] * others;
            let (c, s, _) = lines[i];
            idx[n] = 2 * i;
            val[n] = di * (c * y - s * x);
            idx[n + 1] = 2 * i + 1;
            val[n + 1] = -di;
            n += 2;
            dsigma -= di * z[i];
        }
        idx[n] = SIGMA;
        val[n] = dsigma;
        idx[n + 1] = INNER;
        val[n + 1] = u;
        idx[n + 2] = OUTER;
        val[n + 2] = 1.0 - u;
        n += 3;
        for row in 0..n {
            let (ir, vr) = (idx[row], val[row]);
            r[ir] += vr * res;
            let base = ir * P;
            for col in row..n {
                m[base + idx[col]] += vr * val[col];
            }
        }
    }
    for (i, (blk, rb)) in single.iter().enumerate() {
        let params = [2 * i, 2 * i + 1, SIGMA, INNER, OUTER];
        let mut k = 0;
        for (rr, &pr) in params.iter().enumerate() {
            r[pr] += rb[rr];
            for &pc in &params[rr..] {
                m[pr * P + pc] += blk[k];
                k += 1;
            }
        }
    }
    m[INNER * P + INNER] += n_in;
    m[OUTER * P + OUTER] += n_out;
    r[INNER] += r_in;
    r[OUTER] += r_out;
    // Indices increase within a row, so only the upper triangle was filled.
    let jtj = Mat::from_fn(|row, col| {
        if row <= col {
            m[row * P + col]
        } else {
            m[col * P + row]
        }
    });
    Evaluation {
        cost,
        jtj,
        jtr: Vector::from(r),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdf_is_accurate_and_symmetric() {
        let cdf = |z: f64| gauss_and_cdf(z).1;
        assert!((cdf(0.0) - 0.5).abs() < 1e-9);
        assert!((cdf(1.0) - 0.841_344_746).abs() < 2e-7);
        assert!((cdf(-2.0) - 0.022_750_132).abs() < 2e-7);
        for z in [0.3, 1.7, 3.2] {
            assert!((cdf(z) + cdf(-z) - 1.0).abs() < 1e-12);
        }
        assert!((gauss_and_cdf(1.5).0 - (-1.125_f64).exp()).abs() < 1e-15);
    }

    /// The analytic Jacobian agrees with central differences of the cost's gradient:
    /// `Jᵀr = −½ ∂cost/∂θ`.
    #[test]
    fn gradient_matches_finite_differences() {
        let mut px = Pixels::default();
        for k in 0..400 {
            let x = f64::from(k % 20) - 9.5;
            let y = f64::from(k / 20) - 9.5;
            px.x.push(x);
            px.y.push(y);
            px.v.push(100.0 + 3.0 * x - 2.0 * y + f64::from(k % 7));
        }
        let mut th = Vector::zeros();
        for i in 0..4 {
            let phi = 0.1 + std::f64::consts::FRAC_PI_2 * i as f64;
            th[2 * i] = phi;
            th[2 * i + 1] = 6.0 + 0.3 * i as f64;
        }
        th[SIGMA] = 1.3;
        th[INNER] = 180.0;
        th[OUTER] = 40.0;
        let e = evaluate(&px, &th);
        for k in 0..P {
            let h = 1e-6 * th[k].abs().max(1.0);
            let mut tp = th;
            let mut tm = th;
            tp[k] += h;
            tm[k] -= h;
            let num = -0.25 * (evaluate(&px, &tp).cost - evaluate(&px, &tm).cost) / h;
            let tol = 1e-4 * num.abs().max(1.0);
            assert!(
                (e.jtr[k] - num).abs() < tol,
                "param {k}: {} vs {num}",
                e.jtr[k]
            );
        }
    }
}
