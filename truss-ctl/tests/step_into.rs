//! `Controller::step_into` (issue 14, item 4: the allocation-free steady state).
//!
//! - It is `Controller::step` bit for bit: two controllers driven along the same sequence of
//!   poses, one returning a new `ControlStep` per period, the other writing into one kept
//!   record, agree on every number of every period, through halts (a NaN estimate, a pose of
//!   the wrong size) and recoveries, on testbed-2d and octahedron-3d, with every backend; and
//!   each record says what is measured independently of the controller (the target velocity
//!   from the goal, ẋ and the command of its verified solution, zeros when halted).
//! - Its steady state allocates nothing: this binary installs
//!   a counting allocator (`stats_alloc`; the workspace forbids the unsafe code of a
//!   `GlobalAlloc` of its own) and counts the allocation calls of nominal periods after
//!   warm-up with sqp-clarabel.

use nalgebra::DVector;
use stats_alloc::{Region, StatsAlloc, INSTRUMENTED_SYSTEM};
use std::alloc::System;
use truss_ctl::control::controller::{ControlStep, Controller, ControllerConfig};
use truss_model::Truss;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// The counter is global: the tests of this binary run one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Every number of a period, as bits (the solve time excepted).
fn fingerprint(s: &ControlStep) -> Vec<u64> {
    let mut v: Vec<u64> = s
        .command
        .iter()
        .chain(s.xdot.iter())
        .chain(s.target_velocity.iter())
        .map(|x| x.to_bits())
        .collect();
    v.push(u64::from(s.halted));
    if let Some(sol) = &s.solution {
        v.extend(sol.z.iter().map(|x| x.to_bits()));
        v.extend(sol.roller_velocities.iter().map(|x| x.to_bits()));
        v.extend([
            sol.objective.to_bits(),
            sol.max_violation.to_bits(),
            sol.kkt_residual.to_bits(),
            sol.iterations as u64,
        ]);
        v.extend(sol.violations.iter().map(|p| p.worst.to_bits()));
    }
    v
}

/// What a record must say, measured independently of the controller: the target velocity
/// from the goal (the vector to it over one period, at most the target speed), the command
/// and ẋ those of its verified solution, and zeros when halted.
fn check_record(truss: &Truss, estimate: &DVector<f64>, goal: &DVector<f64>, s: &ControlStep) {
    let config = ControllerConfig::default();
    let expected_tv = if estimate.len() == truss.num_coords() && goal.iter().all(|g| g.is_finite())
    {
        let v = (goal - truss.target_position(estimate)) / config.dt;
        let speed = v.norm();
        if speed > config.target_speed {
            v * (config.target_speed / speed)
        } else {
            v
        }
    } else {
        DVector::zeros(truss.dim())
    };
    let bits = |v: &DVector<f64>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    // Bitwise: a NaN estimate gives a NaN target velocity, as it always did.
    assert_eq!(bits(&s.target_velocity), bits(&expected_tv));
    if s.halted {
        assert!(s.halt_reason.is_some());
        assert!(s.command.iter().all(|&c| c == 0.0) && s.xdot.iter().all(|&v| v == 0.0));
        assert_eq!(s.command.len(), truss.num_rollers());
        assert_eq!(s.xdot.len(), truss.num_coords());
    } else {
        let sol = s
            .solution
            .as_ref()
            .expect("a solved period keeps its solution");
        assert!(sol.status.is_solved() && s.halt_reason.is_none());
        assert_eq!(s.xdot, sol.xdot);
        assert_eq!(s.command, sol.roller_velocities);
        assert_eq!(
            sol.z.rows(0, truss.num_coords()),
            sol.xdot.rows(0, truss.num_coords())
        );
    }
}

fn controller<'a>(truss: &'a Truss, backend: &str) -> Controller<'a> {
    let solver = solvers::backend(backend).expect("a built-in backend");
    Controller::new(truss, ControllerConfig::default(), solver, Vec::new()).expect("controller")
}

/// The poses of a run: the nominal pose moved along the commanded ẋ (Euler, so each period
/// starts from a new pose), with a NaN estimate at period 4 and a short one at period 7.
#[test]
fn step_into_is_step_bit_for_bit() {
    let _serial = serial();
    for preset in ["testbed-2d", "octahedron-3d"] {
        let truss = truss_model::named(preset).expect("preset");
        let dim = truss.dim();
        for backend in solvers::available() {
            let (mut a, mut b) = (controller(&truss, backend), controller(&truss, backend));
            let mut kept = ControlStep::empty();
            let mut x = truss.nominal_pose().clone();
            let mut direction = DVector::zeros(dim);
            direction[0] = 0.02;
            direction[1] = 0.01;
            let (mut halted, mut solved) = (0, 0);
            for period in 0..12 {
                let estimate = match period {
                    4 => DVector::from_element(x.len(), f64::NAN),
                    7 => DVector::zeros(x.len() - 1),
                    _ => x.clone(),
                };
                let goal = if estimate.len() == x.len() && period != 4 {
                    truss.target_position(&x) + &direction
                } else {
                    direction.clone()
                };
                let fresh = a.step(&estimate, &goal);
                b.step_into(&estimate, &goal, &mut kept);
                assert_eq!(
                    fingerprint(&fresh),
                    fingerprint(&kept),
                    "{preset}, {backend}, period {period}"
                );
                assert_eq!(fresh.halt_reason, kept.halt_reason);
                check_record(&truss, &estimate, &goal, &kept);
                if fresh.halted {
                    halted += 1;
                } else {
                    solved += 1;
                    x += &fresh.xdot * ControllerConfig::default().dt;
                }
            }
            // Both kinds of period were compared (the two bad estimates halt).
            assert!(
                halted >= 2 && solved >= 8,
                "{preset}, {backend}: {halted} halted, {solved} solved"
            );
            assert_eq!(a.halts(), b.halts());
        }
    }
}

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
    let _serial = serial();
    let truss = truss_model::named("testbed-2d").expect("preset");
    let mut c = controller(&truss, "sqp-clarabel");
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
