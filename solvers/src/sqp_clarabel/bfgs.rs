//! The quasi-Newton model of the Lagrangian Hessian: H = P + B, where P is the exact
//! quadratic part and B approximates the curvature of the nonlinear terms
//! ∇²f − Σ y_g,j ∇²g_j + Σ y_h,j ∇²h_j.
//!
//! H is updated as a whole by Powell's damped BFGS formula (Nocedal & Wright, Procedure 18.2)
//! with the exact change of the Lagrangian gradient, y = ∇ₗ(z⁺) − ∇ₗ(z) (which contains P s),
//! so B = H − P only ever learns what P does not already know. The damping keeps H positive
//! definite on every direction it has seen, hence every QP convex.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

/// Whether P is positive definite on the null space of A_eq (the reduced Hessian ZᵀPZ, Z an
/// orthonormal null-space basis from the eigenvectors of A_eqᵀA_eq). Then the QPs are
/// strictly convex with B = 0 and the SQP starts from the exact quadratic part.
pub(super) fn reduced_positive_definite(p: &DMatrix<f64>, a_eq: &DMatrix<f64>) -> bool {
    let n = p.ncols();
    if n == 0 {
        return true;
    }
    let scale = p.amax().max(f64::MIN_POSITIVE);
    let z = if a_eq.nrows() == 0 {
        DMatrix::identity(n, n)
    } else {
        let ata = a_eq.tr_mul(a_eq);
        let eig = SymmetricEigen::new(ata);
        let top = eig.eigenvalues.amax().max(1.0);
        let null: Vec<usize> = (0..n)
            .filter(|&i| eig.eigenvalues[i] <= 1e-12 * top)
            .collect();
        if null.is_empty() {
            return true;
        }
        eig.eigenvectors.select_columns(&null)
    };
    let reduced = z.tr_mul(&(p * &z));
    let sym = (&reduced + reduced.transpose()) * 0.5;
    SymmetricEigen::new(sym).eigenvalues.min() > 1e-10 * scale
}

/// Powell-damped BFGS update of `h` with step `s` and gradient change `y`; `hs` is an
/// n-vector buffer. Returns false (and leaves `h` unchanged) when s is negligible or sᵀHs
/// is not positive (a direction H has no curvature on, e.g. a rigid mode of P).
pub(super) fn damped_bfgs_update(
    h: &mut DMatrix<f64>,
    s: &DVector<f64>,
    y: &DVector<f64>,
    hs: &mut DVector<f64>,
) -> bool {
    let ss = s.norm_squared();
    if ss.is_nan() || ss <= 0.0 {
        return false;
    }
    hs.gemv(1.0, h, s, 0.0);
    let shs = s.dot(hs);
    let scale = h.amax().max(1e-300);
    if shs.is_nan() || shs <= 1e-14 * scale * ss {
        return false;
    }
    let sy = s.dot(y);
    // θ = 1 unless the curvature sᵀy is below 0.2 sᵀHs; r = θ y + (1 − θ) H s.
    let theta = if sy >= 0.2 * shs {
        1.0
    } else {
        0.8 * shs / (shs - sy)
    };
    let r = y * theta + &*hs * (1.0 - theta);
    let sr = s.dot(&r);
    if sr.is_nan() || sr <= 0.0 || !r.iter().all(|v| v.is_finite()) {
        return false;
    }
    // H ← H − (Hs)(Hs)ᵀ/(sᵀHs) + r rᵀ/(sᵀr), then symmetrised against round-off.
    h.ger(-1.0 / shs, hs, hs, 1.0);
    h.ger(1.0 / sr, &r, &r, 1.0);
    let n = h.ncols();
    for j in 0..n {
        for i in 0..j {
            let v = 0.5 * (h[(i, j)] + h[(j, i)]);
            h[(i, j)] = v;
            h[(j, i)] = v;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reduced_definiteness_sees_the_null_space() {
        // P = diag(1, 0) is PD on the null space of [0 1] (the x₀ axis), not of [1 0].
        let p = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.0]));
        assert!(reduced_positive_definite(
            &p,
            &DMatrix::from_row_slice(1, 2, &[0.0, 1.0])
        ));
        assert!(!reduced_positive_definite(
            &p,
            &DMatrix::from_row_slice(1, 2, &[1.0, 0.0])
        ));
        assert!(!reduced_positive_definite(&p, &DMatrix::zeros(0, 2)));
    }

    #[test]
    fn update_satisfies_the_secant_equation_and_stays_definite() {
        let mut h = DMatrix::identity(2, 2);
        let s = DVector::from_vec(vec![1.0, 0.5]);
        let y = DVector::from_vec(vec![3.0, 1.0]);
        let mut hs = DVector::zeros(2);
        assert!(damped_bfgs_update(&mut h, &s, &y, &mut hs));
        // sᵀy = 3.5 ≥ 0.2 sᵀHs = 0.25: undamped, so H s = y to round-off.
        assert!((&h * &s - &y).amax() < 1e-12);
        // Negative curvature is damped: H stays positive definite.
        let y_bad = DVector::from_vec(vec![-1.0, 0.0]);
        assert!(damped_bfgs_update(&mut h, &s, &y_bad, &mut hs));
        assert!(SymmetricEigen::new(h).eigenvalues.min() > 0.0);
    }
}
