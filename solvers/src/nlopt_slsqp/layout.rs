//! Preprocessing of an [`NlpProblem`] into what NLopt's SLSQP is handed: variable bounds,
//! linear rows and the quadratic objective, all in NLopt's variables.
//!
//! - A row of A_in with a single nonzero a·z_j ≤ b is a bound (z_j ≤ b/a for a > 0, z_j ≥ b/a
//!   for a < 0): SLSQP keeps bounds exactly and never evaluates outside them. An all-zero row
//!   0 ≤ b is dropped, or makes the problem infeasible when b < −feas_tol; a row with b = +∞ is
//!   vacuous and dropped, one with b = −∞ makes the problem infeasible.
//! - A_eq z = b_eq is checked by its least-squares residual ‖A_eq z_ls − b_eq‖∞ (SVD, singular
//!   values below `RANK_TOL · max(σ_max, 1)` treated as zero): above feas_tol the equalities are
//!   inconsistent and the problem is infeasible before any iteration. The SVD is checked by
//!   recomposition (see [`checked_svd`]); if neither A_eq's nor its transpose's passes, the
//!   rows go to SLSQP as they are and phase 1 judges them. When A_eq is consistent but rank
//!   deficient (redundant rows), SLSQP's least-squares subproblem would meet a singular
//!   constraint block, so the rows are replaced by the equivalent full-rank system
//!   Σ_r V_rᵀ z = U_rᵀ b_eq (r = numerical rank), which keeps the rows' scale.
//! - **Hessian scaling.** SLSQP models the Lagrangian's Hessian by BFGS from the identity, so
//!   on a quadratic objective it spends about one iteration per variable learning P. When the
//!   objective is exactly ½zᵀPz + qᵀz and there are no bounds (every truss step), the variables
//!   are changed to w = Lᵀz with L Lᵀ = M = P + ρ A_eqᵀA_eq + ε·mean(diag)·I (Cholesky;
//!   ρ = ‖P‖_F / ‖A_eq‖_F², ε = `SCALING_REGULARISATION`). On the null space of A_eq,
//!   eᵀPe = (Lᵀe)ᵀ(Lᵀe) up to ε, so SLSQP's initial identity is the exact reduced Hessian
//!   and an equality-constrained step converges in one QP. The optimum is unchanged (a linear
//!   change of variables); every row is mapped: A → A T with T = L⁻ᵀ, z = T w.

use nalgebra::{DMatrix, DVector};
use truss_opt::{NlpProblem, OptError, Result};

/// Relative threshold below which a singular value of A_eq counts as zero.
const RANK_TOL: f64 = 1e-12;
/// Relative recomposition error above which an SVD is not trusted.
const SVD_CHECK: f64 = 1e-10;
/// Relative ridge added to M before its Cholesky factorisation (keeps L⁻¹ bounded by ~1e3
/// times the problem's scale when the reduced Hessian is singular in some direction).
const SCALING_REGULARISATION: f64 = 1e-6;

/// Problem-shaped data derived once per solve; its buffers are reused while the shape holds.
#[derive(Debug, Clone)]
pub(super) struct Layout {
    /// Number of problem variables n (NLopt sees n + 1 in phase 1: the slack t is last).
    pub n: usize,
    /// Whether NLopt's variables are w = Lᵀz (see the module docs) rather than z.
    pub scaled: bool,
    /// T = L⁻ᵀ (n × n): z = T w. Valid when `scaled`.
    pub to_z: DMatrix<f64>,
    /// Lᵀ (n × n): w = Lᵀ z. Valid when `scaled`.
    to_w: DMatrix<f64>,
    /// Quadratic objective in NLopt's variables (TᵀPT or P).
    pub p: DMatrix<f64>,
    /// Linear objective in NLopt's variables (Tᵀq or q).
    pub q: DVector<f64>,
    /// Linear equality rows in NLopt's variables (reduced when A_eq is rank deficient).
    pub eq_a: DMatrix<f64>,
    /// Their right-hand side.
    pub eq_b: DVector<f64>,
    /// General linear inequality rows (not bounds) in NLopt's variables.
    pub in_a: DMatrix<f64>,
    /// Their right-hand side.
    pub in_b: DVector<f64>,
    /// Phase 1: every row of A_in with b < +∞, bounds included, in NLopt's variables.
    pub all_a: DMatrix<f64>,
    /// Their right-hand side.
    pub all_b: DVector<f64>,
    /// Lower bounds, length n + 1 (the last entry is the phase-1 slack's, 0).
    lower: Vec<f64>,
    /// Upper bounds, length n + 1.
    upper: Vec<f64>,
    /// Phase-1 bounds: none on z, t ≥ 0.
    free_lower: Vec<f64>,
    /// Phase-1 upper bounds: none.
    free_upper: Vec<f64>,
}

/// What preprocessing concluded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Preprocessed {
    /// Hand the problem to SLSQP.
    Ready,
    /// The linear constraints alone cannot hold (inconsistent equalities, crossed bounds or a
    /// violated constant row).
    Infeasible,
}

impl Layout {
    pub fn empty() -> Self {
        Self {
            n: 0,
            scaled: false,
            to_z: DMatrix::zeros(0, 0),
            to_w: DMatrix::zeros(0, 0),
            p: DMatrix::zeros(0, 0),
            q: DVector::zeros(0),
            eq_a: DMatrix::zeros(0, 0),
            eq_b: DVector::zeros(0),
            in_a: DMatrix::zeros(0, 0),
            in_b: DVector::zeros(0),
            all_a: DMatrix::zeros(0, 0),
            all_b: DVector::zeros(0),
            lower: Vec::new(),
            upper: Vec::new(),
            free_lower: Vec::new(),
            free_upper: Vec::new(),
        }
    }

    /// Linear inequality rows for NLopt: the general ones, or all of them in phase 1.
    pub fn inequalities(&self, phase1: bool) -> (&DMatrix<f64>, &DVector<f64>) {
        if phase1 {
            (&self.all_a, &self.all_b)
        } else {
            (&self.in_a, &self.in_b)
        }
    }

    /// Variable bounds (lower, upper) for NLopt's `dim` variables.
    pub fn bounds(&self, phase1: bool, dim: usize) -> (&[f64], &[f64]) {
        if phase1 {
            (&self.free_lower[..dim], &self.free_upper[..dim])
        } else {
            (&self.lower[..dim], &self.upper[..dim])
        }
    }

    /// NLopt's variables of a point z (the first n entries of `out`).
    pub fn to_nlopt(&self, z: &[f64], out: &mut [f64]) {
        let n = self.n;
        if self.scaled {
            for (i, o) in out.iter_mut().take(n).enumerate() {
                *o = (i..n).map(|j| self.to_w[(i, j)] * z[j]).sum();
            }
        } else {
            out[..n].copy_from_slice(&z[..n]);
        }
    }

    /// The point z of NLopt's variables x (its first n entries).
    pub fn to_problem(&self, x: &DVector<f64>) -> DVector<f64> {
        let w = x.rows(0, self.n);
        if self.scaled {
            &self.to_z * w
        } else {
            w.into_owned()
        }
    }

    /// Check the problem data and derive bounds, rows, objective and scaling.
    pub fn prepare(
        &mut self,
        problem: &dyn NlpProblem,
        feas_tol: f64,
        allow_scaling: bool,
    ) -> Result<Preprocessed> {
        let n = problem.num_vars();
        check_shapes(problem, n)?;
        self.n = n;
        for (v, fill, last) in [
            (&mut self.lower, f64::NEG_INFINITY, 0.0),
            (&mut self.upper, f64::INFINITY, f64::INFINITY),
            (&mut self.free_lower, f64::NEG_INFINITY, 0.0),
            (&mut self.free_upper, f64::INFINITY, f64::INFINITY),
        ] {
            v.clear();
            v.resize(n + 1, fill);
            v[n] = last;
        }
        let Some(general) = self.split_inequalities(problem, feas_tol) else {
            return Ok(Preprocessed::Infeasible);
        };
        for j in 0..n {
            if self.lower[j] > self.upper[j] {
                if self.lower[j] - self.upper[j] > feas_tol {
                    return Ok(Preprocessed::Infeasible);
                }
                let mid = 0.5 * (self.lower[j] + self.upper[j]);
                self.lower[j] = mid;
                self.upper[j] = mid;
            }
        }
        if self.prepare_equalities(problem, feas_tol) == Preprocessed::Infeasible {
            return Ok(Preprocessed::Infeasible);
        }
        let (a_in, b_in) = (problem.a_ineq(), problem.b_ineq());
        let finite: Vec<usize> = (0..a_in.nrows())
            .filter(|&r| b_in[r] < f64::INFINITY)
            .collect();
        let rows = |which: &[usize]| match which.is_empty() {
            true => DMatrix::zeros(0, n),
            false => a_in.select_rows(which),
        };
        self.in_a = rows(&general);
        self.in_b = b_in.select_rows(&general);
        self.all_a = rows(&finite);
        self.all_b = b_in.select_rows(&finite);
        self.p.clone_from(problem.p());
        self.q.clone_from(problem.q());
        let bounded = self.lower[..n]
            .iter()
            .chain(&self.upper[..n])
            .any(|b| b.is_finite());
        self.scaled = allow_scaling
            && n > 0
            && !problem.has_nonlinear_objective()
            && !bounded
            && self.factor_scaling();
        if self.scaled {
            let t = &self.to_z;
            self.p = t.tr_mul(&(&self.p * t));
            self.p = (&self.p + self.p.transpose()) * 0.5;
            self.q = t.tr_mul(&self.q);
            self.eq_a = &self.eq_a * t;
            self.in_a = &self.in_a * t;
            self.all_a = &self.all_a * t;
        }
        Ok(Preprocessed::Ready)
    }

    /// Rows of A_in that stay general inequalities; the others become bounds or are dropped.
    /// None when a constant row is violated.
    fn split_inequalities(
        &mut self,
        problem: &dyn NlpProblem,
        feas_tol: f64,
    ) -> Option<Vec<usize>> {
        let (a, b) = (problem.a_ineq(), problem.b_ineq());
        let mut general = Vec::new();
        for r in 0..a.nrows() {
            if b[r] == f64::INFINITY {
                continue;
            }
            if b[r] == f64::NEG_INFINITY {
                return None;
            }
            let mut nonzero = (0..self.n).filter(|&j| a[(r, j)] != 0.0);
            match (nonzero.next(), nonzero.next()) {
                (None, _) if b[r] < -feas_tol => return None,
                (None, _) => {}
                (Some(j), None) => {
                    let bound = b[r] / a[(r, j)];
                    if a[(r, j)] > 0.0 {
                        self.upper[j] = self.upper[j].min(bound);
                    } else {
                        self.lower[j] = self.lower[j].max(bound);
                    }
                }
                _ => general.push(r),
            }
        }
        Some(general)
    }

    fn prepare_equalities(&mut self, problem: &dyn NlpProblem, feas_tol: f64) -> Preprocessed {
        let (a, b) = (problem.a_eq(), problem.b_eq());
        self.eq_a.clone_from(a);
        self.eq_b.clone_from(b);
        if a.nrows() == 0 {
            self.eq_a = DMatrix::zeros(0, self.n);
            return Preprocessed::Ready;
        }
        // Without a trustworthy SVD, hand the rows over unchanged and let SLSQP and phase 1
        // judge them.
        let Some((u, sigma, v_t)) = checked_svd(a) else {
            return Preprocessed::Ready;
        };
        let eps = RANK_TOL * sigma.max().max(1.0);
        let kept: Vec<usize> = (0..sigma.len()).filter(|&i| sigma[i] > eps).collect();
        // Least-squares solution z = V Σ⁺ Uᵀ b over the kept singular values.
        let mut z = DVector::zeros(self.n);
        for &i in &kept {
            z.axpy(u.column(i).dot(b) / sigma[i], &v_t.row(i).transpose(), 1.0);
        }
        let residual = (a * z - b).amax();
        if residual.is_nan() || residual > feas_tol {
            return Preprocessed::Infeasible;
        }
        if kept.len() < a.nrows() {
            self.eq_a = DMatrix::from_fn(kept.len(), self.n, |row, j| {
                sigma[kept[row]] * v_t[(kept[row], j)]
            });
            self.eq_b = DVector::from_fn(kept.len(), |row, _| u.column(kept[row]).dot(b));
        }
        Preprocessed::Ready
    }

    /// Factor M = P + ρ A_eqᵀA_eq + ε·mean(diag)·I; false (no scaling) when P is zero or M
    /// is not positive definite.
    fn factor_scaling(&mut self) -> bool {
        let n = self.n;
        let p_norm = self.p.norm();
        if !p_norm.is_finite() || p_norm <= 0.0 {
            return false;
        }
        let a_norm2 = self.eq_a.norm_squared();
        let mut m = self.p.clone();
        if a_norm2 > 0.0 {
            m += self.eq_a.tr_mul(&self.eq_a) * (p_norm / a_norm2);
        }
        let ridge = SCALING_REGULARISATION * m.trace() / n as f64;
        for i in 0..n {
            m[(i, i)] += ridge;
        }
        let m = (&m + m.transpose()) * 0.5;
        let Some(chol) = m.cholesky() else {
            return false;
        };
        let l = chol.l();
        let Some(l_inv) = l.clone().try_inverse() else {
            return false;
        };
        self.to_w = l.transpose();
        self.to_z = l_inv.transpose();
        self.to_z.iter().all(|v| v.is_finite())
    }
}

/// A thin SVD (U m×k, σ k, Vᵀ k×n) of `a` (m × n) that recomposes `a` to `SVD_CHECK`
/// relative, from `a` or else from aᵀ; None when neither does. nalgebra's SVD occasionally
/// returns factors that do not recompose the matrix (dimforge/nalgebra#1172; seen here on a
/// 45 × 45 KKT matrix of cond ≈ 86 with a recomposition error of 1.3e-3).
pub(super) fn checked_svd(a: &DMatrix<f64>) -> Option<(DMatrix<f64>, DVector<f64>, DMatrix<f64>)> {
    let tol = SVD_CHECK * a.amax().max(1.0);
    let recomposes = |u: &DMatrix<f64>, sigma: &DVector<f64>, v_t: &DMatrix<f64>| {
        let r = u * DMatrix::from_diagonal(sigma) * v_t - a;
        r.amax() <= tol
    };
    let svd = a.clone().svd(true, true);
    if let (Some(u), Some(v_t)) = (svd.u, svd.v_t) {
        if recomposes(&u, &svd.singular_values, &v_t) {
            return Some((u, svd.singular_values, v_t));
        }
    }
    let svd = a.transpose().svd(true, true);
    if let (Some(u), Some(v_t)) = (svd.u, svd.v_t) {
        let (u, v_t) = (v_t.transpose(), u.transpose());
        if recomposes(&u, &svd.singular_values, &v_t) {
            return Some((u, svd.singular_values, v_t));
        }
    }
    None
}

fn check_shapes(problem: &dyn NlpProblem, n: usize) -> Result<()> {
    let mismatch = |what: &str, expected: usize, got: usize| {
        Err(OptError::SizeMismatch {
            what: what.into(),
            expected,
            got,
        })
    };
    if problem.p().shape() != (n, n) {
        return mismatch("P columns", n, problem.p().ncols());
    }
    if problem.q().len() != n {
        return mismatch("q", n, problem.q().len());
    }
    if problem.a_eq().ncols() != n && problem.a_eq().nrows() > 0 {
        return mismatch("A_eq columns", n, problem.a_eq().ncols());
    }
    if problem.b_eq().len() != problem.a_eq().nrows() {
        return mismatch("b_eq", problem.a_eq().nrows(), problem.b_eq().len());
    }
    if problem.a_ineq().ncols() != n && problem.a_ineq().nrows() > 0 {
        return mismatch("A_in columns", n, problem.a_ineq().ncols());
    }
    if problem.b_ineq().len() != problem.a_ineq().nrows() {
        return mismatch("b_in", problem.a_ineq().nrows(), problem.b_ineq().len());
    }
    let finite = problem
        .p()
        .iter()
        .chain(problem.q().iter())
        .chain(problem.a_eq().iter())
        .chain(problem.b_eq().iter())
        .chain(problem.a_ineq().iter())
        .all(|v| v.is_finite())
        && problem.b_ineq().iter().all(|v| !v.is_nan());
    if finite {
        Ok(())
    } else {
        Err(OptError::NonFinite {
            what: "problem data (P, q, A_eq, b_eq, A_in, b_in)".into(),
        })
    }
}
