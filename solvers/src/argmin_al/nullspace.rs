//! Elimination of the linear equalities: every z with A_eq z = b_eq is z = z_p + N y.
//!
//! With the SVD A_eq = U Σ Vᵀ and r = #{σ_i > ε σ_max}: z_p = V_r Σ_r⁻¹ U_rᵀ b_eq is the
//! minimum-norm least-squares solution, N = V_{r+1..n} (n × k, k = n − r) an orthonormal basis of
//! ker A_eq, and ‖A_eq z_p − b_eq‖∞ > 0 measures the inconsistency of the rows. The same
//! factorisation recovers the equality multipliers: y_eq = −(A_eqᵀ)⁺ r_d.

use nalgebra::{DMatrix, DVector};

/// Singular values below `RANK_TOL · σ_max` count as zero (dependent rows).
const RANK_TOL: f64 = 1e-10;
/// Cap on the implicit-shift sweeps of nalgebra's SVD (it converges in a few dozen).
const SVD_MAX_ITER: usize = 10_000;

/// The factorisation of one A_eq, b_eq, kept across solves while they are unchanged.
#[derive(Debug, Clone)]
pub(super) struct NullSpace {
    /// Particular solution z_p (n).
    pub z_p: DVector<f64>,
    /// Orthonormal basis N of ker A_eq (n × k).
    pub basis: DMatrix<f64>,
    /// ‖A_eq z_p − b_eq‖∞.
    pub residual: f64,
    /// U_r (m × r), the range directions of A_eq's rows.
    u_r: DMatrix<f64>,
    /// σ_r (r).
    sigma_r: DVector<f64>,
    /// V_r (n × r).
    v_r: DMatrix<f64>,
    /// The A_eq and b_eq this factorisation belongs to.
    a_key: DMatrix<f64>,
    b_key: DVector<f64>,
}

impl NullSpace {
    /// Factorise A_eq (m × n) with right-hand side b_eq (m); None when the SVD does not converge
    /// (the data are checked finite by the caller).
    pub fn compute(a: &DMatrix<f64>, b: &DVector<f64>) -> Option<Self> {
        let (m, n) = a.shape();
        if m == 0 {
            return Some(Self {
                z_p: DVector::zeros(n),
                basis: DMatrix::identity(n, n),
                residual: 0.0,
                u_r: DMatrix::zeros(0, 0),
                sigma_r: DVector::zeros(0),
                v_r: DMatrix::zeros(n, 0),
                a_key: a.clone(),
                b_key: b.clone(),
            });
        }
        // Pad with zero rows to at least n rows, so that the thin SVD returns the full V.
        let rows = m.max(n);
        let mut padded = DMatrix::zeros(rows, n);
        padded.rows_mut(0, m).copy_from(a);
        let svd = nalgebra::SVD::try_new_unordered(padded, true, true, f64::EPSILON, SVD_MAX_ITER)?;
        let (u, v_t) = (svd.u?, svd.v_t?);
        let sigma = svd.singular_values;
        let smax = sigma.iter().copied().fold(0.0, f64::max);
        let threshold = RANK_TOL * smax;
        let range: Vec<usize> = (0..sigma.len()).filter(|&i| sigma[i] > threshold).collect();
        let null: Vec<usize> = (0..n).filter(|i| !range.contains(i)).collect();
        let r = range.len();
        let mut u_r = DMatrix::zeros(m, r);
        let mut v_r = DMatrix::zeros(n, r);
        let mut sigma_r = DVector::zeros(r);
        for (c, &i) in range.iter().enumerate() {
            u_r.column_mut(c).copy_from(&u.column(i).rows(0, m));
            v_r.column_mut(c).copy_from(&v_t.row(i).transpose());
            sigma_r[c] = sigma[i];
        }
        let mut basis = DMatrix::zeros(n, null.len());
        for (c, &i) in null.iter().enumerate() {
            basis.column_mut(c).copy_from(&v_t.row(i).transpose());
        }
        let coeff = (u_r.tr_mul(b)).component_div(&sigma_r);
        let z_p = &v_r * coeff;
        let residual = (a * &z_p - b).amax();
        Some(Self {
            z_p,
            basis,
            residual,
            u_r,
            sigma_r,
            v_r,
            a_key: a.clone(),
            b_key: b.clone(),
        })
    }

    /// Whether this factorisation is that of exactly (a, b).
    pub fn matches(&self, a: &DMatrix<f64>, b: &DVector<f64>) -> bool {
        self.a_key.shape() == a.shape() && self.a_key == *a && self.b_key == *b
    }

    /// Null-space dimension k.
    pub fn dim(&self) -> usize {
        self.basis.ncols()
    }

    /// y = Nᵀ (z − z_p): the coordinates of z's projection onto the affine set.
    pub fn project(&self, z: &DVector<f64>) -> DVector<f64> {
        self.basis.tr_mul(&(z - &self.z_p))
    }

    /// The equality multipliers that best cancel the rest of the stationarity residual:
    /// y_eq = argmin ‖r_d + A_eqᵀ y‖ = −U_r Σ_r⁻¹ V_rᵀ r_d (m).
    pub fn eq_multipliers(&self, r_d: &DVector<f64>) -> DVector<f64> {
        let coeff = self.v_r.tr_mul(r_d).component_div(&self.sigma_r);
        -(&self.u_r * coeff)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn particular_solution_basis_and_multipliers_of_a_consistent_system() {
        // Two dependent rows (row 2 = 2 · row 1) and one independent: rank 2 in R⁴.
        let a = DMatrix::from_row_slice(
            3,
            4,
            &[1.0, 2.0, 0.0, -1.0, 2.0, 4.0, 0.0, -2.0, 0.0, 1.0, 1.0, 1.0],
        );
        let b = DVector::from_vec(vec![1.0, 2.0, 3.0]);
        let ns = NullSpace::compute(&a, &b).expect("svd");
        assert_eq!(ns.dim(), 2);
        assert!(ns.residual < 1e-14, "{}", ns.residual);
        assert!((&a * &ns.basis).amax() < 1e-14);
        assert!((ns.basis.tr_mul(&ns.basis) - DMatrix::identity(2, 2)).amax() < 1e-14);
        // A residual r_d = −A_eqᵀ y* in the row space is cancelled exactly.
        let y_star = DVector::from_vec(vec![0.5, 0.0, -2.0]);
        let r_d = -(a.transpose() * &y_star);
        let y = ns.eq_multipliers(&r_d);
        assert!((r_d + a.transpose() * y).amax() < 1e-13);
    }

    #[test]
    fn inconsistent_rows_leave_a_residual() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        let b = DVector::from_vec(vec![1.0, 2.0]);
        let ns = NullSpace::compute(&a, &b).expect("svd");
        // Least squares gives x1 + x2 = 1.5, residual 0.5 in each row.
        assert!((ns.residual - 0.5).abs() < 1e-12, "{}", ns.residual);
        assert_eq!(ns.dim(), 1);
    }
}
