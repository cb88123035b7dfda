//! The NLP side of the backend: the nonlinear rows at a point, violations, the ℓ1 merit, the
//! consistency check of the linear equalities and the quasi-Newton proximal metric.

use nalgebra::{DMatrix, DVector};
use truss_opt::{NlpProblem, Result, Violation};

use super::qp::Shape;

/// Relative rank cutoff of the equality-consistency check (as in [`truss_opt::KktOracle`]).
const RANK_CUTOFF: f64 = 1e-12;
/// H counts as flat along s when sᵀHs ≤ this · ‖s‖² · max(1, ‖H‖max).
const BFGS_FLAT: f64 = 1e-12;

/// g, h and their Jacobians at one point.
#[derive(Debug, Clone, Default)]
pub(super) struct NonlinearEval {
    pub g: DVector<f64>,
    pub jg: DMatrix<f64>,
    pub h: DVector<f64>,
    pub jh: DMatrix<f64>,
}

impl NonlinearEval {
    pub fn resize(&mut self, s: Shape) {
        if self.g.len() != s.m_g || self.jg.ncols() != s.n {
            self.g = DVector::zeros(s.m_g);
            self.jg = DMatrix::zeros(s.m_g, s.n);
        }
        if self.h.len() != s.m_h || self.jh.ncols() != s.n {
            self.h = DVector::zeros(s.m_h);
            self.jh = DMatrix::zeros(s.m_h, s.n);
        }
    }

    /// Evaluate at z; `Ok(false)` when a value or derivative is not finite.
    pub fn evaluate(&mut self, problem: &dyn NlpProblem, z: &DVector<f64>) -> Result<bool> {
        if !self.g.is_empty() {
            problem.nonlinear(z, &mut self.g, &mut self.jg)?;
        }
        if !self.h.is_empty() {
            problem.nonlinear_eq(z, &mut self.h, &mut self.jh)?;
        }
        Ok(self
            .g
            .iter()
            .chain(self.jg.iter())
            .chain(self.h.iter())
            .chain(self.jh.iter())
            .all(|v| v.is_finite()))
    }

    /// Worst nonlinear violation max((−g)⁺, |h|).
    pub fn max_violation(&self) -> f64 {
        Violation::new()
            .at_least_zero(&self.g)
            .equalities(&self.h)
            .max
    }

    /// Sum of the nonlinear violations (the g rows and the h rows summed separately).
    pub fn sum_violation(&self) -> f64 {
        let g = Violation::new().at_least_zero(&self.g).sum;
        g + Violation::new().equalities(&self.h).sum
    }

    /// (J(other) − J(self))ᵀ y over the nonlinear rows, y in OSQP's sign (`y_g`, `y_h`).
    pub fn jacobian_change(&self, other: &Self, y_g: &[f64], y_h: &[f64]) -> DVector<f64> {
        let yg = DVector::from_column_slice(y_g);
        let yh = DVector::from_column_slice(y_h);
        (&other.jg - &self.jg).tr_mul(&yg) + (&other.jh - &self.jh).tr_mul(&yh)
    }
}

/// ½zᵀPz + qᵀz.
pub(super) fn objective(problem: &dyn NlpProblem, z: &DVector<f64>) -> f64 {
    0.5 * z.dot(&(problem.p() * z)) + problem.q().dot(z)
}

/// The ℓ1 merit φ = F + μV at z (V: every row's violation), the nonlinear rows evaluated there.
pub(super) fn merit(
    problem: &dyn NlpProblem,
    z: &DVector<f64>,
    at: &NonlinearEval,
    mu: f64,
) -> f64 {
    objective(problem, z) + mu * (problem.linear_violation(z).sum + at.sum_violation())
}

/// Whether A z = b has a solution: its least-squares residual (dense SVD) within
/// `tol`·max(1, ‖b‖∞). The small-problem path, and the reference of the sparse check
/// ([`super::consistency`]).
pub(super) fn dense_equalities_consistent(a: &DMatrix<f64>, b: &DVector<f64>, tol: f64) -> bool {
    if a.nrows() == 0 {
        return true;
    }
    let svd = a.clone().svd(true, false);
    let Some(u) = svd.u.as_ref() else {
        return false;
    };
    let cutoff = RANK_CUTOFF * svd.singular_values.max().max(1.0);
    let mut projected = DVector::zeros(b.len());
    for (k, &s) in svd.singular_values.iter().enumerate() {
        if s > cutoff {
            let uk = u.column(k);
            projected += uk * uk.dot(b);
        }
    }
    (b - projected).amax() <= tol * b.amax().max(1.0)
}

/// The proximal metric W (module docs): the curvature of the nonlinear rows' Lagrangian term,
/// Σ_j y_j ∇²c_j (OSQP's sign of y), which the linearisation drops. H = P + W is updated by
/// Powell's damped BFGS formula from the secant pair of each accepted step, s and
/// y_L = P s + (J(z + s) − J(z))ᵀy, so that it needs no extra evaluations; damping keeps H
/// positive semidefinite (a convex QP), and W is reset to 0 if it leaves [−cap, cap].
#[derive(Debug, Clone, Default)]
pub(super) struct CurvatureMetric {
    /// W (n × n, symmetric); P + W is positive semidefinite.
    pub w: DMatrix<f64>,
}

impl CurvatureMetric {
    /// W = 0 for `n` variables.
    pub fn reset(&mut self, n: usize) {
        if self.w.shape() != (n, n) {
            self.w = DMatrix::zeros(n, n);
        }
        self.w.fill(0.0);
    }

    /// Damped BFGS update of H = P + W with the step s and the Lagrangian-gradient change y_L.
    /// Skipped when s is negligible or H is flat along s.
    pub fn update(&mut self, p: &DMatrix<f64>, s: &DVector<f64>, y_l: &DVector<f64>, cap: f64) {
        let h = p + &self.w;
        let hs = &h * s;
        let shs = s.dot(&hs);
        let ss = s.norm_squared();
        // Written so that a NaN also skips the update.
        let informative = ss > 0.0 && shs > BFGS_FLAT * ss * h.amax().max(1.0);
        if !informative {
            return;
        }
        // Powell's damping (Nocedal & Wright, Procedure 18.2).
        let sy = s.dot(y_l);
        let theta = if sy >= 0.2 * shs {
            1.0
        } else {
            0.8 * shs / (shs - sy)
        };
        let r = y_l * theta + &hs * (1.0 - theta);
        let sr = s.dot(&r);
        let curved = sr > 0.0;
        if !curved {
            return;
        }
        let updated = h - (&hs * hs.transpose()) / shs + (&r * r.transpose()) / sr - p;
        self.w = if updated.iter().all(|v| v.is_finite()) && updated.amax() <= cap {
            (&updated + updated.transpose()) * 0.5
        } else {
            DMatrix::zeros(p.nrows(), p.ncols())
        };
    }
}
