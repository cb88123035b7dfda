//! The conformance suite, unchanged, against every backend.

solvers::conformance_suite!(sqp_clarabel, || isotruss_tests::make("sqp-clarabel"));
solvers::conformance_suite!(osqp_linearised, || isotruss_tests::make("osqp-linearised"));
solvers::conformance_suite!(argmin, || isotruss_tests::make("argmin"));
solvers::conformance_suite!(nlopt_slsqp, || isotruss_tests::make("nlopt-slsqp"));
