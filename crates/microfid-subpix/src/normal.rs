//! The normal CDF and the bivariate normal CDF: the blurred images of a straight step edge and
//! of a wedge (two edges meeting at any angle) under an isotropic Gaussian PSF.
//!
//! A pixel at `z` blur sigmas inside a step edge sees `Φ(z)` of the bright side. Where two
//! edges with unit normals `n₁`, `n₂` meet, the blurred indicator of the wedge
//! `{n₁·p < c₁, n₂·p < c₂}` at `z₁`, `z₂` sigmas inside each is `Φ₂(z₁, z₂; ρ)` with
//! `ρ = n₁·n₂`: the product `Φ(z₁)Φ(z₂)` is its right-angled case (`ρ = 0`). Tilted markers'
//! corners are far from right angles (`|ρ|` up to about 0.7 at 60°), where the product is off
//! by up to 0.05 px in the fitted corner.

/// The standard normal CDF `Φ(z)` (absolute error < 1.5e-7, exactly `Φ(−z) = 1 − Φ(z)`): the
/// blurred image of a straight step edge under a Gaussian PSF, at `z` blur sigmas from it.
#[must_use]
#[inline]
pub fn normal_cdf(z: f64) -> f64 {
    gauss_and_cdf(z).1
}

/// The standard normal density `φ(z)` and CDF `Φ(z)` (as [`normal_cdf`]) from one
/// exponential: what a fit needs for a step edge's blurred value and its derivative
/// (`dΦ(z)/dz = φ(z)`).
#[must_use]
#[inline]
pub fn normal_pdf_and_cdf(z: f64) -> (f64, f64) {
    let (g, cdf) = gauss_and_cdf(z);
    (INV_SQRT_TAU * g, cdf)
}

/// `φ` and `Φ` at the evenly spaced points `z_k = (k − t) / σ`, `k = 0..N`, for one `σ`: the
/// blurred responses of the `N` boundaries of a row of cells of unit width, at `t` cells from
/// the first, under a Gaussian blur of `σ` cells.
///
/// [`NormalGrid::eval`] costs two exponentials instead of `N`: `exp(−z_k²/2)` follows from
/// its value at the boundary nearest to `t` by the recurrence `g_{k±1} = g_k · r_k`,
/// `r_{k±1} = r_k · e^{−1/σ²}` (the ratio of neighbouring Gaussians changes by a constant
/// factor), run outwards so that every factor is at most 1 and nothing overflows. Each step
/// adds about one rounding error, far below the CDF's own 1.5e-7.
///
/// ```
/// use microfid_subpix::{NormalGrid, normal_pdf_and_cdf};
/// let grid = NormalGrid::new(0.6).unwrap();
/// for t in [-1.0, 0.0, 2.3, 2.5, 6.2, 7.0] {
///     let (pdf, cdf) = grid.eval::<7>(t);
///     for k in 0..7 {
///         let (p, c) = normal_pdf_and_cdf((k as f64 - t) / 0.6);
///         assert!((pdf[k] - p).abs() < 1e-12 && (cdf[k] - c).abs() < 1e-12);
///     }
/// }
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalGrid {
    inv_sigma: f64,
    inv_var: f64,
    /// `e^{−1/σ²}`, the factor between neighbouring ratios.
    step: f64,
    /// `e^{1/σ²}` where finite (else infinite): turns an upward ratio into the downward one.
    inv_step: f64,
}

impl NormalGrid {
    /// The grid for a blur of `sigma` cells; `None` unless `sigma` is positive and finite.
    #[must_use]
    pub fn new(sigma: f64) -> Option<Self> {
        if !(sigma.is_finite() && sigma > 0.0) {
            return None;
        }
        let inv_var = 1.0 / (sigma * sigma);
        Some(Self {
            inv_sigma: 1.0 / sigma,
            inv_var,
            step: (-inv_var).exp(),
            inv_step: inv_var.exp(),
        })
    }

    /// `(φ(z_k), Φ(z_k))` for `k = 0..N` at the position `t` (cells; finite).
    #[must_use]
    #[inline(always)]
    pub fn eval<const N: usize>(&self, t: f64) -> ([f64; N], [f64; N]) {
        let mut g = [0.0; N];
        let mut pdf = [0.0; N];
        let mut cdf = [0.0; N];
        if N == 0 {
            return (pdf, cdf);
        }
        // The boundary nearest to t (clamped into the grid) has the largest Gaussian
        // (`floor(t + 0.5)` by truncation: `f64::round` is a libm call on baseline x86-64).
        let near = crate::interp::floor(t + 0.5).clamp(0.0, (N - 1) as f64);
        let k0 = near as usize;
        let d = near - t;
        g[k0] = (-0.5 * d * d * self.inv_var).exp();
        // Upwards: g(d + 1) / g(d) = exp(−(d + ½)/σ²), the ratio shrinking by e^{−1/σ²} a step;
        // downwards: g(d − 1) / g(d) = exp((d − ½)/σ²) = e^{−1/σ²} / (upward ratio).
        let up = (-(d + 0.5) * self.inv_var).exp();
        let mut ratio = up;
        for k in k0 + 1..N {
            g[k] = g[k - 1] * ratio;
            ratio *= self.step;
        }
        let mut ratio = if up > 1e-300 && self.inv_step.is_finite() {
            1.0 / (up * self.inv_step)
        } else {
            ((d - 0.5) * self.inv_var).exp()
        };
        for k in (0..k0).rev() {
            g[k] = g[k + 1] * ratio;
            ratio *= self.step;
        }
        for k in 0..N {
            let z = (k as f64 - t) * self.inv_sigma;
            pdf[k] = INV_SQRT_TAU * g[k];
            cdf[k] = cdf_from_gauss(z, g[k]);
        }
        (pdf, cdf)
    }
}

/// `1/√(2π)`: turns [`gauss_and_cdf`]'s `exp(−z²/2)` into the density `φ(z)`.
pub(crate) const INV_SQRT_TAU: f64 = 0.398_942_280_401_432_7;

/// `exp(-z²/2)` and the standard normal CDF `Φ(z)` from one exponential: Abramowitz–Stegun
/// 7.1.26 for erf (absolute error < 1.5e-7, odd-symmetric, so it does not shift a fitted edge)
/// needs `exp(-x²)` with `x = |z|/√2`, which is the Gaussian's own factor.
#[inline(always)]
pub(crate) fn gauss_and_cdf(z: f64) -> (f64, f64) {
    let g = (-0.5 * z * z).exp();
    (g, cdf_from_gauss(z, g))
}

/// `Φ(z)` by Abramowitz–Stegun 7.1.26 given `g = exp(−z²/2)` (see [`gauss_and_cdf`]).
#[inline(always)]
fn cdf_from_gauss(z: f64, g: f64) -> f64 {
    let x = z.abs() * std::f64::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * g;
    if z >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

/// One correlation `ρ` of [`bivariate_cdf`], with its quadrature prepared: per Gauss–Legendre
/// node `sin t` and `1 / (2 cos² t)`, and the weights times `asin ρ / 4π`. Build it once per
/// pair of edges and evaluate many pixels with it.
#[derive(Debug, Clone, Copy, Default)]
pub struct Wedge {
    /// The correlation `ρ = n₁·n₂` of the two edges' unit normals, clamped to ±[`MAX_RHO`].
    pub rho: f64,
    sin: [f64; 2 * GL_NODES.len()],
    half_sec2: [f64; 2 * GL_NODES.len()],
    weight: [f64; 2 * GL_NODES.len()],
}

impl Wedge {
    /// The wedge of correlation `rho` (clamped to ±[`MAX_RHO`]).
    pub fn new(rho: f64) -> Self {
        let rho = rho.clamp(-MAX_RHO, MAX_RHO);
        let half = 0.5 * rho.asin();
        let mut w = Self {
            rho,
            ..Self::default()
        };
        for (i, (&x, &g)) in GL_NODES.iter().zip(&GL_WEIGHTS).enumerate() {
            for (j, t) in [half * (1.0 + x), half * (1.0 - x)].into_iter().enumerate() {
                let (sn, cs) = t.sin_cos();
                w.sin[2 * i + j] = sn;
                w.half_sec2[2 * i + j] = 0.5 / (cs * cs);
                w.weight[2 * i + j] = g * half / std::f64::consts::TAU;
            }
        }
        w
    }
}

/// Largest `|ρ|` of [`bivariate_cdf`] (edges meeting at 18° or less are clamped to it).
pub const MAX_RHO: f64 = 0.95;

/// Gauss–Legendre nodes (positive half) and weights of order 6 on [−1, 1]: for the
/// correlations of tilted markers' edges (|ρ| ≲ 0.7) the value is within 1e-6 of the exact
/// one, far below the noise (on a contrast of 140 grey levels).
const GL_NODES: [f64; 3] = [
    0.238_619_186_083_196_9,
    0.661_209_386_466_264_5,
    0.932_469_514_203_152,
];
const GL_WEIGHTS: [f64; 3] = [
    0.467_913_934_572_691,
    0.360_761_573_048_138_6,
    0.171_324_492_379_170_4,
];

/// The standard bivariate normal CDF `Φ₂(h, k; ρ) = P(X < h, Y < k)` of the correlation of
/// `wedge` and its partial derivatives with respect to `h`, `k` and `ρ`. The value is
/// `Φ(h)Φ(k) + (1/2π) ∫₀^{asin ρ} exp(−(h² + k² − 2hk sin t) / (2 cos² t)) dt`
/// (Drezner–Wesolowsky), by Gauss–Legendre quadrature; the derivatives are the closed forms
/// `∂/∂h = φ(h) Φ((k − ρh)/√(1 − ρ²))` and `∂/∂ρ = φ₂(h, k; ρ)`.
pub fn bivariate_cdf(h: f64, k: f64, wedge: &Wedge) -> (f64, f64, f64, f64) {
    let rho = wedge.rho;
    let (ph, ch) = normal_pdf_and_cdf(h);
    let (pk, ck) = normal_pdf_and_cdf(k);
    let mut value = ch * ck;
    if rho.abs() < 1e-9 {
        return (value, ph * ck, pk * ch, ph * pk);
    }
    let (hh, hk) = (h * h + k * k, h * k);
    for i in 0..wedge.sin.len() {
        value += wedge.weight[i] * (-(hh - 2.0 * hk * wedge.sin[i]) * wedge.half_sec2[i]).exp();
    }
    let r = (1.0 - rho * rho).sqrt();
    let dh = ph * normal_cdf((k - rho * h) / r);
    let dk = pk * normal_cdf((h - rho * k) / r);
    let drho =
        (-(h * h - 2.0 * rho * h * k + k * k) / (2.0 * r * r)).exp() / (std::f64::consts::TAU * r);
    (value.clamp(0.0, 1.0), dh, dk, drho)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_matches_the_pointwise_functions_for_any_blur() {
        for sigma in [0.02, 0.1, 0.35, 0.6, 1.7, 3.0, 50.0] {
            let grid = NormalGrid::new(sigma).expect("a positive sigma");
            for i in -30..=100 {
                let t = f64::from(i) * 0.1 + 0.013;
                let (pdf, cdf) = grid.eval::<7>(t);
                for k in 0..7 {
                    let (p, c) = normal_pdf_and_cdf((k as f64 - t) / sigma);
                    assert!(
                        (pdf[k] - p).abs() < 1e-12,
                        "σ {sigma} t {t} k {k}: {} {p}",
                        pdf[k]
                    );
                    assert!(
                        (cdf[k] - c).abs() < 1e-12,
                        "σ {sigma} t {t} k {k}: {} {c}",
                        cdf[k]
                    );
                }
            }
        }
        assert!(NormalGrid::new(0.0).is_none() && NormalGrid::new(f64::NAN).is_none());
    }

    #[test]
    fn bivariate_cdf_matches_closed_forms_and_its_derivatives() {
        for rho in [-0.7, -0.3, 0.0, 0.2, 0.6] {
            let w = Wedge::new(rho);
            // Φ₂(0, 0; ρ) = 1/4 + asin ρ / 2π; Φ₂(h, ∞) = Φ(h).
            let (q, ..) = bivariate_cdf(0.0, 0.0, &w);
            let exact = 0.25 + f64::asin(rho) / std::f64::consts::TAU;
            assert!((q - exact).abs() < 1e-6, "rho {rho}: {q} vs {exact}");
            let (q, ..) = bivariate_cdf(0.8, 9.0, &w);
            assert!((q - normal_cdf(0.8)).abs() < 1e-6);
            for (h, k) in [(0.3, -0.5), (-1.2, 0.7), (1.5, 1.1)] {
                let (_, dh, dk, drho) = bivariate_cdf(h, k, &w);
                let e = 1e-5;
                let f = |h: f64, k: f64, w: &Wedge| bivariate_cdf(h, k, w).0;
                let nh = (f(h + e, k, &w) - f(h - e, k, &w)) / (2.0 * e);
                let nk = (f(h, k + e, &w) - f(h, k - e, &w)) / (2.0 * e);
                let nr =
                    (f(h, k, &Wedge::new(rho + e)) - f(h, k, &Wedge::new(rho - e))) / (2.0 * e);
                assert!((dh - nh).abs() < 1e-5, "dh {dh} vs {nh}");
                assert!((dk - nk).abs() < 1e-5, "dk {dk} vs {nk}");
                assert!((drho - nr).abs() < 1e-5, "drho {drho} vs {nr}");
            }
        }
    }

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
}
