//! Rigid-body piece: A_fixed ẋ = 0 pins the fixed coordinates (3 rows in 2D, 6 in 3D).

use crate::{
    ConstraintSet, LinearRowsMut, Result, RowCounts, SparseObjectiveMut, SparseRowsMut,
    StepContext, VarLayout,
};

/// A_fixed ẋ = 0: removes the rigid-body modes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RigidBody;

impl ConstraintSet for RigidBody {
    fn name(&self) -> &str {
        "rigid-body"
    }
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts> {
        Ok(RowCounts {
            eq: ctx.truss.fixed().len(),
            ..Default::default()
        })
    }
    fn linear(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        mut eq: LinearRowsMut<'_>,
        _: LinearRowsMut<'_>,
    ) -> Result<()> {
        for (row, f) in ctx.truss.fixed().iter().enumerate() {
            eq.a[(row, vars.xdot.start + ctx.truss.coord(f.vertex, f.axis))] = 1.0;
        }
        Ok(())
    }
    /// No objective terms (overrides the dense fallback, which would scan n² entries).
    fn objective_sparse(&self, _: &StepContext, _: &VarLayout, _: &mut SparseObjectiveMut<'_>) {}
    fn linear_sparse(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        mut eq: SparseRowsMut<'_>,
        _: SparseRowsMut<'_>,
    ) -> Result<()> {
        for (row, f) in ctx.truss.fixed().iter().enumerate() {
            eq.add(
                row,
                vars.xdot.start + ctx.truss.coord(f.vertex, f.axis),
                1.0,
            );
        }
        Ok(())
    }
}
