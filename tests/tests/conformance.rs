//! The conformance suite, unchanged, against every backend.

solvers::conformance_suite!(sqp_clarabel, || isotruss_tests::make(solvers::SQP_CLARABEL));
solvers::conformance_suite!(osqp_linearised, || isotruss_tests::make(
    solvers::OSQP_LINEARISED
));
solvers::conformance_suite!(argmin, || isotruss_tests::make(solvers::ARGMIN));
solvers::conformance_suite!(nlopt_slsqp, || isotruss_tests::make(solvers::NLOPT_SLSQP));
