//! The least-squares consistency test of the linear equalities used to classify QP failures.

use truss_opt::NlpProblem;

/// Whether A_eq z = b_eq has no solution: least-squares residual above 10·`tol`·max(1, ‖b‖∞).
/// The SVD solve is followed by two steps of iterative refinement, because nalgebra's SVD can
/// lose accuracy (reconstruction errors of ~1e-6 were seen on 45 × 45 truss KKT matrices;
/// nalgebra issue #1172), which alone would make a consistent system look inconsistent.
pub(super) fn equalities_inconsistent(problem: &dyn NlpProblem, tol: f64) -> bool {
    let (a, b) = (problem.a_eq(), problem.b_eq());
    if a.nrows() == 0 {
        return false;
    }
    let svd = a.clone().svd(true, true);
    let eps = 1e-12 * a.amax().max(1.0);
    let Ok(mut z) = svd.solve(b, eps) else {
        return false;
    };
    for _ in 0..2 {
        let r = b - a * &z;
        match svd.solve(&r, eps) {
            Ok(dz) => z += dz,
            Err(_) => break,
        }
    }
    (a * z - b).amax() > 10.0 * tol * b.amax().max(1.0)
}
