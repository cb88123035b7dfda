//! A dense LU factorisation with partial pivoting that reuses its storage: nalgebra 0.34's
//! `LU::new`, `LU::determinant` and `LU::solve_mut` operation for operation, so its
//! determinant and solutions equal nalgebra's bit for bit, without nalgebra's allocations (the
//! factor matrix, the permutation sequence and, in `solve`, the result).
//!
//! The operations mirrored (nalgebra `src/linalg/lu.rs`, `permutation_sequence.rs`,
//! `solve.rs`):
//! - column i's pivot is the first entry of largest |·| at or below the diagonal (`icamax`);
//!   a zero pivot skips the column;
//! - a pivot below the diagonal swaps the two rows (recorded as one transposition), then the
//!   multipliers are the column's entries below the diagonal times 1/pivot, and every later
//!   column k gets `a_jk = (−a_ik)·l_ji + a_jk`, one rounded product and one rounded sum
//!   (nalgebra's `gauss_step(_swap)` and `axpy`, whose extra factors 1 are exact);
//! - the determinant is the diagonal's product, left to right from 1, times ±1 by the parity
//!   of the transpositions;
//! - a solve applies the transpositions in order, then forward substitution with the unit
//!   lower triangle and back substitution with the upper one, column by column as nalgebra's
//!   `solve_lower_triangular_with_diag_mut` and `solve_upper_triangular_vector_mut` do; a zero
//!   diagonal entry met by the back substitution makes it fail (nalgebra's `solve` returns
//!   `None` there).

use nalgebra::{DMatrix, DVector};

use crate::{ModelError, Result};

/// LU factors P A = L U of a square matrix, in reusable storage (module documentation): the
/// same factors, determinant and solutions as nalgebra's `A.lu()` bit for bit. Once the
/// storage has held an n × n factorisation, factoring and solving n × n systems allocates
/// nothing.
#[derive(Debug, Clone, Default)]
pub struct DenseLu {
    /// L below the diagonal (unit diagonal implied) and U on and above it.
    lu: DMatrix<f64>,
    /// Row transpositions (i, pivot row), in the order applied; only those with i ≠ pivot.
    swaps: Vec<(usize, usize)>,
}

impl DenseLu {
    /// Factor the square matrix `a` (copied into this factorisation's storage, which is
    /// reallocated only when its shape differs from `a`'s, as is the transposition list's
    /// capacity when below n). A non-square `a` is [`ModelError::SizeMismatch`]. A singular
    /// `a` factors (as nalgebra's does: its zero pivots are skipped); its determinant is then
    /// 0 and [`Self::solve_mut`] may fail.
    pub fn factor(&mut self, a: &DMatrix<f64>) -> Result<()> {
        let n = a.nrows();
        if a.ncols() != n {
            return Err(ModelError::SizeMismatch {
                what: "columns of the square matrix to factor".into(),
                expected: n,
                got: a.ncols(),
            });
        }
        if self.lu.shape() != a.shape() {
            self.lu = DMatrix::zeros(n, n);
        }
        self.lu.copy_from(a);
        self.swaps.clear();
        self.swaps.reserve(n);
        // Column-major storage: entry (r, c) is data[c·n + r]. The loops run over contiguous
        // column slices (no bounds checks in the inner loops); the arithmetic is nalgebra's,
        // operation for operation.
        let data = self.lu.as_mut_slice();
        for i in 0..n {
            let col_i = i * n;
            // icamax: the first entry of largest modulus in column i, rows i...
            let mut piv = i;
            let mut best = data[col_i + i].abs();
            for (r, v) in data[col_i + i + 1..col_i + n].iter().enumerate() {
                let v = v.abs();
                if v > best {
                    best = v;
                    piv = i + 1 + r;
                }
            }
            let diag = data[col_i + piv];
            if diag == 0.0 {
                continue;
            }
            if piv != i {
                self.swaps.push((i, piv));
                for c in 0..=i {
                    data.swap(c * n + i, c * n + piv);
                }
            }
            let inv_diag = 1.0 / diag;
            for v in &mut data[col_i + i + 1..col_i + n] {
                *v *= inv_diag;
            }
            for c in i + 1..n {
                let (left, right) = data.split_at_mut(c * n);
                let multipliers = &left[col_i + i + 1..col_i + n];
                let column = &mut right[..n];
                if piv != i {
                    column.swap(i, piv);
                }
                let a = -column[i];
                for (x, m) in column[i + 1..].iter_mut().zip(multipliers) {
                    *x += a * *m;
                }
            }
        }
        Ok(())
    }

    /// Order of the factored matrix (0 before the first [`Self::factor`]).
    pub fn dim(&self) -> usize {
        self.lu.nrows()
    }

    /// The packed factors: U on and above the diagonal, L's multipliers below it (unit
    /// diagonal implied), as nalgebra's `LU` stores them.
    pub fn packed(&self) -> &DMatrix<f64> {
        &self.lu
    }

    /// det A: the product of U's diagonal (from 1, in order) times the permutation's sign.
    /// No allocation.
    pub fn determinant(&self) -> f64 {
        let mut res = 1.0;
        for i in 0..self.lu.nrows() {
            res *= self.lu[(i, i)];
        }
        let sign = if self.swaps.len().is_multiple_of(2) {
            1.0
        } else {
            -1.0
        };
        res * sign
    }

    /// Overwrite `b` (n entries) with A⁻¹ b; no allocation. False (and `b` unspecified) when
    /// U has a zero diagonal entry, where nalgebra's `solve` returns `None`; false also when
    /// `b` does not have n entries.
    pub fn solve_mut(&self, b: &mut DVector<f64>) -> bool {
        let n = self.lu.nrows();
        if b.len() != n {
            return false;
        }
        for &(i, j) in &self.swaps {
            b.swap_rows(i, j);
        }
        let (data, b) = (self.lu.as_slice(), b.as_mut_slice());
        for i in 0..n.saturating_sub(1) {
            let coeff = b[i] / 1.0;
            let a = -coeff;
            for (x, l) in b[i + 1..].iter_mut().zip(&data[i * n + i + 1..(i + 1) * n]) {
                *x += a * *l;
            }
        }
        for i in (0..n).rev() {
            let diag = data[i * n + i];
            if diag == 0.0 {
                return false;
            }
            let coeff = b[i] / diag;
            b[i] = coeff;
            let a = -coeff;
            for (x, u) in b[..i].iter_mut().zip(&data[i * n..i * n + i]) {
                *x += a * *u;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::DenseLu;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn same(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    /// Random matrices of orders 1..30, generic, nearly singular (a row a tiny perturbation of
    /// a combination of others), exactly singular (a repeated row, a zero column, the zero
    /// matrix) and with ties in the pivot column: packed factors, determinant and solution
    /// (or failure) equal nalgebra's bit for bit.
    #[test]
    fn dense_lu_matches_nalgebra_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        let mut lu = DenseLu::default();
        let mut failures_seen = 0;
        for case in 0..3000 {
            let n = 1 + case % 30;
            let kind = (case / 30) % 7;
            let mut a = DMatrix::from_fn(n, n, |_, _| rng.gen_range(-1.0..1.0));
            match kind {
                1 if n > 1 => {
                    let (i, j) = (rng.gen_range(0..n), rng.gen_range(0..n));
                    let eps = 1e-15 * rng.gen_range(-1.0..1.0);
                    for c in 0..n {
                        a[(i, c)] = 0.5 * a[(j, c)] + eps;
                    }
                }
                2 if n > 1 => {
                    let (i, j) = (rng.gen_range(0..n), rng.gen_range(0..n));
                    for c in 0..n {
                        a[(i, c)] = a[(j, c)];
                    }
                }
                3 => {
                    let j = rng.gen_range(0..n);
                    a.column_mut(j).fill(0.0);
                }
                4 => a.fill(0.0),
                5 => a.apply(|v| *v = f64::round(*v * 3.0)),
                6 => a.apply(|v: &mut f64| *v = if *v > 0.5 { 1.0 } else { 0.0 }),
                _ => {}
            }
            let b = DVector::from_fn(n, |_, _| rng.gen_range(-1.0..1.0));
            let reference = a.clone().lu();
            lu.factor(&a).expect("square");
            assert!(
                same(lu.packed().as_slice(), reference.lu_internal().as_slice()),
                "case {case}: factors"
            );
            assert_eq!(
                lu.determinant().to_bits(),
                reference.determinant().to_bits(),
                "case {case}: determinant"
            );
            let mut x = b.clone();
            let ok = lu.solve_mut(&mut x);
            match reference.solve(&b) {
                Some(y) => {
                    assert!(ok, "case {case}: nalgebra solved, DenseLu failed");
                    assert!(same(x.as_slice(), y.as_slice()), "case {case}: solution");
                }
                None => {
                    assert!(!ok, "case {case}: nalgebra failed, DenseLu solved");
                    failures_seen += 1;
                }
            }
        }
        assert!(
            failures_seen > 100,
            "singular cases exercised: {failures_seen}"
        );
    }

    #[test]
    fn dense_lu_rejects_non_square_and_mismatched_rhs() {
        let mut lu = DenseLu::default();
        assert!(lu.factor(&DMatrix::zeros(2, 3)).is_err());
        lu.factor(&DMatrix::identity(3, 3)).expect("square");
        assert!(!lu.solve_mut(&mut DVector::zeros(2)));
        assert_eq!(lu.dim(), 3);
    }
}
