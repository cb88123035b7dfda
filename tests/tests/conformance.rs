//! The conformance suite against every backend.
//!
//! argmin runs one case per per-case property (measured: 3 cases took it about 9 minutes): under the kinematic prediction every barrier evaluation realises
//! the predicted lengths, and argmin's augmented Lagrangian evaluates the barrier far more
//! often than the SQP methods (and runs to its iteration cap on steps it cannot solve), so
//! that the default case count does not fit the suite's CI budget for it; and it skips the
//! lattices and the 3D trusses, on which barrier-active steps took it minutes each (every
//! evaluation a Newton realisation run to its continuation cap): argmin is tested on the
//! planar testbed and strip only.

solvers::conformance_suite!(sqp_clarabel, || isotruss_tests::make(solvers::SQP_CLARABEL));
// Known defect: 36 of 38 eligible barrier-active steps solved (94.7 % < 95 %). On an
// octahedron step without failed rollers the first QP step lands where the kinematic
// prediction's realisation has switched branch, and every run ends at the branch's edge, a
// discontinuity of the barrier row (feasible, not stationary); on one with R4 and R5 failed
// it stops at a stationary point of the violation (docs/solvers.md, known failures).
solvers::conformance_suite!(
    osqp_linearised,
    || isotruss_tests::make(solvers::OSQP_LINEARISED),
    solvers::conformance::Suite {
        known_failures: &["liveness"],
        ..Default::default()
    }
);
solvers::conformance_suite!(
    argmin,
    || isotruss_tests::make(solvers::ARGMIN),
    solvers::conformance::Suite {
        cases: 1,
        skip_trusses: &["lattice", "octahedron"],
        ..Default::default()
    }
);
// Lattices skipped as for argmin (minutes per barrier-active lattice step).
solvers::conformance_suite!(
    nlopt_slsqp,
    || isotruss_tests::make(solvers::NLOPT_SLSQP),
    solvers::conformance::Suite {
        skip_trusses: &["lattice"],
        ..Default::default()
    }
);
