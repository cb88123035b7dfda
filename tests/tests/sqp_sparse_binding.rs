//! sqp-clarabel on a large sparse problem whose barrier binds: the first iterations keep
//! H = H₀ so that Clarabel's KKT factor stays sparse (solvers::sqp_clarabel, "Sparse
//! problems"), where the dense storage of the same problem runs the damped BFGS from the first
//! iteration. Both must reach the same verified KKT point: the barrier active, every piece's
//! violation measured independently by `Problem::verify` within the verification tolerance,
//! and ẋ and the objective the same to the solvers' tolerances. The step minimises a quadratic
//! that is strictly convex on the null space of A_eq, with smallest reduced eigenvalue λ; two
//! feasible points whose stationarity residuals are r₁ and r₂ then lie within
//! (r₁ + r₂)/λ of each other (strong convexity over the convex linearised set; a factor 10 is
//! allowed for the norms and the barrier's curvature). On this strip λ is small (the objective
//! is flat along some roller motions), so that bound, not a fixed 1e-9, is the test.

use nalgebra::DVector;
use solvers::sqp_clarabel::{SqpClarabel, SPARSE_CURVATURE_FREE_ITERS};
use solvers::truss_opt::{
    Barrier, BrokenRollers, LengthRateObjective, LoopClosure, Motion, NlpSolver, Prediction,
    Problem, RigidBody, SolverSettings, StepInput, Storage,
};
use truss_model::generators;

#[test]
fn strip_101_binding_step_is_the_same_with_sparse_and_dense_storage() {
    let t = generators::strip(101).expect("strip");
    let x = t.nominal_pose().clone();
    let sigma = t.sigma_crit(&x).expect("sigma");
    let solve = |storage: Storage| {
        let mut p = Problem::new(&t)
            .with_objective(LengthRateObjective::default())
            .with(Motion::all_axes())
            .with(RigidBody)
            .with(LoopClosure)
            .with(BrokenRollers::new(vec![]))
            .with(
                Barrier::new(0.999 * sigma, 0.2)
                    .expect("barrier")
                    .with_prediction(Prediction::Euler),
            )
            .with_storage(storage);
        p.set_state(&StepInput::new(
            x.clone(),
            DVector::from_vec(vec![0.05, 0.0]),
        ))
        .expect("state");
        let mut solver = SqpClarabel::new(SolverSettings::default());
        let sol = solver.solve(&p, None).expect("solve");
        let worst = p
            .verify(&sol.z)
            .expect("verify")
            .iter()
            .map(|v| v.worst)
            .fold(0.0, f64::max);
        // λ: the smallest eigenvalue of P on the null space of A_eq. The projector onto that
        // null space, I − V_rV_rᵀ (V_r: A_eq's right singular vectors of nonzero value), has
        // eigenvalue 1 exactly on it; its eigenvectors there are a basis Z.
        let (pm, a) = (p.p().clone(), p.a_eq().clone());
        let n = pm.ncols();
        let svd = a.svd(false, true);
        let v_t = svd.v_t.expect("V");
        let smax = svd.singular_values.amax();
        let mut projector = nalgebra::DMatrix::<f64>::identity(n, n);
        for (i, sv) in svd.singular_values.iter().enumerate() {
            if *sv > 1e-10 * smax {
                let v = v_t.row(i).transpose();
                projector -= &v * v.transpose();
            }
        }
        let eig = nalgebra::SymmetricEigen::new(projector);
        let basis: Vec<_> = (0..n)
            .filter(|&c| eig.eigenvalues[c] > 0.5)
            .map(|c| eig.eigenvectors.column(c).into_owned())
            .collect();
        let z = nalgebra::DMatrix::from_columns(&basis);
        let reduced = z.transpose() * &pm * &z;
        let lambda = nalgebra::SymmetricEigen::new((&reduced + reduced.transpose()) * 0.5)
            .eigenvalues
            .min();
        (p.is_sparse(), sol, worst, lambda)
    };
    let (sparse_flag, sparse, sparse_worst, _) = solve(Storage::Sparse);
    let (dense_flag, dense, dense_worst, lambda) = solve(Storage::Dense);
    assert!(
        lambda > 0.0,
        "P is not positive definite on the null space: {lambda:e}"
    );
    assert!(sparse_flag && !dense_flag);
    for (name, sol, worst) in [
        ("sparse", &sparse, sparse_worst),
        ("dense", &dense, dense_worst),
    ] {
        assert!(sol.status.is_solved(), "{name}: {:?}", sol.status);
        assert!(worst <= 1e-6, "{name}: worst violation {worst:e}");
        // The barrier binds: its multiplier is positive.
        let y = sol.kkt_multipliers.nonlinear.amax();
        assert!(y > 0.0, "{name}: barrier multiplier {y:e}");
    }
    // Without curvature the run must still end within the curvature-free iterations here.
    assert!(
        sparse.iterations <= SPARSE_CURVATURE_FREE_ITERS + 1,
        "{}",
        sparse.iterations
    );
    let bound = 10.0 * (sparse.kkt_residual + dense.kkt_residual) / lambda + 1e-9;
    let dx = (&sparse.z - &dense.z).norm();
    assert!(
        dx <= bound,
        "z differs by {dx:e} > {bound:e} (KKT residuals {:e}, {:e}; λ = {lambda:e})",
        sparse.kkt_residual,
        dense.kkt_residual
    );
    // Objective gap of an approximate KKT point ≤ its residual times the distance to the
    // optimum: r·|Δz| ≈ 1e-8·1e-4 here, far below 1e-6·|f| (f ≈ 1.3e-4).
    let df = (sparse.objective - dense.objective).abs() / dense.objective.abs();
    assert!(df <= 1e-6, "objective differs by {df:e} (relative)");
}
