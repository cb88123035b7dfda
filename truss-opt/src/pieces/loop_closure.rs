//! Loop closure: A_loop ẋ = 0, every tube keeps its perimeter.

use crate::{
    ConstraintSet, LinearRowsMut, Result, RowCounts, SparseObjectiveMut, SparseRowsMut,
    StepContext, VarLayout,
};

/// A_loop ẋ = 0, one row per triangle: the sum of the triangle's rows of R(x_k).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopClosure;

impl ConstraintSet for LoopClosure {
    fn name(&self) -> &str {
        "loop-closure"
    }
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts> {
        Ok(RowCounts {
            eq: ctx.truss.num_triangles(),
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
        let n = vars.xdot.len();
        for (e, edge) in ctx.truss.edges().iter().enumerate() {
            let mut row = eq.a.view_mut((edge.triangle, vars.xdot.start), (1, n));
            row += ctx.rigidity().row(e);
        }
        Ok(())
    }
    /// No objective terms (overrides the dense fallback, which would scan n² entries).
    fn objective_sparse(&self, _: &StepContext, _: &VarLayout, _: &mut SparseObjectiveMut<'_>) {}
    /// Row t is the sum of triangle t's rows of R: 2D entries per edge, added in edge order
    /// (the dense order), so the summed entries equal the dense ones bit for bit.
    fn linear_sparse(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        mut eq: SparseRowsMut<'_>,
        _: SparseRowsMut<'_>,
    ) -> Result<()> {
        let r = ctx.rigidity_rows();
        for (e, edge) in ctx.truss.edges().iter().enumerate() {
            let (cols, vals) = r.row(e);
            for (&c, &v) in cols.iter().zip(vals) {
                eq.add(edge.triangle, vars.xdot.start + c, v);
            }
        }
        Ok(())
    }
}
