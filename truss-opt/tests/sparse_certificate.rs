//! The KKT certificate check on large sparse problems (`stationarity_with` from the CSC data)
//! against the same check on the dense storage of the same problem: the residual and the
//! number of active rows agree (the two differ only in the order of the sums), for an exact
//! certificate and for a perturbed one.

use nalgebra::DVector;
use truss_opt::{
    stationarity_with, Barrier, KktOracle, LoopClosure, Motion, Multipliers, NlpSolver, Problem,
    RigidBody, RollerSpeedLimit, StepInput, Storage,
};

fn step<'a>(t: &'a truss_model::Truss, storage: Storage, full: bool) -> Problem<'a> {
    let mut p = Problem::new(t)
        .with_storage(storage)
        .with(Motion::all_axes())
        .with(RigidBody)
        .with(LoopClosure);
    if full {
        p = p
            .with(RollerSpeedLimit::default())
            .with(Barrier::relative(t, 0.5, 0.2).expect("barrier"));
    }
    let input = StepInput::new(
        t.nominal_pose().clone(),
        DVector::from_vec(vec![0.02, 0.01]),
    );
    p.set_state(&input).expect("state");
    p
}

#[test]
fn sparse_certificate_equals_the_dense_one() {
    let t = truss_model::generators::strip(201).expect("strip");
    // The equality-constrained optimum and its multipliers (the inequalities are inactive
    // there: the speed limits and the barrier at half of σ_crit(nominal)).
    let eq_only = step(&t, Storage::Dense, false);
    let raw = KktOracle::new()
        .solve_raw(&eq_only, &DVector::zeros(eq_only.num_vars()))
        .expect("oracle");
    let y = raw.multipliers.expect("multipliers").eq;
    let (dense, sparse) = (
        step(&t, Storage::Dense, true),
        step(&t, Storage::Sparse, true),
    );
    assert!(sparse.is_sparse() && !dense.is_sparse());
    for scale in [1.0, 1.01] {
        let m = Multipliers {
            eq: &y * scale,
            ineq: DVector::from_element(dense.num_ineq(), 0.3),
            nonlinear: DVector::from_element(dense.num_nonlinear(), 0.3),
        };
        let d = stationarity_with(&dense, &raw.z, 1e-8, Some(&m), 1.0).expect("dense");
        let s = stationarity_with(&sparse, &raw.z, 1e-8, Some(&m), 1.0).expect("sparse");
        assert_eq!(d.active, s.active, "scale {scale}");
        assert!(
            (d.residual - s.residual).abs() <= 1e-12 * (1.0 + d.residual),
            "scale {scale}: dense {:.3e}, sparse {:.3e}",
            d.residual,
            s.residual
        );
        // Inactive rows' multipliers are dropped by both (the 0.3 is not measured).
        assert_eq!(d.multipliers.ineq, s.multipliers.ineq);
        if scale == 1.0 {
            assert!(s.residual <= 1e-9, "exact certificate: {:.3e}", s.residual);
        } else {
            assert!(
                s.residual > 1e-6,
                "perturbed certificate: {:.3e}",
                s.residual
            );
        }
    }
}
