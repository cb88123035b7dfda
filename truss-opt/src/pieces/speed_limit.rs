//! Roller speed limit: |[(Bᵀ)⁺ R ẋ]_i| ≤ ḋ_max for every active roller.

use crate::{
    ConstraintSet, LinearRowsMut, OptError, Result, RowCounts, SparseObjectiveMut, SparseRowsMut,
    StepContext, VarLayout,
};

/// |ḋ_i| ≤ ḋ_max (m/s) as 2·N_rollers linear rows; `None` uses the truss's physical limit.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RollerSpeedLimit {
    max: Option<f64>,
}

impl RollerSpeedLimit {
    /// An explicit limit ḋ_max > 0 (m/s).
    pub fn with_max(max: f64) -> Result<Self> {
        if !(max.is_finite() && max > 0.0) {
            return Err(OptError::InvalidParameter {
                name: "roller speed limit".into(),
                value: max,
                reason: "must be positive and finite".into(),
            });
        }
        Ok(Self { max: Some(max) })
    }
    fn limit(&self, ctx: &StepContext) -> f64 {
        self.max.unwrap_or(ctx.truss.limits().roller_speed_max)
    }
}

impl ConstraintSet for RollerSpeedLimit {
    fn name(&self) -> &str {
        "roller-speed-limit"
    }
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts> {
        Ok(RowCounts {
            ineq: 2 * ctx.truss.num_rollers(),
            ..Default::default()
        })
    }
    fn linear(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        _: LinearRowsMut<'_>,
        mut ineq: LinearRowsMut<'_>,
    ) -> Result<()> {
        let (m, n, lim) = (ctx.truss.num_rollers(), vars.xdot.len(), self.limit(ctx));
        for i in 0..m {
            let row = ctx.inverse_kinematics().row(i);
            ineq.a
                .view_mut((2 * i, vars.xdot.start), (1, n))
                .copy_from(&row);
            ineq.a
                .view_mut((2 * i + 1, vars.xdot.start), (1, n))
                .copy_from(&(-row));
            ineq.b[2 * i] = lim;
            ineq.b[2 * i + 1] = lim;
        }
        Ok(())
    }
    /// No objective terms (overrides the dense fallback, which would scan n² entries).
    fn objective_sparse(&self, _: &StepContext, _: &VarLayout, _: &mut SparseObjectiveMut<'_>) {}
    fn linear_sparse(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        _: SparseRowsMut<'_>,
        mut ineq: SparseRowsMut<'_>,
    ) -> Result<()> {
        let (m, lim) = (ctx.truss.num_rollers(), self.limit(ctx));
        let ik = ctx.inverse_kinematics_rows();
        for i in 0..m {
            let (cols, vals) = ik.row(i);
            for (&c, &v) in cols.iter().zip(vals) {
                ineq.add(2 * i, vars.xdot.start + c, v);
                ineq.add(2 * i + 1, vars.xdot.start + c, -v);
            }
            ineq.b[2 * i] = lim;
            ineq.b[2 * i + 1] = lim;
        }
        Ok(())
    }
}
