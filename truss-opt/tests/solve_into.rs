//! `NlpSolver::solve_into` on one reused `Solution` gives `NlpSolver::solve`'s result bit for
//! bit, field by field, across states, answer kinds (certificate, least squares, violated,
//! non-finite, unconverged) and problems of different sizes (testbed-2d, octahedron-3d,
//! testbed-2d again), so a wrong-sized `Solution` is reused too.

mod common;

use common::{default_problem, state, Fixed, Mode};
use nalgebra::DVector;
use truss_model::{octahedron_3d, testbed_2d};
use truss_opt::{Multipliers, NlpSolver, Solution};

fn bits(v: &DVector<f64>) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn mult_bits(m: &Multipliers) -> [Vec<u64>; 3] {
    [bits(&m.eq), bits(&m.ineq), bits(&m.nonlinear)]
}

fn assert_same(a: &Solution, b: &Solution, what: &str) {
    assert_eq!(a.backend, b.backend, "{what}: backend");
    assert_eq!(a.status, b.status, "{what}: status");
    assert_eq!(a.claimed_status, b.claimed_status, "{what}: claimed status");
    assert_eq!(bits(&a.z), bits(&b.z), "{what}: z");
    assert_eq!(bits(&a.xdot), bits(&b.xdot), "{what}: xdot");
    assert_eq!(
        bits(&a.roller_velocities),
        bits(&b.roller_velocities),
        "{what}: roller velocities"
    );
    assert_eq!(
        a.objective.to_bits(),
        b.objective.to_bits(),
        "{what}: objective"
    );
    assert_eq!(a.iterations, b.iterations, "{what}: iterations");
    assert_eq!(
        a.multipliers.as_ref().map(mult_bits),
        b.multipliers.as_ref().map(mult_bits),
        "{what}: multipliers"
    );
    assert_eq!(a.violations.len(), b.violations.len(), "{what}: violations");
    for (x, y) in a.violations.iter().zip(&b.violations) {
        assert_eq!(x.piece, y.piece, "{what}: piece");
        assert_eq!(x.worst.to_bits(), y.worst.to_bits(), "{what}: {}", x.piece);
    }
    assert_eq!(
        a.max_violation.to_bits(),
        b.max_violation.to_bits(),
        "{what}: max violation"
    );
    assert_eq!(
        a.kkt_residual.to_bits(),
        b.kkt_residual.to_bits(),
        "{what}: kkt residual"
    );
    assert_eq!(
        mult_bits(&a.kkt_multipliers),
        mult_bits(&b.kkt_multipliers),
        "{what}: kkt multipliers"
    );
}

#[test]
fn solve_into_a_reused_solution_equals_solve_bit_for_bit() {
    let trusses = [testbed_2d(), octahedron_3d(), testbed_2d()];
    let modes = [
        Mode::Exact,
        Mode::NoMultipliers,
        Mode::Perturbed,
        Mode::Exact,
        Mode::NonFinite,
        Mode::Unconverged,
        Mode::Exact,
    ];
    let mut reused = Solution::empty();
    let mut statuses = Vec::new();
    for (ti, t) in trusses.iter().enumerate() {
        let mut p = default_problem(t);
        let mut warm: Option<DVector<f64>> = None;
        for (k, &mode) in modes.iter().enumerate() {
            state(&mut p, k + 10 * ti);
            let what = format!("{} #{ti} step {k} {mode:?}", t.name());
            let fresh = Fixed::new(mode).solve(&p, warm.as_ref()).expect("solve");
            Fixed::new(mode)
                .solve_into(&p, warm.as_ref(), &mut reused)
                .expect("solve_into");
            // Every field but the wall time (which differs between two calls).
            assert_same(&fresh, &reused, &what);
            statuses.push(fresh.status);
            warm = fresh
                .z
                .iter()
                .all(|v| v.is_finite())
                .then(|| fresh.z.clone());
        }
    }
    // The cases reach the verifier's different verdicts.
    for s in [
        truss_opt::Status::Solved,
        truss_opt::Status::ConstraintViolation,
        truss_opt::Status::IterationLimit,
    ] {
        assert!(statuses.contains(&s), "{s} never reached: {statuses:?}");
    }
}

#[test]
fn verified_with_into_equals_verified_with() {
    let t = testbed_2d();
    let mut p = default_problem(&t);
    let mut out = Solution::default();
    for k in 0..4 {
        state(&mut p, k);
        let raw = Fixed::new(Mode::Exact)
            .solve_raw(&p, &DVector::zeros(p.num_vars()))
            .expect("raw");
        let d = std::time::Duration::from_micros(7);
        let a = Solution::verified_with(&p, raw.clone(), d, "x", 1e-6, 1e-5).expect("verify");
        Solution::verified_with_into(&p, raw, d, "x", 1e-6, 1e-5, &mut out).expect("into");
        assert_same(&a, &out, &format!("step {k}"));
        assert_eq!(a.solve_time, out.solve_time);
    }
}
