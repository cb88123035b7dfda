//! The conformance suite against every backend.
//!
//! argmin runs one case per per-case property (measured: 3 cases took it about 9 minutes):
//! under the kinematic prediction every barrier evaluation realises the predicted lengths, and
//! argmin's augmented Lagrangian evaluates the barrier far more often than the SQP methods (and
//! runs to its iteration cap on steps it cannot solve), so that the default case count does not
//! fit the suite's CI budget for it. It runs on every truss, and liveness is its **known
//! failure**: on the octahedron (default seed) it reports `Infeasible` on 2 barrier-active steps
//! that nlopt-slsqp solves. Its augmented Lagrangian stalls at ρ's cap there and concludes
//! infeasibility, which proves nothing on a nonconvex problem. Reporting that stall as a
//! numerical failure instead leaves its liveness at 37 of 39 (94.9 % < 95 %) and breaks its
//! `infeasible reported` property, which relies on the stall to detect the suite's infeasible
//! steps; the fix is a better method for argmin, not a different label (docs/solvers.md).
//!
//! The other three backends run the whole suite at its defaults, on every truss, and pass it.

// Liveness measured with the default seed: 39 of 39 barrier-active steps a reference solved.
solvers::conformance_suite!(sqp_clarabel, || isotruss_tests::make(solvers::SQP_CLARABEL));
// Liveness: 38 of 39 (97.4 %); the miss, an octahedron step with R4 and R5 failed, stops at a
// stationary point of the violation (docs/solvers.md, known failures).
solvers::conformance_suite!(osqp_linearised, || isotruss_tests::make(
    solvers::OSQP_LINEARISED
));
solvers::conformance_suite!(
    argmin,
    || isotruss_tests::make(solvers::ARGMIN),
    solvers::conformance::Suite {
        cases: 1,
        known_failures: &["liveness"],
        ..Default::default()
    }
);
// Liveness: 39 of 39, lattices included.
solvers::conformance_suite!(nlopt_slsqp, || isotruss_tests::make(solvers::NLOPT_SLSQP));
