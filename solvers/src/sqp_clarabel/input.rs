//! Validation of the problem data handed to the backend, and the least-squares consistency
//! test of the linear equalities used to classify QP failures.

use nalgebra::{DMatrix, DVector};
use truss_opt::{NlpProblem, OptError, Result};

/// Shapes and finiteness of the data and the start: `Err` for input the backend cannot
/// accept (b_in may hold +∞, a row that is dropped, or −∞, a row that cannot hold).
pub(super) fn check(problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<()> {
    let n = problem.num_vars();
    if n == 0 {
        return Err(OptError::Unsupported {
            backend: "sqp-clarabel".into(),
            reason: "a problem without variables".into(),
        });
    }
    if start.len() != n {
        return Err(OptError::SizeMismatch {
            what: "start".into(),
            expected: n,
            got: start.len(),
        });
    }
    let shapes = [
        ("P", problem.p().nrows() == n && problem.p().ncols() == n),
        ("q", problem.q().len() == n),
        ("A_eq", problem.a_eq().ncols() == n),
        ("b_eq", problem.b_eq().len() == problem.a_eq().nrows()),
        ("A_in", problem.a_ineq().ncols() == n),
        ("b_in", problem.b_ineq().len() == problem.a_ineq().nrows()),
    ];
    if let Some((what, _)) = shapes.iter().find(|(_, ok)| !ok) {
        return Err(OptError::SizeMismatch {
            what: format!("{what} of the problem"),
            expected: n,
            got: 0,
        });
    }
    let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
    let finite_v = |v: &DVector<f64>| v.iter().all(|x| x.is_finite());
    let data_ok = finite(problem.p())
        && finite_v(problem.q())
        && finite(problem.a_eq())
        && finite_v(problem.b_eq())
        && finite(problem.a_ineq())
        && problem.b_ineq().iter().all(|v| !v.is_nan());
    if !data_ok {
        return Err(OptError::NonFinite {
            what: "problem data".into(),
        });
    }
    if !start.iter().all(|v| v.is_finite()) {
        return Err(OptError::NonFinite {
            what: "start".into(),
        });
    }
    Ok(())
}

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
