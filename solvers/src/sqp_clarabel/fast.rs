//! The fast path: the equality-constrained QP solved directly, accepted without Clarabel
//! when it leaves every inequality inactive.
//!
//! Without a nonlinear objective term or nonlinear equalities, the problem is
//!
//! min φ(z) = ½zᵀPz + qᵀz  s.t.  A_eq z = b_eq,  A_in z ≤ b_in,  g(z) ≥ 0.
//!
//! Let E = {z : A_eq z = b_eq} and z* the KKT point of min φ over E: P z* + q + A_eqᵀ y = 0,
//! A_eq z* = b_eq. The fast path accepts z* when, checked at z* itself,
//!
//! 1. P + ρ A_eqᵀA_eq − ε·s·I is positive definite (a Cholesky factorisation succeeds;
//!    s = max(1, ‖P‖_max), ε = 1e-10, the same margin as the SQP's reduced-Hessian test),
//! 2. every linear inequality holds with a margin: (A_in z*)_i ≤ b_in,i − μ(1 + |b_in,i|),
//! 3. every nonlinear inequality (the barrier) holds with a margin: g_j(z*) ≥ μ,
//! 4. and the KKT test of the whole problem passes with y_in = 0, y_g = 0 (the same
//!    verdict as every other answer of the backend),
//!
//! μ = 10·`feas_tol`.
//!
//! **Why z* is then optimal.** (1) gives, for every v ≠ 0 with A_eq v = 0,
//! vᵀPv = vᵀ(P + ρA_eqᵀA_eq)v > ε·s·‖v‖² > 0: P is positive definite on the null space of
//! A_eq. For any z ∈ E, v = z − z* lies in that null space, and
//! φ(z) − φ(z*) = (Pz* + q)ᵀv + ½vᵀPv = −yᵀA_eq v + ½vᵀPv = ½vᵀPv > 0 for z ≠ z*: z* is the
//! unique global minimiser of φ over E. The feasible set F of the whole problem is a subset
//! of E, and by (2)–(3) z* ∈ F, so z* is the unique global minimiser over F too, whatever the
//! shape of g; it is the minimiser of phase 0a's relaxation (E with the linear inequalities)
//! as well, which the full method would return from Clarabel. The multipliers (y, 0, 0)
//! satisfy the problem's KKT conditions exactly in exact arithmetic (complementarity holds
//! with every inequality inactive), and (4) confirms it in floating point. The margins in
//! (2)–(3) are not needed for the argument; they keep a row that is active up to rounding
//! (where the direct solve and the conic solver could disagree about activity) on the full
//! method.
//!
//! **The solve.** With M = P + ρA_eqᵀA_eq (ρ = s / max(1, ‖A_eq‖²_max)) and
//! r = −q + ρA_eqᵀb_eq, the KKT system is M z + A_eqᵀy = r, A_eq z = b_eq (the added term
//! ρA_eqᵀ(A_eq z − b_eq) vanishes on E), so y solves (A_eq M⁻¹A_eqᵀ) y = A_eq M⁻¹ r − b_eq and
//! z* = M⁻¹(r − A_eqᵀ y): two dense Cholesky factorisations, of M (n × n) and of the Schur
//! complement (m_eq × m_eq; it fails, and the full method runs, when A_eq is rank deficient).
//!
//! **Size.** The path is tried below [`FAST_MAX_VARS`] variables only. Dense, its cost grows
//! as n²·m_eq (forming A_eqᵀA_eq, the solves with A_eqᵀ), while Clarabel factorises the
//! relaxation sparse. Measured with the limit lifted (medians of 21 interleaved solves, one
//! thread, nominal pose): strip-101 (n = 306, m_eq = 106) 31.7 ms against 18.5 ms for the
//! full method, forming A_eqᵀA_eq alone 3–6 ms; the testbed 0.135 ms against 0.139 ms. So
//! large problems run the full method; a sparse assembly of M would be needed to gain there. A sparse assembly of M would lift the limit.

use nalgebra::{Cholesky, DMatrix, DVector};
use truss_opt::{NlpProblem, Status};

use super::SqpClarabel;

/// Positive-definiteness margin of M, relative to max(1, ‖P‖_max).
const PD_MARGIN: f64 = 1e-10;
/// Inactivity margin, in units of `feas_tol`.
const MARGIN_FEAS_TOLS: f64 = 10.0;
/// Largest problem (variables) the fast path is tried on (module documentation, **Size**).
pub(super) const FAST_MAX_VARS: usize = 100;

impl SqpClarabel {
    /// Try the fast path (module documentation). On success the answer is in `ws.cur` with
    /// its multipliers in `ws.yqp`, and true is returned; otherwise nothing the full method
    /// reads has changed (`ws.trial` and `ws.yqp` are overwritten before use there).
    pub(super) fn fast_path(&mut self, problem: &dyn NlpProblem) -> bool {
        let lay = self.ws.lay;
        if !self.fast_path
            || problem.has_nonlinear_objective()
            || lay.m_h > 0
            || lay.n == 0
            || lay.n >= FAST_MAX_VARS
        {
            return false;
        }
        let Some((z, y)) = equality_qp(problem.p(), problem.q(), problem.a_eq(), problem.b_eq())
        else {
            return false;
        };
        let margin = MARGIN_FEAS_TOLS * self.settings.feas_tol;
        let ws = &mut self.ws;
        ws.trial.z.copy_from(&z);
        if !ws.trial.evaluate(problem) {
            return false;
        }
        let b_in = problem.b_ineq();
        // Rows with b_in = +∞ have r_in = −∞ and pass.
        let linear_inactive = ws
            .trial
            .r_in
            .iter()
            .zip(b_in.iter())
            .all(|(r, b)| *r <= -margin * (1.0 + b.abs()) || *b == f64::INFINITY);
        let barrier_inactive = ws.trial.g.iter().all(|&g| g >= margin);
        if !(linear_inactive && barrier_inactive) {
            return false;
        }
        ws.yqp.eq.copy_from(&y);
        ws.yqp.ineq.fill(0.0);
        ws.yqp.g.fill(0.0);
        ws.yqp.h.fill(0.0);
        let (stat, comp) = ws.trial.kkt_residuals(problem, &ws.yqp, &mut ws.hs);
        let feas = ws.trial.viol_max;
        if self.verdict(feas, stat, comp, Status::NumericalFailure) != Status::Solved {
            return false;
        }
        let ws = &mut self.ws;
        std::mem::swap(&mut ws.cur, &mut ws.trial);
        self.fast_path_taken += 1;
        true
    }
}

/// The KKT point (z*, y) of min ½zᵀPz + qᵀz s.t. A z = b, when P + ρAᵀA is positive
/// definite with margin and A has full row rank (module documentation); None otherwise.
pub(super) fn equality_qp(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Option<(DVector<f64>, DVector<f64>)> {
    let n = p.ncols();
    let s = p.amax().max(1.0);
    let rho = if a.nrows() == 0 {
        0.0
    } else {
        s / a.amax().powi(2).max(1.0)
    };
    let mut m = p.clone();
    if a.nrows() > 0 {
        m.gemm_tr(rho, a, a, 1.0);
    }
    let sym = (&m + m.transpose()) * 0.5;
    let mut shifted = sym.clone();
    for i in 0..n {
        shifted[(i, i)] -= PD_MARGIN * s;
    }
    Cholesky::new(shifted)?;
    let chol = Cholesky::new(sym)?;
    let mut r = -q;
    if a.nrows() > 0 {
        r.gemv_tr(rho, a, b, 1.0);
    }
    let minv_r = chol.solve(&r);
    if a.nrows() == 0 {
        return minv_r
            .iter()
            .all(|v| v.is_finite())
            .then(|| (minv_r, DVector::zeros(0)));
    }
    let minv_at = chol.solve(&a.transpose());
    let schur = a * &minv_at;
    let schur = (&schur + schur.transpose()) * 0.5;
    let rhs = a * &minv_r - b;
    let y = Cholesky::new(schur)?.solve(&rhs);
    let z = minv_r - minv_at * &y;
    (z.iter().all(|v| v.is_finite()) && y.iter().all(|v| v.is_finite())).then_some((z, y))
}
