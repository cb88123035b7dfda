//! Motion: the target vertex moves at the commanded velocity, A_move ẋ = b_move.

use super::check_axes;
use crate::{
    ConstraintSet, LinearRowsMut, Result, RowCounts, SparseObjectiveMut, SparseRowsMut,
    StepContext, VarLayout,
};

/// Hard motion constraint on selected axes of the target vertex: ṗ_target\[a\] = b_move\[a\]
/// (m/s) for each axis a. The velocity is read from the step input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Motion {
    axes: Option<Vec<usize>>,
}

impl Motion {
    /// Constrain every axis of the target vertex (the paper's motion constraint).
    pub fn all_axes() -> Self {
        Self { axes: None }
    }
    /// Constrain only these axes (0 = x, 1 = y, 2 = z); the others are left free.
    pub fn axes(axes: Vec<usize>) -> Self {
        Self { axes: Some(axes) }
    }
    /// The constrained axes: the given ones, or every axis of a `dim`-dimensional truss
    /// (borrowed either way, so that assembling a step allocates nothing here).
    pub(crate) fn resolved(axes: &Option<Vec<usize>>, dim: usize) -> std::borrow::Cow<'_, [usize]> {
        const ALL: [usize; 3] = [0, 1, 2];
        match (axes, ALL.get(..dim)) {
            (Some(a), _) => std::borrow::Cow::Borrowed(a.as_slice()),
            (None, Some(all)) => std::borrow::Cow::Borrowed(all),
            (None, None) => std::borrow::Cow::Owned((0..dim).collect()),
        }
    }
}

impl Default for Motion {
    fn default() -> Self {
        Self::all_axes()
    }
}

impl ConstraintSet for Motion {
    fn name(&self) -> &str {
        "motion"
    }
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts> {
        let axes = Self::resolved(&self.axes, ctx.truss.dim());
        check_axes("motion", &axes, ctx.truss.dim())?;
        Ok(RowCounts {
            eq: axes.len(),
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
        let t = ctx.truss;
        for (row, &a) in Self::resolved(&self.axes, t.dim()).iter().enumerate() {
            eq.a[(row, vars.xdot.start + t.coord(t.target(), a))] = 1.0;
            eq.b[row] = ctx.target_velocity[a];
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
        let t = ctx.truss;
        for (row, &a) in Self::resolved(&self.axes, t.dim()).iter().enumerate() {
            eq.add(row, vars.xdot.start + t.coord(t.target(), a), 1.0);
            eq.b[row] = ctx.target_velocity[a];
        }
        Ok(())
    }
}
