//! Loop closure: A_loop ẋ = 0, every tube keeps its perimeter.

use crate::{ConstraintSet, LinearRowsMut, Result, RowCounts, StepContext, VarLayout};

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
            row += ctx.rigidity.row(e);
        }
        Ok(())
    }
}
