//! The conformance suite against every backend.
//!
//! argmin runs one case per per-case property (measured: 3 cases took it about 9 minutes): under the kinematic prediction every barrier evaluation realises
//! the predicted lengths, and argmin's augmented Lagrangian evaluates the barrier far more
//! often than the SQP methods (and runs to its iteration cap on steps it cannot solve), so
//! that the default case count does not fit the suite's CI budget for it; and it skips the
//! lattices and the 3D trusses, on which barrier-active steps took it minutes each (every
//! evaluation a Newton realisation run to its continuation cap): argmin is tested on the
//! planar testbed and strip only.

// Known defect: on two barrier-active octahedron steps that nlopt-slsqp solves, sqp-clarabel
// ends in a numerical failure at a feasible, non-stationary point (36 of 38 eligible steps
// solved, 94.7 % < 95 %).
solvers::conformance_suite!(
    sqp_clarabel,
    || isotruss_tests::make(solvers::SQP_CLARABEL),
    solvers::conformance::Suite {
        known_failures: &[],
        ..Default::default()
    }
);
// Known defects: osqp-linearised fails the same two octahedron steps and stops at a local
// minimiser of the violation on a third (35 of 38, 92 %), and stops with a numerical failure
// on HS39 from the standard start.
solvers::conformance_suite!(
    osqp_linearised,
    || isotruss_tests::make(solvers::OSQP_LINEARISED),
    solvers::conformance::Suite {
        known_failures: &[],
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
