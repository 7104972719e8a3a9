//! The blurred pattern's bright share of one pixel and its derivatives (module docs of
//! [`super`]).

use microfid_subpix::{Wedge, bivariate_cdf, normal_pdf_and_cdf};

use super::{GVec, NG, Pattern, SIGMA, Z_CUTOFF};

/// Lines of the extended grid per family: `u = k` (or `v = k`) for `k ∈ −2..=8`.
const LINES: usize = 11;

/// One image line `l·p̃ = 0` in normalised coordinates, with `1 / ‖(l₁, l₂)‖`.
#[derive(Debug, Clone, Copy, Default)]
struct Line {
    l: [f64; 3],
    inv_q: f64,
}

/// The grid lines of one geometry, and what turns their distances into shares.
#[derive(Debug, Clone)]
pub(super) struct Lines {
    /// `u = k` at index `k + 2`.
    u: [Line; LINES],
    /// `v = k` at index `k + 2`.
    v: [Line; LINES],
    /// Pixels per normalised unit.
    scale: f64,
    /// Blur σ, pixels.
    sigma: f64,
    /// Per pair of lines (`u` index, `v` index): the correlation of their wedge and its
    /// quadrature nodes ([`Wedge`]).
    wedges: Vec<Wedge>,
}

impl Lines {
    /// The lines of the parameters `theta` (frame scale `scale`, pixels per normalised unit);
    /// `None` when a line degenerates or the blur is not positive.
    pub(super) fn new(theta: &GVec, scale: f64) -> Option<Self> {
        let sigma = theta[SIGMA];
        if !(sigma.is_finite() && sigma > 0.0) {
            return None;
        }
        let g1 = [theta[0], theta[1], theta[2]];
        let g2 = [theta[3], theta[4], theta[5]];
        let g3 = [theta[6], theta[7], 1.0];
        let line = |g: &[f64; 3], k: f64| -> Option<Line> {
            let l = [g[0] - k * g3[0], g[1] - k * g3[1], g[2] - k * g3[2]];
            let q = l[0].hypot(l[1]);
            (q.is_finite() && q > 1e-12).then_some(Line { l, inv_q: 1.0 / q })
        };
        let mut u = [Line::default(); LINES];
        let mut v = [Line::default(); LINES];
        for (idx, (lu, lv)) in u.iter_mut().zip(v.iter_mut()).enumerate() {
            let k = idx as f64 - 2.0;
            *lu = line(&g1, k)?;
            *lv = line(&g2, k)?;
        }
        let mut wedges = Vec::with_capacity(LINES * LINES);
        for lu in &u {
            for lv in &v {
                let rho = (lu.l[0] * lv.l[0] + lu.l[1] * lv.l[1]) * lu.inv_q * lv.inv_q;
                wedges.push(Wedge::new(rho));
            }
        }
        Some(Self {
            u,
            v,
            scale,
            sigma,
            wedges,
        })
    }

    /// Signed distance (pixels) of the normalised point `(x, y)` from the line `u = k`
    /// (`v = k` when `along_v`), positive where `u > k`, for `k ∈ −2..=8` (`None` outside).
    pub(super) fn distance(&self, along_v: bool, k: i32, x: f64, y: f64) -> Option<f64> {
        let lines = if along_v { &self.v } else { &self.u };
        let ln = lines.get(usize::try_from(k + 2).ok()?)?;
        Some(self.scale * (ln.l[0] * x + ln.l[1] * y + ln.l[2]) * ln.inv_q)
    }
}

/// One family's four lines around a pixel: CDFs, and what their derivatives need.
#[derive(Debug, Clone, Copy, Default)]
struct Family {
    cdf: [f64; 4],
    pdf: [f64; 4],
    /// Distances in blur σ.
    z: [f64; 4],
    /// `l·p̃` (normalised units times `‖(l₁, l₂)‖`).
    n: [f64; 4],
    /// Index of each line in its family's array.
    idx: [usize; 4],
}

impl Family {
    /// Lines `first..first + 4` of `lines` at the normalised point `(x, y)`.
    fn at(lines: &[Line; LINES], first: i32, x: f64, y: f64, scale: f64, sigma: f64) -> Self {
        let mut f = Self::default();
        for a in 0..4 {
            let idx = (first + a as i32 + 2).clamp(0, LINES as i32 - 1) as usize;
            let ln = &lines[idx];
            let n = ln.l[0] * x + ln.l[1] * y + ln.l[2];
            let z = scale * n * ln.inv_q / sigma;
            f.idx[a] = idx;
            f.n[a] = n;
            f.z[a] = z;
            if z > Z_CUTOFF {
                f.cdf[a] = 1.0;
            } else if z >= -Z_CUTOFF {
                let (pdf, cdf) = normal_pdf_and_cdf(z);
                f.cdf[a] = cdf;
                f.pdf[a] = pdf;
            }
        }
        f
    }
}

/// What the share's derivatives collect per line before the chain rule to `θ`: `∂S/∂d`
/// (per pixel of distance) and `∂S/∂(l₁, l₂)` through the correlations of the junctions.
#[derive(Debug, Clone, Copy, Default)]
struct LineGrad {
    dd: [f64; 4],
    dl: [[f64; 2]; 4],
}

/// The bright share `S` of the pixel at the normalised point `(x, y)` whose cell (at the
/// starting geometry) is `(i0, j0)`, and (when `grad`) `∂S/∂θ` (zero otherwise).
///
/// By inclusion–exclusion over the lines around the pixel, `S = Σ D(k, m) · Q(k, m)` where
/// `Q(k, m)` is the blurred indicator of the wedge `u > k, v > m` and `D` the mixed second
/// difference of the cell colours (non-zero only where edges of both directions meet, and at
/// the window's rim). Under an isotropic Gaussian blur `Q` is the bivariate normal CDF
/// `Φ₂(d_k/σ, e_m/σ; ρ)` with `ρ` the cosine between the two lines' normals: exact for any
/// angle between the edges (the product `Φ·Φ` is the right-angled case).
pub(super) fn share(
    lines: &Lines,
    pattern: &Pattern,
    (x, y): (f64, f64),
    (i0, j0): (i32, i32),
    grad: bool,
) -> (f64, GVec) {
    let (scale, sigma) = (lines.scale, lines.sigma);
    let fu = Family::at(&lines.u, i0 - 1, x, y, scale, sigma);
    let fv = Family::at(&lines.v, j0 - 1, x, y, scale, sigma);
    // The 3 × 3 window's colours, zero around it.
    let val = |a: usize, b: usize| -> f64 {
        if (1..=3).contains(&a) && (1..=3).contains(&b) {
            pattern.at(i0 - 2 + a as i32, j0 - 2 + b as i32)
        } else {
            0.0
        }
    };
    let (mut s, mut dsigma) = (0.0, 0.0);
    let (mut gu, mut gv) = (LineGrad::default(), LineGrad::default());
    for a in 0..4 {
        for b in 0..4 {
            let dmix = val(a + 1, b + 1) - val(a, b + 1) - val(a + 1, b) + val(a, b);
            if dmix == 0.0 {
                continue;
            }
            let (zh, zk) = (fu.z[a], fv.z[b]);
            let (q, dh, dk, drho, rho) = if zh > Z_CUTOFF {
                (fv.cdf[b], 0.0, fv.pdf[b], 0.0, 0.0)
            } else if zk > Z_CUTOFF {
                (fu.cdf[a], fu.pdf[a], 0.0, 0.0, 0.0)
            } else if zh < -Z_CUTOFF || zk < -Z_CUTOFF {
                continue;
            } else {
                let wedge = &lines.wedges[fu.idx[a] * LINES + fv.idx[b]];
                let (q, dh, dk, drho) = bivariate_cdf(zh, zk, wedge);
                (q, dh, dk, drho, wedge.rho)
            };
            s += dmix * q;
            if grad {
                gu.dd[a] += dmix * dh / sigma;
                gv.dd[b] += dmix * dk / sigma;
                dsigma -= dmix * (dh * zh + dk * zk) / sigma;
                if drho != 0.0 {
                    let (lu, lv) = (&lines.u[fu.idx[a]], &lines.v[fv.idx[b]]);
                    let nu = [lu.l[0] * lu.inv_q, lu.l[1] * lu.inv_q];
                    let nv = [lv.l[0] * lv.inv_q, lv.l[1] * lv.inv_q];
                    for c in 0..2 {
                        gu.dl[a][c] += dmix * drho * (nv[c] - rho * nu[c]) * lu.inv_q;
                        gv.dl[b][c] += dmix * drho * (nu[c] - rho * nv[c]) * lv.inv_q;
                    }
                }
            }
        }
    }
    let mut g = GVec::zeros();
    if grad {
        family_gradient(&fu, &gu, &lines.u, (x, y), scale, 0, &mut g);
        family_gradient(&fv, &gv, &lines.v, (x, y), scale, 3, &mut g);
        g[SIGMA] = dsigma;
    }
    (s.clamp(0.0, 1.0), g)
}

/// Adds one family's part of `∂S/∂θ` to `g` (the chain rule through `l = g_row − k·g₃`,
/// `g₃₃` fixed at 1): `row` is the first parameter of the family's row of `G` (0 for `g₁`,
/// 3 for `g₂`).
fn family_gradient(
    f: &Family,
    lg: &LineGrad,
    lines: &[Line; LINES],
    (x, y): (f64, f64),
    scale: f64,
    row: usize,
    g: &mut GVec,
) {
    for a in 0..4 {
        if lg.dd[a] == 0.0 && lg.dl[a] == [0.0, 0.0] {
            continue;
        }
        let ln = &lines[f.idx[a]];
        let k = f.idx[a] as f64 - 2.0;
        // ∂d/∂l = s/q · (x − n l₁/q², y − n l₂/q², 1).
        let w = lg.dd[a] * scale * ln.inv_q;
        let nq2 = f.n[a] * ln.inv_q * ln.inv_q;
        let dl = [
            w * (x - nq2 * ln.l[0]) + lg.dl[a][0],
            w * (y - nq2 * ln.l[1]) + lg.dl[a][1],
            w,
        ];
        g[row] += dl[0];
        g[row + 1] += dl[1];
        g[row + 2] += dl[2];
        g[6] -= k * dl[0];
        g[7] -= k * dl[1];
    }
    debug_assert_eq!(g.len(), NG);
}
