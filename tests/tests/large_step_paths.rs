//! A whole control step on strip-101 (D·N = 306, above the sparse threshold) through the
//! dense path ([`SpectrumMethod::Dense`]: dense RᵀR, dense SVDs, dense prediction Jacobian)
//! and through the sparse one ([`SpectrumMethod::Sparse`], what `Auto` selects there): the
//! same verified solution. The problem data agree to rounding (truss-opt/tests/
//! assembly_sparse.rs) and the step is the minimiser of a strictly convex QP where the barrier
//! does not bind, which Clarabel solves to residuals of 1e-10 on both, so ẋ must agree to 1e-9
//! relative to max(1, ‖ẋ‖∞), and the objective to 1e-9 relative to 1 + |f|.

use nalgebra::DVector;
use solvers::sqp_clarabel::SqpClarabel;
use solvers::truss_opt::{
    Barrier, BrokenRollers, LoopClosure, Motion, NlpSolver, Problem, RigidBody, SolverSettings,
    StepInput,
};
use truss_model::{generators, SpectrumMethod, Truss};

fn step(
    t: &Truss,
    x: &DVector<f64>,
    sigma_min: f64,
    failed: Vec<usize>,
) -> solvers::truss_opt::Solution {
    let mut p = Problem::new(t)
        .with(Motion::all_axes())
        .with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(failed))
        .with(Barrier::new(sigma_min, 0.2).expect("barrier"));
    p.set_state(&StepInput::new(
        x.clone(),
        DVector::from_vec(vec![0.02, 0.01]),
    ))
    .expect("state");
    let mut solver = SqpClarabel::new(SolverSettings::default());
    solver.solve(&p, None).expect("solve")
}

#[test]
fn strip_101_step_is_the_same_on_the_dense_and_sparse_paths() {
    let t = generators::strip(101).expect("strip");
    let dense = t.clone().with_spectrum_method(SpectrumMethod::Dense);
    let sparse = t.clone().with_spectrum_method(SpectrumMethod::Sparse);
    let n = t.num_coords();
    let poses = [
        t.nominal_pose().clone(),
        t.nominal_pose() + DVector::from_fn(n, |i, _| 0.01 * ((i * 13 + 5) as f64).sin()),
    ];
    for (k, x) in poses.iter().enumerate() {
        let sigma = dense.sigma_crit(x).expect("σ_crit");
        for failed in [vec![], vec![0, 7]] {
            let a = step(&dense, x, 0.5 * sigma, failed.clone());
            let b = step(&sparse, x, 0.5 * sigma, failed.clone());
            assert!(a.status.is_solved(), "dense pose {k}: {:?}", a.status);
            assert!(b.status.is_solved(), "sparse pose {k}: {:?}", b.status);
            let scale = a.xdot.amax().max(1.0);
            let dx = (&a.xdot - &b.xdot).amax();
            assert!(
                dx <= 1e-9 * scale,
                "pose {k} {failed:?}: ẋ differ by {dx:e}"
            );
            let dd = (&a.roller_velocities - &b.roller_velocities).amax();
            assert!(
                dd <= 1e-9 * a.roller_velocities.amax().max(1.0),
                "pose {k}: ḋ differ by {dd:e}"
            );
            let df = (a.objective - b.objective).abs();
            assert!(
                df <= 1e-9 * (1.0 + a.objective.abs()),
                "pose {k}: objective differs by {df:e}"
            );
        }
    }
}
