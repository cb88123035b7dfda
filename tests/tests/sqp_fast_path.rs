//! The sqp-clarabel fast path (the equality-constrained QP accepted without Clarabel when it
//! leaves every inequality and the barrier inactive) against the full method, on conformance
//! scenarios drawn from the suite's own strategy with a fixed seed.
//!
//! Where the fast path is taken, both answers are the unique minimiser of a strictly convex
//! QP (docs of `solvers::sqp_clarabel`): the full method reaches it through Clarabel, run to
//! residuals of 1e-10, the fast path by a direct solve. They must agree to 1e-9 in ẋ
//! (relative to max(1, ‖ẋ‖∞)) and in the objective (relative to 1 + |f|), and both must be
//! Solved. Where the barrier binds (the scenario's `barrier_active`, decided by the exact
//! KKT oracle), the fast path must never be taken.
//!
//! The barrier's inactivity certificate (a Weyl bound standing in for the spectrum of R(x⁺),
//! `truss_opt::Barrier`, module docs) must change nothing: the same solver run through a view
//! of the problem that offers no certificate returns the same answer bit for bit, and the
//! certificate is valid (at or below every barrier row evaluated at the answer).

use nalgebra::{DMatrix, DVector};
use solvers::conformance::Scenario;
use solvers::sqp_clarabel::SqpClarabel;
use solvers::truss_opt::{
    stationarity_with, NlpProblem, NlpSolver, OptError, Problem, SolverSettings, Status,
};

fn settings_verify_tol() -> f64 {
    SolverSettings::default().verify_tol
}

/// The problem without its certificate: every method but `nonlinear_lower_bound` (left at the
/// trait's default, no proof) forwarded.
struct NoCertificate<'a>(&'a Problem<'a>);

impl NlpProblem for NoCertificate<'_> {
    fn num_vars(&self) -> usize {
        self.0.num_vars()
    }
    fn p(&self) -> &DMatrix<f64> {
        NlpProblem::p(self.0)
    }
    fn q(&self) -> &DVector<f64> {
        NlpProblem::q(self.0)
    }
    fn a_eq(&self) -> &DMatrix<f64> {
        NlpProblem::a_eq(self.0)
    }
    fn b_eq(&self) -> &DVector<f64> {
        NlpProblem::b_eq(self.0)
    }
    fn a_ineq(&self) -> &DMatrix<f64> {
        NlpProblem::a_ineq(self.0)
    }
    fn b_ineq(&self) -> &DVector<f64> {
        NlpProblem::b_ineq(self.0)
    }
    fn num_nonlinear(&self) -> usize {
        NlpProblem::num_nonlinear(self.0)
    }
    fn nonlinear(
        &self,
        z: &DVector<f64>,
        g: &mut DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> Result<(), OptError> {
        NlpProblem::nonlinear(self.0, z, g, jac)
    }
}

#[test]
fn the_barrier_certificate_changes_no_answer_and_is_valid() -> Result<(), Box<dyn std::error::Error>>
{
    let settings = SolverSettings::default();
    let margin = 10.0 * settings.feas_tol;
    let mut with = SqpClarabel::new(settings);
    let mut without = SqpClarabel::new(settings);
    let (mut certified, mut compared) = (0, 0);
    for s in drawn() {
        if s.barrier_active {
            continue;
        }
        let problem = s.problem()?;
        let start = DVector::zeros(problem.num_vars());
        let a = with.solve_raw(&problem, &start)?;
        let b = without.solve_raw(&NoCertificate(&problem), &start)?;
        compared += 1;
        let bits = |z: &DVector<f64>| z.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.z), bits(&b.z), "{s:?}");
        assert_eq!((a.status, a.iterations), (b.status, b.iterations), "{s:?}");
        assert_eq!(a.multipliers, b.multipliers, "{s:?}");
        // The verification's KKT measure skips the rows the certificate proves inactive: the
        // same measure bit for bit.
        let (tol, kkt_tol) = (
            10.0 * settings_verify_tol(),
            SolverSettings::default().kkt_tol,
        );
        let ka = stationarity_with(&problem, &a.z, tol, a.multipliers.as_ref(), kkt_tol)?;
        let kb = stationarity_with(
            &NoCertificate(&problem),
            &a.z,
            tol,
            a.multipliers.as_ref(),
            kkt_tol,
        )?;
        assert_eq!(ka.residual.to_bits(), kb.residual.to_bits(), "{s:?}");
        assert_eq!(ka, kb, "{s:?}");
        // Valid: the bound is at or below every barrier row evaluated at the answer.
        if let Some(bound) = problem.nonlinear_lower_bound(&a.z)? {
            let m = NlpProblem::num_nonlinear(&problem);
            let (mut g, mut jac) = (DVector::zeros(m), DMatrix::zeros(m, problem.num_vars()));
            NlpProblem::nonlinear(&problem, &a.z, &mut g, &mut jac)?;
            assert!(
                g.iter().all(|&gj| gj >= bound),
                "bound {bound} above g = {g}: {s:?}"
            );
            if bound >= margin {
                certified += 1;
            }
        }
    }
    println!("{certified} of {compared} barrier-inactive scenarios certified at their answer");
    // 31 of 31 with this seed (23 with the Frobenius norm alone).
    assert!(
        certified * 10 >= compared * 9,
        "certificate proved inactivity on {certified} of {compared} scenarios only"
    );
    Ok(())
}

/// Scenarios drawn. Of 120 drawn with this seed, 67 took the fast path and 53 had the
/// barrier binding; the binding ones cost about a second each to solve, so only the first
/// [`ACTIVE_CASES`] of them are solved.
const CASES: usize = 60;
/// Barrier-binding scenarios solved (each must not take the fast path).
const ACTIVE_CASES: usize = 6;

fn drawn() -> Vec<Scenario> {
    isotruss_tests::fixed_draw(CASES, usize::MAX, |_| true)
}

#[test]
fn fast_path_equals_the_full_method_and_is_not_taken_when_the_barrier_binds(
) -> Result<(), Box<dyn std::error::Error>> {
    let mut fast = SqpClarabel::new(SolverSettings::default());
    let mut full = SqpClarabel::new(SolverSettings::default()).with_fast_path(false);
    let (mut taken, mut active, mut worst_z, mut worst_f) = (0, 0, 0.0_f64, 0.0_f64);
    for s in drawn() {
        if s.barrier_active && active >= ACTIVE_CASES {
            continue;
        }
        let problem = s.problem()?;
        let before = fast.fast_path_solves();
        let a = fast.solve(&problem, None)?;
        let used = fast.fast_path_solves() > before;
        if s.barrier_active {
            active += 1;
            assert!(!used, "fast path taken with the barrier binding: {s:?}");
            continue;
        }
        let b = full.solve(&problem, None)?;
        assert_eq!(full.fast_path_solves(), 0);
        if !used {
            continue;
        }
        taken += 1;
        assert_eq!(a.status, Status::Solved, "{s:?}");
        assert_eq!(
            b.status,
            Status::Solved,
            "full method on a fast-path case: {s:?}"
        );
        let dz = (&a.xdot - &b.xdot).amax() / b.xdot.amax().max(1.0);
        let df = (a.objective - b.objective).abs() / (1.0 + b.objective.abs());
        worst_z = worst_z.max(dz);
        worst_f = worst_f.max(df);
        assert!(dz <= 1e-9 && df <= 1e-9, "ẋ {dz:.2e}, f {df:.2e}: {s:?}");
        assert_eq!(a.iterations, b.iterations, "{s:?}");
    }
    println!(
        "{taken} of {CASES} scenarios on the fast path, {active} with the barrier binding; \
         worst relative difference ẋ {worst_z:.2e}, objective {worst_f:.2e}"
    );
    // The property is not vacuous on either side.
    assert!(taken >= 10, "fast path taken on {taken} scenarios only");
    assert_eq!(active, ACTIVE_CASES, "barrier-active scenarios");
    Ok(())
}
