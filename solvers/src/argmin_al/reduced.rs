//! The problem in scaled null-space coordinates y and its evaluation.
//!
//! z = z_p + B y with B = N T, N the orthonormal null-space basis and T = L⁻ᵀ from the Cholesky
//! factor of NᵀPN + μI (μ = 1e-3 · mean diagonal): a preconditioner that makes the reduced
//! quadratic ≈ identity, so that L-BFGS needs few iterations even when the pieces' weights
//! differ by orders of magnitude (soft motion: 1e4 against 1). T = I when NᵀPN = 0.
//!
//! F(y) = ½ yᵀ P_r y + q_rᵀ y + f(z_p + B y) with P_r = BᵀPB, q_r = Bᵀ(P z_p + q) (the constant
//! ½z_pᵀPz_p + qᵀz_p is dropped so that the merit keeps its digits). Inequalities, all written
//! c ≥ 0: the linear rows c_i = (b_i − a_iᵀ z_p − (Bᵀa_i)ᵀ y) / ‖Bᵀa_i‖ (normalised, so their
//! multipliers share one scale), the nonlinear rows g(z) with Jacobian J_g B; equalities h(z)
//! with Jacobian J_h B.

use std::cell::RefCell;

use nalgebra::{DMatrix, DVector};
use truss_opt::{NlpProblem, Result, Violation};

use super::nullspace::NullSpace;

/// A linear row whose reduced row norm is below this (relative to ‖a_i‖) is constant on the
/// affine set: it is checked once and left out of the augmented Lagrangian.
const CONSTANT_ROW_TOL: f64 = 1e-10;

/// Relative regularisation μ of the preconditioner (against the mean diagonal of NᵀPN).
const PRECONDITIONER_SHIFT: f64 = 1e-3;

/// Reduced data of one problem instance.
#[derive(Debug, Clone, Default)]
pub(super) struct ReducedData {
    /// Null-space dimension k.
    pub k: usize,
    /// Scaled basis B = N T (n × k).
    pub basis: DMatrix<f64>,
    /// T⁻¹ (k × k): y = T⁻¹ Nᵀ (z − z_p).
    pub t_inv: DMatrix<f64>,
    /// P_r = BᵀPB (k × k).
    pub p_r: DMatrix<f64>,
    /// q_r = Bᵀ(P z_p + q) (k).
    pub q_r: DVector<f64>,
    /// Normalised reduced linear rows, c = b_r − A_r y (m_lin × k).
    pub a_r: DMatrix<f64>,
    /// b_r (m_lin).
    pub b_r: DVector<f64>,
    /// For each kept row: its index in A_in and its factor 1/‖Bᵀa_i‖.
    pub lin_rows: Vec<(usize, f64)>,
    /// Worst violation of the constant (dropped) rows, b_i − a_iᵀz_p ≥ 0.
    pub constant_violation: f64,
    /// Number of nonlinear inequalities g ≥ 0.
    pub m_g: usize,
    /// Number of nonlinear equalities h = 0.
    pub m_h: usize,
    /// Whether a nonlinear objective term is present.
    pub has_f: bool,
}

impl ReducedData {
    /// Reduce `problem` on the affine set of `ns`.
    pub fn build(problem: &dyn NlpProblem, ns: &NullSpace) -> Self {
        let k = ns.dim();
        let p = problem.p();
        let (t, t_inv) = preconditioner(&ns.basis.tr_mul(&(p * &ns.basis)));
        let basis = &ns.basis * t;
        let p_r = basis.tr_mul(&(p * &basis));
        let p_r = (&p_r + p_r.transpose()) * 0.5;
        let q_r = basis.tr_mul(&(p * &ns.z_p + problem.q()));
        let a_in = problem.a_ineq();
        let b_in = problem.b_ineq();
        let a_full = a_in * &basis;
        let slack = b_in - a_in * &ns.z_p;
        let mut lin_rows = Vec::with_capacity(a_in.nrows());
        let mut constant_violation: f64 = 0.0;
        for i in 0..a_in.nrows() {
            let norm = a_full.row(i).norm();
            if norm > CONSTANT_ROW_TOL * a_in.row(i).norm() && norm > 0.0 {
                lin_rows.push((i, 1.0 / norm));
            } else {
                constant_violation = constant_violation.max(-slack[i]);
            }
        }
        let mut a_r = DMatrix::zeros(lin_rows.len(), k);
        let mut b_r = DVector::zeros(lin_rows.len());
        for (r, &(i, s)) in lin_rows.iter().enumerate() {
            a_r.row_mut(r).copy_from(&(a_full.row(i) * s));
            b_r[r] = slack[i] * s;
        }
        Self {
            k,
            basis,
            t_inv,
            p_r,
            q_r,
            a_r,
            b_r,
            lin_rows,
            constant_violation,
            m_g: problem.num_nonlinear(),
            m_h: problem.num_nonlinear_eq(),
            has_f: problem.has_nonlinear_objective(),
        }
    }

    /// Number of kept linear rows.
    pub fn m_lin(&self) -> usize {
        self.lin_rows.len()
    }

    /// z = z_p + B y.
    pub fn lift(&self, ns: &NullSpace, y: &DVector<f64>) -> DVector<f64> {
        &ns.z_p + &self.basis * y
    }

    /// The coordinates y of z's projection onto the affine set.
    pub fn coordinates(&self, ns: &NullSpace, z: &DVector<f64>) -> DVector<f64> {
        &self.t_inv * ns.project(z)
    }
}

/// (T, T⁻¹) with T = L⁻ᵀ, L Lᵀ = P_N + μI; identity when P_N vanishes or is not factorable.
fn preconditioner(p_n: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let k = p_n.nrows();
    let identity = || (DMatrix::identity(k, k), DMatrix::identity(k, k));
    let mean_diag = if k == 0 { 0.0 } else { p_n.trace() / k as f64 };
    if !(mean_diag > 0.0 && mean_diag.is_finite()) {
        return identity();
    }
    let shifted = (p_n + p_n.transpose()) * 0.5
        + DMatrix::identity(k, k) * (PRECONDITIONER_SHIFT * mean_diag);
    let Some(chol) = shifted.cholesky() else {
        return identity();
    };
    let l_t = chol.l().transpose();
    match l_t.solve_upper_triangular(&DMatrix::identity(k, k)) {
        Some(t) if t.iter().all(|v| v.is_finite()) => (t, l_t),
        _ => identity(),
    }
}

/// Everything about one point y.
#[derive(Debug, Clone)]
pub(super) struct Point {
    /// F(y) (without the constant).
    pub f: f64,
    /// ∇F(y) (k).
    pub grad_f: DVector<f64>,
    /// Normalised linear slacks c (m_lin), feasible when ≥ 0.
    pub c: DVector<f64>,
    /// g (m_g).
    pub g: DVector<f64>,
    /// J_g B (m_g × k).
    pub jg: DMatrix<f64>,
    /// h (m_h).
    pub h: DVector<f64>,
    /// J_h B (m_h × k).
    pub jh: DMatrix<f64>,
}

impl Point {
    /// Zeroed point shaped for `data`.
    pub fn new(data: &ReducedData) -> Self {
        Self {
            f: 0.0,
            grad_f: DVector::zeros(data.k),
            c: DVector::zeros(data.m_lin()),
            g: DVector::zeros(data.m_g),
            jg: DMatrix::zeros(data.m_g, data.k),
            h: DVector::zeros(data.m_h),
            jh: DMatrix::zeros(data.m_h, data.k),
        }
    }

    /// Worst violation in the problem's own units: max of (a_iᵀz − b_i)⁺ (the normalised
    /// slacks scaled back), (−g)⁺, |h|.
    pub fn violation(&self, data: &ReducedData) -> f64 {
        // The normalised slacks c_i scaled back to the problem's units.
        let slacks = self.c.iter().zip(&data.lin_rows).map(|(&c, &(_, f))| c / f);
        Violation::new()
            .at_least_zero(slacks)
            .at_least_zero(&self.g)
            .equalities(&self.h)
            .max
    }
}

/// Full-space buffers of the callbacks.
#[derive(Debug)]
struct Scratch {
    g: DVector<f64>,
    jg: DMatrix<f64>,
    h: DVector<f64>,
    jh: DMatrix<f64>,
    grad: DVector<f64>,
}

/// Evaluates F, c, g, h and their reduced derivatives at y.
pub(super) struct Evaluator<'a> {
    /// The problem.
    pub problem: &'a dyn NlpProblem,
    /// The elimination.
    pub ns: &'a NullSpace,
    /// The reduced data.
    pub data: &'a ReducedData,
    scratch: RefCell<Scratch>,
}

impl<'a> Evaluator<'a> {
    /// An evaluator with its own scratch buffers.
    pub fn new(problem: &'a dyn NlpProblem, ns: &'a NullSpace, data: &'a ReducedData) -> Self {
        let n = problem.num_vars();
        Self {
            problem,
            ns,
            data,
            scratch: RefCell::new(Scratch {
                g: DVector::zeros(data.m_g),
                jg: DMatrix::zeros(data.m_g, n),
                h: DVector::zeros(data.m_h),
                jh: DMatrix::zeros(data.m_h, n),
                grad: DVector::zeros(n),
            }),
        }
    }

    /// Fill `pt` at y. Ok(false) when some value or derivative is not finite.
    pub fn evaluate(&self, y: &DVector<f64>, pt: &mut Point) -> Result<bool> {
        let d = self.data;
        let mut s = self.scratch.borrow_mut();
        let py = &d.p_r * y;
        pt.f = 0.5 * y.dot(&py) + d.q_r.dot(y);
        pt.grad_f.copy_from(&(py + &d.q_r));
        pt.c.copy_from(&(&d.b_r - &d.a_r * y));
        if d.has_f || d.m_g > 0 || d.m_h > 0 {
            let z = d.lift(self.ns, y);
            if d.has_f {
                let f = self.problem.nonlinear_objective(&z, &mut s.grad)?;
                pt.f += f;
                pt.grad_f += d.basis.tr_mul(&s.grad);
            }
            if d.m_g > 0 {
                let Scratch { g, jg, .. } = &mut *s;
                self.problem.nonlinear(&z, g, jg)?;
                pt.g.copy_from(g);
                pt.jg.copy_from(&(&*jg * &d.basis));
            }
            if d.m_h > 0 {
                let Scratch { h, jh, .. } = &mut *s;
                self.problem.nonlinear_eq(&z, h, jh)?;
                pt.h.copy_from(h);
                pt.jh.copy_from(&(&*jh * &d.basis));
            }
        }
        let finite = pt.f.is_finite()
            && pt.grad_f.iter().all(|v| v.is_finite())
            && pt.g.iter().all(|v| v.is_finite())
            && pt.jg.iter().all(|v| v.is_finite())
            && pt.h.iter().all(|v| v.is_finite())
            && pt.jh.iter().all(|v| v.is_finite());
        Ok(finite)
    }
}
