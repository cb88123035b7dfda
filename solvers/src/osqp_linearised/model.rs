//! The NLP side of the backend: the nonlinear rows at a point, violations, the ℓ1 merit, the
//! consistency check of the linear equalities and the curvature estimate of the proximal metric.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use truss_opt::{NlpProblem, Result};

use super::qp::Shape;

/// Relative rank cutoff of the equality-consistency check (as in [`truss_opt::KktOracle`]).
const RANK_CUTOFF: f64 = 1e-12;
/// Forward-difference step of the curvature estimate, relative to max(1, ‖z‖∞).
const FD_STEP: f64 = 1e-7;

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
        let g = self.g.iter().fold(0.0_f64, |w, &v| w.max(-v));
        self.h.iter().fold(g, |w, &v| w.max(v.abs()))
    }

    /// Sum of the nonlinear violations.
    pub fn sum_violation(&self) -> f64 {
        let g: f64 = self.g.iter().map(|&v| (-v).max(0.0)).sum();
        g + self.h.iter().map(|v| v.abs()).sum::<f64>()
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

/// Sum and maximum of the linear-row violations at z.
pub(super) fn linear_violation(problem: &dyn NlpProblem, z: &DVector<f64>) -> (f64, f64) {
    let (mut sum, mut max) = (0.0_f64, 0.0_f64);
    if problem.a_eq().nrows() > 0 {
        for v in (problem.a_eq() * z - problem.b_eq()).iter() {
            sum += v.abs();
            max = max.max(v.abs());
        }
    }
    if problem.a_ineq().nrows() > 0 {
        for v in (problem.a_ineq() * z - problem.b_ineq()).iter() {
            sum += v.max(0.0);
            max = max.max(*v);
        }
    }
    (sum, max)
}

/// The ℓ1 merit φ = F + μV at z (V: every row's violation), the nonlinear rows evaluated there.
pub(super) fn merit(
    problem: &dyn NlpProblem,
    z: &DVector<f64>,
    at: &NonlinearEval,
    mu: f64,
) -> f64 {
    objective(problem, z) + mu * (linear_violation(problem, z).0 + at.sum_violation())
}

/// Whether A_eq z = b_eq has a solution: its least-squares residual (SVD) within
/// `tol`·max(1, ‖b‖∞).
pub(super) fn equalities_consistent(problem: &dyn NlpProblem, tol: f64) -> bool {
    let (a, b) = (problem.a_eq(), problem.b_eq());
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

/// The proximal metric W (module docs): the curvature the QP model lacks,
/// W = Σ_j y_j ∇²c_j(z) over the nonlinear rows (OSQP's sign of y), restricted to the null
/// space N of A_eq — every step after the first stays in it, as the QP satisfies the
/// equalities exactly — by forward differences of the Jacobians along each column of N
/// (r = dim N evaluations), symmetrised, with its eigenvalues clipped to [0, cap] so that the QP
/// stays convex, and lifted back, W = N W_r Nᵀ.
#[derive(Debug, Clone, Default)]
pub(super) struct CurvatureMetric {
    /// W (n × n).
    pub w: DMatrix<f64>,
    /// Orthonormal basis N of the null space of A_eq (n × r); the identity without equalities.
    basis: DMatrix<f64>,
    /// Scratch evaluation at a probe point.
    probe: NonlinearEval,
}

impl CurvatureMetric {
    /// Zero W and the basis of this problem's equalities (once per call).
    pub fn reset(&mut self, problem: &dyn NlpProblem, s: Shape) {
        if self.w.shape() != (s.n, s.n) {
            self.w = DMatrix::zeros(s.n, s.n);
        }
        self.w.fill(0.0);
        self.probe.resize(s);
        if s.nonlinear_rows() > 0 {
            self.basis = null_space(problem.a_eq());
        }
    }

    /// W = 0 (a new run).
    pub fn clear(&mut self) {
        self.w.fill(0.0);
    }

    /// Re-estimate W at z, the rows there in `at`, with the multipliers (`y_g`, `y_h`). W is
    /// zero when every multiplier is zero or a probe is not finite.
    pub fn update(
        &mut self,
        problem: &dyn NlpProblem,
        z: &DVector<f64>,
        at: &NonlinearEval,
        (y_g, y_h): (&[f64], &[f64]),
        cap: f64,
    ) -> Result<()> {
        self.w.fill(0.0);
        let r = self.basis.ncols();
        if r == 0 || y_g.iter().chain(y_h).all(|&y| y == 0.0) {
            return Ok(());
        }
        let step = FD_STEP * z.amax().max(1.0);
        let mut wr = DMatrix::zeros(r, r);
        for i in 0..r {
            let zp = z + self.basis.column(i) * step;
            if !self.probe.evaluate(problem, &zp)? {
                return Ok(());
            }
            let change = at.jacobian_change(&self.probe, y_g, y_h) / step;
            wr.set_column(i, &self.basis.tr_mul(&change));
        }
        let eig = SymmetricEigen::new((&wr + wr.transpose()) * 0.5);
        let clipped = eig.eigenvalues.map(|l| l.clamp(0.0, cap));
        let lift = &self.basis * &eig.eigenvectors;
        self.w = &lift * DMatrix::from_diagonal(&clipped) * lift.transpose();
        Ok(())
    }
}

/// An orthonormal basis (n × r) of the null space of `a` (the identity when `a` has no rows).
fn null_space(a: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.ncols();
    if a.nrows() == 0 {
        return DMatrix::identity(n, n);
    }
    // Pad to at least n rows so that the SVD returns every right singular vector.
    let mut padded = DMatrix::zeros(a.nrows().max(n), n);
    padded.rows_mut(0, a.nrows()).copy_from(a);
    let svd = padded.svd(false, true);
    let Some(v_t) = svd.v_t.as_ref() else {
        return DMatrix::identity(n, n);
    };
    let cutoff = RANK_CUTOFF * svd.singular_values.max().max(1.0);
    let free: Vec<usize> = (0..svd.singular_values.len())
        .filter(|&k| svd.singular_values[k] <= cutoff)
        .collect();
    DMatrix::from_fn(n, free.len(), |i, j| v_t[(free[j], i)])
}
