//! Everything the SQP loop measures at one iterate z: objective F(z) = ½zᵀPz + qᵀz + f(z)
//! and its gradient, the nonlinear rows and their Jacobians, the linear residuals, the ℓ1 and
//! max constraint violations, and (given multipliers) the KKT stationarity and
//! complementarity residuals.

use nalgebra::{DMatrix, DVector};
use truss_opt::{NlpProblem, Violation};

/// Multipliers in the sign convention of `truss_opt::Multipliers`:
/// ∇F + A_eqᵀ y_eq + A_inᵀ y_in − ∇gᵀ y_g + ∇hᵀ y_h = 0, y_in, y_g ≥ 0.
#[derive(Debug, Clone)]
pub(super) struct Duals {
    /// Linear equalities (m_eq).
    pub eq: DVector<f64>,
    /// Linear inequalities (m_in, zero on rows with an infinite bound).
    pub ineq: DVector<f64>,
    /// Nonlinear inequalities g ≥ 0 (m_g).
    pub g: DVector<f64>,
    /// Nonlinear equalities h = 0 (m_h).
    pub h: DVector<f64>,
}

impl Duals {
    /// Zero multipliers of the given sizes.
    pub(super) fn zeros(m_eq: usize, m_in: usize, m_g: usize, m_h: usize) -> Self {
        Self {
            eq: DVector::zeros(m_eq),
            ineq: DVector::zeros(m_in),
            g: DVector::zeros(m_g),
            h: DVector::zeros(m_h),
        }
    }

    /// Largest |y| over every row.
    pub(super) fn amax(&self) -> f64 {
        [&self.eq, &self.ineq, &self.g, &self.h]
            .iter()
            .map(|v| if v.is_empty() { 0.0 } else { v.amax() })
            .fold(0.0, f64::max)
    }
}

/// One evaluated iterate. Buffers are allocated once per problem shape.
#[derive(Debug, Clone)]
pub(super) struct Point {
    /// The iterate z (n).
    pub z: DVector<f64>,
    /// F(z).
    pub f: f64,
    /// ∇F(z) (n).
    pub grad: DVector<f64>,
    /// g(z) (m_g).
    pub g: DVector<f64>,
    /// ∇g(z) (m_g × n).
    pub jg: DMatrix<f64>,
    /// h(z) (m_h).
    pub h: DVector<f64>,
    /// ∇h(z) (m_h × n).
    pub jh: DMatrix<f64>,
    /// A_eq z − b_eq (m_eq).
    pub r_eq: DVector<f64>,
    /// A_in z − b_in (m_in; −∞ on rows with an infinite bound).
    pub r_in: DVector<f64>,
    /// ℓ1 norm of the constraint violation.
    pub viol_l1: f64,
    /// Largest single violation.
    pub viol_max: f64,
    grad_f: DVector<f64>,
}

impl Point {
    /// Buffers for n variables, m_g and m_h nonlinear rows, m_eq and m_in linear rows.
    pub(super) fn sized(n: usize, m_g: usize, m_h: usize, m_eq: usize, m_in: usize) -> Self {
        Self {
            z: DVector::zeros(n),
            f: 0.0,
            grad: DVector::zeros(n),
            g: DVector::zeros(m_g),
            jg: DMatrix::zeros(m_g, n),
            h: DVector::zeros(m_h),
            jh: DMatrix::zeros(m_h, n),
            r_eq: DVector::zeros(m_eq),
            r_in: DVector::zeros(m_in),
            viol_l1: 0.0,
            viol_max: 0.0,
            grad_f: DVector::zeros(n),
        }
    }

    /// Whether the buffers fit `problem`.
    pub(super) fn fits(&self, problem: &dyn NlpProblem) -> bool {
        self.z.len() == problem.num_vars()
            && self.g.len() == problem.num_nonlinear()
            && self.h.len() == problem.num_nonlinear_eq()
            && self.r_eq.len() == problem.num_eq()
            && self.r_in.len() == problem.num_ineq()
    }

    /// Evaluate everything at `self.z`. False when a callback failed or returned a non-finite
    /// value (the caller treats the point as unusable).
    pub(super) fn evaluate(&mut self, problem: &dyn NlpProblem) -> bool {
        self.evaluate_with(problem, None)
    }

    /// [`Self::evaluate`] for a point that is accepted only with every nonlinear inequality
    /// inactive (their multipliers zero): when the problem proves every row at least `margin`
    /// at z without evaluating it ([`NlpProblem::nonlinear_lower_bound`]), each row of g holds
    /// that bound and ∇g is zero (with zero multipliers it enters neither the stationarity nor
    /// the complementarity residual, and the violation measures see rows ≥ margin ≥ 0 either
    /// way). Otherwise everything is evaluated. Such a point's g and ∇g are not the problem's:
    /// it must be accepted as the answer or discarded, never stepped from.
    pub(super) fn evaluate_inactive(&mut self, problem: &dyn NlpProblem, margin: f64) -> bool {
        if self.g.is_empty() || !self.h.is_empty() {
            return self.evaluate(problem);
        }
        match problem.nonlinear_lower_bound(&self.z) {
            Ok(Some(b)) if b >= margin && b.is_finite() => self.evaluate_with(problem, Some(b)),
            _ => self.evaluate(problem),
        }
    }

    /// [`Self::evaluate`], with the nonlinear inequality rows set to `bound` (and their
    /// Jacobian to zero) instead of evaluated when it is given ([`Self::evaluate_inactive`]).
    fn evaluate_with(&mut self, problem: &dyn NlpProblem, bound: Option<f64>) -> bool {
        let z = &self.z;
        let f_nl = if problem.has_nonlinear_objective() {
            match problem.nonlinear_objective(z, &mut self.grad_f) {
                Ok(v) => v,
                Err(_) => return false,
            }
        } else {
            self.grad_f.fill(0.0);
            0.0
        };
        // ∇F = P z + q + ∇f, F = ½ zᵀ(P z) + qᵀz + f.
        // A problem stored sparse is multiplied through its CSC matrices, O(nonzeros).
        let sparse = problem.is_sparse();
        if sparse {
            self.grad.copy_from(&problem.p_csc().mul_vec(z));
        } else {
            self.grad.gemv(1.0, problem.p(), z, 0.0);
        }
        self.f = 0.5 * z.dot(&self.grad) + problem.q().dot(z) + f_nl;
        self.grad += problem.q();
        self.grad += &self.grad_f;
        if let Some(b) = bound {
            self.g.fill(b);
            self.jg.fill(0.0);
        } else if !self.g.is_empty() && problem.nonlinear(z, &mut self.g, &mut self.jg).is_err() {
            return false;
        }
        if !self.h.is_empty() && problem.nonlinear_eq(z, &mut self.h, &mut self.jh).is_err() {
            return false;
        }
        if sparse {
            self.r_eq
                .copy_from(&(problem.a_eq_csc().mul_vec(z) - problem.b_eq()));
            self.r_in
                .copy_from(&(problem.a_ineq_csc().mul_vec(z) - problem.b_ineq()));
        } else {
            self.r_eq.copy_from(problem.b_eq());
            self.r_eq.gemv(1.0, problem.a_eq(), z, -1.0);
            self.r_in.copy_from(problem.b_ineq());
            self.r_in.gemv(1.0, problem.a_ineq(), z, -1.0);
        }
        let finite = self.f.is_finite()
            && self.grad.iter().all(|v| v.is_finite())
            && self.g.iter().all(|v| v.is_finite())
            && self.jg.iter().all(|v| v.is_finite())
            && self.h.iter().all(|v| v.is_finite())
            && self.jh.iter().all(|v| v.is_finite())
            && self.r_eq.iter().all(|v| v.is_finite());
        if !finite {
            return false;
        }
        // Rows with b_in = +∞ have r_in = −∞ and never count.
        let v = Violation::new()
            .equalities(&self.r_eq)
            .at_most_zero(&self.r_in)
            .at_least_zero(&self.g)
            .equalities(&self.h);
        self.viol_l1 = v.sum;
        self.viol_max = v.max;
        true
    }

    /// Largest violation of the linear rows alone.
    pub(super) fn linear_violation(&self) -> f64 {
        Violation::new()
            .equalities(&self.r_eq)
            .at_most_zero(&self.r_in)
            .max
    }

    /// ℓ1 violation of the nonlinear rows alone.
    pub(super) fn nonlinear_violation(&self) -> f64 {
        Violation::new()
            .at_least_zero(&self.g)
            .equalities(&self.h)
            .sum
    }

    /// ℓ1 violation of the constraints linearised here, at z + d.
    pub(super) fn linearised_violation(&self, problem: &dyn NlpProblem, d: &DVector<f64>) -> f64 {
        // The four groups summed separately, then added.
        let l1 = |v: Violation| v.sum;
        let (a_eq_d, a_in_d) = if problem.is_sparse() {
            (
                problem.a_eq_csc().mul_vec(d),
                problem.a_ineq_csc().mul_vec(d),
            )
        } else {
            (problem.a_eq() * d, problem.a_ineq() * d)
        };
        let eq = l1(Violation::new().equalities(&(&self.r_eq + a_eq_d)));
        let ineq = l1(Violation::new().at_most_zero(&(&self.r_in + a_in_d)));
        let g = l1(Violation::new().at_least_zero(&(&self.g + &self.jg * d)));
        let h = l1(Violation::new().equalities(&(&self.h + &self.jh * d)));
        eq + ineq + g + h
    }

    /// ∇ₗ(z, y) without the linear rows: ∇F − ∇gᵀy_g + ∇hᵀy_h, into `out`. Differences of it
    /// between two iterates are the quasi-Newton y (the linear rows' terms cancel).
    pub(super) fn nonlinear_lagrangian_gradient(&self, y: &Duals, out: &mut DVector<f64>) {
        out.copy_from(&self.grad);
        if !self.g.is_empty() {
            out.gemv_tr(-1.0, &self.jg, &y.g, 1.0);
        }
        if !self.h.is_empty() {
            out.gemv_tr(1.0, &self.jh, &y.h, 1.0);
        }
    }

    /// (stationarity, complementarity) residuals in the ∞-norm at this point for multipliers
    /// `y`: ‖∇F + A_eqᵀy_eq + A_inᵀy_in − ∇gᵀy_g + ∇hᵀy_h‖∞ and
    /// max(|y_in,i (A_in z − b_in)_i|, |y_g,j g_j|). `work` is an n-vector buffer.
    pub(super) fn kkt_residuals(
        &self,
        problem: &dyn NlpProblem,
        y: &Duals,
        work: &mut DVector<f64>,
    ) -> (f64, f64) {
        self.nonlinear_lagrangian_gradient(y, work);
        if problem.is_sparse() {
            if !y.eq.is_empty() {
                *work += problem.a_eq_csc().tr_mul_vec(&y.eq);
            }
            if !y.ineq.is_empty() {
                *work += problem.a_ineq_csc().tr_mul_vec(&y.ineq);
            }
        } else {
            if !y.eq.is_empty() {
                work.gemv_tr(1.0, problem.a_eq(), &y.eq, 1.0);
            }
            if !y.ineq.is_empty() {
                work.gemv_tr(1.0, problem.a_ineq(), &y.ineq, 1.0);
            }
        }
        let stat = if work.is_empty() { 0.0 } else { work.amax() };
        let mut comp: f64 = 0.0;
        for (yi, ri) in y.ineq.iter().zip(self.r_in.iter()) {
            if ri.is_finite() {
                comp = comp.max((yi * ri).abs());
            }
        }
        for (yj, gj) in y.g.iter().zip(self.g.iter()) {
            comp = comp.max((yj * gj).abs());
        }
        (stat, comp)
    }
}
