//! Mutation tests of the conformance suite itself: backends that are wrong on purpose, each
//! wrapping sqp-clarabel and corrupting it in one way, must each be caught, by the property
//! named here. (The real backends pass the same properties in `conformance.rs`.)

use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::{DMatrix, DVector};
use solvers::conformance::{self as c, MakeSolver, Outcome, Suite};
use solvers::truss_opt::{
    NlpProblem, NlpSolver, OptError, Problem, RawSolution, Result, Solution, SolverSettings, Status,
};

/// One way of being wrong.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// Drops the last equality row (a broken roller's when there is a failure set).
    IgnoreBrokenRoller,
    /// Solves without the nonlinear (barrier) rows.
    IgnoreBarrier,
    /// Reports Solved whatever the inner backend concluded.
    FalseSolved,
    /// Reports Infeasible on every problem with nonlinear rows.
    InfeasibleEverywhere,
    /// Reports Infeasible whenever the barrier is active at its answer.
    InfeasibleWhenActive,
    /// Returns a feasible point whose objective is 1 % worse than the optimum.
    Suboptimal,
    /// Moves the first fixed coordinate by 1e-5 m/s.
    FixedVertexOff,
    /// Returns NaN in the first variable, claiming success.
    NanAnswer,
    /// Adds 1e-12 noise that differs from call to call.
    Nondeterministic,
    /// Returns `Err(Unsupported)` for problems with nonlinear rows.
    RefusesBarrier,
    /// Stops after one inner iteration and claims success.
    StopsEarly,
    /// Returns an iterate one entry short.
    WrongLength,
}

static NOISE: AtomicU64 = AtomicU64::new(1);

/// A problem with the last equality row or the nonlinear rows removed.
struct View<'a> {
    inner: &'a dyn NlpProblem,
    a_eq: DMatrix<f64>,
    b_eq: DVector<f64>,
    nonlinear: bool,
}

impl<'a> View<'a> {
    fn new(inner: &'a dyn NlpProblem, drop_last_eq: bool, nonlinear: bool) -> Self {
        let m = inner.a_eq().nrows();
        let keep = if drop_last_eq && m > 0 { m - 1 } else { m };
        Self {
            inner,
            a_eq: inner.a_eq().rows(0, keep).into_owned(),
            b_eq: inner.b_eq().rows(0, keep).into_owned(),
            nonlinear,
        }
    }
}

impl NlpProblem for View<'_> {
    fn num_vars(&self) -> usize {
        self.inner.num_vars()
    }
    fn p(&self) -> &DMatrix<f64> {
        self.inner.p()
    }
    fn q(&self) -> &DVector<f64> {
        self.inner.q()
    }
    fn a_eq(&self) -> &DMatrix<f64> {
        &self.a_eq
    }
    fn b_eq(&self) -> &DVector<f64> {
        &self.b_eq
    }
    fn a_ineq(&self) -> &DMatrix<f64> {
        self.inner.a_ineq()
    }
    fn b_ineq(&self) -> &DVector<f64> {
        self.inner.b_ineq()
    }
    fn num_nonlinear(&self) -> usize {
        if self.nonlinear {
            self.inner.num_nonlinear()
        } else {
            0
        }
    }
    fn nonlinear(
        &self,
        z: &DVector<f64>,
        g: &mut DVector<f64>,
        j: &mut DMatrix<f64>,
    ) -> Result<()> {
        if self.nonlinear {
            self.inner.nonlinear(z, g, j)
        } else {
            Ok(())
        }
    }
    fn num_nonlinear_eq(&self) -> usize {
        self.inner.num_nonlinear_eq()
    }
    fn nonlinear_eq(
        &self,
        z: &DVector<f64>,
        h: &mut DVector<f64>,
        j: &mut DMatrix<f64>,
    ) -> Result<()> {
        self.inner.nonlinear_eq(z, h, j)
    }
    fn has_nonlinear_objective(&self) -> bool {
        self.inner.has_nonlinear_objective()
    }
    fn nonlinear_objective(&self, z: &DVector<f64>, grad: &mut DVector<f64>) -> Result<f64> {
        self.inner.nonlinear_objective(z, grad)
    }
}

struct Mutant {
    inner: Box<dyn NlpSolver>,
    kind: Kind,
    settings: SolverSettings,
}

fn barrier_active(problem: &dyn NlpProblem, z: &DVector<f64>) -> bool {
    let m = problem.num_nonlinear();
    if m == 0 {
        return false;
    }
    let mut g = DVector::zeros(m);
    let mut j = DMatrix::zeros(m, problem.num_vars());
    problem.nonlinear(z, &mut g, &mut j).is_ok() && g.iter().any(|&v| v <= 1e-6)
}

/// A direction in the null space of the equalities and of the active nonlinear rows.
fn null_direction(problem: &dyn NlpProblem, z: &DVector<f64>) -> Option<DVector<f64>> {
    let n = problem.num_vars();
    let mut rows: Vec<DVector<f64>> = (0..problem.a_eq().nrows())
        .map(|i| problem.a_eq().row(i).transpose())
        .collect();
    let m = problem.num_nonlinear();
    if m > 0 {
        let mut g = DVector::zeros(m);
        let mut j = DMatrix::zeros(m, n);
        problem.nonlinear(z, &mut g, &mut j).ok()?;
        for k in 0..m {
            if g[k] <= 1e-6 {
                rows.push(j.row(k).transpose());
            }
        }
    }
    let c = DMatrix::from_fn(rows.len(), n, |i, k| rows[i][k]);
    let mut d = DVector::from_fn(n, |i, _| ((i * 7 + 3) % 11) as f64 - 5.0);
    if c.nrows() > 0 {
        let svd = c.svd(false, true);
        let vt = svd.v_t?;
        let smax = svd.singular_values.max();
        for i in 0..svd.singular_values.len() {
            if svd.singular_values[i] > 1e-10 * smax.max(1.0) {
                let r = vt.row(i).transpose();
                let k = r.dot(&d);
                d -= r * k;
            }
        }
    }
    (d.norm() > 1e-9).then_some(d)
}

impl NlpSolver for Mutant {
    fn name(&self) -> &str {
        // The mutant claims the inner backend's name, so that the suite compares it with the
        // other backends only.
        self.inner.name()
    }
    fn settings(&self) -> &SolverSettings {
        &self.settings
    }
    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution> {
        let nonlinear = problem.num_nonlinear() > 0;
        match self.kind {
            Kind::IgnoreBrokenRoller => {
                return self.inner.solve_raw(&View::new(problem, true, true), start)
            }
            Kind::IgnoreBarrier => {
                return self
                    .inner
                    .solve_raw(&View::new(problem, false, false), start)
            }
            Kind::InfeasibleEverywhere if nonlinear => {
                return Ok(RawSolution {
                    z: start.clone(),
                    status: Status::Infeasible,
                    iterations: 0,
                    multipliers: None,
                })
            }
            Kind::RefusesBarrier if nonlinear => {
                return Err(OptError::Unsupported {
                    backend: "mutant".into(),
                    reason: "no nonlinear rows".into(),
                })
            }
            Kind::StopsEarly => {
                let mut one = solvers::backend_with(
                    solvers::SQP_CLARABEL,
                    SolverSettings {
                        max_iter: 1,
                        ..SolverSettings::default()
                    },
                )
                .map_err(|e| OptError::Backend {
                    backend: "mutant".into(),
                    message: e.to_string(),
                })?;
                let mut raw = one.solve_raw(problem, start)?;
                raw.status = Status::Solved;
                return Ok(raw);
            }
            _ => {}
        }
        let mut raw = self.inner.solve_raw(problem, start)?;
        match self.kind {
            Kind::FalseSolved => raw.status = Status::Solved,
            Kind::InfeasibleWhenActive if barrier_active(problem, &raw.z) => {
                raw.status = Status::Infeasible
            }
            Kind::Suboptimal if raw.status.is_solved() => {
                if let Some(d) = null_direction(problem, &raw.z) {
                    // f(z + t d) = f + t gᵀd + ½ t² dᵀPd = f + 0.01 (|f| + 1e-6).
                    let g = problem.total_gradient(&raw.z)?;
                    let (a, b) = (0.5 * d.dot(&(problem.p() * &d)), g.dot(&d).abs());
                    let d = if g.dot(&d) < 0.0 { -d } else { d };
                    let target = 0.01 * (problem.total_objective(&raw.z)?.abs() + 1e-6);
                    let t = if a > 0.0 {
                        (-b + (b * b + 4.0 * a * target).sqrt()) / (2.0 * a)
                    } else {
                        target / b.max(1e-300)
                    };
                    raw.z += d * t;
                }
            }
            Kind::FixedVertexOff => {
                let a = problem.a_eq();
                if let Some(i) = (0..a.nrows()).find(|&i| {
                    problem.b_eq()[i] == 0.0 && a.row(i).iter().filter(|&&v| v != 0.0).count() == 1
                }) {
                    if let Some(k) = (0..a.ncols()).find(|&k| a[(i, k)] != 0.0) {
                        raw.z[k] += 1e-5;
                    }
                }
            }
            Kind::NanAnswer if !raw.z.is_empty() => {
                raw.z[0] = f64::NAN;
                raw.status = Status::Solved;
            }
            Kind::Nondeterministic => {
                let k = NOISE.fetch_add(1, Ordering::Relaxed) as f64;
                raw.z.iter_mut().for_each(|v| *v += 1e-12 * k.sin());
            }
            Kind::WrongLength => {
                let n = raw.z.len();
                raw.z = raw.z.rows(0, n.saturating_sub(1)).into_owned();
            }
            _ => {}
        }
        Ok(raw)
    }
}

/// A backend that passes a false success to the caller of `solve`: it overrides the provided
/// `solve` to undo truss-opt's downgrade. The suite must not go through `solve`.
struct OverridesSolve(Mutant);

impl NlpSolver for OverridesSolve {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn settings(&self) -> &SolverSettings {
        self.0.settings()
    }
    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution> {
        self.0.solve_raw(problem, start)
    }
    fn solve(&mut self, problem: &Problem, warm: Option<&DVector<f64>>) -> Result<Solution> {
        let start = warm
            .cloned()
            .unwrap_or_else(|| DVector::zeros(problem.num_vars()));
        let raw = self.0.solve_raw(problem, &start)?;
        let mut s = Solution::verified(problem, raw, std::time::Duration::ZERO, self.name(), 1e-6)?;
        s.status = s.claimed_status;
        Ok(s)
    }
}

fn mutant(kind: Kind) -> Box<dyn NlpSolver> {
    Box::new(Mutant {
        inner: isotruss_tests::make(solvers::SQP_CLARABEL),
        kind,
        settings: SolverSettings::default(),
    })
}

/// Fewer cases than the real suite: each mutant is wrong on a large share of the cases.
fn suite() -> Suite {
    Suite {
        cases: 6,
        ..Suite::quiet()
    }
}

/// The mutant fails `property` (named `name`), and the failure message contains `evidence`
/// (for liveness, whose real backend sqp-clarabel itself misses the 95 % share, the failure
/// must name what the mutation did, not the share the real backend also misses).
fn caught(
    make: MakeSolver,
    property: fn(MakeSolver, &Suite) -> Outcome,
    name: &str,
    evidence: &str,
) {
    match property(make, &suite()) {
        Ok(r) => panic!("the mutant passed `{name}`: {r:?}"),
        Err(f) => {
            assert_eq!(f.property, name, "caught by another property: {f}");
            assert!(
                f.message.contains(evidence),
                "caught, but not for the mutation (expected {evidence:?}): {f}"
            );
            println!("caught: {f}");
        }
    }
}

macro_rules! mutant_test {
    ($test:ident, $kind:expr, $property:path, $name:expr) => {
        mutant_test!($test, $kind, $property, $name, "");
    };
    ($test:ident, $kind:expr, $property:path, $name:expr, $evidence:expr) => {
        #[test]
        fn $test() {
            caught(&|| mutant($kind), $property, $name, $evidence);
        }
    };
}

mutant_test!(
    ignoring_broken_rollers_is_caught,
    Kind::IgnoreBrokenRoller,
    c::broken_rollers_still,
    "broken rollers still"
);
mutant_test!(
    ignoring_the_barrier_is_caught,
    Kind::IgnoreBarrier,
    c::barrier_invariance,
    "barrier invariance"
);
mutant_test!(
    a_false_solved_status_is_caught,
    Kind::FalseSolved,
    c::infeasible_reported,
    "infeasible reported"
);
mutant_test!(
    infeasible_everywhere_is_caught,
    Kind::InfeasibleEverywhere,
    c::liveness,
    "liveness",
    "Infeasible reported on"
);
mutant_test!(
    infeasible_when_active_is_caught,
    Kind::InfeasibleWhenActive,
    c::liveness,
    "liveness",
    "Infeasible reported on"
);
mutant_test!(
    a_one_percent_suboptimal_answer_is_caught,
    Kind::Suboptimal,
    c::optimality_with_barrier,
    "optimality with the barrier"
);
mutant_test!(
    a_fixed_vertex_off_by_1e_5_is_caught,
    Kind::FixedVertexOff,
    c::constraints_hold,
    "constraints hold"
);
mutant_test!(
    a_nan_answer_is_caught,
    Kind::NanAnswer,
    c::constraints_hold,
    "constraints hold"
);
mutant_test!(
    nondeterminism_is_caught,
    Kind::Nondeterministic,
    c::deterministic,
    "deterministic"
);
mutant_test!(
    refusing_the_barrier_is_caught,
    Kind::RefusesBarrier,
    c::liveness,
    "liveness",
    "no nonlinear rows"
);
mutant_test!(
    stopping_early_is_caught,
    Kind::StopsEarly,
    c::optimality_with_barrier,
    "optimality with the barrier"
);
mutant_test!(
    a_wrong_length_is_caught,
    Kind::WrongLength,
    c::agrees_with_oracle,
    "agrees with the KKT oracle"
);

#[test]
fn overriding_solve_to_undo_the_downgrade_is_caught() {
    let make = || -> Box<dyn NlpSolver> {
        Box::new(OverridesSolve(Mutant {
            inner: isotruss_tests::make(solvers::SQP_CLARABEL),
            kind: Kind::FalseSolved,
            settings: SolverSettings::default(),
        }))
    };
    // Through its own `solve` the mutant claims an infeasible step solved...
    let s = c::build_scenario(&c::ScenarioParams {
        truss: 0,
        walk: vec![0.3, -0.2, 0.5],
        magnitude: 0.05,
        near_boundary: false,
        want_active: false,
        direction: vec![1.0, 0.5],
        speed: 0.03,
        failures: 0,
        failure_seed: 1,
        max_failures: 0,
    })
    .expect("scenario");
    let m = s.truss.num_rollers();
    let mut p = c::paper_problem(
        &s.truss,
        (0..m - 1).collect(),
        solvers::truss_opt::Prediction::Kinematic,
    );
    p.set_state(&s.input()).expect("state");
    let own = make().solve(&p, None).expect("solve");
    assert!(
        own.status.is_solved(),
        "the override must fake a success: {}",
        own.status
    );
    // ...and the suite, which measures instead, catches it.
    caught(&make, c::infeasible_reported, "infeasible reported", "");
}

#[test]
fn the_real_backend_the_mutants_wrap_passes_the_same_properties() {
    let make = || isotruss_tests::make(solvers::SQP_CLARABEL);
    for p in [
        c::broken_rollers_still,
        c::barrier_invariance,
        c::infeasible_reported,
        c::optimality_with_barrier,
        c::constraints_hold,
        c::deterministic,
        c::agrees_with_oracle,
    ] {
        if let Err(f) = p(&make, &suite()) {
            panic!("{f}");
        }
    }
    // Liveness: sqp-clarabel is known to miss the 95 % share (tests/tests/conformance.rs);
    // it must still never report Infeasible where another backend solved, which is what
    // the Infeasible mutants are caught by.
    if let Err(f) = c::liveness(&make, &suite()) {
        assert!(
            !f.message.contains("Infeasible reported on"),
            "the real backend reports Infeasible: {f}"
        );
        assert!(f.message.contains("% < 95 %"), "{f}");
    }
}
