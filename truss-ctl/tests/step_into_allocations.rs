//! `Controller::step_into`'s steady state allocates nothing (issue 14, item 4): this binary
//! installs a counting allocator (`stats_alloc`; the workspace forbids the unsafe code of a
//! `GlobalAlloc` of its own) and counts the allocation calls of nominal periods of
//! sqp-clarabel on testbed-2d after warm-up. It holds one test, so that nothing else in the
//! process allocates while it counts (`step_into.rs` tests what the periods compute).

use stats_alloc::{Region, StatsAlloc, INSTRUMENTED_SYSTEM};
use std::alloc::System;
use truss_ctl::control::controller::{ControlStep, Controller, ControllerConfig};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Allocation calls per nominal period of sqp-clarabel on testbed-2d after warm-up
/// (docs/performance.md, "Allocations per step"): none. One exception, by machine: the fast
/// path's product A M⁻¹Aᵀ reproduces matrixmultiply's fused kernels without its packing
/// buffer only where matrixmultiply uses them (x86-64 with AVX2 + FMA, or AVX-512); elsewhere
/// nalgebra's own product runs and allocates that buffer once per period.
fn expected_allocations() -> usize {
    #[cfg(target_arch = "x86_64")]
    {
        let fused = std::arch::is_x86_feature_detected!("avx512f")
            || (std::arch::is_x86_feature_detected!("fma")
                && std::arch::is_x86_feature_detected!("avx2"));
        usize::from(!fused)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        1
    }
}

#[test]
fn steady_state_allocates_nothing() {
    let truss = truss_model::named("testbed-2d").expect("preset");
    let solver = solvers::backend("sqp-clarabel").expect("a built-in backend");
    let mut c = Controller::new(&truss, ControllerConfig::default(), solver, Vec::new())
        .expect("controller");
    let x = truss.nominal_pose().clone();
    let mut goal = truss.target_position(&x);
    goal[0] += 0.02;
    goal[1] += 0.01;
    let mut out = ControlStep::empty();
    for _ in 0..5 {
        c.step_into(&x, &goal, &mut out);
    }
    assert!(!out.halted, "{:?}", out.halt_reason);
    let counts: Vec<usize> = (0..20)
        .map(|_| {
            let region = Region::new(GLOBAL);
            c.step_into(&x, &goal, &mut out);
            let s = region.change();
            s.allocations + s.reallocations
        })
        .collect();
    assert!(!out.halted);
    let expected = expected_allocations();
    assert!(
        counts.iter().all(|&k| k == expected),
        "allocation calls per period: {counts:?} (expected {expected})"
    );
    // For comparison, `step` (a new record per period) allocates its vectors and the
    // verification's buffers every time.
    let region = Region::new(GLOBAL);
    let _ = c.step(&x, &goal);
    let s = region.change();
    assert!(s.allocations + s.reallocations > expected);
}
