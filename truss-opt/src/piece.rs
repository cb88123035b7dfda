//! The [`ConstraintSet`] trait: one composable piece of the per-step problem.

use std::ops::Range;

use nalgebra::{DMatrix, DMatrixViewMut, DVector, DVectorViewMut};

use crate::sparse::Triplets;
use crate::{Result, StepContext};

/// How many rows of each kind a piece contributes at this step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RowCounts {
    /// Linear equality rows A z = b.
    pub eq: usize,
    /// Linear inequality rows A z ≤ b.
    pub ineq: usize,
    /// Nonlinear inequality rows g(z) ≥ 0.
    pub nonlinear: usize,
}

/// Where the decision variables live. z = [ẋ; extra variables of each piece in order].
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct VarLayout {
    /// Total number of variables.
    pub n: usize,
    /// Indices of ẋ in z (always `0..D·N`).
    pub xdot: Range<usize>,
    /// Indices of this piece's own extra variables (empty for most pieces).
    pub own: Range<usize>,
}

/// A block of linear rows to fill: `a` (rows × n, zeroed) and `b` (rows, zeroed).
#[derive(Debug)]
pub struct LinearRowsMut<'m> {
    /// Coefficients, one row per constraint, one column per variable.
    pub a: DMatrixViewMut<'m, f64>,
    /// Right-hand side.
    pub b: DVectorViewMut<'m, f64>,
}

/// A block of linear rows to fill on the sparse path ([`crate::Storage::Sparse`]): entries
/// are added one by one (repeated entries are summed, in the order they were added) and the
/// right-hand side `b` (rows, zeroed) is written as in [`LinearRowsMut`]. Row and column
/// indices are local to the block (`0..nrows()`, `0..ncols()`, columns = variables); an
/// entry outside it makes the assembly fail with [`crate::OptError::InconsistentPiece`].
#[derive(Debug)]
pub struct SparseRowsMut<'m> {
    row0: usize,
    nrows: usize,
    entries: &'m mut Triplets,
    /// Right-hand side.
    pub b: DVectorViewMut<'m, f64>,
}

impl<'m> SparseRowsMut<'m> {
    pub(crate) fn new(
        entries: &'m mut Triplets,
        row0: usize,
        nrows: usize,
        b: DVectorViewMut<'m, f64>,
    ) -> Self {
        Self {
            row0,
            nrows,
            entries,
            b,
        }
    }
    /// Rows of the block.
    pub fn nrows(&self) -> usize {
        self.nrows
    }
    /// Columns (the number of variables n).
    pub fn ncols(&self) -> usize {
        self.entries.ncols()
    }
    /// A[row, col] += value.
    #[inline]
    pub fn add(&mut self, row: usize, col: usize, value: f64) {
        if row >= self.nrows {
            // Recorded as outside the whole matrix, so the assembly reports it.
            self.entries.push(usize::MAX, col, value);
            return;
        }
        self.entries.push(self.row0 + row, col, value);
    }
    /// Add the nonzeros of a dense block (`nrows() × ncols()`) and nothing else: how the
    /// default [`ConstraintSet::linear_sparse`] turns a dense `linear` into entries.
    pub fn add_dense(&mut self, a: &DMatrix<f64>) {
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                let v = a[(i, j)];
                if v != 0.0 {
                    self.add(i, j, v);
                }
            }
        }
    }
}

/// The objective terms ½ zᵀPz + qᵀz on the sparse path: entries of P are added one by one
/// (P is symmetric: add both (i, j) and (j, i) off the diagonal, as a dense `objective`
/// would), q is the dense vector itself. See [`SparseRowsMut`] for the index rules.
#[derive(Debug)]
pub struct SparseObjectiveMut<'m> {
    entries: &'m mut Triplets,
    /// Linear term q (n).
    pub q: &'m mut DVector<f64>,
    scratch: &'m mut Option<DMatrix<f64>>,
}

impl<'m> SparseObjectiveMut<'m> {
    pub(crate) fn new(
        entries: &'m mut Triplets,
        q: &'m mut DVector<f64>,
        scratch: &'m mut Option<DMatrix<f64>>,
    ) -> Self {
        Self {
            entries,
            q,
            scratch,
        }
    }
    /// Number of variables n.
    pub fn n(&self) -> usize {
        self.entries.ncols()
    }
    /// P[i, j] += value.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, value: f64) {
        self.entries.push(i, j, value);
    }
    /// Run a dense objective writer `f(p, q)` against a zeroed n × n scratch matrix and add
    /// the nonzeros it left (q is the real one). This is the fallback of
    /// [`ConstraintSet::objective_sparse`] and [`crate::Objective::quadratic_sparse`]; it costs
    /// one pass over n² entries per call, so a piece used on large trusses should write its
    /// entries directly.
    pub fn add_dense<R>(&mut self, f: impl FnOnce(&mut DMatrix<f64>, &mut DVector<f64>) -> R) -> R {
        let n = self.n();
        let scratch = match self.scratch.take() {
            Some(m) if m.shape() == (n, n) => m,
            _ => DMatrix::zeros(n, n),
        };
        let mut scratch = scratch;
        let out = f(&mut scratch, self.q);
        if !crate::problem::all_zero(scratch.as_slice()) {
            for j in 0..n {
                for i in 0..n {
                    let v = scratch[(i, j)];
                    if v != 0.0 {
                        self.entries.push(i, j, v);
                        scratch[(i, j)] = 0.0;
                    }
                }
            }
        }
        *self.scratch = Some(scratch);
        out
    }
}

/// One piece of the control-step problem (docs/conventions.md §2): motion, rigid body, loop closure, broken
/// rollers, barrier, or one of your own.
///
/// A piece declares its row counts at a step ([`ConstraintSet::counts`]), fills its linear
/// rows once per step ([`ConstraintSet::linear`]) and evaluates its nonlinear rows at any
/// candidate z ([`ConstraintSet::nonlinear`]). Only `name` and `counts` are required.
/// Conventions: equalities `A z = b`, linear inequalities `A z ≤ b`, nonlinear inequalities
/// `g(z) ≥ 0`. See docs/problem.md for a worked example of a new piece.
pub trait ConstraintSet: Send + Sync + std::fmt::Debug {
    /// Short name used in reports (e.g. "motion", "barrier").
    fn name(&self) -> &str;

    /// Whether the context must carry the SVD of R(x_k).
    fn needs_spectrum(&self) -> bool {
        false
    }

    /// Number of extra decision variables (e.g. slacks) the piece adds after ẋ.
    fn extra_variables(&self, _ctx: &StepContext) -> Result<usize> {
        Ok(0)
    }

    /// Row counts at this step; also the place to validate the piece against the truss.
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts>;

    /// Fill the linear rows (blocks are exactly `counts().eq` and `counts().ineq` tall).
    fn linear(
        &self,
        _ctx: &StepContext,
        _vars: &VarLayout,
        _eq: LinearRowsMut<'_>,
        _ineq: LinearRowsMut<'_>,
    ) -> Result<()> {
        Ok(())
    }

    /// [`ConstraintSet::linear`] on the sparse path: add the entries of the linear rows.
    /// The default fills dense blocks of just this piece's rows with `linear` and adds their
    /// nonzeros, so a piece that implements only `linear` works on both paths unchanged; the
    /// built-in pieces write their entries directly, in O(nonzeros).
    fn linear_sparse(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        mut eq: SparseRowsMut<'_>,
        mut ineq: SparseRowsMut<'_>,
    ) -> Result<()> {
        let n = eq.ncols();
        let mut a_eq = DMatrix::zeros(eq.nrows(), n);
        let mut a_in = DMatrix::zeros(ineq.nrows(), n);
        let (m_eq, m_in) = (eq.nrows(), ineq.nrows());
        self.linear(
            ctx,
            vars,
            LinearRowsMut {
                a: a_eq.view_mut((0, 0), (m_eq, n)),
                b: eq.b.rows_mut(0, m_eq),
            },
            LinearRowsMut {
                a: a_in.view_mut((0, 0), (m_in, n)),
                b: ineq.b.rows_mut(0, m_in),
            },
        )?;
        eq.add_dense(&a_eq);
        ineq.add_dense(&a_in);
        Ok(())
    }

    /// Evaluate the nonlinear rows g(z) ≥ 0 and their Jacobian (rows × n) at `z`.
    fn nonlinear(
        &self,
        _ctx: &StepContext,
        _vars: &VarLayout,
        _z: &DVector<f64>,
        _g: DVectorViewMut<'_, f64>,
        _jac: DMatrixViewMut<'_, f64>,
    ) -> Result<()> {
        Ok(())
    }

    /// A lower bound on every one of this piece's nonlinear rows at z, proven without
    /// evaluating them, or `None` (the default: no proof). See
    /// [`crate::NlpProblem::nonlinear_lower_bound`].
    fn nonlinear_lower_bound(
        &self,
        _ctx: &StepContext,
        _vars: &VarLayout,
        _z: &DVector<f64>,
    ) -> Result<Option<f64>> {
        Ok(None)
    }

    /// Add objective terms ½ zᵀ P z + qᵀ z (e.g. a slack penalty).
    fn objective(
        &self,
        _ctx: &StepContext,
        _vars: &VarLayout,
        _p: &mut DMatrix<f64>,
        _q: &mut DVector<f64>,
    ) {
    }

    /// [`ConstraintSet::objective`] on the sparse path. The default runs `objective` on a
    /// zeroed dense scratch ([`SparseObjectiveMut::add_dense`]): correct for any piece, but one
    /// pass over n² entries per step; pieces without objective terms on large trusses should
    /// override it with an empty body.
    fn objective_sparse(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        out: &mut SparseObjectiveMut<'_>,
    ) {
        out.add_dense(|p, q| self.objective(ctx, vars, p, q));
    }

    /// The piece's worst violation at z measured by its own, independent means (e.g. a fresh
    /// SVD), or `None` to let the verifier measure the rows.
    fn independent_violation(
        &self,
        _ctx: &StepContext,
        _vars: &VarLayout,
        _z: &DVector<f64>,
    ) -> Result<Option<f64>> {
        Ok(None)
    }
}
