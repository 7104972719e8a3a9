use super::*;
use std::convert::Infallible;

/// A problem `N` parameters, `M` residuals, given by a function returning the residuals and
/// their Jacobian; records what `minimize` asked of it.
struct Fit<const N: usize, const M: usize, F> {
    x: SVector<f64, N>,
    model: F,
    /// `step_size` calls a step below this norm `small` (`Small`, or `Negligible` when
    /// `skip_small`).
    small: f64,
    skip_small: bool,
    evaluations: usize,
    unevaluated_accepts: usize,
}

type Residuals<const N: usize, const M: usize> = (SVector<f64, M>, SMatrix<f64, M, N>);

impl<const N: usize, const M: usize, F: Fn(&SVector<f64, N>) -> Residuals<N, M>> Fit<N, M, F> {
    fn new(x: SVector<f64, N>, model: F) -> Self {
        Self {
            x,
            model,
            small: 0.0,
            skip_small: false,
            evaluations: 0,
            unevaluated_accepts: 0,
        }
    }

    fn cost_at(&self, x: &SVector<f64, N>) -> f64 {
        (self.model)(x).0.norm_squared()
    }

    fn gradient(&self) -> SVector<f64, N> {
        let (r, j) = (self.model)(&self.x);
        j.transpose() * r
    }
}

impl<const N: usize, const M: usize, F: Fn(&SVector<f64, N>) -> Residuals<N, M>> Problem<N>
    for Fit<N, M, F>
{
    type Error = Infallible;

    fn normal_equations(&mut self) -> Result<NormalEquations<N>, Infallible> {
        let (r, j) = (self.model)(&self.x);
        Ok(NormalEquations::new(
            j.transpose() * j,
            j.transpose() * r,
            r.norm_squared(),
        ))
    }

    fn step_size(&self, step: &SVector<f64, N>) -> StepSize {
        match (step.norm() < self.small, self.skip_small) {
            (false, _) => StepSize::Significant,
            (true, false) => StepSize::Small,
            (true, true) => StepSize::Negligible,
        }
    }

    fn cost_after(&mut self, step: &SVector<f64, N>) -> f64 {
        self.evaluations += 1;
        self.cost_at(&(self.x + step))
    }

    fn accept(&mut self, step: &SVector<f64, N>, evaluated: bool) -> Result<(), Infallible> {
        self.x += step;
        self.unevaluated_accepts += usize::from(!evaluated);
        Ok(())
    }
}

/// Rosenbrock's function as least squares: `r = (10 (y − x²), 1 − x)`, minimum 0 at (1, 1).
fn rosenbrock(x: &SVector<f64, 2>) -> Residuals<2, 2> {
    let r = SVector::<f64, 2>::new(10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]);
    let j = SMatrix::<f64, 2, 2>::new(-20.0 * x[0], 10.0, -1.0, 0.0);
    (r, j)
}

fn rosenbrock_fit() -> Fit<2, 2, fn(&SVector<f64, 2>) -> Residuals<2, 2>> {
    Fit::new(SVector::<f64, 2>::new(-1.2, 1.0), rosenbrock)
}

fn run<const N: usize, P: Problem<N, Error = Infallible>>(
    problem: &mut P,
    options: &LmOptions,
) -> LmReport {
    let Ok(report) = minimize(problem, options);
    report
}

#[test]
fn rosenbrock_reaches_its_minimum() {
    let mut fit = rosenbrock_fit();
    let report = run(&mut fit, &LmOptions::DEFAULT);
    assert!(
        (fit.x - SVector::<f64, 2>::new(1.0, 1.0)).norm() < 1e-10,
        "{}",
        fit.x
    );
    assert!(report.cost < 1e-20, "{report:?}");
    assert!(report.stop.converged(), "{report:?}");
    assert!(
        report.iterations > 1 && report.iterations < 100,
        "{report:?}"
    );
    assert!(report.trials >= report.iterations);
    // The report's cost is the cost at the parameters the problem holds.
    assert_eq!(report.cost, fit.cost_at(&fit.x));
}

/// Noisy samples of `y = 2.5 exp(−1.3 t)` fitted by `(a, b)`: the fit ends at a stationary
/// point of the cost (zero gradient) that no nearby parameter improves.
#[test]
fn exponential_decay_fit_reaches_a_stationary_minimum() {
    let noise = [
        0.02, -0.015, 0.01, -0.03, 0.025, 0.0, -0.01, 0.015, -0.02, 0.005,
    ];
    let model = move |p: &SVector<f64, 2>| {
        let mut r = SVector::<f64, 10>::zeros();
        let mut j = SMatrix::<f64, 10, 2>::zeros();
        for (i, n) in noise.iter().enumerate() {
            let t = 0.3 * i as f64;
            let e = (-p[1] * t).exp();
            r[i] = p[0] * e - (2.5 * (-1.3 * t).exp() + n);
            j[(i, 0)] = e;
            j[(i, 1)] = -p[0] * t * e;
        }
        (r, j)
    };
    let mut fit = Fit::new(SVector::<f64, 2>::new(1.0, 0.1), model);
    let report = run(&mut fit, &LmOptions::DEFAULT);
    assert!(report.stop.converged(), "{report:?}");
    assert!(
        (fit.x[0] - 2.5).abs() < 0.05 && (fit.x[1] - 1.3).abs() < 0.05,
        "{}",
        fit.x
    );
    assert!(fit.gradient().norm() < 1e-10, "{}", fit.gradient());
    let best = fit.cost_at(&fit.x);
    for d in [[1e-4, 0.0], [-1e-4, 0.0], [0.0, 1e-4], [0.0, -1e-4]] {
        assert!(fit.cost_at(&(fit.x + SVector::<f64, 2>::from(d))) > best);
    }
}

/// `r = (x₀ − 3, x₀ + 1)` does not depend on `x₁`: `JᵀJ` is singular.
fn blind(x: &SVector<f64, 2>) -> Residuals<2, 2> {
    let r = SVector::<f64, 2>::new(x[0] - 3.0, x[0] + 1.0);
    let j = SMatrix::<f64, 2, 2>::new(1.0, 0.0, 1.0, 0.0);
    (r, j)
}

#[test]
fn a_singular_system_raises_lambda_until_it_is_exhausted() {
    let mut fit = Fit::new(SVector::<f64, 2>::new(0.0, 7.0), blind);
    let options = LmOptions {
        damping: Damping::Marquardt { floor: 0.0 },
        ..LmOptions::DEFAULT
    };
    let report = run(&mut fit, &options);
    assert_eq!(report.stop, StopReason::LambdaExhausted);
    assert!(!report.stop.converged());
    // λ = 1e-3, 1e-2, …, 1e11: 15 trials, none positive definite, nothing evaluated.
    assert_eq!(
        (report.iterations, report.trials, fit.evaluations),
        (0, 15, 0)
    );
    assert!(report.lambda >= 1e12);
    assert_eq!(fit.x, SVector::<f64, 2>::new(0.0, 7.0));
}

#[test]
fn a_damping_floor_or_levenberg_solves_the_singular_system() {
    for damping in [Damping::Marquardt { floor: 1e-12 }, Damping::Levenberg] {
        let mut fit = Fit::new(SVector::<f64, 2>::new(0.0, 7.0), blind);
        let report = run(
            &mut fit,
            &LmOptions {
                damping,
                ..LmOptions::DEFAULT
            },
        );
        // At the exact minimum no step lowers the cost any more, which λ running out says.
        assert!(
            report.stop.converged() || report.stop == StopReason::LambdaExhausted,
            "{damping:?}: {report:?}"
        );
        // The least-squares x₀ is the mean of 3 and −1 (to what the cost 8 + 2 (x₀ − 1)²
        // resolves in f64, ~3e-8); x₁ is left where it was.
        assert!((fit.x[0] - 1.0).abs() < 1e-7, "{damping:?}: {}", fit.x);
        assert_eq!(fit.x[1], 7.0, "{damping:?}");
    }
}

#[test]
fn the_iteration_budget_is_reported() {
    let mut fit = rosenbrock_fit();
    let options = LmOptions {
        max_iterations: 3,
        ..LmOptions::DEFAULT
    };
    let report = run(&mut fit, &options);
    assert_eq!(report.stop, StopReason::MaxIterations);
    assert!(!report.stop.converged());
    assert_eq!(report.iterations, 3);
    assert_eq!(report.cost, fit.cost_at(&fit.x));
    assert!(report.cost > 1e-6, "not yet at the minimum: {report:?}");
}

#[test]
fn no_iterations_evaluate_nothing() {
    let mut fit = rosenbrock_fit();
    let options = LmOptions {
        max_iterations: 0,
        ..LmOptions::DEFAULT
    };
    let report = run(&mut fit, &options);
    assert_eq!(report.stop, StopReason::MaxIterations);
    assert_eq!(
        (report.iterations, report.trials, fit.evaluations),
        (0, 0, 0)
    );
    assert!(report.cost.is_nan());
}

#[test]
fn the_trial_budget_counts_every_trial() {
    // Start far up Rosenbrock's valley wall with tiny λ: the first trials are rejected.
    let mut fit = Fit::new(SVector::<f64, 2>::new(-1.2, 1.0), rosenbrock);
    let options = LmOptions {
        lambda_initial: 1e-9,
        lambda_min: 1e-9,
        max_trials: 2,
        ..LmOptions::DEFAULT
    };
    let report = run(&mut fit, &options);
    assert_eq!(report.stop, StopReason::MaxTrials);
    assert_eq!(report.trials, 2);
    assert_eq!(fit.evaluations, 2);
}

#[test]
fn lambda_stays_within_its_bounds() {
    let mut fit = rosenbrock_fit();
    let options = LmOptions {
        lambda_initial: 1e-2,
        lambda_min: 1e-6,
        ..LmOptions::DEFAULT
    };
    let report = run(&mut fit, &options);
    assert!(report.stop.converged(), "{report:?}");
    // Many accepted steps would have taken λ far below its floor.
    assert!(report.iterations > 8, "{report:?}");
    assert!(report.lambda >= 1e-6, "{report:?}");
}

#[test]
fn a_small_step_ends_the_fit_after_it_is_accepted() {
    let mut fit = rosenbrock_fit();
    fit.small = 1e-3;
    let report = run(&mut fit, &LmOptions::DEFAULT);
    assert_eq!(report.stop, StopReason::SmallStep);
    assert_eq!(fit.unevaluated_accepts, 0);
    // Close to the minimum, but not converged to machine precision.
    assert!(
        (fit.x - SVector::<f64, 2>::new(1.0, 1.0)).norm() < 1e-3,
        "{}",
        fit.x
    );
    assert!(report.cost > 0.0);
}

#[test]
fn a_negligible_step_is_taken_without_evaluating_it() {
    let mut fit = rosenbrock_fit();
    fit.small = 1e-3;
    fit.skip_small = true;
    let report = run(&mut fit, &LmOptions::DEFAULT);
    assert_eq!(report.stop, StopReason::SmallStep);
    assert_eq!(fit.unevaluated_accepts, 1);
    assert_eq!(fit.evaluations + 1, report.trials, "{report:?}");
    // The report's cost is that before the unevaluated step, which lowered it further.
    assert!(fit.cost_at(&fit.x) < report.cost);
}

#[test]
fn an_exact_fit_is_not_iterated() {
    let mut fit = Fit::new(SVector::<f64, 2>::new(1.0, 1.0), rosenbrock);
    let report = run(&mut fit, &LmOptions::DEFAULT);
    assert_eq!(report.stop, StopReason::SmallCost);
    assert_eq!((report.iterations, report.trials, report.cost), (0, 0, 0.0));
}

/// A cost that every step raises by `rise` (relative): the current point is a minimum.
struct Rising {
    rise: f64,
    accepted: bool,
}

impl Problem<1> for Rising {
    type Error = Infallible;

    fn normal_equations(&mut self) -> Result<NormalEquations<1>, Infallible> {
        Ok(NormalEquations::new(
            SMatrix::<f64, 1, 1>::new(1.0),
            SVector::<f64, 1>::new(1.0),
            2.0,
        ))
    }

    fn cost_after(&mut self, _step: &SVector<f64, 1>) -> f64 {
        2.0 * (1.0 + self.rise)
    }

    fn accept(&mut self, _step: &SVector<f64, 1>, _evaluated: bool) -> Result<(), Infallible> {
        self.accepted = true;
        Ok(())
    }
}

#[test]
fn a_flat_cost_stops_only_with_a_flat_tolerance() {
    let flat = LmOptions {
        flat_tolerance: Some(1e-13),
        ..LmOptions::DEFAULT
    };
    let mut problem = Rising {
        rise: 1e-15,
        accepted: false,
    };
    let report = run(&mut problem, &flat);
    assert_eq!((report.stop, report.trials), (StopReason::Flat, 1));
    // A real rise is no flat cost; without the test the same rise is rejected to the end.
    problem.rise = 1e-6;
    assert_eq!(run(&mut problem, &flat).stop, StopReason::LambdaExhausted);
    problem.rise = 1e-15;
    let report = run(&mut problem, &LmOptions::DEFAULT);
    assert_eq!(
        (report.stop, report.trials),
        (StopReason::LambdaExhausted, 15)
    );
}

#[test]
fn an_equal_cost_is_accepted_only_when_asked() {
    let mut problem = Rising {
        rise: 0.0,
        accepted: false,
    };
    let strict = LmOptions {
        relative_decrease: None,
        ..LmOptions::DEFAULT
    };
    assert_eq!(run(&mut problem, &strict).stop, StopReason::LambdaExhausted);
    assert!(!problem.accepted);
    let equal = LmOptions {
        accept_equal: true,
        max_iterations: 2,
        ..strict
    };
    let report = run(&mut problem, &equal);
    assert!(problem.accepted);
    assert_eq!(
        (report.stop, report.iterations),
        (StopReason::MaxIterations, 2)
    );
    // With the relative-decrease test, no decrease at all ends the fit at once.
    let report = run(
        &mut problem,
        &LmOptions {
            accept_equal: true,
            ..LmOptions::DEFAULT
        },
    );
    assert_eq!(
        (report.stop, report.iterations),
        (StopReason::SmallDecrease, 1)
    );
}

/// A problem whose cost is undefined (non-finite) for `x < 0`, with its minimum at `x = −1`
/// beyond that edge; fails to linearise after `fail_after` accepted steps.
struct Bounded {
    x: f64,
    accepted: usize,
    fail_after: usize,
}

impl Problem<1> for Bounded {
    type Error = &'static str;

    fn normal_equations(&mut self) -> Result<NormalEquations<1>, &'static str> {
        if self.accepted >= self.fail_after {
            return Err("cannot linearise");
        }
        let r = self.x + 1.0;
        Ok(NormalEquations::new(
            SMatrix::<f64, 1, 1>::new(1.0),
            SVector::<f64, 1>::new(r),
            r * r,
        ))
    }

    fn cost_after(&mut self, step: &SVector<f64, 1>) -> f64 {
        let x = self.x + step[0];
        if x < 0.0 {
            f64::INFINITY
        } else {
            (x + 1.0).powi(2)
        }
    }

    fn accept(&mut self, step: &SVector<f64, 1>, _evaluated: bool) -> Result<(), &'static str> {
        self.x += step[0];
        self.accepted += 1;
        Ok(())
    }
}

#[test]
fn steps_out_of_the_domain_are_rejected() {
    let mut problem = Bounded {
        x: 4.0,
        accepted: 0,
        fail_after: usize::MAX,
    };
    let report = minimize(&mut problem, &LmOptions::DEFAULT);
    // Damped steps approach the edge x = 0 but never cross it.
    assert!(problem.x >= 0.0 && problem.x < 1e-3, "{}", problem.x);
    assert!(report.is_ok_and(|r| r.iterations > 1 && r.cost.is_finite()));
}

#[test]
fn an_error_ends_the_fit_with_the_last_accepted_parameters() {
    let mut problem = Bounded {
        x: 4.0,
        accepted: 0,
        fail_after: 1,
    };
    assert_eq!(
        minimize(&mut problem, &LmOptions::DEFAULT),
        Err("cannot linearise")
    );
    assert_eq!(problem.accepted, 1);
    assert!(problem.x < 4.0 && problem.x >= 0.0);
}

#[test]
fn damping_adds_to_the_diagonal_as_documented() {
    let normal = NormalEquations::new(
        SMatrix::<f64, 2, 2>::new(4.0, 0.1, 0.1, 0.0),
        SVector::<f64, 2>::new(1.0, 2.0),
        1.0,
    );
    let solve = |m: SMatrix<f64, 2, 2>| m.cholesky().map(|c| c.solve(&-normal.jtr));
    let expect = |m: SMatrix<f64, 2, 2>| {
        let step = solve(m);
        assert!(step.is_some(), "{m} is positive definite");
        step
    };
    // Marquardt: 4 + 0.5·4 and 0 + 0.5·max(0, 0.25).
    let marquardt = Damping::Marquardt { floor: 0.25 };
    assert_eq!(
        normal.damped_step(0.5, marquardt),
        expect(SMatrix::<f64, 2, 2>::new(6.0, 0.1, 0.1, 0.125))
    );
    // Without a floor the zero diagonal stays zero: not positive definite.
    assert_eq!(
        normal.damped_step(0.5, Damping::Marquardt { floor: 0.0 }),
        None
    );
    assert_eq!(
        normal.damped_step(0.5, Damping::Levenberg),
        expect(SMatrix::<f64, 2, 2>::new(4.5, 0.1, 0.1, 0.5))
    );
    // A separate damping scale replaces the diagonal.
    let scaled = normal.with_damping_scale(SVector::<f64, 2>::new(2.0, 8.0));
    assert_eq!(
        scaled.damped_step(0.5, marquardt),
        expect(SMatrix::<f64, 2, 2>::new(5.0, 0.1, 0.1, 4.0))
    );
}

/// Normal equations at an infinite cost, and every trial infinite or NaN too.
struct Unbounded {
    trial: f64,
    accepted: bool,
}

impl Problem<1> for Unbounded {
    type Error = Infallible;

    fn normal_equations(&mut self) -> Result<NormalEquations<1>, Infallible> {
        Ok(NormalEquations::new(
            SMatrix::<f64, 1, 1>::new(1.0),
            SVector::<f64, 1>::new(1.0),
            f64::INFINITY,
        ))
    }

    fn cost_after(&mut self, _step: &SVector<f64, 1>) -> f64 {
        self.trial
    }

    fn accept(&mut self, _step: &SVector<f64, 1>, _evaluated: bool) -> Result<(), Infallible> {
        self.accepted = true;
        Ok(())
    }
}

#[test]
fn a_non_finite_trial_is_never_accepted() {
    let options = LmOptions {
        accept_equal: true,
        flat_tolerance: Some(1e-13),
        ..LmOptions::DEFAULT
    };
    for trial in [f64::INFINITY, f64::NAN] {
        let mut problem = Unbounded {
            trial,
            accepted: false,
        };
        let report = run(&mut problem, &options);
        assert!(!problem.accepted, "{trial}");
        assert_eq!(report.stop, StopReason::LambdaExhausted, "{trial}");
    }
}
