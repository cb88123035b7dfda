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

use nalgebra::{DMatrix, DVector};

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
    fn not_finite(problem: &dyn NlpProblem) -> Self {
        Self {
            residual: f64::INFINITY,
            active: 0,
            multipliers: Multipliers {
                eq: DVector::zeros(problem.a_eq().nrows()),
                ineq: DVector::zeros(problem.a_ineq().nrows()),
                nonlinear: DVector::zeros(problem.num_nonlinear()),
            },
            nonlinear_eq: DVector::zeros(problem.num_nonlinear_eq()),
        }
    }
}

/// Measure first-order stationarity at `z` (module docs). A linear row is active when its
/// slack b_i − a_iᵀz is at most `active_tol · (1 + |b_i|)`, a nonlinear row when
/// g_j(z) ≤ `active_tol`. `Err` only when a callback fails.
pub fn stationarity(
    problem: &dyn NlpProblem,
    z: &DVector<f64>,
    active_tol: f64,
) -> Result<Stationarity> {
    let n = problem.num_vars();
    if z.len() != n || z.iter().any(|v| !v.is_finite()) {
        return Ok(Stationarity::not_finite(problem));
    }
    let grad = problem.total_gradient(z)?;
    if grad.iter().any(|v| !v.is_finite()) {
        return Ok(Stationarity::not_finite(problem));
    }
    let (m_eq, m_in, m_g, m_h) = (
        problem.a_eq().nrows(),
        problem.a_ineq().nrows(),
        problem.num_nonlinear(),
        problem.num_nonlinear_eq(),
    );
    let mut g = DVector::zeros(m_g);
    let mut jg = DMatrix::zeros(m_g, n);
    if m_g > 0 {
        problem.nonlinear(z, &mut g, &mut jg)?;
    }
    let mut h = DVector::zeros(m_h);
    let mut jh = DMatrix::zeros(m_h, n);
    if m_h > 0 {
        problem.nonlinear_eq(z, &mut h, &mut jh)?;
    }
    if g.iter()
        .chain(jg.iter())
        .chain(jh.iter())
        .any(|v| !v.is_finite())
    {
        return Ok(Stationarity::not_finite(problem));
    }
    // Equality normals as columns: Eᵀ = [A_eqᵀ | J_hᵀ].
    let mut e = DMatrix::zeros(n, m_eq + m_h);
    if m_eq > 0 {
        e.columns_mut(0, m_eq)
            .copy_from(&problem.a_eq().transpose());
    }
    if m_h > 0 {
        e.columns_mut(m_eq, m_h).copy_from(&jh.transpose());
    }
    // Active inequality normals as columns, with their origin.
    let a_in = problem.a_ineq();
    let b_in = problem.b_ineq();
    let mut origin: Vec<(bool, usize)> = Vec::new();
    if m_in > 0 {
        let slack = b_in - a_in * z;
        for i in 0..m_in {
            if b_in[i].is_finite() && slack[i] <= active_tol * (1.0 + b_in[i].abs()) {
                origin.push((false, i));
            }
        }
    }
    for j in 0..m_g {
        if g[j] <= active_tol {
            origin.push((true, j));
        }
    }
    let mut gm = DMatrix::zeros(n, origin.len());
    for (c, &(nonlinear, i)) in origin.iter().enumerate() {
        if nonlinear {
            gm.set_column(c, &(-jg.row(i).transpose()));
        } else {
            gm.set_column(c, &a_in.row(i).transpose());
        }
    }
    // Project out the equality span: Q = I − U Uᵀ with U an orthonormal basis of range(E).
    let basis = range_basis(&e);
    let project = |v: &DMatrix<f64>| -> DMatrix<f64> {
        match &basis {
            Some(u) => v - u * (u.transpose() * v),
            None => v.clone(),
        }
    };
    let grad_m = DMatrix::from_column_slice(n, 1, grad.as_slice());
    let pg = project(&grad_m).column(0).into_owned();
    let pgm = project(&gm);
    let mu = nnls(&pgm, &(-&pg));
    // Equality multipliers: least squares E y = −(∇F + G μ).
    let rhs = -(&grad + &gm * &mu);
    let y = if e.ncols() > 0 {
        e.clone()
            .svd(true, true)
            .solve(&rhs, 1e-12 * e.amax().max(1.0))
            .unwrap_or_else(|_| DVector::zeros(e.ncols()))
    } else {
        DVector::zeros(0)
    };
    let r = &grad + &e * &y + &gm * &mu;
    let residual = r.amax() / (1.0 + grad.amax());
    let mut ineq = DVector::zeros(m_in);
    let mut nonlinear = DVector::zeros(m_g);
    for (c, &(nl, i)) in origin.iter().enumerate() {
        if nl {
            nonlinear[i] = mu[c];
        } else {
            ineq[i] = mu[c];
        }
    }
    Ok(Stationarity {
        residual: if residual.is_nan() {
            f64::INFINITY
        } else {
            residual
        },
        active: origin.len(),
        multipliers: Multipliers {
            eq: y.rows(0, m_eq).into_owned(),
            ineq,
            nonlinear,
        },
        nonlinear_eq: y.rows(m_eq, m_h).into_owned(),
    })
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
}
