//! Heap allocations of the verification once warm (issue 14, item 4): verifying a backend's
//! answer into a reused `Solution` (`Solution::verified_with_into`) on testbed-2d with the
//! paper's default pieces allocates nothing of its own.
//!
//! This binary (and only this one) installs a counting global allocator
//! (`stats_alloc::StatsAlloc` around the system allocator, as truss-ctl's allocation bench):
//! the counter is global, so every assertion is in one test.

mod common;

use std::alloc::System;
use std::time::Duration;

use common::{default_problem, state, Fixed, Mode};
use nalgebra::DVector;
use stats_alloc::{Region, StatsAlloc, INSTRUMENTED_SYSTEM};
use truss_model::testbed_2d;
use truss_opt::{NlpSolver, Solution};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Allocation calls (alloc + realloc) of `f`.
fn count<R>(f: impl FnOnce() -> R) -> (usize, R) {
    let region = Region::new(GLOBAL);
    let r = f();
    let s = region.change();
    (s.allocations + s.reallocations, r)
}

/// What still allocates in the verification of the default problem, per step: the barrier's
/// `independent_violation` copies ẋ out of z (`z.rows(..).into_owned()`,
/// truss-opt/src/pieces/barrier.rs, the first line of `independent_violation`) to key its
/// memos. Not part of this change (the barrier is another engineer's); 0 once it borrows.
const BARRIER_XDOT_COPY: usize = 1;

#[test]
fn verification_into_a_reused_solution_does_not_allocate_once_warm() {
    let t = testbed_2d();
    let mut p = default_problem(&t);
    let mut backend = Fixed::new(Mode::Exact);
    let d = Duration::from_micros(1);
    let (tol, kkt_tol) = (backend.settings().verify_tol, backend.settings().kkt_tol);
    let mut out = Solution::empty();
    // Warm-up: the first verification sizes every buffer.
    state(&mut p, 0);
    let raw = backend
        .solve_raw(&p, &DVector::zeros(p.num_vars()))
        .expect("raw");
    Solution::verified_with_into(&p, raw, d, backend.name(), tol, kkt_tol, &mut out)
        .expect("warm-up");
    let mut fresh_counts = Vec::new();
    let mut into_counts = Vec::new();
    for k in 1..=8 {
        // A new state and a backend answer at it (outside the counted region), as a control
        // step's set_state and solve_raw.
        state(&mut p, k);
        let raw = backend
            .solve_raw(&p, &DVector::zeros(p.num_vars()))
            .expect("raw");
        // The allocating form, for the record (its count is printed, not asserted).
        let (fresh, a) =
            count(|| Solution::verified_with(&p, raw.clone(), d, backend.name(), tol, kkt_tol));
        let a = a.expect("verified_with");
        // verified_with evaluated the rows memo at this z: redo the backend's last
        // evaluation so that the counted call sees what the first one saw.
        let raw = backend
            .solve_raw(&p, &DVector::zeros(p.num_vars()))
            .expect("raw");
        let (into, r) = count(|| {
            Solution::verified_with_into(&p, raw, d, backend.name(), tol, kkt_tol, &mut out)
        });
        r.expect("verified_with_into");
        assert!(out.status.is_solved(), "step {k}: {}", out.status);
        assert_eq!(a.objective.to_bits(), out.objective.to_bits(), "step {k}");
        fresh_counts.push(fresh);
        into_counts.push(into);
    }
    eprintln!("allocations per verification: verified_with {fresh_counts:?}, verified_with_into {into_counts:?}");
    assert!(
        into_counts.iter().all(|&c| c == BARRIER_XDOT_COPY),
        "verified_with_into allocated {into_counts:?} (expected {BARRIER_XDOT_COPY} per step, the barrier's ẋ copy)"
    );

    // Without the barrier the same steps allocate nothing at all: what remains above is the
    // barrier's own.
    let mut p = truss_opt::Problem::new(&t)
        .with(truss_opt::Motion::all_axes())
        .with(truss_opt::RigidBody)
        .with(truss_opt::LoopClosure)
        .with(truss_opt::BrokenRollers::new(vec![1]));
    let mut out = Solution::empty();
    let mut counts = Vec::new();
    for k in 0..6 {
        state(&mut p, k);
        let raw = backend
            .solve_raw(&p, &DVector::zeros(p.num_vars()))
            .expect("raw");
        let (c, r) = count(|| {
            Solution::verified_with_into(&p, raw, d, backend.name(), tol, kkt_tol, &mut out)
        });
        r.expect("verified_with_into");
        assert!(
            out.status.is_solved(),
            "no barrier, step {k}: {}",
            out.status
        );
        counts.push(c);
    }
    eprintln!("without the barrier: {counts:?}");
    assert!(
        counts[1..].iter().all(|&c| c == 0),
        "without the barrier: {counts:?}"
    );
}
