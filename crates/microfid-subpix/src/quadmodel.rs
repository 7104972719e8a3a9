//! Joint least-squares fit of a blurred quadrilateral to the raw pixels around its boundary.
//!
//! Model of the intensity of the pixel centred at `p`:
//! `I(p) = B(p) + (A(p) − B(p)) · Π₀³ Φ(−dᵢ(p) / σ)`, where `dᵢ(p) = nᵢ(φᵢ) · (p − p₀) − cᵢ` is the
//! signed distance from edge line `i` (positive outwards; `p₀` is the centroid of the fitted
//! pixels), `Φ` the standard normal CDF and `σ` the effective blur (optics plus pixel
//! integration). `A(p)` and `B(p)` are the inner and outer grey levels. Near a corner whose
//! angle is not a right one (a tilted marker's), where only its two edges `i`, `i + 1` are
//! within reach, the product of their two factors is replaced by the exact blurred wedge, the
//! bivariate normal CDF `Φ₂(−dᵢ/σ, −dᵢ₊₁/σ; nᵢ·nᵢ₊₁)` ([`crate::normal`]).
//!
//! # Levels that vary along the edges
//!
//! Bright-field microscopes light unevenly (gradients, vignetting) and silicon and gold are
//! textured, so the levels drift along every edge. With one level pair for the whole ring such
//! a drift tilts and shifts the fitted lines (0.06 px RMS at 65 px under
//! `Microscope::bright_field`, against 0.016 px on a flat image; `docs/accuracy.md`). So each
//! edge is also cut into segments of about [`Ring::segment_px`] along it, each with its own
//! level pair, each level linear along the segment (`A = a₀ + a₁ t`, `B = b₀ + b₁ t`, `t` from
//! −1 to 1 over the segment; constant levels would leave a sawtooth whose slope pulls every
//! edge's angle the same way under a gradient); a pixel belongs to the segment of its nearest edge (the largest of the four
//! distances from the starting lines, so the assignment does not move during the fit).
//!
//! Local levels are nuisance parameters that cost precision where the levels do not vary (on
//! a flat image the corner RMS rises by about a quarter), so the fit **selects** the model:
//! it fits one level pair for the whole ring first, then the segmented levels from there,
//! and keeps the segmented fit only when its residual falls by more than the extra
//! parameters explain (a χ² test at [`SEGMENTED_SIGMAS`] standard deviations above the
//! expected drop).
//!
//! The geometry `(φ₀, c₀, …, φ₃, c₃, σ)` is shared by all segments; the levels enter linearly
//! and each touches one segment only, so the Gauss–Newton normal equations have a block-arrow
//! shape and the levels are eliminated segment by segment (Schur complement): a step costs
//! time linear in the number of segments. Levenberg–Marquardt damps the geometry only.
//!
//! Why one joint fit rather than one fit per edge: a per-edge model must skip a margin at each
//! corner, where the neighbouring edge's blur enters its band. The model is the exact blurred
//! image of the quad's corners under a Gaussian PSF at any angle, so the joint model can use
//! the edges over their full length, tips included. The corners are the ends of the fitted
//! segments, where a line fitted to 3/4 of an edge is least certain: using the whole edge
//! lowers the corner error by about a third at the same noise. Under Gaussian noise this is the
//! maximum-likelihood quad.

use image::GrayImage;
use microfid_lm::{self as lm, Damping, LmOptions, NormalEquations, StepSize};
use nalgebra::{Point2, SMatrix, SVector, Vector2};

use crate::line::Line;
use crate::normal::{INV_SQRT_TAU, Wedge, bivariate_cdf, gauss_and_cdf};

/// Number of geometry parameters: `(φ, c)` per edge, then `σ`.
const G: usize = 9;
type Mat = SMatrix<f64, G, G>;
type Vector = SVector<f64, G>;
const SIGMA: usize = 8;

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
/// Most level segments of one ring: very large quads get longer segments, so one fit's
/// cost stays bounded.
const MAX_SEGMENTS: usize = 256;
/// The segmented fit is kept when the residual sum of squares falls by more than
/// `k + SEGMENTED_SIGMAS · √(2k)` noise variances, `k` the number of extra level parameters:
/// the χ² expectation plus this many of its standard deviations.
pub(crate) const SEGMENTED_SIGMAS: f64 = 3.0;
/// Ridge added to every level block, relative to its largest diagonal entry, so that a
/// segment whose pixels do not determine one of its levels (all on one side of the edge, say)
/// leaves that level where it is instead of making the block singular.
const LEVEL_RIDGE: f64 = 1e-9;
/// Level coefficients of one block: inner `a₀, a₁`, outer `b₀, b₁`.
const NL: usize = 4;
/// Entries of the upper triangle of an `NL × NL` block.
const NL_TRI: usize = NL * (NL + 1) / 2;
type LevelBlock = SMatrix<f64, NL, NL>;
type Coupling = SMatrix<f64, NL, G>;

/// Result of [`fit_quad_model`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct QuadModelFit {
    /// The four fitted edge lines, normals pointing out of the quad.
    pub lines: [Line; 4],
    /// Fitted effective blur sigma (pixels).
    pub sigma: f64,
    /// RMS intensity residual of the pixels nearest each edge (grey levels).
    pub edge_rms: [f64; 4],
    /// Mean fitted step `B − A` over the segments (outer minus inner level, grey levels).
    pub step: f64,
    /// Number of level segments of the kept model (1: one level pair for the whole ring).
    pub segments: usize,
}

/// Where to fit: the ring of pixels within `outer` pixels outside every edge line and not
/// farther than `inner[i]` inside every edge `i` (pixels), and how finely the levels may vary.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ring {
    /// How far inside the quad the ring reaches, per edge.
    pub inner: [f64; 4],
    /// How far outside the quad the ring reaches.
    pub outer: f64,
    /// Length of the level segments along each edge (pixels; an edge has
    /// `max(1, round(length / segment_px))` of them). Infinite: one level pair for the whole
    /// ring, no model selection.
    pub segment_px: f64,
    /// `(edge, from, to)`: the pixels nearest to that edge whose position along it (pixels
    /// from its start corner) is within `from..=to` are left out (something of the quad's
    /// colour covers the edge there).
    pub blocked: Option<(usize, f64, f64)>,
    /// A line (edge index) that keeps its starting position.
    pub fixed_line: Option<usize>,
}

/// The ring's pixels relative to their centroid, with their values and level segments
/// (structure of arrays).
#[derive(Debug, Default)]
struct Pixels {
    x: Vec<f64>,
    y: Vec<f64>,
    v: Vec<f64>,
    /// Level segment of the pixel in the segmented model.
    seg: Vec<u32>,
    /// Position along its segment, −1 to 1.
    t: Vec<f64>,
}

/// Most ring pixels reserved up front (the arrays still grow beyond it if needed).
const RESERVE_MAX_PIXELS: f64 = 65_536.0;

impl Pixels {
    /// Empty arrays with room for `n` pixels.
    fn with_capacity(n: usize) -> Self {
        Self {
            x: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            v: Vec::with_capacity(n),
            seg: Vec::with_capacity(n),
            t: Vec::with_capacity(n),
        }
    }

    /// Every other pixel in a checkerboard pattern (`x + y` even), same centroid origin.
    fn checkerboard(&self) -> Self {
        let mut out = Self::default();
        let (Some(&x0), Some(&y0)) = (self.x.first(), self.y.first()) else {
            return out;
        };
        for k in 0..self.v.len() {
            let (x, y) = (self.x[k], self.y[k]);
            // Coordinates are integers minus the (shared) centroid: test the parity of the
            // integer offset from the first pixel, recovered by rounding its magnitude (a cast,
            // not `f64::round`, which is a libm call on baseline x86-64).
            let offset = ((x - x0) + (y - y0)).abs() + 0.5;
            if (offset as i64) % 2 == 0 {
                out.x.push(x);
                out.y.push(y);
                out.v.push(self.v[k]);
                out.seg.push(self.seg[k]);
                out.t.push(self.t[k]);
            }
        }
        out
    }
}

/// The inner and outer level coefficients `(a₀, a₁, b₀, b₁)` of every segment; with `shared`,
/// block 0's constant pair serves every pixel (one level pair for the whole ring; its slopes
/// stay 0).
#[derive(Debug, Clone)]
struct Levels {
    coef: Vec<[f64; NL]>,
    shared: bool,
}

impl Levels {
    /// One block per segment, all starting at the constant levels `inner` and `outer`.
    fn new(blocks: usize, inner: f64, outer: f64, shared: bool) -> Self {
        Self {
            coef: vec![[inner, 0.0, outer, 0.0]; blocks],
            shared,
        }
    }

    /// The position along the segment that the levels of this model see.
    #[inline(always)]
    fn t(&self, t: f64) -> f64 {
        if self.shared { 0.0 } else { t }
    }

    /// The levels `[A, B]` of a pixel of segment `seg` at position `t` along it.
    #[inline(always)]
    fn at(&self, seg: u32, t: f64) -> [f64; 2] {
        let c = &self.coef[self.block(seg)];
        let t = self.t(t);
        [c[0] + c[1] * t, c[2] + c[3] * t]
    }

    /// Index of the block a pixel of segment `seg` accumulates into.
    #[inline(always)]
    fn block(&self, seg: u32) -> usize {
        if self.shared { 0 } else { seg as usize }
    }

    /// The mean step `B − A` over the segments (at their middles).
    fn mean_step(&self) -> f64 {
        let n = self.coef.len().max(1) as f64;
        self.coef.iter().map(|c| c[2] - c[0]).sum::<f64>() / n
    }
}

/// Fits the quad model starting from `lines` (normals outwards, consecutive edges, corner `i`
/// between lines `i − 1` and `i`), blur `sigma0` and levels `inner0` / `outer0`: first with
/// one level pair for the whole ring, then (unless [`Ring::segment_px`] is infinite or the
/// edges are too short for two segments) with a level pair per segment, kept if the χ² test
/// of the module docs says the levels vary. Returns `None` when the ring has too few pixels
/// or the fit does not converge to a sane blur.
pub(crate) fn fit_quad_model(
    image: &GrayImage,
    lines: &[Line; 4],
    corners: &[Point2<f64>; 4],
    ring: Ring,
    sigma0: f64,
    inner0: f64,
    outer0: f64,
) -> Option<QuadModelFit> {
    let (p0, px, segments) = collect_ring(image, lines, corners, ring);
    if px.v.len() < MIN_PIXELS {
        return None;
    }
    let mut theta = Vector::zeros();
    for (i, l) in lines.iter().enumerate() {
        theta[2 * i] = l.normal.y.atan2(l.normal.x);
        theta[2 * i + 1] = -l.signed_distance(&p0);
    }
    theta[SIGMA] = sigma0;
    let problem = Problem {
        px: &px,
        half_length: (0..4)
            .map(|i| 0.5 * (corners[(i + 1) % 4] - corners[i]).norm())
            .fold(0.0, f64::max),
        sigma_max: ring.inner.iter().fold(ring.outer, |m, &r| m.max(r)),
        fixed_line: ring.fixed_line,
    };
    let global = Levels::new(1, inner0, outer0, true);
    // Large rings start on every other pixel (a checkerboard, so every edge keeps its
    // sampling) and switch to all pixels once the steps are small: the optimum is that of the
    // full ring, reached with about a third fewer full evaluations.
    let coarse = (px.v.len() >= COARSE_MIN_PIXELS).then(|| px.checkerboard());
    let (theta, global, cost) = problem.fit(coarse.as_ref(), theta, global)?;
    let mut best = (theta, global, 1);
    if segments > 1 {
        let c = best.1.coef[0];
        let local = Levels::new(segments, c[0], c[2], false);
        if let Some((theta_s, local, cost_s)) = problem.fit(None, theta, local) {
            // Extra parameters and the noise variance of the larger model.
            let extra = (NL * segments - 2) as f64;
            let dof = (px.v.len() as f64 - (G + NL * segments) as f64).max(1.0);
            let variance = (cost_s / dof).max(1e-12);
            let drop = (cost - cost_s) / variance;
            if drop > extra + SEGMENTED_SIGMAS * (2.0 * extra).sqrt() {
                best = (theta_s, local, segments);
            }
        }
    }
    finish(&px, &best.0, &best.1, &p0, best.2)
}

/// The pixels of one fit and the limits of its geometry.
struct Problem<'a> {
    px: &'a Pixels,
    /// Half the longest edge (pixels): turns an angle step into a movement at the edge's end.
    half_length: f64,
    /// Largest sane blur σ (pixels): the ring's reach.
    sigma_max: f64,
    /// A line (index) that keeps its starting position: its two parameters take no step.
    fixed_line: Option<usize>,
}

/// The edge model's Levenberg–Marquardt on the geometry (the levels eliminated,
/// [`Solver::reduce`]): Marquardt damping by the geometry block's own diagonal,
/// `+ λ·max(Gᵢᵢ, 1e-12)`, λ from 1e-3, at least 1e-9, trials while λ ≤ 1e10, at most
/// [`MAX_EVALUATIONS`] − 1 trials after the starting point's evaluation, a step that leaves
/// the cost unchanged accepted; it ends when a step moves no line by more than
/// [`STEP_TOLERANCE_PX`] (on the full ring; no relative-decrease test).
const EDGE_LM: LmOptions = LmOptions {
    damping: Damping::Marquardt { floor: 1e-12 },
    lambda_initial: 1e-3,
    lambda_min: 1e-9,
    // The next f64 above 1e10: trials go on while λ ≤ 1e10.
    lambda_max: 1e10_f64.next_up(),
    max_iterations: usize::MAX,
    max_trials: MAX_EVALUATIONS - 1,
    relative_decrease: None,
    accept_equal: true,
    ..LmOptions::DEFAULT
};

impl Problem<'_> {
    /// Whether `sigma` is a sane blur for this ring.
    fn sigma_ok(&self, sigma: f64) -> bool {
        sigma > 0.05 && sigma < self.sigma_max
    }

    /// How far the geometry step `delta` moves the lines at most (pixels, at the ends of the
    /// longest edge).
    fn moved(&self, delta: &Vector) -> f64 {
        (0..4)
            .map(|i| delta[2 * i + 1].abs() + delta[2 * i].abs() * self.half_length)
            .fold(0.0, f64::max)
    }

    /// Levenberg–Marquardt from `theta` and `levels`, on `coarse` first if given. Returns the
    /// geometry, the levels and the residual sum of squares over all pixels at the last
    /// evaluated point; `None` if the blur leaves its range.
    fn fit(
        &self,
        coarse: Option<&Pixels>,
        theta: Vector,
        levels: Levels,
    ) -> Option<(Vector, Levels, f64)> {
        let blocks = levels.coef.len();
        let mut descent = Descent {
            problem: self,
            active: coarse.unwrap_or(self.px),
            theta,
            candidate: (theta, levels.clone()),
            levels,
            here: Evaluation::new(blocks),
            there: Evaluation::new(blocks),
            solver: Solver::new(blocks),
        };
        evaluate(descent.active, &theta, &descent.levels, &mut descent.here);
        // A level block that is singular even with its ridge ends the fit where it is.
        let _stopped = lm::minimize(&mut descent, &EDGE_LM);
        let Descent {
            active,
            theta,
            levels,
            mut here,
            ..
        } = descent;
        if !std::ptr::eq(active, self.px) {
            evaluate(self.px, &theta, &levels, &mut here);
        }
        self.sigma_ok(theta[SIGMA])
            .then_some((theta, levels, here.cost))
    }
}

/// A level block of the normal equations is not positive definite, even with its ridge.
struct SingularLevels;

/// One fit of [`Problem::fit`] in progress: the geometry and levels, their evaluation `here`
/// on the `active` pixels (the half ring, then the full one), the candidate of the last trial
/// and its evaluation `there`.
struct Descent<'p, 'a> {
    problem: &'p Problem<'a>,
    active: &'a Pixels,
    theta: Vector,
    levels: Levels,
    candidate: (Vector, Levels),
    here: Evaluation,
    there: Evaluation,
    solver: Solver,
}

impl Descent<'_, '_> {
    fn on_full_ring(&self) -> bool {
        std::ptr::eq(self.active, self.problem.px)
    }
}

impl lm::Problem<G> for Descent<'_, '_> {
    type Error = SingularLevels;

    fn normal_equations(&mut self) -> Result<NormalEquations<G>, SingularLevels> {
        let mut ne = self.solver.reduce(&self.here).ok_or(SingularLevels)?;
        if let Some(k) = self.problem.fixed_line {
            // Decoupled with a unit diagonal and no gradient: a zero step for that line.
            for i in [2 * k, 2 * k + 1] {
                ne.jtj.row_mut(i).fill(0.0);
                ne.jtj.column_mut(i).fill(0.0);
                ne.jtj[(i, i)] = 1.0;
                ne.jtr[i] = 0.0;
                ne.damping_scale[i] = 1.0;
            }
        }
        Ok(ne)
    }

    /// Negligible on the full ring when no line moves by [`STEP_TOLERANCE_PX`]: a step this
    /// small is taken without evaluating it, which saves one full evaluation per fit. Near the
    /// minimum the Gauss–Newton model is exact to far below the tolerance, and a damped step
    /// this small cannot move a line by more.
    fn step_size(&self, step: &Vector) -> StepSize {
        let sane = self.problem.sigma_ok(self.theta[SIGMA] + step[SIGMA]);
        if sane && self.on_full_ring() && self.problem.moved(step) < STEP_TOLERANCE_PX {
            StepSize::Negligible
        } else {
            StepSize::Significant
        }
    }

    /// Infinite, without evaluating, for a blur out of range.
    fn cost_after(&mut self, step: &Vector) -> f64 {
        let (theta, levels) = &mut self.candidate;
        *theta = self.theta + step;
        if !self.problem.sigma_ok(theta[SIGMA]) {
            return f64::INFINITY;
        }
        self.solver.levels_into(&self.levels, step, levels);
        evaluate(self.active, theta, levels, &mut self.there);
        self.there.cost
    }

    /// Takes the step; from the half ring, switches to the full ring once a step moves no
    /// line by [`COARSE_TOLERANCE_PX`].
    fn accept(&mut self, step: &Vector, evaluated: bool) -> Result<(), SingularLevels> {
        if !evaluated {
            self.candidate.0 = self.theta + step;
            self.solver
                .levels_into(&self.levels, step, &mut self.candidate.1);
        }
        self.theta = self.candidate.0;
        std::mem::swap(&mut self.levels, &mut self.candidate.1);
        if evaluated {
            std::mem::swap(&mut self.here, &mut self.there);
            if !self.on_full_ring() && self.problem.moved(step) < COARSE_TOLERANCE_PX {
                self.active = self.problem.px;
                evaluate(self.active, &self.theta, &self.levels, &mut self.here);
            }
        }
        Ok(())
    }
}

fn line_of(theta: &Vector, i: usize, p0: &Point2<f64>) -> Line {
    let normal = Vector2::new(theta[2 * i].cos(), theta[2 * i].sin());
    Line {
        normal,
        offset: normal.dot(&p0.coords) + theta[2 * i + 1],
    }
}

fn finish(
    px: &Pixels,
    theta: &Vector,
    levels: &Levels,
    p0: &Point2<f64>,
    segments: usize,
) -> Option<QuadModelFit> {
    let lines = [0, 1, 2, 3].map(|i| line_of(theta, i, p0));
    let step = levels.mean_step();
    if !(lines.iter().all(|l| l.offset.is_finite()) && theta[SIGMA].is_finite() && step.is_finite())
    {
        return None;
    }
    // Per-edge residuals: each pixel belongs to its nearest edge (largest distance).
    let model = Model::new(theta);
    let mut sum = [0.0; 4];
    let mut count = [0usize; 4];
    for k in 0..px.v.len() {
        let (u, d) = model.coverage(px.x[k], px.y[k]);
        let [a, b] = levels.at(px.seg[k], px.t[k]);
        let nearest = (0..4).fold(0, |best, i| if d[i] > d[best] { i } else { best });
        sum[nearest] += (px.v[k] - (b + (a - b) * u)).powi(2);
        count[nearest] += 1;
    }
    let edge_rms = [0, 1, 2, 3].map(|i| (sum[i] / count[i].max(1) as f64).sqrt());
    Some(QuadModelFit {
        lines,
        sigma: theta[SIGMA],
        edge_rms,
        step,
        segments,
    })
}

/// The geometry at one parameter vector, with the lines' normals evaluated once.
struct Model {
    /// `(cos φᵢ, sin φᵢ, cᵢ)` per edge.
    lines: [(f64, f64, f64); 4],
    inv_sigma: f64,
    /// Per corner between edges `i` and `i + 1`: the wedge of their normals' correlation
    /// when it is far enough from zero to matter ([`MIN_CORNER_RHO`]), and `∂ρ/∂φᵢ`
    /// (`= −∂ρ/∂φᵢ₊₁`) when `ρ` was not clamped.
    wedges: [Option<(Wedge, f64)>; 4],
}

/// Below this `|ρ|` (corners within about 1° of a right angle) a corner keeps the product of
/// its two edges' CDFs: the bivariate CDF differs from it by at most `|ρ|/2π` of the step, at
/// the tip only, and costs about five times as much per pixel.
const MIN_CORNER_RHO: f64 = 0.02;

impl Model {
    fn new(theta: &Vector) -> Self {
        let lines: [(f64, f64, f64); 4] = std::array::from_fn(|i| {
            let (s, c) = theta[2 * i].sin_cos();
            (c, s, theta[2 * i + 1])
        });
        let wedges = std::array::from_fn(|i| {
            let ((ci, si, _), (cj, sj, _)) = (lines[i], lines[(i + 1) % 4]);
            let rho = ci * cj + si * sj;
            (rho.abs() >= MIN_CORNER_RHO).then(|| {
                let wedge = Wedge::new(rho);
                // ρ = cos(φᵢ − φⱼ): ∂ρ/∂φᵢ = −sin(φᵢ − φⱼ); zero where ρ was clamped.
                let drho = if wedge.rho == rho {
                    -(si * cj - ci * sj)
                } else {
                    0.0
                };
                (wedge, drho)
            })
        });
        Self {
            lines,
            inv_sigma: 1.0 / theta[SIGMA],
            wedges,
        }
    }

    /// The tilted corner whose two edges are the only ones within [`Z_CUTOFF`] σ of a pixel,
    /// as `(i, wedge, ∂ρ/∂φᵢ)` (edges `i` and `i + 1`), or `None` where the product of the
    /// CDFs is the model (right-angled corners, pixels near one edge or near three).
    fn tilted_corner(&self, active: &[bool; 4], n_active: usize) -> Option<(usize, &Wedge, f64)> {
        if n_active != 2 {
            return None;
        }
        let i = (0..4).find(|&i| active[i] && active[(i + 1) % 4])?;
        self.wedges[i].as_ref().map(|(w, d)| (i, w, *d))
    }

    /// The blurred coverage `u` of the quad at `(x, y)` (relative to `p₀`) and the four edge
    /// distances. Beyond [`Z_CUTOFF`] σ from an edge its factor is taken as exactly 0 or 1, as
    /// in [`evaluate`].
    fn coverage(&self, x: f64, y: f64) -> (f64, [f64; 4]) {
        let mut u = 1.0;
        let mut d = [0.0; 4];
        let mut z = [0.0; 4];
        let mut active = [false; 4];
        for (i, (di, &(c, s, off))) in d.iter_mut().zip(&self.lines).enumerate() {
            *di = c * x + s * y - off;
            z[i] = *di * self.inv_sigma;
            if z[i] > Z_CUTOFF {
                u = 0.0;
            } else if z[i] >= -Z_CUTOFF {
                u *= 1.0 - gauss_and_cdf(z[i]).1;
                active[i] = true;
            }
        }
        let n_active = active.iter().filter(|&&a| a).count();
        if u > 0.0
            && let Some((i, wedge, _)) = self.tilted_corner(&active, n_active)
        {
            u = bivariate_cdf(-z[i], -z[(i + 1) % 4], wedge).0;
        }
        (u, d)
    }
}

/// The centroid of the ring's pixel centres, the pixels relative to it with their level
/// segments, and the number of segments.
///
/// The ring is the convex region `{all dᵢ ≤ outer}` minus the convex region
/// `{all dᵢ < −innerᵢ}`; on every row each is an interval of x, found from the four half-planes,
/// so only ring pixels are visited. Hot loop (every ring pixel of every refined candidate):
/// kept in one function.
fn collect_ring(
    image: &GrayImage,
    lines: &[Line; 4],
    corners: &[Point2<f64>; 4],
    ring: Ring,
) -> (Point2<f64>, Pixels, usize) {
    let (w, h) = image.dimensions();
    // Per edge: the number of segments, their length and the index of the first.
    let lengths = [0, 1, 2, 3].map(|i| (corners[(i + 1) % 4] - corners[i]).norm());
    let perimeter: f64 = lengths.iter().sum();
    // The ring's area (its band along the perimeter, plus the outer corners), so the pixel
    // arrays grow once; capped, as the quad comes from the image.
    let reach = ring.outer + 0.25 * ring.inner.iter().sum::<f64>();
    let area = perimeter * reach + 4.0 * ring.outer * ring.outer;
    let mut px = Pixels::with_capacity((1.1 * area).clamp(0.0, RESERVE_MAX_PIXELS) as usize);
    let segment_px = ring.segment_px.max(perimeter / MAX_SEGMENTS as f64);
    let counts = lengths.map(|len| {
        if segment_px.is_finite() && segment_px > 0.0 {
            ((len / segment_px).round() as usize).clamp(1, MAX_SEGMENTS / 4)
        } else {
            1
        }
    });
    let segments = if segment_px.is_finite() {
        counts.iter().sum()
    } else {
        1
    };
    let firsts = [
        0,
        counts[0],
        counts[0] + counts[1],
        counts[0] + counts[1] + counts[2],
    ];
    let seg_len = [0, 1, 2, 3].map(|i| lengths[i] / counts[i] as f64);
    let dirs = [0, 1, 2, 3].map(|i| (corners[(i + 1) % 4] - corners[i]) / lengths[i].max(1e-12));

    let (y0, y1) = corners
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), c| (a.min(c.y), b.max(c.y)));
    let ya = (y0 - ring.outer).ceil().max(0.0);
    let yb = (y1 + ring.outer).floor().min(f64::from(h) - 1.0);
    let x_max = f64::from(w) - 1.0;
    if !(ya <= yb && x_max >= 0.0) {
        return (Point2::origin(), px, segments);
    }
    let raw = image.as_raw();
    let stride = w as usize;
    let (ya, yb) = (ya as u32, yb as u32);
    for y in ya..=yb {
        let yf = f64::from(y);
        let Some((oa, ob)) = row_interval(lines, yf, &[ring.outer; 4]) else {
            continue;
        };
        let xa = oa.ceil().max(0.0);
        let xb = ob.floor().min(x_max);
        if xa > xb {
            continue;
        }
        // Pixels strictly inside the inner polygon are skipped (open interval).
        let hole = row_interval(lines, yf, &ring.inner.map(|r| -r));
        for x in xa as u32..=xb as u32 {
            let xf = f64::from(x);
            if let Some((ia, ib)) = hole
                && xf > ia
                && xf < ib
            {
                continue;
            }
            // The nearest edge and the position along it, when the segments or a blocked
            // stretch need them.
            let nearest = (segments > 1 || ring.blocked.is_some()).then(|| {
                let p = Point2::new(xf, yf);
                let dist = lines.each_ref().map(|l| l.signed_distance(&p));
                let e = (0..4).fold(0, |best, i| if dist[i] > dist[best] { i } else { best });
                (e, dirs[e].dot(&(p - corners[e])))
            });
            if let (Some((edge, from, to)), Some((e, along))) = (ring.blocked, nearest)
                && e == edge
                && (from..=to).contains(&along)
            {
                continue;
            }
            let (seg, t) = if let Some((e, along)) = nearest.filter(|_| segments > 1) {
                // Truncation is the floor here (the value is clamped to ≥ 0 first), without
                // the libm call `f64::floor` is on baseline x86-64.
                let k = ((along / seg_len[e]).max(0.0) as usize).min(counts[e] - 1);
                let t = (along - (k as f64 + 0.5) * seg_len[e]) / (0.5 * seg_len[e]);
                ((firsts[e] + k) as u32, t)
            } else {
                (0, 0.0)
            };
            px.x.push(xf);
            px.y.push(yf);
            px.v.push(f64::from(raw[y as usize * stride + x as usize]));
            px.seg.push(seg);
            px.t.push(t);
        }
    }
    let n = px.v.len().max(1) as f64;
    let p0 = Point2::new(px.x.iter().sum::<f64>() / n, px.y.iter().sum::<f64>() / n);
    px.x.iter_mut().for_each(|x| *x -= p0.x);
    px.y.iter_mut().for_each(|y| *y -= p0.y);
    (p0, px, segments)
}

/// The x interval of row `y` where every line's signed distance is at most its `t`, or `None`.
fn row_interval(lines: &[Line; 4], y: f64, t: &[f64; 4]) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (l, t) in lines.iter().zip(t) {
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
/// One level block's share of the normal equations: the upper triangle of `D = Σ ℓ ℓᵀ`, the
/// coupling to the geometry `C = Σ g ℓᵀ` and `Σ ℓ r`, where `ℓ = (u, u t, 1 − u, (1 − u) t)` is
/// the pixel's derivative by its block's level coefficients.
#[derive(Debug, Clone, Copy)]
struct BlockSums {
    d: [f64; NL_TRI],
    c: [[f64; NL]; G],
    r: [f64; NL],
}

impl BlockSums {
    const ZERO: Self = Self {
        d: [0.0; NL_TRI],
        c: [[0.0; NL]; G],
        r: [0.0; NL],
    };

    /// Adds a level row `l` with residual `res`.
    #[inline(always)]
    fn add(&mut self, l: &[f64; NL], res: f64) {
        let mut k = 0;
        for r in 0..NL {
            self.r[r] += l[r] * res;
            for c in r..NL {
                self.d[k] += l[r] * l[c];
                k += 1;
            }
        }
    }

    /// `D` as a full symmetric matrix.
    fn level_block(&self) -> LevelBlock {
        let mut m = LevelBlock::zeros();
        let mut k = 0;
        for r in 0..NL {
            for c in r..NL {
                m[(r, c)] = self.d[k];
                m[(c, r)] = self.d[k];
                k += 1;
            }
        }
        m
    }
}

/// The sum of squared residuals at one parameter vector and the Gauss–Newton normal
/// equations in block-arrow form: the geometry block, then one block per level pair.
struct Evaluation {
    cost: f64,
    /// Upper triangle of the geometry block of JᵀJ, row-major over `G × G`.
    g: [f64; G * G],
    /// The geometry part of Jᵀr.
    rg: [f64; G],
    blocks: Vec<BlockSums>,
}

impl Evaluation {
    fn new(blocks: usize) -> Self {
        Self {
            cost: 0.0,
            g: [0.0; G * G],
            rg: [0.0; G],
            blocks: vec![BlockSums::ZERO; blocks],
        }
    }
}

/// Cost and normal equations over the ring, in one pass. Each pixel's geometry row is sparse
/// (only the edges within [`Z_CUTOFF`] σ of it have non-zero derivatives) and its level row
/// touches its own level pair only; pixels near no edge inform only one level. Hot loop (every
/// ring pixel in every Levenberg–Marquardt iteration): kept in one function.
fn evaluate(px: &Pixels, th: &Vector, levels: &Levels, out: &mut Evaluation) {
    let model = Model::new(th);
    let Model {
        lines, inv_sigma, ..
    } = model;
    out.cost = 0.0;
    out.g = [0.0; G * G];
    out.rg = [0.0; G];
    out.blocks.iter_mut().for_each(|s| *s = BlockSums::ZERO);
    for k in 0..px.v.len() {
        let (x, y, v) = (px.x[k], px.y[k], px.v[k]);
        let t = levels.t(px.t[k]);
        let [a, b] = levels.at(px.seg[k], t);
        let blk = &mut out.blocks[levels.block(px.seg[k])];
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
        if outside {
            // Far outside one edge: u = 0, the outer level only.
            let res = v - b;
            out.cost += res * res;
            blk.add(&[0.0, 0.0, 1.0, t], res);
            continue;
        }
        if n_active == 0 {
            // Deep inside all edges: u = 1, the inner level only.
            let res = v - a;
            out.cost += res * res;
            blk.add(&[1.0, t, 0.0, 0.0], res);
            continue;
        }
        if n_active == 1 {
            // Near one edge only (most of the ring): u = 1 − Φ(zᵢ), a geometry row of three
            // entries (φᵢ, cᵢ, σ), accumulated without the general scatter below.
            let i = last_active;
            let u = q[i];
            let w = 1.0 - u;
            let res = v - (b + (a - b) * u);
            out.cost += res * res;
            let lrow = [u, u * t, w, w * t];
            blk.add(&lrow, res);
            let di = -(a - b) * g[i] * INV_SQRT_TAU * inv_sigma;
            let (c, s, _) = lines[i];
            let row = [di * (c * y - s * x), -di, -di * z[i]];
            let (pi, ci) = (2 * i, 2 * i + 1);
            out.rg[pi] += row[0] * res;
            out.rg[ci] += row[1] * res;
            out.rg[SIGMA] += row[2] * res;
            out.g[pi * G + pi] += row[0] * row[0];
            out.g[pi * G + ci] += row[0] * row[1];
            out.g[pi * G + SIGMA] += row[0] * row[2];
            out.g[ci * G + ci] += row[1] * row[1];
            out.g[ci * G + SIGMA] += row[1] * row[2];
            out.g[SIGMA * G + SIGMA] += row[2] * row[2];
            for (r, &vr) in [pi, ci, SIGMA].into_iter().zip(&row) {
                for (c, l) in blk.c[r].iter_mut().zip(&lrow) {
                    *c += vr * l;
                }
            }
            continue;
        }
        // The coverage u, ∂u/∂zᵢ, and ∂u/∂φᵢ through a tilted corner's correlation.
        let mut du_dz = [0.0_f64; 4];
        let mut du_dphi = [0.0_f64; 4];
        let u = if let Some((i, wedge, drho_dphi)) = model.tilted_corner(&active, n_active) {
            let j = (i + 1) % 4;
            let (u, dh, dk, drho) = bivariate_cdf(-z[i], -z[j], wedge);
            du_dz[i] = -dh;
            du_dz[j] = -dk;
            du_dphi[i] = drho * drho_dphi;
            du_dphi[j] = -drho * drho_dphi;
            u
        } else {
            for i in 0..4 {
                if active[i] {
                    let others = q[(i + 1) % 4] * q[(i + 2) % 4] * q[(i + 3) % 4];
                    // dq/dz = −φ(z) = −g / √(2π) for q = 1 − Φ(z).
                    du_dz[i] = -g[i] * INV_SQRT_TAU * others;
                }
            }
            q[0] * q[1] * q[2] * q[3]
        };
        let w = 1.0 - u;
        let res = v - (b + (a - b) * u);
        out.cost += res * res;
        let lrow = [u, u * t, w, w * t];
        blk.add(&lrow, res);
        // Geometry row: (φᵢ, cᵢ) of each active edge, then σ.
        let mut idx = [0usize; G];
        let mut val = [0.0_f64; G];
        let mut n = 0;
        let mut dsigma = 0.0;
        for i in 0..4 {
            if !active[i] {
                continue;
            }
            // ∂I/∂dᵢ (per pixel of distance from edge i).
            let di = (a - b) * du_dz[i] * inv_sigma;
            let (c, s, _) = lines[i];
            idx[n] = 2 * i;
            val[n] = di * (c * y - s * x) + (a - b) * du_dphi[i];
            idx[n + 1] = 2 * i + 1;
            val[n + 1] = -di;
            n += 2;
            dsigma -= di * z[i];
        }
        idx[n] = SIGMA;
        val[n] = dsigma;
        n += 1;
        for row in 0..n {
            let (ir, vr) = (idx[row], val[row]);
            out.rg[ir] += vr * res;
            let base = ir * G;
            for col in row..n {
                out.g[base + idx[col]] += vr * val[col];
            }
            for (c, l) in blk.c[ir].iter_mut().zip(&lrow) {
                *c += vr * l;
            }
        }
    }
}

/// Eliminates each level block from the normal equations (the geometry's system is then
/// damped and solved by microfid-lm), and keeps what the level update needs (`D⁻¹ Cᵀ` and
/// `D⁻¹ r` per block).
struct Solver {
    x: Vec<Coupling>,
    y: Vec<SVector<f64, NL>>,
}

impl Solver {
    fn new(blocks: usize) -> Self {
        Self {
            x: vec![Coupling::zeros(); blocks],
            y: vec![SVector::zeros(); blocks],
        }
    }

    /// The geometry's normal equations with every level block eliminated (Schur complement:
    /// `S = G − Σ Cᵀ D⁻¹ C`, right-hand side `r_g − Σ Cᵀ D⁻¹ r`), with the diagonal of the
    /// geometry block `G` as damping scale: λ damps as if added to `G` before the elimination
    /// (Marquardt's scaling of the geometry only; the level blocks keep their fixed ridge).
    /// Keeps `D⁻¹ Cᵀ` and `D⁻¹ r` for [`Solver::levels_into`]. `None` if a level block is not
    /// positive definite.
    fn reduce(&mut self, e: &Evaluation) -> Option<NormalEquations<G>> {
        let mut s = Mat::from_fn(|r, c| {
            if r <= c {
                e.g[r * G + c]
            } else {
                e.g[c * G + r]
            }
        });
        let scale = s.diagonal();
        let mut rhs = Vector::from(e.rg);
        for ((sums, x), y) in e.blocks.iter().zip(&mut self.x).zip(&mut self.y) {
            let mut dm = sums.level_block();
            let ridge = LEVEL_RIDGE * (0..NL).map(|i| dm[(i, i)]).fold(1.0, f64::max);
            for i in 0..NL {
                dm[(i, i)] += ridge;
            }
            let chol = dm.cholesky()?;
            let ct = Coupling::from_fn(|l, gi| sums.c[gi][l]);
            *x = chol.solve(&ct);
            *y = chol.solve(&SVector::from(sums.r));
            s -= ct.transpose() * *x;
            rhs -= ct.transpose() * *y;
        }
        // `evaluate` accumulates the residuals as data minus model: its right-hand side is
        // `−Jᵀr` of microfid-lm's convention.
        Some(NormalEquations::new(s, -rhs, e.cost).with_damping_scale(scale))
    }

    /// `levels` after the geometry step `delta` of the last [`Solver::reduce`]d system, into
    /// `out` (its buffer reused).
    fn levels_into(&self, levels: &Levels, delta: &Vector, out: &mut Levels) {
        out.coef.clear();
        out.coef.extend_from_slice(&levels.coef);
        out.shared = levels.shared;
        for ((coef, x), y) in out.coef.iter_mut().zip(&self.x).zip(&self.y) {
            let dl = y - x * delta;
            for (c, d) in coef.iter_mut().zip(dl.iter()) {
                *c += d;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two level segments of pixels, for the derivative tests: a right-angled quad.
    fn test_pixels() -> (Pixels, Vector, Levels) {
        test_quad(20, [0.0; 4], 6.0, 1.3)
    }

    /// A `n × n` patch of pixels with two level segments, edge normals at `0.1 + i·π/2 +
    /// skew[i]`, offsets `offset + 0.3 i` from the patch centre, blur `sigma`.
    fn test_quad(n: u32, skew: [f64; 4], offset: f64, sigma: f64) -> (Pixels, Vector, Levels) {
        let mut px = Pixels::default();
        let half = 0.5 * f64::from(n - 1);
        for k in 0..n * n {
            let x = f64::from(k % n) - half;
            let y = f64::from(k / n) - half;
            px.x.push(x);
            px.y.push(y);
            px.v.push(100.0 + 3.0 * x - 2.0 * y + f64::from(k % 7));
            px.seg.push(u32::from(y > 0.0));
            px.t.push(0.1 * x);
        }
        let mut th = Vector::zeros();
        for i in 0..4 {
            let phi = 0.1 + std::f64::consts::FRAC_PI_2 * i as f64 + skew[i];
            th[2 * i] = phi;
            th[2 * i + 1] = offset + 0.3 * i as f64;
        }
        th[SIGMA] = sigma;
        let levels = Levels {
            coef: vec![[180.0, 4.0, 40.0, -3.0], [170.0, -2.0, 50.0, 1.0]],
            shared: false,
        };
        (px, th, levels)
    }

    /// The analytic Jacobian agrees with central differences of the cost's gradient
    /// (`Jᵀr = −½ ∂cost/∂θ`), for the geometry and for every level: on a right-angled quad
    /// (products of CDFs) and on a skewed one whose corners use the bivariate CDF.
    #[test]
    fn gradient_matches_finite_differences() {
        check_gradient(test_pixels());
        let skewed = test_quad(40, [0.0, 0.35, -0.2, 0.5], 14.0, 1.1);
        let model = Model::new(&skewed.1);
        assert!(model.wedges.iter().all(Option::is_some));
        // Some pixels of the patch take the wedge path (their coverage is not the product).
        let px = &skewed.0;
        let wedge_pixels = (0..px.v.len())
            .filter(|&k| {
                let (u, d) = model.coverage(px.x[k], px.y[k]);
                let product: f64 = d
                    .iter()
                    .map(|&di| {
                        let z = di * model.inv_sigma;
                        if z > Z_CUTOFF {
                            0.0
                        } else if z < -Z_CUTOFF {
                            1.0
                        } else {
                            1.0 - gauss_and_cdf(z).1
                        }
                    })
                    .product();
                (u - product).abs() > 1e-4
            })
            .count();
        assert!(wedge_pixels > 20, "{wedge_pixels} pixels on the wedge path");
        check_gradient(skewed);
    }

    fn check_gradient((px, th, levels): (Pixels, Vector, Levels)) {
        let mut e = Evaluation::new(2);
        evaluate(&px, &th, &levels, &mut e);
        let mut scratch = Evaluation::new(2);
        let mut cost = |th: &Vector, lv: &Levels| {
            evaluate(&px, th, lv, &mut scratch);
            scratch.cost
        };
        for k in 0..G {
            let h = 1e-6 * th[k].abs().max(1.0);
            let (mut tp, mut tm) = (th, th);
            tp[k] += h;
            tm[k] -= h;
            let num = -0.25 * (cost(&tp, &levels) - cost(&tm, &levels)) / h;
            let tol = 1e-4 * num.abs().max(1.0);
            assert!(
                (e.rg[k] - num).abs() < tol,
                "param {k}: {} vs {num}",
                e.rg[k]
            );
        }
        for seg in 0..2 {
            for side in 0..NL {
                let h = 1e-4;
                let (mut lp, mut lm) = (levels.clone(), levels.clone());
                lp.coef[seg][side] += h;
                lm.coef[seg][side] -= h;
                let num = -0.25 * (cost(&th, &lp) - cost(&th, &lm)) / h;
                let got = e.blocks[seg].r[side];
                assert!(
                    (got - num).abs() < 1e-4 * num.abs().max(1.0),
                    "segment {seg} level {side}: {got} vs {num}"
                );
            }
        }
    }

    /// Where two edges meet at a skewed corner, the model's coverage is the bivariate CDF of
    /// the wedge: checked against a brute-force average of the sharp wedge's indicator over a
    /// Gaussian blur.
    #[test]
    fn tilted_corner_coverage_matches_brute_force_blur() {
        let (_, th, _) = test_quad(40, [0.0, 0.5, 0.0, 0.0], 14.0, 1.2);
        let model = Model::new(&th);
        // Points near the corner between edges 0 and 1.
        let (c0, s0, o0) = model.lines[0];
        let (c1, s1, o1) = model.lines[1];
        let det = c0 * s1 - s0 * c1;
        let tip = ((o0 * s1 - s0 * o1) / det, (c0 * o1 - o0 * c1) / det);
        let inside = |x: f64, y: f64| model.lines.iter().all(|&(c, s, o)| c * x + s * y - o < 0.0);
        let sigma = th[SIGMA];
        for (dx, dy) in [(-0.8, -0.6), (0.4, -1.1), (-1.5, 0.3), (0.0, 0.0)] {
            let (x, y) = (tip.0 + dx, tip.1 + dy);
            // Gauss–Hermite-free brute force: a fine grid over ±6σ weighted by the Gaussian.
            let (mut acc, mut norm) = (0.0, 0.0);
            let steps = 240;
            for a in 0..steps {
                for b in 0..steps {
                    let ex = (f64::from(a) + 0.5) / f64::from(steps) * 12.0 - 6.0;
                    let ey = (f64::from(b) + 0.5) / f64::from(steps) * 12.0 - 6.0;
                    let wgt = (-0.5 * (ex * ex + ey * ey)).exp();
                    norm += wgt;
                    if inside(x + sigma * ex, y + sigma * ey) {
                        acc += wgt;
                    }
                }
            }
            let (u, _) = model.coverage(x, y);
            assert!(
                (u - acc / norm).abs() < 2e-3,
                "({dx}, {dy}): {u} vs {}",
                acc / norm
            );
        }
    }

    /// A step of the eliminated system equals the step of the full dense system (geometry and
    /// levels together), undamped.
    #[test]
    fn schur_step_matches_dense_solve() {
        let (px, th, levels) = test_pixels();
        let mut e = Evaluation::new(2);
        evaluate(&px, &th, &levels, &mut e);
        let mut solver = Solver::new(2);
        let dg = solver
            .reduce(&e)
            .and_then(|n| n.damped_step(0.0, EDGE_LM.damping))
            .expect("positive definite");
        let mut dl = levels.clone();
        solver.levels_into(&levels, &dg, &mut dl);
        const N: usize = G + 2 * NL;
        let mut a = SMatrix::<f64, N, N>::zeros();
        let mut r = SVector::<f64, N>::zeros();
        for i in 0..G {
            r[i] = e.rg[i];
            for j in 0..G {
                a[(i, j)] = e.g[i.min(j) * G + i.max(j)];
            }
        }
        for (s, sums) in e.blocks.iter().enumerate() {
            let o = G + NL * s;
            let d = sums.level_block();
            for i in 0..NL {
                r[o + i] = sums.r[i];
                for j in 0..NL {
                    a[(o + i, o + j)] = d[(i, j)];
                }
                for gi in 0..G {
                    a[(gi, o + i)] = sums.c[gi][i];
                    a[(o + i, gi)] = sums.c[gi][i];
                }
            }
        }
        let full = a.lu().solve(&r).expect("solvable");
        for i in 0..G {
            let tol = 1e-4 * full[i].abs().max(1e-3);
            assert!(
                (full[i] - dg[i]).abs() < tol,
                "geometry {i}: {} vs {}",
                dg[i],
                full[i]
            );
        }
        for s in 0..2 {
            for side in 0..NL {
                let step = dl.coef[s][side] - levels.coef[s][side];
                let want = full[G + NL * s + side];
                assert!(
                    (step - want).abs() < 1e-4 * want.abs().max(1e-3),
                    "level {s}/{side}"
                );
            }
        }
    }
}
