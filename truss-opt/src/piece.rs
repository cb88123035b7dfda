//! The [`ConstraintSet`] trait: one composable piece of the per-step problem.

use std::ops::Range;

use nalgebra::{DMatrix, DMatrixViewMut, DVector, DVectorViewMut};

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

    /// Add objective terms ½ zᵀ P z + qᵀ z (e.g. a slack penalty).
    fn objective(
        &self,
        _ctx: &StepContext,
        _vars: &VarLayout,
        _p: &mut DMatrix<f64>,
        _q: &mut DVector<f64>,
    ) {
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
