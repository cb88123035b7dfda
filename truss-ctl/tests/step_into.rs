//! `Controller::step_into` (issue 14, item 4: the allocation-free steady state).
//!
//! - It is `Controller::step` bit for bit: two controllers driven along the same sequence of
//!   poses, one returning a new `ControlStep` per period, the other writing into one kept
//!   record, agree on every number of every period, through halts (a NaN estimate, a pose of
//!   the wrong size) and recoveries, on testbed-2d and octahedron-3d, with every backend; and
//!   each record says what is measured independently of the controller (the target velocity
//!   from the goal, ẋ and the command of its verified solution, zeros when halted).
//!
//! Its steady state's allocation count is tested in `step_into_allocations.rs` (a binary of
//! its own, so that no other test allocates while it counts).

use nalgebra::DVector;
use truss_ctl::control::controller::{ControlStep, Controller, ControllerConfig};
use truss_model::Truss;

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
