//! First-order (KKT) stationarity measured from the problem data, independently of any
//! backend's own multipliers.
//!
//! At a candidate z the measure forms the gradient ∇F(z) of the total objective, the
//! equality normals (rows of A_eq and of the Jacobian of h) and the normals of the
//! inequality rows that are active at z (slack within `active_tol`): a row a_iᵀz ≤ b_i
//! contributes a_i, a nonlinear row g_j(z) ≥ 0 contributes −∇g_j. It then finds the
//! multipliers that best explain the gradient,
//!
//! min ‖∇F + Eᵀy + Gᵀμ‖₂ over y free and μ ≥ 0,
//!
//! by projecting out the span of the equality normals and solving the remaining
//! non-negative least-squares problem exactly (Lawson–Hanson active-set method). The sign
//! condition on the inequality multipliers is part of the problem solved: a point that is
//! stationary only with a negative barrier or inequality multiplier has a large residual.
//!
//! The residual reported is ‖∇F + Eᵀy + Gᵀμ‖∞ / (1 + ‖∇F‖∞), dimensionless, 0 at an exact
//! KKT point and of order 1 at a point where the constraints cannot explain the gradient at
//! all (e.g. z = 0 on HS39). A non-finite z, gradient or row value gives +∞.

use nalgebra::{DMatrix, DMatrixView, DVector, DVectorView};

use crate::{Multipliers, NlpProblem, Result};

/// The stationarity measured at one point.
#[derive(Debug, Clone, PartialEq)]
pub struct Stationarity {
    /// Relative KKT stationarity residual ‖∇F + Eᵀy + Gᵀμ‖∞ / (1 + ‖∇F‖∞) (module docs).
    pub residual: f64,
    /// Number of inequality rows (linear and nonlinear) taken as active.
    pub active: usize,
    /// The least-squares multipliers, in the sign convention of [`Multipliers`]
    /// (inequality multipliers non-negative, 0 on inactive rows).
    pub multipliers: Multipliers,
    /// Multipliers of the nonlinear equalities h(z) = 0 (empty for truss problems).
    pub nonlinear_eq: DVector<f64>,
}

impl Stationarity {
    /// The public result from what the workspace-based measure wrote.
    fn from_parts(
        residual: f64,
        active: usize,
        multipliers: Multipliers,
        ws: KktWorkspace,
    ) -> Self {
        Self {
            residual,
            active,
            multipliers,
            nonlinear_eq: ws.nonlinear_eq,
        }
    }
}

/// Multipliers with no entries (no allocation), to be filled by the measure.
pub(crate) fn empty_multipliers() -> Multipliers {
    Multipliers {
        eq: DVector::zeros(0),
        ineq: DVector::zeros(0),
        nonlinear: DVector::zeros(0),
    }
}

/// The buffers of the dense measure, reused between calls ([`stationarity_with_into`]): the
/// problem's data at the point (gradient, rows, equality and active normals) and the
/// measure's temporaries. Every buffer is resized (reallocated) only when the problem's
/// shape changes or the active set outgrows it; the numbers never depend on what a buffer
/// held before.
#[derive(Debug, Clone)]
pub(crate) struct KktWorkspace {
    grad: DVector<f64>,
    g: DVector<f64>,
    jg: DMatrix<f64>,
    h: DVector<f64>,
    jh: DMatrix<f64>,
    /// Equality normals as columns: Eᵀ = [A_eqᵀ | J_hᵀ].
    e: DMatrix<f64>,
    slack: DVector<f64>,
    /// Active inequality normals as columns (a_i for a linear row, −∇g_j for a nonlinear
    /// one), column-major, n × `origin.len()` (a `Vec` so that a changing active set reuses
    /// its capacity).
    gm: Vec<f64>,
    /// For each column of `gm`: (nonlinear, row index).
    origin: Vec<(bool, usize)>,
    /// The certificate's μ on the active rows (in `origin`'s order).
    mu: Vec<f64>,
    /// The measure's E y, G μ and residual vector.
    ey: DVector<f64>,
    gmu: DVector<f64>,
    r: DVector<f64>,
    /// Multipliers of the nonlinear equalities written by the last measure.
    nonlinear_eq: DVector<f64>,
    n: usize,
    m_eq: usize,
    m_in: usize,
    m_g: usize,
    m_h: usize,
}

impl Default for KktWorkspace {
    fn default() -> Self {
        Self {
            grad: DVector::zeros(0),
            g: DVector::zeros(0),
            jg: DMatrix::zeros(0, 0),
            h: DVector::zeros(0),
            jh: DMatrix::zeros(0, 0),
            e: DMatrix::zeros(0, 0),
            slack: DVector::zeros(0),
            gm: Vec::new(),
            origin: Vec::new(),
            mu: Vec::new(),
            ey: DVector::zeros(0),
            gmu: DVector::zeros(0),
            r: DVector::zeros(0),
            nonlinear_eq: DVector::zeros(0),
            n: 0,
            m_eq: 0,
            m_in: 0,
            m_g: 0,
            m_h: 0,
        }
    }
}

/// `m` as an all-zero `rows × cols` matrix, reusing its storage when the shape is already right.
fn zeroed(m: &mut DMatrix<f64>, rows: usize, cols: usize) {
    if m.shape() == (rows, cols) {
        m.fill(0.0);
    } else {
        *m = DMatrix::zeros(rows, cols);
    }
}

/// `v` as an all-zero vector of length `n`, reusing its storage when the length is right.
fn zeroed_vec(v: &mut DVector<f64>, n: usize) {
    if v.len() == n {
        v.fill(0.0);
    } else {
        *v = DVector::zeros(n);
    }
}

impl KktWorkspace {
    /// Evaluate the problem's data at `z` (what was `Point::at`); `false` when z, the
    /// gradient or a row is not finite. The buffers are zeroed as the fresh `zeros` they
    /// replace were, so the values are the same bit for bit.
    fn load(
        &mut self,
        problem: &dyn NlpProblem,
        z: &DVector<f64>,
        active_tol: f64,
    ) -> Result<bool> {
        let n = problem.num_vars();
        if z.len() != n || z.iter().any(|v| !v.is_finite()) {
            return Ok(false);
        }
        problem.total_gradient_into(z, &mut self.grad)?;
        if self.grad.iter().any(|v| !v.is_finite()) {
            return Ok(false);
        }
        let (m_eq, m_in, m_g, m_h) = (
            problem.num_eq(),
            problem.num_ineq(),
            problem.num_nonlinear(),
            problem.num_nonlinear_eq(),
        );
        (self.n, self.m_eq, self.m_in, self.m_g, self.m_h) = (n, m_eq, m_in, m_g, m_h);
        zeroed_vec(&mut self.g, m_g);
        zeroed(&mut self.jg, m_g, n);
        // Rows proven above the activity threshold ([`NlpProblem::nonlinear_lower_bound`]: the
        // barrier's Weyl bound) are inactive, and inactive rows enter no measure below: their
        // values and gradients are not needed, and the result is the one their evaluation
        // gives.
        let bound = if m_g > 0 {
            problem.nonlinear_lower_bound(z)?
        } else {
            None
        };
        if let Some(b) = bound.filter(|b| *b > active_tol && b.is_finite()) {
            self.g.fill(b);
        } else if m_g > 0 {
            problem.nonlinear(z, &mut self.g, &mut self.jg)?;
        }
        zeroed_vec(&mut self.h, m_h);
        zeroed(&mut self.jh, m_h, n);
        if m_h > 0 {
            problem.nonlinear_eq(z, &mut self.h, &mut self.jh)?;
        }
        if self
            .g
            .iter()
            .chain(self.jg.iter())
            .chain(self.jh.iter())
            .any(|v| !v.is_finite())
        {
            return Ok(false);
        }
        // Every column of E is overwritten below, so only its shape matters.
        if self.e.shape() != (n, m_eq + m_h) {
            self.e = DMatrix::zeros(n, m_eq + m_h);
        }
        if m_eq > 0 {
            self.e.columns_mut(0, m_eq).tr_copy_from(problem.a_eq());
        }
        if m_h > 0 {
            self.e.columns_mut(m_eq, m_h).tr_copy_from(&self.jh);
        }
        let a_in = problem.a_ineq();
        let b_in = problem.b_ineq();
        self.origin.clear();
        if m_in > 0 {
            // slack = b − A z, with A z by `gemm` as `&A * z` computes it.
            crate::solution::ensure_len(&mut self.slack, m_in);
            a_in.mul_to(z, &mut self.slack);
            self.slack.zip_apply(b_in, |s, b| *s = b - *s);
            for i in 0..m_in {
                if b_in[i].is_finite() && self.slack[i] <= active_tol * (1.0 + b_in[i].abs()) {
                    self.origin.push((false, i));
                }
            }
        }
        for j in 0..m_g {
            if self.g[j] <= active_tol {
                self.origin.push((true, j));
            }
        }
        self.gm.clear();
        for &(nonlinear, i) in &self.origin {
            if nonlinear {
                self.gm.extend(self.jg.row(i).iter().map(|v| -v));
            } else {
                self.gm.extend(a_in.row(i).iter().copied());
            }
        }
        Ok(true)
    }

    /// The active normals as an n × k matrix view.
    fn gm_view(&self) -> DMatrixView<'_, f64> {
        DMatrixView::from_slice(&self.gm, self.n, self.origin.len())
    }

    /// The measure for multipliers y (equalities, A_eq's then h's) and μ (active rows, in
    /// `origin`'s order), written into `out` (and the nonlinear-equality multipliers into
    /// `self.nonlinear_eq`); returns (residual, active rows).
    fn measure(&mut self, y: &DVector<f64>, mu: &[f64], out: &mut Multipliers) -> (f64, usize) {
        // r = ∇F + E y + G μ, each product by `gemm` (what `&E * y` calls), summed in that order.
        crate::solution::ensure_len(&mut self.ey, self.n);
        crate::solution::ensure_len(&mut self.gmu, self.n);
        self.e.mul_to(y, &mut self.ey);
        let k = self.origin.len();
        let gm = DMatrixView::from_slice(&self.gm, self.n, k);
        gm.mul_to(&DVectorView::from_slice(mu, k), &mut self.gmu);
        crate::solution::ensure_len(&mut self.r, self.n);
        self.r.copy_from(&self.grad);
        self.r += &self.ey;
        self.r += &self.gmu;
        let residual = self.r.amax() / (1.0 + self.grad.amax());
        zeroed_vec(&mut out.ineq, self.m_in);
        zeroed_vec(&mut out.nonlinear, self.m_g);
        for (c, &(nl, i)) in self.origin.iter().enumerate() {
            if nl {
                out.nonlinear[i] = mu[c];
            } else {
                out.ineq[i] = mu[c];
            }
        }
        crate::solution::ensure_len(&mut out.eq, self.m_eq);
        out.eq.copy_from(&y.rows(0, self.m_eq));
        crate::solution::ensure_len(&mut self.nonlinear_eq, self.m_h);
        self.nonlinear_eq.copy_from(&y.rows(self.m_eq, self.m_h));
        (
            if residual.is_nan() {
                f64::INFINITY
            } else {
                residual
            },
            k,
        )
    }

    /// The measure for the caller's multipliers, if they have the problem's sizes and are
    /// finite: negative inequality multipliers are clamped to 0 and multipliers of inactive
    /// rows dropped, so what is measured is always a valid certificate (y free, μ ≥ 0 on
    /// active rows only).
    fn certificate(&mut self, m: &Multipliers, out: &mut Multipliers) -> Option<(f64, usize)> {
        if m.eq.len() != self.m_eq
            || m.ineq.len() != self.m_in
            || m.nonlinear.len() != self.m_g
            || self.m_h > 0
            || m.eq
                .iter()
                .chain(m.ineq.iter())
                .chain(m.nonlinear.iter())
                .any(|v| !v.is_finite())
        {
            return None;
        }
        // μ lives in `self.mu`; taken out for the measure (no allocation) and put back.
        let mut mu = std::mem::take(&mut self.mu);
        mu.clear();
        mu.extend(self.origin.iter().map(|&(nl, i)| {
            if nl {
                m.nonlinear[i].max(0.0)
            } else {
                m.ineq[i].max(0.0)
            }
        }));
        let measured = self.measure(&m.eq, &mu, out);
        self.mu = mu;
        Some(measured)
    }

    /// The least-squares measure (module docs). This fallback allocates (SVDs, NNLS).
    fn least_squares(&mut self, out: &mut Multipliers) -> (f64, usize) {
        let n = self.grad.len();
        let gm_owned = self.gm_view().into_owned();
        // Project out the equality span: Q = I − U Uᵀ with U an orthonormal basis of range(E).
        let basis = range_basis(&self.e);
        let project = |v: &DMatrix<f64>| -> DMatrix<f64> {
            match &basis {
                Some(u) => v - u * (u.transpose() * v),
                None => v.clone(),
            }
        };
        let grad_m = DMatrix::from_column_slice(n, 1, self.grad.as_slice());
        let pg = project(&grad_m).column(0).into_owned();
        let pgm = project(&gm_owned);
        let mu = nnls(&pgm, &(-&pg));
        // Equality multipliers: least squares E y = −(∇F + G μ).
        let rhs = -(&self.grad + &gm_owned * &mu);
        let y = if self.e.ncols() > 0 {
            self.e
                .clone()
                .svd(true, true)
                .solve(&rhs, 1e-12 * self.e.amax().max(1.0))
                .unwrap_or_else(|_| DVector::zeros(self.e.ncols()))
        } else {
            DVector::zeros(0)
        };
        self.measure(&y, mu.as_slice(), out)
    }
}

/// The measure at a non-finite z, gradient or row, written into `out`: +∞, no active row,
/// zero multipliers of the problem's sizes.
fn not_finite_into(
    problem: &dyn NlpProblem,
    ws: &mut KktWorkspace,
    out: &mut Multipliers,
) -> (f64, usize) {
    zeroed_vec(&mut out.eq, problem.num_eq());
    zeroed_vec(&mut out.ineq, problem.num_ineq());
    zeroed_vec(&mut out.nonlinear, problem.num_nonlinear());
    zeroed_vec(&mut ws.nonlinear_eq, problem.num_nonlinear_eq());
    (f64::INFINITY, 0)
}

/// Measure first-order stationarity at `z` (module docs). A linear row is active when its
/// slack b_i − a_iᵀz is at most `active_tol · (1 + |b_i|)`, a nonlinear row when
/// g_j(z) ≤ `active_tol`. `Err` only when a callback fails.
pub fn stationarity(
    problem: &dyn NlpProblem,
    z: &DVector<f64>,
    active_tol: f64,
) -> Result<Stationarity> {
    let mut ws = KktWorkspace::default();
    let mut m = empty_multipliers();
    let (residual, active) = if ws.load(problem, z, active_tol)? {
        ws.least_squares(&mut m)
    } else {
        not_finite_into(problem, &mut ws, &mut m)
    };
    Ok(Stationarity::from_parts(residual, active, m, ws))
}

/// [`stationarity`], first trying `certificate` (e.g. the backend's own multipliers): when
/// those multipliers, made a valid certificate (negative inequality multipliers clamped to
/// 0, multipliers of inactive rows dropped), give a residual within `accept`, that residual
/// and those multipliers are returned, an upper bound on the least-squares residual that
/// already proves stationarity within `accept`; otherwise the least-squares measure. The
/// residual is always computed here from the problem data: the certificate is checked, not
/// trusted. It saves the least-squares solves on the routine step.
pub fn stationarity_with(
    problem: &dyn NlpProblem,
    z: &DVector<f64>,
    active_tol: f64,
    certificate: Option<&Multipliers>,
    accept: f64,
) -> Result<Stationarity> {
    let mut ws = KktWorkspace::default();
    let mut m = empty_multipliers();
    let (residual, active) =
        stationarity_with_into(problem, z, active_tol, certificate, accept, &mut ws, &mut m)?;
    Ok(Stationarity::from_parts(residual, active, m, ws))
}

/// [`stationarity_with`] writing the multipliers into `out` (reusing its vectors) and keeping
/// its temporaries in `ws`; returns (residual, active rows), the nonlinear-equality
/// multipliers are left in `ws`. The same numbers bit for bit. Once `ws` and `out` have
/// served a problem of this shape, the dense certificate path allocates nothing besides
/// what the problem's own callbacks do; the sparse certificate and the least-squares
/// fallback still allocate.
pub(crate) fn stationarity_with_into(
    problem: &dyn NlpProblem,
    z: &DVector<f64>,
    active_tol: f64,
    certificate: Option<&Multipliers>,
    accept: f64,
    ws: &mut KktWorkspace,
    out: &mut Multipliers,
) -> Result<(f64, usize)> {
    if problem.is_sparse() {
        // Large sparse problems: the certificate checked from the CSC data (no dense
        // n × m normals); the least-squares measure below only when it does not prove it.
        if let Some(s) = certificate
            .map(|m| sparse_certificate(problem, z, active_tol, m))
            .transpose()?
            .flatten()
        {
            if s.residual <= accept {
                *out = s.multipliers;
                ws.nonlinear_eq = s.nonlinear_eq;
                return Ok((s.residual, s.active));
            }
        }
    }
    if !ws.load(problem, z, active_tol)? {
        return Ok(not_finite_into(problem, ws, out));
    }
    if let Some(m) = certificate {
        if let Some((residual, active)) = ws.certificate(m, out) {
            if residual <= accept {
                return Ok((residual, active));
            }
        }
    }
    Ok(ws.least_squares(out))
}

/// [`KktWorkspace::certificate`] from the problem's CSC data: r = ∇F + A_eqᵀy + Σ_active μ_i a_i −
/// Σ_active μ_j ∇g_j with the same activity rule, clamping and dropping of inactive
/// multipliers, so the residual is the dense measure's up to the order of the sums. `None` where
/// the certificate does not apply (sizes, non-finite values, nonlinear equalities).
fn sparse_certificate(
    problem: &dyn NlpProblem,
    z: &DVector<f64>,
    active_tol: f64,
    m: &Multipliers,
) -> Result<Option<Stationarity>> {
    let n = problem.num_vars();
    let (m_eq, m_in, m_g) = (
        problem.num_eq(),
        problem.num_ineq(),
        problem.num_nonlinear(),
    );
    if z.len() != n
        || problem.num_nonlinear_eq() > 0
        || m.eq.len() != m_eq
        || m.ineq.len() != m_in
        || m.nonlinear.len() != m_g
        || z.iter()
            .chain(m.eq.iter())
            .chain(m.ineq.iter())
            .chain(m.nonlinear.iter())
            .any(|v| !v.is_finite())
    {
        return Ok(None);
    }
    let grad = problem.total_gradient(z)?;
    let mut g = DVector::zeros(m_g);
    let mut jg = DMatrix::zeros(m_g, n);
    if m_g > 0 {
        problem.nonlinear(z, &mut g, &mut jg)?;
    }
    if grad
        .iter()
        .chain(g.iter())
        .chain(jg.iter())
        .any(|v| !v.is_finite())
    {
        return Ok(None);
    }
    let mut r = grad.clone();
    r += problem.a_eq_csc().tr_mul_vec(&m.eq);
    let a_in = problem.a_ineq_csc();
    let b_in = problem.b_ineq();
    let slack = b_in - a_in.mul_vec(z);
    let mut ineq = DVector::zeros(m_in);
    let mut active = 0;
    for i in 0..m_in {
        if b_in[i].is_finite() && slack[i] <= active_tol * (1.0 + b_in[i].abs()) {
            ineq[i] = m.ineq[i].max(0.0);
            active += 1;
        }
    }
    r += a_in.tr_mul_vec(&ineq);
    let mut nonlinear = DVector::zeros(m_g);
    for j in 0..m_g {
        if g[j] <= active_tol {
            nonlinear[j] = m.nonlinear[j].max(0.0);
            r.axpy(-nonlinear[j], &jg.row(j).transpose(), 1.0);
            active += 1;
        }
    }
    let residual = r.amax() / (1.0 + grad.amax());
    Ok(Some(Stationarity {
        residual: if residual.is_nan() {
            f64::INFINITY
        } else {
            residual
        },
        active,
        multipliers: Multipliers {
            eq: m.eq.clone(),
            ineq,
            nonlinear,
        },
        nonlinear_eq: DVector::zeros(0),
    }))
}

/// An orthonormal basis of the column space of `e` (None when it is empty or zero).
fn range_basis(e: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    if e.ncols() == 0 || e.nrows() == 0 {
        return None;
    }
    let svd = e.clone().svd(true, false);
    let u = svd.u?;
    let smax = svd.singular_values.max();
    if !(smax > 0.0) {
        return None;
    }
    let cut = smax * 1e-10 * (e.nrows().max(e.ncols()) as f64);
    let keep: Vec<usize> = (0..svd.singular_values.len())
        .filter(|&i| svd.singular_values[i] > cut)
        .collect();
    let mut b = DMatrix::zeros(e.nrows(), keep.len());
    for (c, &i) in keep.iter().enumerate() {
        b.set_column(c, &u.column(i));
    }
    Some(b)
}

/// Least squares on the columns in `set` of `m` (rank-revealing), zero elsewhere.
fn subset_ls(m: &DMatrix<f64>, d: &DVector<f64>, set: &[bool]) -> DVector<f64> {
    let cols: Vec<usize> = (0..set.len()).filter(|&j| set[j]).collect();
    let mut out = DVector::zeros(set.len());
    if cols.is_empty() {
        return out;
    }
    let mut sub = DMatrix::zeros(m.nrows(), cols.len());
    for (c, &j) in cols.iter().enumerate() {
        sub.set_column(c, &m.column(j));
    }
    let eps = 1e-12 * sub.amax().max(f64::MIN_POSITIVE);
    if let Ok(s) = sub.svd(true, true).solve(d, eps) {
        for (c, &j) in cols.iter().enumerate() {
            out[j] = s[c];
        }
    }
    out
}

/// min ‖M μ − d‖₂ subject to μ ≥ 0, by the Lawson–Hanson active-set method (exact in finite
/// arithmetic; a few iterations per column here).
pub(crate) fn nnls(m: &DMatrix<f64>, d: &DVector<f64>) -> DVector<f64> {
    let k = m.ncols();
    let mut x = DVector::zeros(k);
    if k == 0 {
        return x;
    }
    let mut passive = vec![false; k];
    let tol = 1e-13 * (m.amax() * d.amax()).max(f64::MIN_POSITIVE) * (m.nrows() as f64);
    for _ in 0..3 * k + 3 {
        let w = m.transpose() * (d - m * &x);
        let candidate = (0..k)
            .filter(|&j| !passive[j] && w[j] > tol)
            .max_by(|&a, &b| w[a].total_cmp(&w[b]));
        let Some(j) = candidate else { break };
        passive[j] = true;
        for _ in 0..3 * k + 3 {
            let s = subset_ls(m, d, &passive);
            if (0..k).all(|i| !passive[i] || s[i] > 0.0) {
                x = s;
                break;
            }
            let mut alpha = 1.0f64;
            for i in 0..k {
                if passive[i] && s[i] <= 0.0 {
                    let denom = x[i] - s[i];
                    if denom > 0.0 {
                        alpha = alpha.min(x[i] / denom);
                    }
                }
            }
            x = &x + (s - &x) * alpha;
            for i in 0..k {
                if passive[i] && x[i] <= 1e-15 {
                    passive[i] = false;
                    x[i] = 0.0;
                }
            }
        }
    }
    x.iter_mut().for_each(|v| *v = v.max(0.0));
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GenericNlp;

    fn v(x: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(x)
    }

    #[test]
    fn nnls_matches_a_hand_solved_case() {
        // min ‖μ − (1, −2)‖ with μ ≥ 0: μ = (1, 0).
        let mu = nnls(&DMatrix::identity(2, 2), &v(&[1.0, -2.0]));
        assert_eq!(mu, v(&[1.0, 0.0]));
        // Coupled columns: M = [1 1; 0 1], d = (2, 1) has the unconstrained solution (1, 1).
        let m = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let mu = nnls(&m, &v(&[2.0, 1.0]));
        assert!((mu - v(&[1.0, 1.0])).amax() < 1e-14);
    }

    /// min x₁ + x₂ s.t. x₁ + x₂ ≥ 1 written as −x₁ − x₂ ≤ −1, and x₁ = x₂.
    fn lp() -> GenericNlp {
        GenericNlp::new(2)
            .quadratic(DMatrix::zeros(2, 2), v(&[1.0, 1.0]))
            .and_then(|p| p.inequalities(DMatrix::from_row_slice(1, 2, &[-1.0, -1.0]), v(&[-1.0])))
            .and_then(|p| p.equalities(DMatrix::from_row_slice(1, 2, &[1.0, -1.0]), v(&[0.0])))
            .expect("lp")
    }

    #[test]
    fn an_optimum_is_stationary_with_a_non_negative_multiplier() {
        let s = stationarity(&lp(), &v(&[0.5, 0.5]), 1e-9).expect("measure");
        assert!(s.residual < 1e-14, "{}", s.residual);
        assert_eq!(s.active, 1);
        assert!((s.multipliers.ineq[0] - 1.0).abs() < 1e-14);
    }

    #[test]
    fn a_feasible_non_optimal_point_is_not_stationary() {
        // Interior point: no active row explains the gradient (1, 1).
        let s = stationarity(&lp(), &v(&[2.0, 2.0]), 1e-9).expect("measure");
        assert!(s.residual > 0.1, "{}", s.residual);
        // Maximising instead: stationary only with a negative multiplier, which is refused.
        let mut max = lp();
        max = max
            .quadratic(DMatrix::zeros(2, 2), v(&[-1.0, -1.0]))
            .expect("max");
        let s = stationarity(&max, &v(&[0.5, 0.5]), 1e-9).expect("measure");
        assert!(s.residual > 0.1, "{}", s.residual);
    }

    #[test]
    fn hs39_at_zero_is_feasible_but_not_stationary() {
        // HS39: min −x₁ s.t. x₂ − x₁³ − x₃² = 0, x₁² − x₂ − x₄² = 0; z = 0 is feasible.
        let nlp = GenericNlp::new(4)
            .quadratic(DMatrix::zeros(4, 4), v(&[-1.0, 0.0, 0.0, 0.0]))
            .expect("hs39")
            .nonlinear_equalities(
                2,
                Box::new(|x, h, j| {
                    h[0] = x[1] - x[0].powi(3) - x[2] * x[2];
                    h[1] = x[0] * x[0] - x[1] - x[3] * x[3];
                    j[(0, 0)] = -3.0 * x[0] * x[0];
                    j[(0, 1)] = 1.0;
                    j[(0, 2)] = -2.0 * x[2];
                    j[(1, 0)] = 2.0 * x[0];
                    j[(1, 1)] = -1.0;
                    j[(1, 3)] = -2.0 * x[3];
                }),
            );
        let zero = DVector::zeros(4);
        assert_eq!(nlp.max_violation(&zero).expect("v"), 0.0);
        let s = stationarity(&nlp, &zero, 1e-9).expect("measure");
        assert!(s.residual >= 0.5 - 1e-12, "{}", s.residual);
        let s = stationarity(&nlp, &v(&[1.0, 1.0, 0.0, 0.0]), 1e-9).expect("measure");
        assert!(s.residual < 1e-14, "{}", s.residual);
    }

    #[test]
    fn non_finite_points_and_gradients_are_infinitely_non_stationary() {
        let s = stationarity(&lp(), &v(&[f64::NAN, 0.5]), 1e-9).expect("measure");
        assert_eq!(s.residual, f64::INFINITY);
        let nan_q = GenericNlp::new(1)
            .quadratic(DMatrix::zeros(1, 1), v(&[f64::NAN]))
            .expect("q");
        let s = stationarity(&nan_q, &v(&[0.0]), 1e-9).expect("measure");
        assert_eq!(s.residual, f64::INFINITY);
    }

    fn multipliers(eq: &[f64], ineq: &[f64]) -> Multipliers {
        Multipliers {
            eq: v(eq),
            ineq: v(ineq),
            nonlinear: DVector::zeros(0),
        }
    }

    #[test]
    fn a_valid_certificate_is_checked_and_used() {
        // At the optimum (0.5, 0.5): ∇F = (1, 1), a_in = (−1, −1), a_eq = (1, −1), so
        // μ = 1, y = 0 is the exact certificate.
        let z = v(&[0.5, 0.5]);
        let exact = multipliers(&[0.0], &[1.0]);
        let s = stationarity_with(&lp(), &z, 1e-9, Some(&exact), 1e-5).expect("measure");
        assert_eq!(s.multipliers, exact);
        assert!(s.residual < 1e-15, "{}", s.residual);
        // A slightly wrong certificate, still within the tolerance: its own residual is
        // reported (|1 − 0.999999| / (1 + 1)), which bounds the least-squares one.
        let near = multipliers(&[0.0], &[0.999_999]);
        let s = stationarity_with(&lp(), &z, 1e-9, Some(&near), 1e-5).expect("measure");
        assert!((s.residual - 0.5e-6).abs() < 1e-15, "{}", s.residual);
    }

    #[test]
    fn a_wrong_certificate_falls_back_to_least_squares() {
        let z = v(&[0.5, 0.5]);
        let ls = stationarity(&lp(), &z, 1e-9).expect("measure");
        // Negative multiplier (clamped to 0, then it explains nothing), wrong sizes, NaN,
        // and a multiplier on an inactive row of an interior point: each gives the
        // least-squares answer.
        for bad in [
            multipliers(&[0.0], &[-1.0]),
            multipliers(&[0.0, 0.0], &[1.0]),
            multipliers(&[f64::NAN], &[1.0]),
        ] {
            let s = stationarity_with(&lp(), &z, 1e-9, Some(&bad), 1e-5).expect("measure");
            assert_eq!(s, ls, "{bad:?}");
        }
        let interior = v(&[2.0, 2.0]);
        let ls = stationarity(&lp(), &interior, 1e-9).expect("measure");
        let s = stationarity_with(
            &lp(),
            &interior,
            1e-9,
            Some(&multipliers(&[0.0], &[1.0])),
            1e-5,
        )
        .expect("measure");
        assert_eq!(s, ls);
        assert!(s.residual > 0.1, "{}", s.residual);
    }
}
