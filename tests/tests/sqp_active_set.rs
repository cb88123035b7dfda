//! sqp-clarabel's direct active-set solve of its QP subproblems (module `active` of
//! `solvers::sqp_clarabel`) against the same backend with every QP solved by Clarabel, on the
//! barrier-binding conformance scenarios drawn from the suite's own strategy with a fixed seed.
//!
//! An accepted direct solve is the exact minimiser of the QP, where Clarabel returns an
//! interior-point approximation of it (residuals 1e-10), so the two runs follow slightly
//! different iterates and stop at different points of the SQP's convergence region. Where
//! both end Solved (the independent verification of `NlpSolver::solve` included), their
//! distance is bounded by what that region allows: with both points within `feas_tol` of
//! feasibility and `opt_tol` of stationarity, the difference is of order
//! (opt_tol + feas_tol)·κ, κ the conditioning of the step's reduced Hessian. The test asserts
//! 1e-6 relative in ẋ (about κ ≤ 10³ at the default tolerances) and 1e-7 relative in the
//! objective, and prints the worst differences it saw.
//!
//! Which steps end Solved is not a per-step property of the change: on these nonconvex,
//! nonsmooth steps a rounding-level change of one QP can lengthen or shorten a run that
//! creeps along a coalescing cluster, and a long run can meet the iteration limit. So the
//! count is compared over the sample: the direct solves must solve at least as many steps as
//! Clarabel alone.

use solvers::conformance::Scenario;
use solvers::sqp_clarabel::SqpClarabel;
use solvers::truss_opt::{NlpSolver, SolverSettings, Status};

/// Barrier-binding scenarios compared (each is solved twice; about 15 s in all). With this
/// seed: 36 Solved with the direct solves, 35 with Clarabel alone. Over the first 96 (measured
/// once): 72 against 69; four steps that Clarabel alone ends AlmostSolved are Solved, and one
/// step that Clarabel alone solves in 61 iterations reaches the 100-iteration limit.
const ACTIVE_CASES: usize = 48;

fn barrier_binding() -> Vec<Scenario> {
    isotruss_tests::fixed_draw(ACTIVE_CASES, 2000, |s| s.barrier_active)
}

#[test]
fn direct_qp_solves_agree_with_clarabel_where_the_barrier_binds(
) -> Result<(), Box<dyn std::error::Error>> {
    let mut direct = SqpClarabel::new(SolverSettings::default());
    let mut clarabel = SqpClarabel::new(SolverSettings::default()).with_active_set(false);
    let (mut worst_z, mut worst_f) = (0.0_f64, 0.0_f64);
    let (mut direct_solved, mut clarabel_solved) = (0, 0);
    let cases = barrier_binding();
    assert_eq!(cases.len(), ACTIVE_CASES, "barrier-binding scenarios drawn");
    for s in &cases {
        let problem = s.problem()?;
        let a = direct.solve(&problem, None)?;
        let b = clarabel.solve(&problem, None)?;
        if a.status == Status::Solved {
            direct_solved += 1;
        }
        if b.status == Status::Solved {
            clarabel_solved += 1;
        }
        if a.status != Status::Solved || b.status != Status::Solved {
            println!(
                "{}: {:?} after {} iterations (Clarabel alone: {:?} after {})",
                s.truss_name, a.status, a.iterations, b.status, b.iterations
            );
            continue;
        }
        let dz = (&a.xdot - &b.xdot).amax() / b.xdot.amax().max(1.0);
        let df = (a.objective - b.objective).abs() / (1.0 + b.objective.abs());
        println!(
            "{}: ẋ {dz:.2e}, f {df:.2e}, iterations {} / {}",
            s.truss_name, a.iterations, b.iterations
        );
        worst_z = worst_z.max(dz);
        worst_f = worst_f.max(df);
        assert!(dz <= 1e-6 && df <= 1e-7, "ẋ {dz:.2e}, f {df:.2e}: {s:?}");
    }
    let (solved, declined) = direct.active_set_solves();
    println!(
        "Solved: {direct_solved} with direct QP solves, {clarabel_solved} with Clarabel alone, \
         of {ACTIVE_CASES}; worst relative difference ẋ {worst_z:.2e}, objective {worst_f:.2e}; \
         {solved} QPs solved directly, {declined} handed to Clarabel"
    );
    assert!(
        clarabel_solved * 2 >= ACTIVE_CASES,
        "only {clarabel_solved} compared"
    );
    assert!(
        direct_solved >= clarabel_solved,
        "Solved: {direct_solved} with direct QP solves against {clarabel_solved} with Clarabel alone"
    );
    assert_eq!(clarabel.active_set_solves(), (0, 0));
    // Not vacuous: most QPs of these steps were solved directly.
    assert!(
        solved >= 4 * declined && solved >= ACTIVE_CASES,
        "{solved} direct solves against {declined} declined"
    );
    Ok(())
}
