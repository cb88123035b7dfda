//! Whether A_eq z = b_eq has a solution, without a dense SVD (the large-problem path of the
//! pre-check, docs/solvers/osqp-linearised.md item 1).
//!
//! b is consistent exactly when the least-squares residual b − A A⁺ b vanishes. With
//! M = AAᵀ (m × m, sparse: two rows of A_eq share an entry only where they share a
//! variable) and a small shift δ, the iteration
//!
//! ```text
//! y_{k+1} = y_k + (M + δI)⁻¹ r_k,   r_{k+1} = b − A Aᵀ y_{k+1}
//! ```
//!
//! (iterated Tikhonov, i.e. iterative refinement of the shifted normal equations, with the
//! residual always recomputed from A itself) multiplies the component of r along an
//! eigenvector of M with eigenvalue λ by δ/(λ + δ) per step and leaves the component in the
//! null space of Aᵀ (λ = 0) unchanged. So r converges to the part of b that no z can reach:
//! the residual falls below the tolerance when b is consistent, and stalls at that part when
//! it is not. One sparse Cholesky factor of M + δI (symbolic analysis reused while the
//! pattern of A_eq is unchanged) serves every step; each step is two triangular solves and two
//! products with the nonzeros of A.
//!
//! With δ = [`SHIFT_REL`]·max_i ‖a_i‖², a direction with λ ≥ 10⁻⁸·max‖a_i‖² (a singular value
//! above 10⁻⁴ of the largest) loses at least 99 % of its residual per step. The stall test
//! (the residual's 2-norm falls by less than [`STALL_DECREASE`] in one step) can only hold
//! when what is left lies along eigenvalues below ≈ 10⁻⁴δ, i.e. singular values below
//! ≈ 10⁻⁷ of the largest: those count as dependent here, where the dense check's cutoff is
//! 10⁻¹² ([`super::model`]). Between the two cutoffs the checks can differ; a decision is only
//! taken when the iteration stalled or converged, and otherwise (the cap
//! [`MAX_REFINEMENTS`], a failed factorisation) the caller falls back to the dense SVD.

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
#[cfg(test)]
use nalgebra::DMatrix;
use nalgebra::DVector;
use truss_opt::CscMatrix;

/// δ relative to the largest squared row norm of A_eq.
pub(super) const SHIFT_REL: f64 = 1e-10;
/// The residual has stalled when its 2-norm falls by less than this fraction in one step.
pub(super) const STALL_DECREASE: f64 = 1e-4;
/// Refinement steps before the check gives up ([`Verdict::Undecided`]).
pub(super) const MAX_REFINEMENTS: usize = 50;

/// What the sparse check concluded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Verdict {
    /// The residual fell below the tolerance.
    Consistent,
    /// The residual stalled above the tolerance.
    Inconsistent,
    /// Neither within [`MAX_REFINEMENTS`] steps, or the factorisation failed.
    Undecided,
}

/// The sparse check with the symbolic Cholesky analysis of its last pattern of AAᵀ.
#[derive(Default)]
pub(super) struct SparseEqualityCheck {
    /// Upper triangle of AAᵀ + δI in CSC (the diagonal always stored).
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    symbolic: Option<SymbolicLlt<usize>>,
    /// Symbolic analyses done so far (every other check reused one).
    pub analyses: usize,
}

impl std::fmt::Debug for SparseEqualityCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SparseEqualityCheck")
            .field("nnz", &self.row_idx.len())
            .field("analyses", &self.analyses)
            .finish_non_exhaustive()
    }
}

/// A's nonzeros by column (rows increasing within a column).
struct Columns {
    ptr: Vec<usize>,
    rows: Vec<usize>,
    values: Vec<f64>,
}

impl Columns {
    #[cfg(test)]
    fn of(a: &DMatrix<f64>) -> Self {
        let (m, n) = a.shape();
        let mut ptr = Vec::with_capacity(n + 1);
        let (mut rows, mut values) = (Vec::new(), Vec::new());
        ptr.push(0);
        for j in 0..n {
            for i in 0..m {
                let v = a[(i, j)];
                if v != 0.0 {
                    rows.push(i);
                    values.push(v);
                }
            }
            ptr.push(rows.len());
        }
        Self { ptr, rows, values }
    }

    /// The nonzeros of a CSC matrix (its stored zeros dropped, so that the same matrix gives
    /// the same columns as [`Columns::of`]), O(stored entries).
    fn of_csc(a: &CscMatrix) -> Self {
        let mut ptr = Vec::with_capacity(a.ncols + 1);
        let (mut rows, mut values) = (Vec::with_capacity(a.nnz()), Vec::with_capacity(a.nnz()));
        ptr.push(0);
        for j in 0..a.ncols {
            let (r, v) = a.column(j);
            for (&i, &x) in r.iter().zip(v) {
                if x != 0.0 {
                    rows.push(i);
                    values.push(x);
                }
            }
            ptr.push(rows.len());
        }
        Self { ptr, rows, values }
    }

    fn column(&self, j: usize) -> (&[usize], &[f64]) {
        let r = self.ptr[j]..self.ptr[j + 1];
        (&self.rows[r.clone()], &self.values[r])
    }

    fn ncols(&self) -> usize {
        self.ptr.len() - 1
    }

    /// r = b − A Aᵀ y, with x = Aᵀy in `x`.
    fn residual(&self, b: &DVector<f64>, y: &DVector<f64>, x: &mut [f64], r: &mut DVector<f64>) {
        for (j, xj) in x.iter_mut().enumerate() {
            let (rows, values) = self.column(j);
            *xj = rows.iter().zip(values).map(|(&i, &v)| v * y[i]).sum();
        }
        r.copy_from(b);
        for (j, &xj) in x.iter().enumerate() {
            let (rows, values) = self.column(j);
            for (&i, &v) in rows.iter().zip(values) {
                r[i] -= v * xj;
            }
        }
    }
}

impl SparseEqualityCheck {
    /// Whether A z = b has a solution: its least-squares residual within
    /// `tol`·max(1, ‖b‖∞) (module docs for the method and its cutoff).
    #[cfg(test)]
    pub fn check(&mut self, a: &DMatrix<f64>, b: &DVector<f64>, tol: f64) -> Verdict {
        if a.nrows() == 0 {
            return Verdict::Consistent;
        }
        self.check_columns(a.nrows(), &Columns::of(a), b, tol)
    }

    /// [`SparseEqualityCheck::check`] on A in CSC: O(nonzeros) to set up.
    pub fn check_csc(&mut self, a: &CscMatrix, b: &DVector<f64>, tol: f64) -> Verdict {
        if a.nrows == 0 {
            return Verdict::Consistent;
        }
        self.check_columns(a.nrows, &Columns::of_csc(a), b, tol)
    }

    fn check_columns(&mut self, m: usize, cols: &Columns, b: &DVector<f64>, tol: f64) -> Verdict {
        // Pattern of the upper triangle of AAᵀ, keyed (column, row) with row ≤ column.
        let mut keys: Vec<(usize, usize)> = (0..m).map(|i| (i, i)).collect();
        for j in 0..cols.ncols() {
            let (rows, _) = cols.column(j);
            for (p, &r1) in rows.iter().enumerate() {
                keys.extend(rows[p..].iter().map(|&r2| (r2, r1)));
            }
        }
        keys.sort_unstable();
        keys.dedup();
        let mut col_ptr = Vec::with_capacity(m + 1);
        col_ptr.push(0);
        let mut row_idx = Vec::with_capacity(keys.len());
        for (k, &(c, r)) in keys.iter().enumerate() {
            while col_ptr.len() <= c {
                col_ptr.push(k);
            }
            row_idx.push(r);
        }
        while col_ptr.len() <= m {
            col_ptr.push(row_idx.len());
        }
        let slot = |r: usize, c: usize| -> Option<usize> {
            let range = col_ptr[c]..col_ptr[c + 1];
            row_idx[range.clone()]
                .binary_search(&r)
                .ok()
                .map(|k| range.start + k)
        };
        let mut values = vec![0.0; row_idx.len()];
        for j in 0..cols.ncols() {
            let (rows, vals) = cols.column(j);
            for (p, (&r1, &v1)) in rows.iter().zip(vals).enumerate() {
                for (&r2, &v2) in rows[p..].iter().zip(&vals[p..]) {
                    let Some(s) = slot(r1, r2) else {
                        return Verdict::Undecided;
                    };
                    values[s] += v1 * v2;
                }
            }
        }
        let diagonal: Option<Vec<usize>> = (0..m).map(|i| slot(i, i)).collect();
        let Some(diagonal) = diagonal else {
            return Verdict::Undecided;
        };
        let scale = diagonal.iter().fold(0.0_f64, |w, &s| w.max(values[s]));
        let shift = if scale > 0.0 { SHIFT_REL * scale } else { 1.0 };
        for &s in &diagonal {
            values[s] += shift;
        }
        if self.col_ptr != col_ptr || self.row_idx != row_idx || self.symbolic.is_none() {
            let sym = SymbolicSparseColMatRef::new_checked(m, m, &col_ptr, None, &row_idx);
            self.symbolic = SymbolicLlt::try_new(sym, faer::Side::Upper).ok();
            self.col_ptr = col_ptr;
            self.row_idx = row_idx;
            self.analyses += 1;
        }
        let Some(symbolic) = self.symbolic.clone() else {
            return Verdict::Undecided;
        };
        let sym = SymbolicSparseColMatRef::new_checked(m, m, &self.col_ptr, None, &self.row_idx);
        let mat = SparseColMatRef::new(sym, &values);
        let Ok(llt) = Llt::try_new_with_symbolic(symbolic, mat, faer::Side::Upper) else {
            return Verdict::Undecided;
        };
        refine(cols, &llt, b, tol * b.amax().max(1.0))
    }
}

/// The refinement of the module docs, from y = 0.
fn refine(cols: &Columns, llt: &Llt<usize, f64>, b: &DVector<f64>, tol: f64) -> Verdict {
    let m = b.len();
    let mut y = DVector::zeros(m);
    let mut r = b.clone();
    let mut dy = DVector::zeros(m);
    let mut x = vec![0.0; cols.ncols()];
    let mut norm = r.norm();
    for _ in 0..MAX_REFINEMENTS {
        let worst = r.amax();
        if !worst.is_finite() {
            return Verdict::Undecided;
        }
        if worst <= tol {
            return Verdict::Consistent;
        }
        dy.copy_from(&r);
        llt.solve_in_place(faer::MatMut::from_column_major_slice_mut(
            dy.as_mut_slice(),
            m,
            1,
        ));
        y += &dy;
        cols.residual(b, &y, &mut x, &mut r);
        let next = r.norm();
        if next >= (1.0 - STALL_DECREASE) * norm {
            return if r.amax() <= tol {
                Verdict::Consistent
            } else {
                Verdict::Inconsistent
            };
        }
        norm = next;
    }
    if r.amax() <= tol {
        Verdict::Consistent
    } else {
        Verdict::Undecided
    }
}
