//! The NLP side of the backend: the nonlinear rows at a point, violations, the ℓ1 merit, the
//! consistency check of the linear equalities and the quasi-Newton proximal metric.

use nalgebra::{DMatrix, DVector};
use truss_opt::{CscMatrix, NlpProblem, Result, Violation};

use super::qp::{sym_upper_mul, Shape};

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

/// The upper triangle of the symmetric part ½(P + Pᵀ) of a CSC matrix, by its nonzeros (as
/// the dense path's mask: a problem stored dense or sparse gives OSQP the same matrix) and
/// every diagonal entry (zero where P has none, where ρI goes), with the position of each
/// diagonal entry in its values: the sparse path's P in H = P + W + ρI. O(nnz).
pub(super) fn symmetric_upper(p: &CscMatrix) -> (CscMatrix, Vec<usize>) {
    let n = p.ncols;
    // Pᵀ by a counting sort over the rows (rows ascending in each of its columns).
    let mut count = vec![0usize; p.nrows + 1];
    for &i in &p.rowval {
        count[i + 1] += 1;
    }
    for i in 0..p.nrows {
        count[i + 1] += count[i];
    }
    let mut t_rows = vec![0usize; p.nnz()];
    let mut t_vals = vec![0.0; p.nnz()];
    let mut fill = count.clone();
    for j in 0..n {
        let (rows, vals) = p.column(j);
        for (&i, &v) in rows.iter().zip(vals) {
            t_rows[fill[i]] = j;
            t_vals[fill[i]] = v;
            fill[i] += 1;
        }
    }
    let mut out = CscMatrix::zeros(n, n);
    out.colptr.clear();
    out.colptr.push(0);
    let mut diag = Vec::with_capacity(n);
    for j in 0..n {
        let (ra, va) = p.column(j);
        let (rb, vb) = if j < p.nrows {
            let r = count[j]..count[j + 1];
            (&t_rows[r.clone()], &t_vals[r])
        } else {
            (&t_rows[0..0], &t_vals[0..0])
        };
        let (mut x, mut y) = (0, 0);
        let mut has_diag = false;
        loop {
            let ia = ra.get(x).copied().filter(|&i| i <= j);
            let ib = rb.get(y).copied().filter(|&i| i <= j);
            let (i, a, b) = match (ia, ib) {
                (None, None) => break,
                (Some(i), Some(k)) if i == k => {
                    x += 1;
                    y += 1;
                    (i, va[x - 1], vb[y - 1])
                }
                (Some(i), Some(k)) if i < k => {
                    x += 1;
                    (i, va[x - 1], 0.0)
                }
                (Some(i), None) => {
                    x += 1;
                    (i, va[x - 1], 0.0)
                }
                (_, Some(k)) => {
                    y += 1;
                    (k, 0.0, vb[y - 1])
                }
            };
            let v = (a + b) * 0.5;
            if i == j {
                has_diag = true;
                diag.push(out.nzval.len());
            } else if v == 0.0 {
                continue;
            }
            out.rowval.push(i);
            out.nzval.push(v);
        }
        if !has_diag {
            diag.push(out.nzval.len());
            out.rowval.push(j);
            out.nzval.push(0.0);
        }
        out.colptr.push(out.nzval.len());
    }
    (out, diag)
}

/// ½zᵀPz + qᵀz with P given by the upper triangle of its symmetric part (the sparse path).
pub(super) fn objective_sparse(p_upper: &CscMatrix, q: &DVector<f64>, z: &DVector<f64>) -> f64 {
    0.5 * z.dot(&sym_upper_mul(p_upper, z)) + q.dot(z)
}

/// The ℓ1 merit φ = F + μV at z (V: every row's violation), the nonlinear rows evaluated
/// there, F(z) = `f`.
pub(super) fn merit(
    f: f64,
    problem: &dyn NlpProblem,
    z: &DVector<f64>,
    at: &NonlinearEval,
    mu: f64,
) -> f64 {
    f + mu * (problem.linear_violation(z).sum + at.sum_violation())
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
///
/// On the sparse path W is implicit while it is 0 (no n × n matrix until the first curvature
/// update: the barrier-free step never allocates one); the update is then the same formula
/// with P from its CSC upper triangle.
#[derive(Debug, Clone, Default)]
pub(super) struct CurvatureMetric {
    /// W (n × n, symmetric); P + W is positive semidefinite. On the sparse path only
    /// meaningful when `filled`.
    pub w: DMatrix<f64>,
    /// The sparse path's representation (W = 0 implicit until `filled`).
    sparse: bool,
    /// Sparse path: W ≠ 0 is held in `w`.
    filled: bool,
}

impl CurvatureMetric {
    /// W = 0 for `n` variables.
    pub fn reset(&mut self, n: usize) {
        self.sparse = false;
        self.filled = false;
        if self.w.shape() != (n, n) {
            self.w = DMatrix::zeros(n, n);
        }
        self.w.fill(0.0);
    }

    /// W = 0, implicit (the sparse path): no matrix is allocated or cleared.
    pub fn reset_sparse(&mut self, n: usize) {
        self.sparse = true;
        self.filled = false;
        if self.w.shape() != (n, n) {
            self.w = DMatrix::zeros(0, 0);
        }
    }

    /// The sparse path's dense W, when a curvature update has filled it.
    pub fn dense_w(&self) -> Option<&DMatrix<f64>> {
        (!self.sparse || self.filled).then_some(&self.w)
    }

    /// W d.
    pub fn times(&self, d: &DVector<f64>) -> DVector<f64> {
        match self.dense_w() {
            Some(w) => w * d,
            None => DVector::zeros(d.len()),
        }
    }

    /// [`CurvatureMetric::update`] on the sparse path: P as the upper triangle of its
    /// symmetric part (CSC), W implicit while 0. The same formula, W ← H − Hssᵀ H/sᵀHs +
    /// rrᵀ/sᵀr − P written as W − (Hs)(Hs)ᵀ/sᵀHs + rrᵀ/sᵀr, so no n × n sum with P is formed;
    /// the flatness scale max|H_ij| is taken over W and P's entries exactly.
    pub fn update_sparse(
        &mut self,
        p_upper: &CscMatrix,
        s: &DVector<f64>,
        y_l: &DVector<f64>,
        cap: f64,
    ) {
        let n = s.len();
        let mut hs = sym_upper_mul(p_upper, s);
        if self.filled {
            hs += &self.w * s;
        }
        let Some((shs, r, sr)) = damped_secant(s, &hs, y_l, self.h_amax(p_upper)) else {
            return;
        };
        if !self.filled {
            if self.w.shape() != (n, n) {
                self.w = DMatrix::zeros(n, n);
            } else {
                self.w.fill(0.0);
            }
        }
        // Scaled so that entry (i, j) is computed exactly as (j, i): W stays symmetric.
        let (u, t) = (&hs / shs.sqrt(), &r / sr.sqrt());
        let mut ok = true;
        for j in 0..n {
            for i in 0..n {
                let v = self.w[(i, j)] - u[i] * u[j] + t[i] * t[j];
                ok &= v.is_finite() && v.abs() <= cap;
                self.w[(i, j)] = v;
            }
        }
        self.filled = ok;
    }

    /// max|H_ij| of H = P + W (P by its upper triangle; W symmetric), O(n² ) when W is held,
    /// O(nnz(P)) when it is 0.
    fn h_amax(&self, p_upper: &CscMatrix) -> f64 {
        let p_max = p_upper.nzval.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        if !self.filled {
            return p_max;
        }
        let mut m = 0.0_f64;
        for j in 0..p_upper.ncols {
            let (rows, vals) = p_upper.column(j);
            let mut k = 0;
            for i in 0..=j {
                let mut v = self.w[(i, j)];
                if k < rows.len() && rows[k] == i {
                    v += vals[k];
                    k += 1;
                }
                m = m.max(v.abs());
            }
        }
        m
    }

    /// Damped BFGS update of H = P + W with the step s and the Lagrangian-gradient change y_L.
    /// Skipped when s is negligible or H is flat along s.
    pub fn update(&mut self, p: &DMatrix<f64>, s: &DVector<f64>, y_l: &DVector<f64>, cap: f64) {
        let h = p + &self.w;
        let hs = &h * s;
        let Some((shs, r, sr)) = damped_secant(s, &hs, y_l, h.amax()) else {
            return;
        };
        let updated = h - (&hs * hs.transpose()) / shs + (&r * r.transpose()) / sr - p;
        self.w = if updated.iter().all(|v| v.is_finite()) && updated.amax() <= cap {
            (&updated + updated.transpose()) * 0.5
        } else {
            DMatrix::zeros(p.nrows(), p.ncols())
        };
    }
}

/// The damped secant pair of one BFGS update of H, from Hs, y_L and h_max = max|H_ij|:
/// (sᵀHs, r, sᵀr) with r = θ y_L + (1 − θ) Hs, Powell's damping (Nocedal & Wright, Procedure
/// 18.2). None, and no update, when s is negligible or H is flat along s, or when sᵀr ≤ 0;
/// written so that a NaN also skips the update.
fn damped_secant(
    s: &DVector<f64>,
    hs: &DVector<f64>,
    y_l: &DVector<f64>,
    h_max: f64,
) -> Option<(f64, DVector<f64>, f64)> {
    let shs = s.dot(hs);
    let ss = s.norm_squared();
    let informative = ss > 0.0 && shs > BFGS_FLAT * ss * h_max.max(1.0);
    if !informative {
        return None;
    }
    let sy = s.dot(y_l);
    let theta = if sy >= 0.2 * shs {
        1.0
    } else {
        0.8 * shs / (shs - sy)
    };
    let r = y_l * theta + hs * (1.0 - theta);
    let sr = s.dot(&r);
    let curved = sr > 0.0;
    curved.then_some((shs, r, sr))
}
