//! Soft motion: the motion constraint with a penalised slack, so that when the exact motion is
//! infeasible (barrier, failures, limits) the robot moves as close to it as it safely can.

use nalgebra::{DMatrix, DVector};

use super::{check_axes, Motion};
use crate::{
    ConstraintSet, LinearRowsMut, OptError, Result, RowCounts, SparseObjectiveMut, SparseRowsMut,
    StepContext, VarLayout,
};

/// ṗ_target\[a\] − s_a = b_move\[a\] with objective term w·‖s‖² (w in (s/m)², default 1e4).
/// Use it instead of [`Motion`], not with it.
#[derive(Debug, Clone, PartialEq)]
pub struct SoftMotion {
    axes: Option<Vec<usize>>,
    weight: f64,
}

impl Default for SoftMotion {
    fn default() -> Self {
        Self {
            axes: None,
            weight: 1e4,
        }
    }
}

impl SoftMotion {
    /// Penalty weight w > 0 on the squared slack.
    pub fn with_weight(mut self, weight: f64) -> Result<Self> {
        if !(weight.is_finite() && weight > 0.0) {
            return Err(OptError::InvalidParameter {
                name: "soft motion weight".into(),
                value: weight,
                reason: "must be positive and finite".into(),
            });
        }
        self.weight = weight;
        Ok(self)
    }
    /// Restrict to these axes.
    pub fn with_axes(mut self, axes: Vec<usize>) -> Self {
        self.axes = Some(axes);
        self
    }
    /// The penalty weight.
    pub fn weight(&self) -> f64 {
        self.weight
    }
}

impl ConstraintSet for SoftMotion {
    fn name(&self) -> &str {
        "soft-motion"
    }
    fn extra_variables(&self, ctx: &StepContext) -> Result<usize> {
        Ok(Motion::resolved(&self.axes, ctx.truss.dim()).len())
    }
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts> {
        let axes = Motion::resolved(&self.axes, ctx.truss.dim());
        check_axes("soft-motion", &axes, ctx.truss.dim())?;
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
        for (row, &a) in Motion::resolved(&self.axes, t.dim()).iter().enumerate() {
            eq.a[(row, vars.xdot.start + t.coord(t.target(), a))] = 1.0;
            eq.a[(row, vars.own.start + row)] = -1.0;
            eq.b[row] = ctx.target_velocity[a];
        }
        Ok(())
    }
    fn objective(
        &self,
        _: &StepContext,
        vars: &VarLayout,
        p: &mut DMatrix<f64>,
        _: &mut DVector<f64>,
    ) {
        for i in vars.own.clone() {
            p[(i, i)] += 2.0 * self.weight;
        }
    }
    fn linear_sparse(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        mut eq: SparseRowsMut<'_>,
        _: SparseRowsMut<'_>,
    ) -> Result<()> {
        let t = ctx.truss;
        for (row, &a) in Motion::resolved(&self.axes, t.dim()).iter().enumerate() {
            eq.add(row, vars.xdot.start + t.coord(t.target(), a), 1.0);
            eq.add(row, vars.own.start + row, -1.0);
            eq.b[row] = ctx.target_velocity[a];
        }
        Ok(())
    }
    fn objective_sparse(
        &self,
        _: &StepContext,
        vars: &VarLayout,
        out: &mut SparseObjectiveMut<'_>,
    ) {
        for i in vars.own.clone() {
            out.add(i, i, 2.0 * self.weight);
        }
    }
}
