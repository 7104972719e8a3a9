//! Levenberg–Marquardt over the geometry with the level blocks eliminated (module docs of
//! [`super`]).

use microfid_lm::{LmOptions, NormalEquations, Problem, StepSize, minimize};
use nalgebra::{Point2, SMatrix, SVector};

use super::layout::{Sample, Samples};
use super::model::{Lines, share};
use super::{
    Frame, GMat, GVec, LEVEL_RIDGE, MAX_STEPS, NG, Pattern, SIGMA, STEP_TOLERANCE_PX, corners_of,
};

/// A converged fit: the parameters and the residual sum of squares (grey levels²).
#[derive(Debug, Clone, Copy)]
pub(super) struct Fitted {
    pub(super) theta: GVec,
    pub(super) rss: f64,
}

/// How a model assigns a pixel its level block and the block's basis functions at it.
pub(super) type Basis<const NB: usize> = fn(&Sample) -> (u32, [f64; NB]);

/// The Gauss–Newton normal equations of one evaluation, levels per block.
struct Normal<const NL: usize> {
    ugg: GMat,
    bg: GVec,
    ull: Vec<SMatrix<f64, NL, NL>>,
    ulg: Vec<SMatrix<f64, NL, NG>>,
    bl: Vec<SVector<f64, NL>>,
    rss: f64,
}

impl<const NL: usize> Normal<NL> {
    fn new(blocks: usize) -> Self {
        Self {
            ugg: GMat::zeros(),
            bg: GVec::zeros(),
            ull: vec![SMatrix::zeros(); blocks],
            ulg: vec![SMatrix::zeros(); blocks],
            bl: vec![SVector::zeros(); blocks],
            rss: 0.0,
        }
    }
}

/// One model: samples, pattern, basis and block count.
pub(super) struct Model<'a, const NB: usize> {
    pub(super) samples: &'a Samples,
    pub(super) frame: &'a Frame,
    pub(super) pattern: &'a Pattern,
    pub(super) basis: Basis<NB>,
    pub(super) blocks: usize,
}

impl<const NB: usize> Model<'_, NB> {
    /// The normal equations at `theta` with `levels` (`[a; b]` per block: dark, then bright
    /// coefficients); without the geometry's derivatives unless `grad`. `None` when the
    /// geometry degenerates.
    fn evaluate<const NL: usize>(
        &self,
        theta: &GVec,
        levels: &[SVector<f64, NL>],
        grad: bool,
    ) -> Option<Normal<NL>> {
        debug_assert_eq!(NL, 2 * NB);
        let lines = Lines::new(theta, self.frame.s)?;
        let mut n = Normal::<NL>::new(self.blocks);
        for s in &self.samples.0 {
            let (blk, phi) = (self.basis)(s);
            let blk = blk as usize;
            let lv = levels.get(blk)?;
            let (sh, ds) = share(&lines, self.pattern, (s.x, s.y), (s.i0, s.j0), grad);
            let mut jl = SVector::<f64, NL>::zeros();
            let (mut a, mut b) = (0.0, 0.0);
            for (m, &p) in phi.iter().enumerate() {
                a += lv[m] * p;
                b += lv[NB + m] * p;
                jl[m] = (1.0 - sh) * p;
                jl[NB + m] = sh * p;
            }
            let r = s.value - (a + (b - a) * sh);
            n.rss += r * r;
            n.ull[blk] += jl * jl.transpose();
            n.bl[blk] += jl * r;
            if grad {
                let jg = ds * (b - a);
                n.ugg += jg * jg.transpose();
                n.bg += jg * r;
                n.ulg[blk] += jl * jg.transpose();
            }
        }
        Some(n)
    }

    /// Fits the model from `theta0` (σ included): the levels first, then Levenberg–Marquardt
    /// over the geometry ([`microfid_lm::minimize`] with [`LM_OPTIONS`]), the levels following
    /// every step. A fit that fails part-way keeps its last accepted parameters.
    pub(super) fn fit<const NL: usize>(&self, theta0: &GVec) -> Option<Fitted> {
        let zero = vec![SVector::<f64, NL>::zeros(); self.blocks];
        let first = self.evaluate(theta0, &zero, false)?;
        let levels = solved_levels(&eliminate(&first, false)?, &first, &zero, &GVec::zeros());
        let current = self.evaluate(theta0, &levels, true)?;
        let corners = corners_of(&self.frame.homography_of(theta0)?)?;
        let mut fit = GridProblem {
            model: self,
            theta: *theta0,
            levels,
            current,
            eliminated: None,
            corners,
            trial: None,
        };
        // An elimination that fails part-way (a singular level block) ends the fit where it is.
        let _ = minimize(&mut fit, &LM_OPTIONS);
        Some(Fitted {
            theta: fit.theta,
            rss: fit.current.rss,
        })
    }

    /// The residual sum of squares at `theta` with the levels solved for it.
    pub(super) fn levels_only_rss<const NL: usize>(&self, theta: &GVec) -> Option<f64> {
        let zero = vec![SVector::<f64, NL>::zeros(); self.blocks];
        let first = self.evaluate(theta, &zero, false)?;
        let levels = solved_levels(&eliminate(&first, false)?, &first, &zero, &GVec::zeros());
        Some(self.evaluate(theta, &levels, false)?.rss)
    }
}

/// The damping and stopping values of the pattern fit: Marquardt's scaling of the reduced
/// geometry system (floor 1e-12), λ from 1e-3, × 0.3 after an accepted step down to 1e-9, at
/// most [`MAX_STEPS`] trials; it stops when a step moves no corner by more than
/// [`STEP_TOLERANCE_PX`].
const LM_OPTIONS: LmOptions = LmOptions {
    lambda_initial: 1e-3,
    lambda_decrease: 0.3,
    lambda_min: 1e-9,
    // λ up to 1e6 may be tried (within MAX_STEPS trials from 1e-3 it never gets there).
    lambda_max: 5e6,
    max_iterations: MAX_STEPS,
    max_trials: MAX_STEPS,
    relative_decrease: None,
    ..LmOptions::DEFAULT
};

/// The fit cannot go on: a level block is singular even with its ridge (or a step was
/// accepted that is not the last trial, which `minimize` never does).
#[derive(Debug)]
struct FitEnded;

/// The pattern fit as a [`Problem`] over the geometry; the levels follow each step.
struct GridProblem<'m, 'a, const NB: usize, const NL: usize> {
    model: &'m Model<'a, NB>,
    theta: GVec,
    levels: Vec<SVector<f64, NL>>,
    /// The normal equations at `theta` and `levels`.
    current: Normal<NL>,
    /// The elimination of `current`'s level blocks (after [`Problem::normal_equations`]).
    eliminated: Option<Eliminated<NL>>,
    /// The corners of `theta`.
    corners: [Point2<f64>; 4],
    /// The last trial.
    trial: Option<Trial<NL>>,
}

/// A trial step with what it was evaluated to.
struct Trial<const NL: usize> {
    step: GVec,
    levels: Vec<SVector<f64, NL>>,
    normal: Normal<NL>,
    corners: [Point2<f64>; 4],
}

impl<const NB: usize, const NL: usize> Problem<NG> for GridProblem<'_, '_, NB, NL> {
    type Error = FitEnded;

    fn normal_equations(&mut self) -> Result<NormalEquations<NG>, FitEnded> {
        let e = eliminate(&self.current, true).ok_or(FitEnded)?;
        // Model residuals are `data − model`: the gradient of the cost is −b.
        let normal = NormalEquations::new(e.h, -e.b, self.current.rss);
        self.eliminated = Some(e);
        Ok(normal)
    }

    fn cost_after(&mut self, step: &GVec) -> f64 {
        self.trial = None;
        let Some(e) = &self.eliminated else {
            return f64::INFINITY;
        };
        let theta = self.theta + step;
        if theta[SIGMA] <= 0.0 {
            return f64::INFINITY;
        }
        let levels = solved_levels(e, &self.current, &self.levels, step);
        let evaluated = self.model.evaluate(&theta, &levels, true);
        let corners = self
            .model
            .frame
            .homography_of(&theta)
            .and_then(|h| corners_of(&h));
        let (Some(n), Some(c)) = (evaluated, corners) else {
            return f64::INFINITY;
        };
        let rss = n.rss;
        self.trial = Some(Trial {
            step: *step,
            levels,
            normal: n,
            corners: c,
        });
        rss
    }

    fn step_size(&self, step: &GVec) -> StepSize {
        let moved = self
            .model
            .frame
            .homography_of(&(self.theta + step))
            .and_then(|h| corners_of(&h))
            .map(|c| {
                c.iter()
                    .zip(&self.corners)
                    .map(|(a, b)| (a - b).norm())
                    .fold(0.0, f64::max)
            });
        match moved {
            Some(m) if m < STEP_TOLERANCE_PX => StepSize::Small,
            _ => StepSize::Significant,
        }
    }

    fn accept(&mut self, step: &GVec, _evaluated: bool) -> Result<(), FitEnded> {
        // Every accepted step was evaluated (no step is `Negligible`), so it is the trial.
        let Some(t) = self.trial.take().filter(|t| t.step == *step) else {
            return Err(FitEnded);
        };
        self.theta += t.step;
        (self.levels, self.current, self.corners) = (t.levels, t.normal, t.corners);
        Ok(())
    }
}

/// The normal equations with the level blocks eliminated (Schur complement): the reduced
/// geometry system `h δ = b` (unreduced when `reduce` is false) and every block's inverse.
struct Eliminated<const NL: usize> {
    h: GMat,
    b: GVec,
    inv_blocks: Vec<SMatrix<f64, NL, NL>>,
}

/// Eliminates the level blocks of `n` (each with a ridge of [`LEVEL_RIDGE`] of its largest
/// diagonal entry); `None` when a block is singular even so.
fn eliminate<const NL: usize>(n: &Normal<NL>, reduce: bool) -> Option<Eliminated<NL>> {
    let mut h = n.ugg;
    let mut b = n.bg;
    let mut inv_blocks = Vec::with_capacity(n.ull.len());
    for ((ull, ulg), bl) in n.ull.iter().zip(&n.ulg).zip(&n.bl) {
        let scale = ull.diagonal().max().max(1e-12);
        let mut m = *ull;
        for k in 0..NL {
            m[(k, k)] += LEVEL_RIDGE * scale;
        }
        let inv = m.cholesky()?.inverse();
        if reduce {
            let iu = inv * ulg;
            h -= ulg.transpose() * iu;
            b -= ulg.transpose() * (inv * bl);
        }
        inv_blocks.push(inv);
    }
    Some(Eliminated { h, b, inv_blocks })
}

/// The levels after the geometry step `dg` (back-substitution into the level blocks).
fn solved_levels<const NL: usize>(
    e: &Eliminated<NL>,
    n: &Normal<NL>,
    levels: &[SVector<f64, NL>],
    dg: &GVec,
) -> Vec<SVector<f64, NL>> {
    e.inv_blocks
        .iter()
        .zip(&n.ulg)
        .zip(&n.bl)
        .zip(levels)
        .map(|(((inv, ulg), bl), lv)| lv + inv * (bl - ulg * dg))
        .collect()
}
