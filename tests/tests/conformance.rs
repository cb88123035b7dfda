//! The conformance suite against every backend.
//!
//! argmin runs fewer cases: under the kinematic prediction every barrier evaluation realises
//! the predicted lengths, and argmin's augmented Lagrangian evaluates the barrier far more
//! often than the SQP methods (and runs to its iteration cap on steps it cannot solve), so
//! that the default case count does not fit the suite's CI budget for it.

solvers::conformance_suite!(sqp_clarabel, || isotruss_tests::make(solvers::SQP_CLARABEL));
solvers::conformance_suite!(osqp_linearised, || isotruss_tests::make(
    solvers::OSQP_LINEARISED
));
solvers::conformance_suite!(
    argmin,
    || isotruss_tests::make(solvers::ARGMIN),
    solvers::conformance::Suite {
        cases: 3,
        ..Default::default()
    }
);
solvers::conformance_suite!(nlopt_slsqp, || isotruss_tests::make(solvers::NLOPT_SLSQP));
