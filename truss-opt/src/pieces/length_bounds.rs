//! Edge-length bounds: L_min ≤ L(x_k) + Δt R ẋ ≤ L_max (rollers cannot pass each other).

use crate::{
    ConstraintSet, LinearRowsMut, OptError, Result, RowCounts, SparseObjectiveMut, SparseRowsMut,
    StepContext, VarLayout,
};

/// Keeps every predicted edge length in [L_min, L_max] (m); `None` uses the truss's limits.
/// An infinite L_max contributes no upper rows.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EdgeLengthBounds {
    min: Option<f64>,
    max: Option<f64>,
}

impl EdgeLengthBounds {
    /// Explicit bounds, 0 ≤ min < max (m); `max` may be infinite.
    pub fn with_bounds(min: f64, max: f64) -> Result<Self> {
        if !(min.is_finite() && min >= 0.0 && max > min) {
            return Err(OptError::InvalidParameter {
                name: "edge length bounds".into(),
                value: min,
                reason: format!("need 0 ≤ min < max, got [{min}, {max}]"),
            });
        }
        Ok(Self {
            min: Some(min),
            max: Some(max),
        })
    }
    fn bounds(&self, ctx: &StepContext) -> (f64, f64) {
        let l = ctx.truss.limits();
        (
            self.min.unwrap_or(l.length_min),
            self.max.unwrap_or(l.length_max),
        )
    }
}

impl ConstraintSet for EdgeLengthBounds {
    fn name(&self) -> &str {
        "edge-length-bounds"
    }
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts> {
        let (_, max) = self.bounds(ctx);
        let per_edge = if max.is_finite() { 2 } else { 1 };
        Ok(RowCounts {
            ineq: per_edge * ctx.truss.num_edges(),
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
        let (min, max) = self.bounds(ctx);
        let (n, dt) = (vars.xdot.len(), ctx.dt);
        let mut row = 0;
        for e in 0..ctx.truss.num_edges() {
            let r = ctx.rigidity().row(e) * dt;
            // −Δt R_e ẋ ≤ L_e − L_min
            ineq.a
                .view_mut((row, vars.xdot.start), (1, n))
                .copy_from(&(-&r));
            ineq.b[row] = ctx.lengths[e] - min;
            row += 1;
            if max.is_finite() {
                ineq.a
                    .view_mut((row, vars.xdot.start), (1, n))
                    .copy_from(&r);
                ineq.b[row] = max - ctx.lengths[e];
                row += 1;
            }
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
        let (min, max) = self.bounds(ctx);
        let dt = ctx.dt;
        let r = ctx.rigidity_rows();
        let mut row = 0;
        for e in 0..ctx.truss.num_edges() {
            let (cols, vals) = r.row(e);
            for (&c, &v) in cols.iter().zip(vals) {
                ineq.add(row, vars.xdot.start + c, -(v * dt));
            }
            ineq.b[row] = ctx.lengths[e] - min;
            row += 1;
            if max.is_finite() {
                for (&c, &v) in cols.iter().zip(vals) {
                    ineq.add(row, vars.xdot.start + c, v * dt);
                }
                ineq.b[row] = max - ctx.lengths[e];
                row += 1;
            }
        }
        Ok(())
    }
}
