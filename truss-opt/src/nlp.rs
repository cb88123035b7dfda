//! [`NlpProblem`]: the backend-facing view of a problem, so that the same backends solve the
//! truss step ([`crate::Problem`]) and classical test problems ([`GenericNlp`]).
//!
//! Form: min ½ zᵀPz + qᵀz + f(z)  s.t.  A_eq z = b_eq,  A_in z ≤ b_in,  g(z) ≥ 0,  h(z) = 0,
//! where f (a nonlinear objective term) and h (nonlinear equalities) are absent from every
//! truss problem and only appear in [`GenericNlp`].

use std::borrow::Cow;

use nalgebra::{DMatrix, DVector};

use crate::{CscMatrix, OptError, Result, Rows, Violation};

/// What a backend sees. Shapes: P n×n (symmetric PSD), q n, A_eq m_eq×n, A_in m_in×n,
/// g and its Jacobian m_g (×n), h and its Jacobian m_h (×n).
pub trait NlpProblem {
    /// Number of variables n.
    fn num_vars(&self) -> usize;
    /// Quadratic part P.
    fn p(&self) -> &DMatrix<f64>;
    /// Linear part q.
    fn q(&self) -> &DVector<f64>;
    /// Equality matrix A_eq.
    fn a_eq(&self) -> &DMatrix<f64>;
    /// Equality right-hand side.
    fn b_eq(&self) -> &DVector<f64>;
    /// Inequality matrix A_in (rows A z ≤ b).
    fn a_ineq(&self) -> &DMatrix<f64>;
    /// Inequality right-hand side.
    fn b_ineq(&self) -> &DVector<f64>;
    /// Number of linear equality rows (the rows of A_eq; an implementor that stores its
    /// data sparse answers without a dense matrix).
    fn num_eq(&self) -> usize {
        self.a_eq().nrows()
    }
    /// Number of linear inequality rows (the rows of A_in).
    fn num_ineq(&self) -> usize {
        self.a_ineq().nrows()
    }
    /// Whether the problem stores P, A_eq and A_in sparse, so that a backend should read
    /// them with [`NlpProblem::p_csc`], [`NlpProblem::a_eq_csc`] and
    /// [`NlpProblem::a_ineq_csc`] (the dense accessors still work, at the cost of a dense
    /// copy). False by default.
    fn is_sparse(&self) -> bool {
        false
    }
    /// P in CSC, both triangles. The default converts [`NlpProblem::p`] (its nonzeros).
    fn p_csc(&self) -> Cow<'_, CscMatrix> {
        Cow::Owned(CscMatrix::from_dense(self.p(), 0.0))
    }
    /// A_eq in CSC. The default converts [`NlpProblem::a_eq`].
    fn a_eq_csc(&self) -> Cow<'_, CscMatrix> {
        Cow::Owned(CscMatrix::from_dense(self.a_eq(), 0.0))
    }
    /// A_in in CSC. The default converts [`NlpProblem::a_ineq`].
    fn a_ineq_csc(&self) -> Cow<'_, CscMatrix> {
        Cow::Owned(CscMatrix::from_dense(self.a_ineq(), 0.0))
    }
    /// Number of nonlinear inequality rows g(z) ≥ 0.
    fn num_nonlinear(&self) -> usize;
    /// g(z) and its Jacobian.
    fn nonlinear(
        &self,
        z: &DVector<f64>,
        g: &mut DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> Result<()>;
    /// A lower bound, proven without evaluating the rows, on every nonlinear inequality row
    /// at `z`: `Some(b)` means g_j(z) ≥ b for every j (the barrier's Weyl bound, module
    /// `pieces::barrier`, "Inactivity certificate"); `None` when the problem has no such proof
    /// here (then evaluate the rows). A backend may accept a point whose rows are all inactive
    /// on this bound alone, their multipliers being zero (sqp-clarabel's fast path). The
    /// default is `None`, which is always correct; a wrapper that changes the rows must not
    /// forward its inner problem's bound.
    fn nonlinear_lower_bound(&self, _z: &DVector<f64>) -> Result<Option<f64>> {
        Ok(None)
    }
    /// Number of nonlinear equality rows h(z) = 0 (none in truss problems).
    fn num_nonlinear_eq(&self) -> usize {
        0
    }
    /// h(z) and its Jacobian.
    fn nonlinear_eq(
        &self,
        _z: &DVector<f64>,
        _h: &mut DVector<f64>,
        _jac: &mut DMatrix<f64>,
    ) -> Result<()> {
        Ok(())
    }
    /// Whether a nonlinear objective term f is present (none in truss problems).
    fn has_nonlinear_objective(&self) -> bool {
        false
    }
    /// f(z), writing ∇f(z) into `grad` (0 and untouched when absent).
    fn nonlinear_objective(&self, _z: &DVector<f64>, _grad: &mut DVector<f64>) -> Result<f64> {
        Ok(0.0)
    }
    /// Total objective ½zᵀPz + qᵀz + f(z).
    fn total_objective(&self, z: &DVector<f64>) -> Result<f64> {
        let mut g = DVector::zeros(self.num_vars());
        let f = if self.has_nonlinear_objective() {
            self.nonlinear_objective(z, &mut g)?
        } else {
            0.0
        };
        Ok(0.5 * z.dot(&(self.p() * z)) + self.q().dot(z) + f)
    }
    /// Total objective gradient P z + q + ∇f(z).
    fn total_gradient(&self, z: &DVector<f64>) -> Result<DVector<f64>> {
        let mut g = DVector::zeros(self.num_vars());
        if self.has_nonlinear_objective() {
            self.nonlinear_objective(z, &mut g)?;
        }
        Ok(self.p() * z + self.q() + g)
    }
    /// [`NlpProblem::total_gradient`] written into `out` (replaced when its length differs),
    /// for callers that reuse a buffer between calls (the verification's stationarity
    /// measure). It must give the same numbers bit for bit; the default calls
    /// `total_gradient` and moves the result in, implementations override it to fill `out`
    /// in place without allocating.
    fn total_gradient_into(&self, z: &DVector<f64>, out: &mut DVector<f64>) -> Result<()> {
        *out = self.total_gradient(z)?;
        Ok(())
    }
    /// Violation of the linear rows at z: |A_eq z − b_eq| and (A_in z − b_in)⁺, in that
    /// order (see [`Violation`]; a NaN residual counts as +∞).
    fn linear_violation(&self, z: &DVector<f64>) -> Violation {
        linear_violation_dense(self, z)
    }
    /// Violation at z of the rows selected by `rows`, measured from the problem data: the
    /// linear rows, then g (when `rows` is [`Rows::All`]) and h, each nonlinear row
    /// evaluated here. A NaN residual or a non-finite nonlinear value counts as +∞; `Err`
    /// when a callback fails.
    fn violation(&self, z: &DVector<f64>, rows: Rows) -> Result<Violation> {
        let n = self.num_vars();
        let mut v = match rows {
            Rows::All => self.linear_violation(z),
            Rows::Equalities if self.num_eq() > 0 && self.is_sparse() => {
                Violation::new().equalities(&(self.a_eq_csc().mul_vec(z) - self.b_eq()))
            }
            Rows::Equalities if self.a_eq().nrows() > 0 => {
                Violation::new().equalities(&(self.a_eq() * z - self.b_eq()))
            }
            Rows::Equalities => Violation::new(),
        };
        if rows == Rows::All && self.num_nonlinear() > 0 {
            let mut g = DVector::zeros(self.num_nonlinear());
            let mut j = DMatrix::zeros(self.num_nonlinear(), n);
            self.nonlinear(z, &mut g, &mut j)?;
            v = v.nonlinear_at_least_zero(&g);
        }
        if self.num_nonlinear_eq() > 0 {
            let mut h = DVector::zeros(self.num_nonlinear_eq());
            let mut j = DMatrix::zeros(self.num_nonlinear_eq(), n);
            self.nonlinear_eq(z, &mut h, &mut j)?;
            v = v.nonlinear_equalities(&h);
        }
        Ok(v)
    }
    /// Worst violation over every row at z ([`NlpProblem::violation`] of [`Rows::All`]).
    fn max_violation(&self, z: &DVector<f64>) -> Result<f64> {
        Ok(self.violation(z, Rows::All)?.max)
    }
}

/// The default [`NlpProblem::linear_violation`], from the dense matrices.
pub(crate) fn linear_violation_dense<P: NlpProblem + ?Sized>(
    problem: &P,
    z: &DVector<f64>,
) -> Violation {
    let mut v = Violation::new();
    if problem.a_eq().nrows() > 0 {
        v = v.equalities(&(problem.a_eq() * z - problem.b_eq()));
    }
    if problem.a_ineq().nrows() > 0 {
        v = v.at_most_zero(&(problem.a_ineq() * z - problem.b_ineq()));
    }
    v
}

/// Callback type of a vector function with Jacobian: (z, values, jacobian).
pub type VectorFn = Box<dyn Fn(&DVector<f64>, &mut DVector<f64>, &mut DMatrix<f64>) + Send + Sync>;
/// Callback type of a scalar function with gradient: (z, gradient) → value.
pub type ScalarFn = Box<dyn Fn(&DVector<f64>, &mut DVector<f64>) -> f64 + Send + Sync>;

/// A standalone NLP in the [`NlpProblem`] form, for classical test problems (Hock–Schittkowski)
/// and for users who want the backends outside the truss setting.
pub struct GenericNlp {
    n: usize,
    p: DMatrix<f64>,
    q: DVector<f64>,
    a_eq: DMatrix<f64>,
    b_eq: DVector<f64>,
    a_in: DMatrix<f64>,
    b_in: DVector<f64>,
    objective: Option<ScalarFn>,
    ineq: Option<(usize, VectorFn)>,
    eq: Option<(usize, VectorFn)>,
}

impl std::fmt::Debug for GenericNlp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GenericNlp")
            .field("n", &self.n)
            .finish_non_exhaustive()
    }
}

impl GenericNlp {
    /// An unconstrained problem in `n` variables with zero objective.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            p: DMatrix::zeros(n, n),
            q: DVector::zeros(n),
            a_eq: DMatrix::zeros(0, n),
            b_eq: DVector::zeros(0),
            a_in: DMatrix::zeros(0, n),
            b_in: DVector::zeros(0),
            objective: None,
            ineq: None,
            eq: None,
        }
    }
    fn check(&self, what: &str, rows: usize, cols: usize, expected_cols: usize) -> Result<()> {
        if cols != expected_cols {
            return Err(OptError::SizeMismatch {
                what: what.into(),
                expected: expected_cols,
                got: cols,
            });
        }
        let _ = rows;
        Ok(())
    }
    /// Quadratic objective ½zᵀPz + qᵀz.
    pub fn quadratic(mut self, p: DMatrix<f64>, q: DVector<f64>) -> Result<Self> {
        self.check("P", p.nrows(), p.ncols(), self.n)?;
        self.check("q", q.len(), q.len(), self.n)?;
        self.p = p;
        self.q = q;
        Ok(self)
    }
    /// Linear equalities A z = b.
    pub fn equalities(mut self, a: DMatrix<f64>, b: DVector<f64>) -> Result<Self> {
        self.check("A_eq", a.nrows(), a.ncols(), self.n)?;
        self.check("b_eq", b.len(), b.len(), a.nrows())?;
        self.a_eq = a;
        self.b_eq = b;
        Ok(self)
    }
    /// Linear inequalities A z ≤ b.
    pub fn inequalities(mut self, a: DMatrix<f64>, b: DVector<f64>) -> Result<Self> {
        self.check("A_in", a.nrows(), a.ncols(), self.n)?;
        self.check("b_in", b.len(), b.len(), a.nrows())?;
        self.a_in = a;
        self.b_in = b;
        Ok(self)
    }
    /// Bounds lo ≤ z ≤ hi, appended to the linear inequalities (infinite entries skipped).
    pub fn bounds(mut self, lo: &[f64], hi: &[f64]) -> Result<Self> {
        self.check("lower bounds", 1, lo.len(), self.n)?;
        self.check("upper bounds", 1, hi.len(), self.n)?;
        let mut rows: Vec<(usize, f64, f64)> = Vec::new();
        for i in 0..self.n {
            if lo[i].is_finite() {
                rows.push((i, -1.0, -lo[i]));
            }
            if hi[i].is_finite() {
                rows.push((i, 1.0, hi[i]));
            }
        }
        let m0 = self.a_in.nrows();
        let mut a = DMatrix::zeros(m0 + rows.len(), self.n);
        a.rows_mut(0, m0).copy_from(&self.a_in);
        let mut b = DVector::zeros(m0 + rows.len());
        b.rows_mut(0, m0).copy_from(&self.b_in);
        for (k, (i, s, v)) in rows.into_iter().enumerate() {
            a[(m0 + k, i)] = s;
            b[m0 + k] = v;
        }
        self.a_in = a;
        self.b_in = b;
        Ok(self)
    }
    /// A nonlinear objective term f(z) with gradient.
    pub fn nonlinear_objective_fn(mut self, f: ScalarFn) -> Self {
        self.objective = Some(f);
        self
    }
    /// `m` nonlinear inequalities g(z) ≥ 0 with Jacobian.
    pub fn nonlinear_inequalities(mut self, m: usize, g: VectorFn) -> Self {
        self.ineq = Some((m, g));
        self
    }
    /// `m` nonlinear equalities h(z) = 0 with Jacobian.
    pub fn nonlinear_equalities(mut self, m: usize, h: VectorFn) -> Self {
        self.eq = Some((m, h));
        self
    }
}

impl NlpProblem for GenericNlp {
    fn num_vars(&self) -> usize {
        self.n
    }
    fn p(&self) -> &DMatrix<f64> {
        &self.p
    }
    fn q(&self) -> &DVector<f64> {
        &self.q
    }
    fn a_eq(&self) -> &DMatrix<f64> {
        &self.a_eq
    }
    fn b_eq(&self) -> &DVector<f64> {
        &self.b_eq
    }
    fn a_ineq(&self) -> &DMatrix<f64> {
        &self.a_in
    }
    fn b_ineq(&self) -> &DVector<f64> {
        &self.b_in
    }
    fn num_nonlinear(&self) -> usize {
        self.ineq.as_ref().map_or(0, |(m, _)| *m)
    }
    fn nonlinear(
        &self,
        z: &DVector<f64>,
        g: &mut DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> Result<()> {
        if let Some((_, f)) = &self.ineq {
            jac.fill(0.0);
            f(z, g, jac);
        }
        Ok(())
    }
    fn num_nonlinear_eq(&self) -> usize {
        self.eq.as_ref().map_or(0, |(m, _)| *m)
    }
    fn nonlinear_eq(
        &self,
        z: &DVector<f64>,
        h: &mut DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> Result<()> {
        if let Some((_, f)) = &self.eq {
            jac.fill(0.0);
            f(z, h, jac);
        }
        Ok(())
    }
    fn has_nonlinear_objective(&self) -> bool {
        self.objective.is_some()
    }
    fn nonlinear_objective(&self, z: &DVector<f64>, grad: &mut DVector<f64>) -> Result<f64> {
        match &self.objective {
            Some(f) => {
                grad.fill(0.0);
                Ok(f(z, grad))
            }
            None => Ok(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nan_equality_residual_is_violated() {
        // A = [1 1], b = 1, z = (NaN, 1): the residual is NaN, which `amax` used to skip.
        let nlp = GenericNlp::new(2)
            .equalities(
                DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
                DVector::from_element(1, 1.0),
            )
            .expect("nlp");
        let z = DVector::from_column_slice(&[f64::NAN, 1.0]);
        let v = nlp.max_violation(&z).expect("measure");
        assert!(v == f64::INFINITY, "{v}");
        let feasible = DVector::from_column_slice(&[0.0, 1.0]);
        assert_eq!(nlp.max_violation(&feasible).expect("measure"), 0.0);
    }

    #[test]
    fn equalities_only_skips_the_inequalities() {
        let nlp = GenericNlp::new(1)
            .inequalities(DMatrix::identity(1, 1), DVector::from_element(1, -1.0))
            .expect("nlp")
            .nonlinear_inequalities(1, Box::new(|_, g, _| g[0] = -5.0));
        let z = DVector::zeros(1);
        assert_eq!(nlp.violation(&z, Rows::All).expect("all").max, 5.0);
        assert_eq!(nlp.violation(&z, Rows::Equalities).expect("eq").max, 0.0);
    }
}

/// `problem` without its nonlinear rows (g and h): the same objective, linear rows and
/// dimensions. With a quadratic objective this is the problem's convex relaxation: if it is
/// infeasible, so is the problem; a backend whose own infeasibility test is local can check a
/// conclusion there (the argmin backend does).
#[derive(Clone, Copy)]
pub struct WithoutNonlinearRows<'a>(pub &'a dyn NlpProblem);

impl NlpProblem for WithoutNonlinearRows<'_> {
    fn num_vars(&self) -> usize {
        self.0.num_vars()
    }
    fn p(&self) -> &DMatrix<f64> {
        self.0.p()
    }
    fn q(&self) -> &DVector<f64> {
        self.0.q()
    }
    fn a_eq(&self) -> &DMatrix<f64> {
        self.0.a_eq()
    }
    fn b_eq(&self) -> &DVector<f64> {
        self.0.b_eq()
    }
    fn a_ineq(&self) -> &DMatrix<f64> {
        self.0.a_ineq()
    }
    fn b_ineq(&self) -> &DVector<f64> {
        self.0.b_ineq()
    }
    fn num_eq(&self) -> usize {
        self.0.num_eq()
    }
    fn num_ineq(&self) -> usize {
        self.0.num_ineq()
    }
    fn is_sparse(&self) -> bool {
        self.0.is_sparse()
    }
    fn p_csc(&self) -> Cow<'_, CscMatrix> {
        self.0.p_csc()
    }
    fn a_eq_csc(&self) -> Cow<'_, CscMatrix> {
        self.0.a_eq_csc()
    }
    fn a_ineq_csc(&self) -> Cow<'_, CscMatrix> {
        self.0.a_ineq_csc()
    }
    fn linear_violation(&self, z: &DVector<f64>) -> Violation {
        self.0.linear_violation(z)
    }
    fn total_objective(&self, z: &DVector<f64>) -> Result<f64> {
        self.0.total_objective(z)
    }
    fn total_gradient(&self, z: &DVector<f64>) -> Result<DVector<f64>> {
        self.0.total_gradient(z)
    }
    fn total_gradient_into(&self, z: &DVector<f64>, out: &mut DVector<f64>) -> Result<()> {
        self.0.total_gradient_into(z, out)
    }
    fn num_nonlinear(&self) -> usize {
        0
    }
    fn nonlinear(
        &self,
        _z: &DVector<f64>,
        _g: &mut DVector<f64>,
        _jac: &mut DMatrix<f64>,
    ) -> Result<()> {
        Ok(())
    }
    fn has_nonlinear_objective(&self) -> bool {
        self.0.has_nonlinear_objective()
    }
    fn nonlinear_objective(&self, z: &DVector<f64>, grad: &mut DVector<f64>) -> Result<f64> {
        self.0.nonlinear_objective(z, grad)
    }
}
