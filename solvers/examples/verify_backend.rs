//! Verify a backend of your own with the exported conformance suite (cargo feature
//! `conformance`). Here the "new" backend is plain SLSQP without Hessian scaling — the
//! paper's configuration — wrapped as a third party would wrap theirs. In a test file of
//! your crate, `solvers::conformance_suite!(my_backend, || Box::new(MyBackend::new()))`
//! generates one `#[test]` per property instead.
//!
//! Run: `cargo run --release -p truss-solvers --features conformance --example verify_backend`

use solvers::conformance;
use solvers::nlopt_slsqp::NloptSlsqp;
use solvers::truss_opt::{NlpProblem, NlpSolver, RawSolution, Result, SolverSettings};
use truss_model::nalgebra::DVector;

/// A third-party backend: delegates to NLopt's SLSQP with the Hessian scaling off.
struct PlainSlsqp(NloptSlsqp);

impl NlpSolver for PlainSlsqp {
    fn name(&self) -> &str {
        "plain-slsqp"
    }
    fn settings(&self) -> &SolverSettings {
        self.0.settings()
    }
    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution> {
        self.0.solve_raw(problem, start)
    }
}

fn make() -> Box<dyn NlpSolver> {
    Box::new(PlainSlsqp(
        NloptSlsqp::new(SolverSettings::default()).with_hessian_scaling(false),
    ))
}

fn main() {
    // Each check runs PROPTEST_CASES cases (default 16) and panics with the failing case.
    conformance::check_broken_rollers_still(&make);
    println!("broken rollers stay still: ok");
    conformance::check_barrier_invariance(&make);
    println!("barrier invariance: ok");
    conformance::check_constraints_hold(&make);
    println!("constraints hold: ok");
    conformance::check_agrees_with_oracle(&make);
    println!("agrees with the KKT oracle: ok");
    conformance::check_infeasible_reported(&make);
    println!("infeasible steps reported: ok");
    for p in [
        conformance::hs21(),
        conformance::hs35(),
        conformance::hs71(),
    ] {
        if conformance::check_classical(&make, &p) {
            println!("{}: optimum reached", p.name);
        }
    }
}
