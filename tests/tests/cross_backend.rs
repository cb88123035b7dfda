//! Backends against each other: where two both solve a step, their objectives agree.
//!
//! Tolerance 1e-6·(1 + |f|) where the barrier is inactive at both solutions (the step is then a
//! strictly convex QP with a unique minimiser and every backend is KKT-accurate to better than
//! that); where it is active the step is nonconvex and only feasibility of both answers is
//! required (see `check_backends_agree`). The number of such local-optimum disagreements is
//! printed (run with --nocapture).

use solvers::conformance::{check_backends_agree, check_backends_agree_with};

fn pair(a: &'static str, b: &'static str) {
    let ma = move || isotruss_tests::make(a);
    let mb = move || isotruss_tests::make(b);
    let n = check_backends_agree(&ma, &mb, 1e-6);
    println!("{a} vs {b}: {n} barrier-active steps ended at different local optima");
}

#[test]
fn sqp_clarabel_agrees_with_nlopt_slsqp() {
    pair(solvers::SQP_CLARABEL, solvers::NLOPT_SLSQP);
}

#[test]
fn osqp_linearised_agrees_with_sqp_clarabel() {
    pair(solvers::OSQP_LINEARISED, solvers::SQP_CLARABEL);
}

/// argmin on the planar trusses only, 3 cases, as in its conformance instantiation
/// (tests/tests/conformance.rs): its barrier-active steps on lattices and 3D trusses take it
/// minutes each.
#[test]
fn argmin_agrees_with_nlopt_slsqp() {
    let ma = || isotruss_tests::make(solvers::ARGMIN);
    let mb = || isotruss_tests::make(solvers::NLOPT_SLSQP);
    let suite = solvers::conformance::Suite {
        cases: 3,
        skip_trusses: &["lattice", "octahedron"],
        ..Default::default()
    };
    let n = check_backends_agree_with(&ma, &mb, 1e-6, &suite);
    println!("argmin vs nlopt-slsqp: {n} barrier-active steps ended at different local optima");
}

#[test]
fn every_registered_backend_is_tested() {
    assert_eq!(solvers::available(), solvers::ALL_BACKENDS.to_vec());
}
