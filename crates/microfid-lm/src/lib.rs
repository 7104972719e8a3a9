//! One small Levenberg–Marquardt loop for microfid's fixed-size least-squares fits.
//!
//! Several fits minimise a sum of squared residuals `Σ rᵢ²` over a handful of parameters: the
//! homography refinement and the pose refinement of `microfid-pose`, the small-marker pattern
//! fit of `microfid-detect` and the edge-model fit of `microfid-subpix`. They share this loop
//! so that damping, its limits and the stopping rules are written (and tested) once; each fit
//! states its own values as an [`LmOptions`].
//!
//! # The loop
//!
//! The caller implements [`Problem`] for `N` free parameters (a const generic, so every
//! matrix lives on the stack: nothing is allocated per iteration). The problem owns its
//! parameters and its buffers; [`minimize`] only sees steps `δ ∈ ℝᴺ`. Each iteration:
//!
//! 1. [`Problem::normal_equations`] forms `A = JᵀJ`, `g = Jᵀr` and the cost `Σ r²` at the
//!    current parameters ([`NormalEquations`]).
//! 2. A trial solves the damped system `(A + D(λ)) δ = −g` by Cholesky ([`Damping`]). A
//!    system that is not positive definite raises λ and tries again.
//! 3. [`Problem::cost_after`] evaluates the cost after the step. A lower cost (or an equal one,
//!    with [`LmOptions::accept_equal`]) accepts it ([`Problem::accept`]) and multiplies λ by
//!    [`LmOptions::lambda_decrease`] (0.1 by default, down to [`LmOptions::lambda_min`]);
//!    anything else (a higher or non-finite cost) rejects it and multiplies λ by 10.
//! 4. The fit stops for the first [`StopReason`] that holds: a small relative decrease, a step
//!    the problem judges small ([`Problem::step_size`]), a cost at the floor, a flat cost, λ
//!    reaching [`LmOptions::lambda_max`], or the iteration or trial budget.
//!
//! Why not the `levenberg-marquardt` crate: its damping and stopping rules (MINPACK's) are not
//! those the fits were tuned and compared with OpenCV under, and it takes a Jacobian where the
//! edge-model fit hands over a system already reduced by the Schur complement.
//!
//! ```
//! use microfid_lm::{LmOptions, NormalEquations, Problem, minimize};
//! use nalgebra::{SMatrix, SVector};
//!
//! /// Fits `y = a + b·t` to three points.
//! struct Line {
//!     ab: SVector<f64, 2>,
//! }
//!
//! const DATA: [(f64, f64); 3] = [(0.0, 1.0), (1.0, 3.1), (2.0, 4.9)];
//!
//! impl Line {
//!     fn cost_at(ab: &SVector<f64, 2>) -> f64 {
//!         DATA.iter().map(|(t, y)| (ab[0] + ab[1] * t - y).powi(2)).sum()
//!     }
//! }
//!
//! impl Problem<2> for Line {
//!     type Error = std::convert::Infallible;
//!     fn normal_equations(&mut self) -> Result<NormalEquations<2>, Self::Error> {
//!         let mut jtj = SMatrix::<f64, 2, 2>::zeros();
//!         let mut jtr = SVector::<f64, 2>::zeros();
//!         for (t, y) in DATA {
//!             let j = SVector::<f64, 2>::new(1.0, t);
//!             jtj += j * j.transpose();
//!             jtr += j * (self.ab[0] + self.ab[1] * t - y);
//!         }
//!         Ok(NormalEquations::new(jtj, jtr, Line::cost_at(&self.ab)))
//!     }
//!     fn cost_after(&mut self, step: &SVector<f64, 2>) -> f64 {
//!         Line::cost_at(&(self.ab + step))
//!     }
//!     fn accept(&mut self, step: &SVector<f64, 2>, _evaluated: bool) -> Result<(), Self::Error> {
//!         self.ab += step;
//!         Ok(())
//!     }
//! }
//!
//! let mut line = Line { ab: SVector::zeros() };
//! let Ok(report) = minimize(&mut line, &LmOptions::DEFAULT);
//! assert!((line.ab[0] - 1.05).abs() < 1e-6 && (line.ab[1] - 1.95).abs() < 1e-6);
//! // Residuals (0.05, −0.1, 0.05).
//! assert!((report.cost - 0.015).abs() < 1e-12);
//! ```

use nalgebra::{SMatrix, SVector};

/// λ is multiplied by this after a rejected trial (and after a system that is not positive
/// definite).
const LAMBDA_UP: f64 = 10.0;

/// How λ enters the diagonal of the normal equations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Damping {
    /// Marquardt's scaling: `Aᵢᵢ + λ · max(sᵢ, floor)`, with `s` the damping scale of the
    /// [`NormalEquations`] (the diagonal of `A` unless the problem says otherwise). λ is then
    /// dimensionless and the damping invariant to the parameters' units. `floor` (in the units
    /// of `A`) keeps a parameter the residuals do not see damped, so that the damped system
    /// stays positive definite; `0` leaves such a system singular.
    Marquardt {
        /// Smallest scale a diagonal entry is damped by (units of `A`).
        floor: f64,
    },
    /// Levenberg's: `Aᵢᵢ + λ`, the same for every parameter. λ has the units of `A` (cost per
    /// squared parameter unit), so it suits parameters of one kind and scale only.
    Levenberg,
}

/// The settings of one fit: damping, λ schedule, budgets and stopping tests.
///
/// Fields are public; a fit states its values from [`LmOptions::DEFAULT`] by struct update,
/// e.g. `LmOptions { lambda_max: 1e8, ..LmOptions::DEFAULT }`, which also works in a `const`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmOptions {
    /// How λ damps the normal equations.
    pub damping: Damping,
    /// λ of the first trial.
    pub lambda_initial: f64,
    /// λ is multiplied by this after an accepted step (then raised to `lambda_min` if
    /// below); in (0, 1).
    pub lambda_decrease: f64,
    /// Smallest λ an accepted step lowers it to.
    pub lambda_min: f64,
    /// The fit stops ([`StopReason::LambdaExhausted`]) rather than try a step with λ at or
    /// above this (exclusive bound).
    pub lambda_max: f64,
    /// Most accepted steps ([`StopReason::MaxIterations`]).
    pub max_iterations: usize,
    /// Most trials, accepted or not, counting damped systems that were not positive definite
    /// ([`StopReason::MaxTrials`]); bounds the work of a fit that keeps rejecting steps.
    pub max_trials: usize,
    /// After an accepted step, stop ([`StopReason::SmallDecrease`]) when the cost fell by at
    /// most this fraction of its previous value; `None`: no such test.
    pub relative_decrease: Option<f64>,
    /// After a rejected trial with a finite cost, stop ([`StopReason::Flat`]) when that cost
    /// exceeds the current one by at most this fraction of it: the cost is flat to rounding
    /// along the step, a stationary point. `None`: no such test.
    pub flat_tolerance: Option<f64>,
    /// Stop ([`StopReason::SmallCost`]) before an iteration whose starting cost is at or below
    /// this (units of the cost). The default `0` stops only on an exact fit, which no step can
    /// improve.
    pub min_cost: f64,
    /// Accept a trial whose cost equals the current one (`c ≤ cost` instead of `c < cost`).
    pub accept_equal: bool,
}

impl LmOptions {
    /// The defaults: Marquardt damping with a `1e-12` floor, λ from `1e-3` (× 0.1 after an
    /// accepted step) within
    /// `[1e-12, 1e12)`, 100 iterations, no trial budget, stop on a relative decrease of at most
    /// `1e-15`, no flat test, cost floor `0`, strict decrease.
    pub const DEFAULT: Self = Self {
        damping: Damping::Marquardt { floor: 1e-12 },
        lambda_initial: 1e-3,
        lambda_decrease: 0.1,
        lambda_min: 1e-12,
        lambda_max: 1e12,
        max_iterations: 100,
        max_trials: usize::MAX,
        relative_decrease: Some(1e-15),
        flat_tolerance: None,
        min_cost: 0.0,
        accept_equal: false,
    };

    fn accepts(&self, trial: f64, cost: f64) -> bool {
        trial.is_finite() && (trial < cost || (self.accept_equal && trial == cost))
    }

    fn small_decrease(&self, trial: f64, cost: f64) -> bool {
        self.relative_decrease
            .is_some_and(|tol| cost - trial <= tol * cost)
    }

    fn flat(&self, trial: f64, cost: f64) -> bool {
        self.flat_tolerance
            .is_some_and(|tol| trial.is_finite() && trial - cost <= tol * cost)
    }
}

impl Default for LmOptions {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// The Gauss–Newton normal equations `A δ = −g` of the cost `Σ rᵢ²` at the current parameters,
/// with `A = JᵀJ` and `g = Jᵀr` (`J` the Jacobian of the residuals `r`; half the Hessian and
/// half the gradient of the cost).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalEquations<const N: usize> {
    /// `JᵀJ` (symmetric; units of the cost per squared parameter unit).
    pub jtj: SMatrix<f64, N, N>,
    /// `Jᵀr`.
    pub jtr: SVector<f64, N>,
    /// The cost `Σ rᵢ²` at the current parameters, which a trial must lower.
    pub cost: f64,
    /// `s` of [`Damping::Marquardt`]: the diagonal of `jtj` from [`NormalEquations::new`].
    pub damping_scale: SVector<f64, N>,
}

impl<const N: usize> NormalEquations<N> {
    /// The system `jtj δ = −jtr` at cost `cost`, damped on the diagonal of `jtj`.
    #[must_use]
    pub fn new(jtj: SMatrix<f64, N, N>, jtr: SVector<f64, N>, cost: f64) -> Self {
        Self {
            jtj,
            jtr,
            cost,
            damping_scale: jtj.diagonal(),
        }
    }

    /// The same system damped on `scale` instead: for a reduced system (other parameters
    /// eliminated by the Schur complement) that damps its parameters by the diagonal of the
    /// full system, as if the damping had been added before the elimination.
    #[must_use]
    pub fn with_damping_scale(self, scale: SVector<f64, N>) -> Self {
        Self {
            damping_scale: scale,
            ..self
        }
    }

    /// The step `δ` of the system damped by `lambda`, or `None` when the damped matrix is not
    /// positive definite.
    #[must_use]
    pub fn damped_step(&self, lambda: f64, damping: Damping) -> Option<SVector<f64, N>> {
        let mut a = self.jtj;
        for i in 0..N {
            a[(i, i)] += match damping {
                Damping::Marquardt { floor } => lambda * self.damping_scale[i].max(floor),
                Damping::Levenberg => lambda,
            };
        }
        a.cholesky().map(|c| c.solve(&-self.jtr))
    }
}

/// How a problem judges a step before it is evaluated ([`Problem::step_size`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepSize {
    /// Evaluate it; the fit goes on if it is accepted.
    Significant,
    /// Evaluate it; if it is accepted the fit has converged ([`StopReason::SmallStep`]).
    Small,
    /// So small that evaluating it is not worth the work: it is accepted unevaluated and the
    /// fit has converged ([`StopReason::SmallStep`]).
    Negligible,
}

/// A least-squares problem in `N` free parameters, for [`minimize`].
///
/// The problem owns its current parameters (in any parameterisation: `minimize` only hands it
/// steps `δ ∈ ℝᴺ`) and whatever buffers its evaluations need.
pub trait Problem<const N: usize> {
    /// An error that ends the fit (for problems that cannot fail,
    /// [`std::convert::Infallible`]).
    type Error;

    /// The normal equations and the cost at the current parameters. Called once per
    /// iteration, before its first trial.
    ///
    /// # Errors
    /// Whatever ends the fit, returned by [`minimize`] as it is.
    fn normal_equations(&mut self) -> Result<NormalEquations<N>, Self::Error>;

    /// How small `step` is; the default calls every step [`StepSize::Significant`].
    fn step_size(&self, step: &SVector<f64, N>) -> StepSize {
        let _ = step;
        StepSize::Significant
    }

    /// The cost at the current parameters moved by `step`, without moving them. Non-finite
    /// (e.g. infinity) for parameters outside the problem's domain: the step is rejected.
    fn cost_after(&mut self, step: &SVector<f64, N>) -> f64;

    /// Moves the current parameters by `step`. `evaluated`: whether the last call of
    /// [`Problem::cost_after`] was for this step (`false` for a [`StepSize::Negligible`] one,
    /// which was not evaluated).
    ///
    /// # Errors
    /// Whatever ends the fit, returned by [`minimize`] as it is.
    fn accept(&mut self, step: &SVector<f64, N>, evaluated: bool) -> Result<(), Self::Error>;
}

/// Why [`minimize`] stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// An accepted step lowered the cost by at most [`LmOptions::relative_decrease`].
    SmallDecrease,
    /// The problem judged the last step small ([`StepSize::Small`] and accepted, or
    /// [`StepSize::Negligible`]).
    SmallStep,
    /// The cost was at or below [`LmOptions::min_cost`].
    SmallCost,
    /// A rejected trial's cost was within [`LmOptions::flat_tolerance`] of the current cost.
    Flat,
    /// λ reached [`LmOptions::lambda_max`] without a step that lowers the cost: near a
    /// minimum, no representable step improves it; elsewhere, the model is poor.
    LambdaExhausted,
    /// [`LmOptions::max_iterations`] steps were accepted.
    MaxIterations,
    /// [`LmOptions::max_trials`] trials were made.
    MaxTrials,
}

impl StopReason {
    /// Whether the reason is a convergence test (small decrease, step or cost, or a flat
    /// cost) rather than a budget or λ running out.
    #[must_use]
    pub fn converged(self) -> bool {
        matches!(
            self,
            Self::SmallDecrease | Self::SmallStep | Self::SmallCost | Self::Flat
        )
    }
}

/// What [`minimize`] did; the parameters themselves stay with the [`Problem`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmReport {
    /// Accepted steps.
    pub iterations: usize,
    /// Trials: damped systems formed, accepted, rejected or not positive definite.
    pub trials: usize,
    /// The cost at the final parameters as last evaluated: after an accepted step, the cost
    /// [`Problem::cost_after`] gave it; otherwise that of the last normal equations. After a
    /// [`StepSize::Negligible`] step, the cost before it. NaN when no normal equations were
    /// formed (`max_iterations` of 0).
    pub cost: f64,
    /// λ at the end.
    pub lambda: f64,
    /// Why the fit stopped.
    pub stop: StopReason,
}

/// Runs Levenberg–Marquardt on `problem` from its current parameters (see the crate docs for
/// the loop). The problem holds the result; the report says how the fit went.
///
/// # Errors
/// The first error of [`Problem::normal_equations`] or [`Problem::accept`]; the problem then
/// holds the parameters of the last accepted step.
pub fn minimize<const N: usize, P: Problem<N>>(
    problem: &mut P,
    options: &LmOptions,
) -> Result<LmReport, P::Error> {
    let mut report = LmReport {
        iterations: 0,
        trials: 0,
        cost: f64::NAN,
        lambda: options.lambda_initial,
        stop: StopReason::MaxIterations,
    };
    while report.iterations < options.max_iterations {
        let normal = problem.normal_equations()?;
        report.cost = normal.cost;
        if normal.cost <= options.min_cost {
            report.stop = StopReason::SmallCost;
            return Ok(report);
        }
        if let Some(stop) = iterate(problem, options, &normal, &mut report)? {
            report.stop = stop;
            return Ok(report);
        }
    }
    Ok(report)
}

/// One iteration: trials until one is accepted (`None`: go on) or the fit stops.
fn iterate<const N: usize, P: Problem<N>>(
    problem: &mut P,
    options: &LmOptions,
    normal: &NormalEquations<N>,
    report: &mut LmReport,
) -> Result<Option<StopReason>, P::Error> {
    loop {
        if report.lambda >= options.lambda_max || report.lambda.is_nan() {
            return Ok(Some(StopReason::LambdaExhausted));
        }
        if report.trials >= options.max_trials {
            return Ok(Some(StopReason::MaxTrials));
        }
        report.trials += 1;
        let Some(step) = normal.damped_step(report.lambda, options.damping) else {
            report.lambda *= LAMBDA_UP;
            continue;
        };
        let size = problem.step_size(&step);
        if size == StepSize::Negligible {
            problem.accept(&step, false)?;
            report.iterations += 1;
            return Ok(Some(StopReason::SmallStep));
        }
        let trial = problem.cost_after(&step);
        if options.accepts(trial, normal.cost) {
            problem.accept(&step, true)?;
            report.iterations += 1;
            report.cost = trial;
            report.lambda = (report.lambda * options.lambda_decrease).max(options.lambda_min);
            return Ok(if size == StepSize::Small {
                Some(StopReason::SmallStep)
            } else if options.small_decrease(trial, normal.cost) {
                Some(StopReason::SmallDecrease)
            } else {
                None
            });
        }
        if options.flat(trial, normal.cost) {
            return Ok(Some(StopReason::Flat));
        }
        report.lambda *= LAMBDA_UP;
    }
}

#[cfg(test)]
mod tests;
