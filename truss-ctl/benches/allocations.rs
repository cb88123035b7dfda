//! Heap allocations per control step after warm-up, per backend (the steady-state allocation count of docs/performance.md).
//!
//! This binary (and only this one) installs a counting global allocator
//! (`stats_alloc::StatsAlloc` around the system allocator: the workspace forbids unsafe code,
//! which a `GlobalAlloc` impl needs). For each backend it warms up with 20 steps, then counts
//! the allocation calls (`alloc` + `realloc`) of each of 100 further steps, phase by phase:
//!
//! - `set_state`: `Problem::set_state` (assembly at the state, SVD of R(x_k));
//! - `solve_raw`: the backend call alone, from zero;
//! - `solve`: `NlpSolver::solve` = the backend call + truss-opt's verification and the owned
//!   `Solution`;
//! - `solve_into`: `NlpSolver::solve_into` into one `Solution` kept across steps (the
//!   allocation-free API: the same numbers as `solve`, its buffers reused);
//! - `controller`: `Controller::step` (all of the above plus the controller's bookkeeping),
//!   warm-started from the previous step as in the closed loop, returning a new `ControlStep`;
//! - `step_into`: `Controller::step_into` into one `ControlStep` kept across steps (the
//!   steady state of a control loop; issue 14's target is 0 here).
//!
//! Cases: testbed-2d at the nominal pose and at the near-boundary pose where the DTCBF is
//! active. Only allocations made through Rust's global allocator are seen: C code linked
//! into a backend (NLopt for nlopt-slsqp, the OSQP C library for osqp-linearised) calls
//! `malloc` directly and is counted separately with valgrind (docs/performance.md). Run with
//! `cargo bench -p truss-ctl --bench allocations`.

use stats_alloc::{Region, StatsAlloc, INSTRUMENTED_SYSTEM};
use std::alloc::System;

use nalgebra::DVector;
use truss_ctl::bench::{bench_cases, BenchOptions, StepCase};
use truss_ctl::control::controller::{ControlStep, Controller, ControllerConfig};
use truss_model::Truss;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

const WARMUP: usize = 20;
const STEPS: usize = 100;

/// Allocation calls (alloc + realloc) of `f`.
fn count<R>(f: impl FnOnce() -> R) -> (usize, R) {
    let region = Region::new(GLOBAL);
    let r = f();
    let s = region.change();
    (s.allocations + s.reallocations, r)
}

/// (min, max) of per-step counts.
fn range(v: &[usize]) -> (usize, usize) {
    (
        v.iter().copied().min().unwrap_or(0),
        v.iter().copied().max().unwrap_or(0),
    )
}

fn show(solver: &str, case: &str, phase: &str, v: &[usize]) {
    let (lo, hi) = range(v);
    let per = if lo == hi {
        format!("{lo}")
    } else {
        format!("{lo}..{hi}")
    };
    println!("{solver:<16} {case:<26} {phase:<11} {per:>8} allocations/step");
}

fn case_counts(truss: &Truss, case: &StepCase, config: &ControllerConfig, name: &str) {
    let Ok(mut solver) = solvers::backend(name) else {
        return;
    };
    let Ok(mut problem) = case.problem(truss, config) else {
        println!("{name:<16} {:<26} cannot be assembled", case.label());
        return;
    };
    let input = case.input(config.dt);
    let zero = DVector::zeros(problem.num_vars());
    for _ in 0..WARMUP {
        let _ = problem.set_state(&input);
        let _ = solver.solve(&problem, None);
    }
    let (mut set, mut raw, mut full, mut into) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut kept = truss_opt::Solution::empty();
    let _ = solver.solve_into(&problem, None, &mut kept);
    for _ in 0..STEPS {
        set.push(count(|| problem.set_state(&input).is_ok()).0);
        raw.push(count(|| solver.solve_raw(&problem, &zero).is_ok()).0);
        full.push(count(|| solver.solve(&problem, None).is_ok()).0);
        into.push(count(|| solver.solve_into(&problem, None, &mut kept).is_ok()).0);
    }
    let label = case.label();
    show(name, &label, "set_state", &set);
    show(name, &label, "solve_raw", &raw);
    show(name, &label, "solve", &full);
    show(name, &label, "solve_into", &into);
    let Ok(solver) = solvers::backend(name) else {
        return;
    };
    let Ok(mut controller) = Controller::new(truss, config.clone(), solver, case.failures.clone())
    else {
        return;
    };
    let goal = truss.target_position(&case.x) + &case.velocity * config.dt;
    for _ in 0..WARMUP {
        controller.step(&case.x, &goal);
    }
    let steps: Vec<usize> = (0..STEPS)
        .map(|_| count(|| controller.step(&case.x, &goal).halted).0)
        .collect();
    show(name, &label, "controller", &steps);
    let mut out = ControlStep::empty();
    for _ in 0..WARMUP {
        controller.step_into(&case.x, &goal, &mut out);
    }
    let steps: Vec<usize> = (0..STEPS)
        .map(|_| count(|| controller.step_into(&case.x, &goal, &mut out)).0)
        .collect();
    show(name, &label, "step_into", &steps);
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument selects backends by substring.
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let Ok(truss) = truss_model::named("testbed-2d") else {
        return;
    };
    let mut options = BenchOptions::new(&truss);
    options.failures.clear();
    let cases = match truss_ctl::bench::reference_backend()
        .map_err(|e| e.to_string())
        .and_then(|mut r| bench_cases(&truss, &options, r.as_mut()).map_err(|e| e.to_string()))
    {
        Ok(c) => c,
        Err(e) => {
            eprintln!("testbed-2d: {e}");
            return;
        }
    };
    println!("heap allocation calls per step after {WARMUP} warm-up steps, over {STEPS} steps (min..max)");
    for name in solvers::available() {
        if !filter.is_empty() && !filter.iter().any(|f| name.contains(f.as_str())) {
            continue;
        }
        for case in &cases {
            case_counts(&truss, case, &options.track.controller, name);
        }
    }
}
