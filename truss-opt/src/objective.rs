//! Objectives: quadratic in ẋ, ½ ẋᵀ P ẋ + qᵀ ẋ.

use nalgebra::{DMatrix, DVector};

use crate::{OptError, Result, StepContext, VarLayout};

/// A quadratic objective on ẋ. Implementations add their P and q blocks.
pub trait Objective: Send + Sync + std::fmt::Debug {
    /// Short name.
    fn name(&self) -> &str;
    /// Add ½ ẋᵀ P ẋ + qᵀ ẋ to the (zeroed) `p` (n × n) and `q` (n).
    fn quadratic(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        p: &mut DMatrix<f64>,
        q: &mut DVector<f64>,
    ) -> Result<()>;
}

/// The paper's objective (Eq. 5): ‖R ẋ‖² + k_f ΔLᵀ R ẋ, the squared edge-length rate plus a
/// formation-preserving pull towards the nominal lengths. P = 2 RᵀR, q = k_f RᵀΔL.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LengthRateObjective {
    k_f: f64,
}

impl Default for LengthRateObjective {
    fn default() -> Self {
        Self {
            k_f: crate::defaults::K_F,
        }
    }
}

impl LengthRateObjective {
    /// With formation gain `k_f` (≥ 0, default 1).
    pub fn with_k_f(k_f: f64) -> Result<Self> {
        if !(k_f.is_finite() && k_f >= 0.0) {
            return Err(OptError::InvalidParameter {
                name: "k_f".into(),
                value: k_f,
                reason: "must be finite and non-negative".into(),
            });
        }
        Ok(Self { k_f })
    }
    /// The gain k_f.
    pub fn k_f(&self) -> f64 {
        self.k_f
    }
}

impl Objective for LengthRateObjective {
    fn name(&self) -> &str {
        "length-rate"
    }
    fn quadratic(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        p: &mut DMatrix<f64>,
        q: &mut DVector<f64>,
    ) -> Result<()> {
        let r = &ctx.rigidity;
        let n = vars.xdot.len();
        let rtr = r.tr_mul(r);
        let mut block = p.view_mut((vars.xdot.start, vars.xdot.start), (n, n));
        block += rtr * 2.0;
        let mut qx = q.rows_mut(vars.xdot.start, n);
        qx += r.tr_mul(&ctx.delta_lengths) * self.k_f;
        Ok(())
    }
}
