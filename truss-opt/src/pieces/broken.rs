//! Broken rollers (paper Eq. 6): ḋ_i = [(Bᵀ)⁺ R(x_k)]_{i,:} ẋ = 0 for every failed roller i.

use crate::{
    ConstraintSet, LinearRowsMut, OptError, Result, RowCounts, SparseObjectiveMut, SparseRowsMut,
    StepContext, VarLayout,
};

/// A_broken ẋ = 0 for a failure set F (0-based roller indices; any combination).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct BrokenRollers {
    failed: Vec<usize>,
}

impl BrokenRollers {
    /// Failure set from 0-based roller indices (duplicates removed, sorted).
    pub fn new(mut failed: Vec<usize>) -> Self {
        failed.sort_unstable();
        failed.dedup();
        Self { failed }
    }
    /// The failure set (0-based, sorted).
    pub fn failed(&self) -> &[usize] {
        &self.failed
    }
}

impl ConstraintSet for BrokenRollers {
    fn name(&self) -> &str {
        "broken-rollers"
    }
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts> {
        let count = ctx.truss.num_rollers();
        if let Some(&bad) = self.failed.iter().find(|&&i| i >= count) {
            return Err(OptError::InconsistentPiece {
                piece: "broken-rollers".into(),
                reason: format!("roller R{} does not exist (the truss has {count})", bad + 1),
            });
        }
        Ok(RowCounts {
            eq: self.failed.len(),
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
        for (row, &i) in self.failed.iter().enumerate() {
            eq.a.view_mut((row, vars.xdot.start), (1, n))
                .copy_from(&ctx.inverse_kinematics().row(i));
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
        let ik = ctx.inverse_kinematics_rows();
        for (row, &i) in self.failed.iter().enumerate() {
            let (cols, vals) = ik.row(i);
            for (&c, &v) in cols.iter().zip(vals) {
                eq.add(row, vars.xdot.start + c, v);
            }
        }
        Ok(())
    }
}
