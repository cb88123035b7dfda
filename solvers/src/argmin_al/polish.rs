//! Active-set Newton polish of an augmented-Lagrangian iterate.
//!
//! The rows with a positive multiplier estimate or a slack within `act_tol` are taken as
//! equalities e(y) = 0 (E = ∂e/∂y) and the KKT system of
//! min F(y) s.t. e(y) = 0 is solved by Newton's method:
//!
//! [H  Eᵀ; E  0] [Δy; −ŵ] = [−∇F; −e],   H = P_r + ∇²(f − Σ ŵ_i e_i)   (nonlinear part by
//! central differences of the gradients, exact P_r),
//!
//! with ŵ = (λ_lin, λ_g, −ν). The system is solved by SVD in the least-squares sense, so
//! dependent active rows are tolerated. The caller accepts the result only if it is a KKT point
//! of the whole problem to tighter tolerances than the AL iterate (every row feasible,
//! inequality multipliers ≥ 0, small stationarity) and close to the AL iterate.

use nalgebra::{DMatrix, DVector};
use truss_opt::Result;

use super::merit::AlMultipliers;
use super::reduced::{Evaluator, Point};

/// Newton iterations at most.
const MAX_NEWTON: usize = 8;
/// Active-set corrections at most (each one Newton solve).
const MAX_SET_CHANGES: usize = 6;
/// Relative singular-value cut of the KKT matrix.
const KKT_RANK_TOL: f64 = 1e-13;

/// A polished point and its multipliers.
#[derive(Debug, Clone)]
pub(super) struct Polished {
    /// y.
    pub y: DVector<f64>,
    /// Multipliers (inactive rows zero, inequality multipliers ≥ 0 after clamping).
    pub lam: AlMultipliers,
    /// Worst violation over every row at `y`, in the problem's units.
    pub violation: f64,
    /// ‖∇_y Lagrangian‖₂ at `y`.
    pub stationarity: f64,
    /// Most negative inequality multiplier before clamping (0 if none).
    pub worst_sign: f64,
    /// Newton iterations taken.
    pub iterations: usize,
}

/// Which rows are active.
struct ActiveSet {
    lin: Vec<usize>,
    g: Vec<usize>,
    m_h: usize,
}

impl ActiveSet {
    fn len(&self) -> usize {
        self.lin.len() + self.g.len() + self.m_h
    }
    /// e(y) and E at `pt`.
    fn rows(&self, pt: &Point, a_r: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
        let k = pt.grad_f.len();
        let mut e = DVector::zeros(self.len());
        let mut jac = DMatrix::zeros(self.len(), k);
        let mut r = 0;
        for &i in &self.lin {
            e[r] = pt.c[i];
            jac.row_mut(r).copy_from(&(-a_r.row(i)));
            r += 1;
        }
        for &i in &self.g {
            e[r] = pt.g[i];
            jac.row_mut(r).copy_from(&pt.jg.row(i));
            r += 1;
        }
        for j in 0..self.m_h {
            e[r] = pt.h[j];
            jac.row_mut(r).copy_from(&pt.jh.row(j));
            r += 1;
        }
        (e, jac)
    }
    /// ŵ from multipliers.
    fn weights(&self, lam: &AlMultipliers) -> DVector<f64> {
        let mut w = DVector::zeros(self.len());
        let mut r = 0;
        for &i in &self.lin {
            w[r] = lam.lin[i];
            r += 1;
        }
        for &i in &self.g {
            w[r] = lam.g[i];
            r += 1;
        }
        for j in 0..self.m_h {
            w[r] = -lam.h[j];
            r += 1;
        }
        w
    }
    /// Multipliers from ŵ (inactive rows zero).
    fn multipliers(&self, w: &DVector<f64>, like: &AlMultipliers) -> AlMultipliers {
        let mut lam = AlMultipliers {
            lin: DVector::zeros(like.lin.len()),
            g: DVector::zeros(like.g.len()),
            h: DVector::zeros(like.h.len()),
        };
        let mut r = 0;
        for &i in &self.lin {
            lam.lin[i] = w[r];
            r += 1;
        }
        for &i in &self.g {
            lam.g[i] = w[r];
            r += 1;
        }
        for j in 0..self.m_h {
            lam.h[j] = -w[r];
            r += 1;
        }
        lam
    }
}

/// Gradient of the nonlinear part of the Lagrangian, ∇f − Σ_{active g} ŵ_i ∇g_i − Σ_h ŵ_j ∇h_j
/// (reduced), at `pt`.
fn nonlinear_gradient(
    eval: &Evaluator<'_>,
    set: &ActiveSet,
    w: &DVector<f64>,
    y: &DVector<f64>,
    pt: &Point,
) -> DVector<f64> {
    let d = eval.data;
    let mut grad = &pt.grad_f - (&d.p_r * y + &d.q_r);
    let off = set.lin.len();
    for (r, &i) in set.g.iter().enumerate() {
        grad -= pt.jg.row(i).transpose() * w[off + r];
    }
    let off = off + set.g.len();
    for j in 0..set.m_h {
        grad -= pt.jh.row(j).transpose() * w[off + j];
    }
    grad
}

/// H = P_r + ∇²(nonlinear part) by central differences; None on a non-finite evaluation.
fn hessian(
    eval: &Evaluator<'_>,
    set: &ActiveSet,
    w: &DVector<f64>,
    y: &DVector<f64>,
    scratch: &mut Point,
) -> Result<Option<DMatrix<f64>>> {
    let d = eval.data;
    let k = d.k;
    let mut h = d.p_r.clone();
    if !(d.has_f || !set.g.is_empty() || set.m_h > 0) {
        return Ok(Some(h));
    }
    let step_base = f64::EPSILON.cbrt();
    let mut fd = DMatrix::zeros(k, k);
    for j in 0..k {
        let step = step_base * y[j].abs().max(1.0);
        let mut yp = y.clone();
        yp[j] += step;
        if !eval.evaluate(&yp, scratch)? {
            return Ok(None);
        }
        let gp = nonlinear_gradient(eval, set, w, &yp, scratch);
        let mut ym = y.clone();
        ym[j] -= step;
        if !eval.evaluate(&ym, scratch)? {
            return Ok(None);
        }
        let gm = nonlinear_gradient(eval, set, w, &ym, scratch);
        fd.column_mut(j).copy_from(&((gp - gm) / (2.0 * step)));
    }
    h += (&fd + fd.transpose()) * 0.5;
    Ok(Some(h))
}

/// Least-squares solution of K s = r by SVD (singular values below `KKT_RANK_TOL · max|K|`
/// dropped, so dependent active rows are tolerated), with two steps of iterative refinement:
/// nalgebra's SVD alone leaves residuals of ~1e-9 relative on these small indefinite systems,
/// which would cap the polish's accuracy.
fn solve_kkt(kkt: &DMatrix<f64>, rhs: &DVector<f64>) -> Option<DVector<f64>> {
    let tol = KKT_RANK_TOL * kkt.amax().max(f64::MIN_POSITIVE);
    let svd = nalgebra::SVD::try_new_unordered(kkt.clone(), true, true, f64::EPSILON, 10_000)?;
    let mut sol = svd.solve(rhs, tol).ok()?;
    for _ in 0..2 {
        let residual = rhs - kkt * &sol;
        sol += svd.solve(&residual, tol).ok()?;
    }
    Some(sol)
}

/// Newton's method on the KKT system of `set` from (y, w), in place. Ok(false) when it breaks
/// down (non-finite evaluation or step). Returns the iterations through `iterations`.
fn newton(
    eval: &Evaluator<'_>,
    set: &ActiveSet,
    y: &mut DVector<f64>,
    w: &mut DVector<f64>,
    pt: &mut Point,
    iterations: &mut usize,
) -> Result<bool> {
    let d = eval.data;
    let (k, a) = (d.k, set.len());
    let mut scratch = Point::new(d);
    for _ in 0..MAX_NEWTON {
        let (e, jac) = set.rows(pt, &d.a_r);
        let Some(h) = hessian(eval, set, w, y, &mut scratch)? else {
            return Ok(false);
        };
        let mut kkt = DMatrix::zeros(k + a, k + a);
        kkt.view_mut((0, 0), (k, k)).copy_from(&h);
        kkt.view_mut((0, k), (k, a)).copy_from(&jac.transpose());
        kkt.view_mut((k, 0), (a, k)).copy_from(&jac);
        let mut rhs = DVector::zeros(k + a);
        rhs.rows_mut(0, k).copy_from(&(-&pt.grad_f));
        rhs.rows_mut(k, a).copy_from(&(-&e));
        let Some(sol) = solve_kkt(&kkt, &rhs).filter(|s| s.iter().all(|v| v.is_finite())) else {
            return Ok(false);
        };
        let dy = sol.rows(0, k).into_owned();
        *y += &dy;
        *w = -sol.rows(k, a).into_owned();
        *iterations += 1;
        if !eval.evaluate(y, pt)? {
            return Ok(false);
        }
        // Converged: with (near-)exact second derivatives the next step would be at the
        // rounding level of y.
        if dy.amax() <= 1e-10 * y.amax().max(1e-3) {
            break;
        }
    }
    Ok(true)
}

/// Newton on the KKT system of the rows active at (y0, lam0), with primal-dual active-set
/// corrections: after each Newton solve the row with the most negative multiplier leaves the
/// set, or else the most violated inactive row (beyond `act_tol` / 1000) joins it, at most
/// `MAX_SET_CHANGES` times. None when Newton breaks down.
pub(super) fn polish(
    eval: &Evaluator<'_>,
    y0: &DVector<f64>,
    lam0: &AlMultipliers,
    act_tol: f64,
) -> Result<Option<Polished>> {
    let d = eval.data;
    let mut pt = Point::new(d);
    if !eval.evaluate(y0, &mut pt)? {
        return Ok(None);
    }
    let mut set = ActiveSet {
        lin: (0..d.m_lin())
            .filter(|&i| lam0.lin[i] > 0.0 || pt.c[i] <= act_tol)
            .collect(),
        g: (0..d.m_g)
            .filter(|&i| lam0.g[i] > 0.0 || pt.g[i] <= act_tol)
            .collect(),
        m_h: d.m_h,
    };
    let mut y = y0.clone();
    let mut lam = lam0.clone();
    let mut iterations = 0;
    let mut seen: Vec<(Vec<usize>, Vec<usize>)> = Vec::new();
    for change in 0..=MAX_SET_CHANGES {
        seen.push((set.lin.clone(), set.g.clone()));
        let mut w = set.weights(&lam);
        if !newton(eval, &set, &mut y, &mut w, &mut pt, &mut iterations)? {
            return Ok(None);
        }
        lam = set.multipliers(&w, lam0);
        if change == MAX_SET_CHANGES {
            break;
        }
        let sign_tol = 1e-8 * lam.lin.amax().max(lam.g.amax()).max(1.0);
        let most_negative = |rows: &[usize], values: &DVector<f64>| {
            rows.iter()
                .enumerate()
                .map(|(pos, &i)| (pos, values[i]))
                .min_by(|a, b| a.1.total_cmp(&b.1))
        };
        let neg_lin = most_negative(&set.lin, &lam.lin);
        let neg_g = most_negative(&set.g, &lam.g);
        match (neg_lin, neg_g) {
            (Some((p, v)), other) if v < -sign_tol && !matches!(other, Some(o) if o.1 < v) => {
                set.lin.remove(p);
            }
            (_, Some((p, v))) if v < -sign_tol => {
                set.g.remove(p);
            }
            _ => {
                let add_tol = -1e-3 * act_tol;
                let worst_lin = (0..d.m_lin())
                    .filter(|i| !set.lin.contains(i))
                    .map(|i| (i, pt.c[i]))
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                let worst_g = (0..d.m_g)
                    .filter(|i| !set.g.contains(i))
                    .map(|i| (i, pt.g[i]))
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                match (worst_lin, worst_g) {
                    (Some((i, c)), other)
                        if c < add_tol && !matches!(other, Some(o) if o.1 < c) =>
                    {
                        set.lin.push(i);
                        set.lin.sort_unstable();
                    }
                    (_, Some((i, g))) if g < add_tol => {
                        set.g.push(i);
                        set.g.sort_unstable();
                    }
                    _ => break,
                }
            }
        }
        // A set met before: the corrections cycle (degenerate vertex); leave it to the AL.
        if seen.iter().any(|(l, g)| *l == set.lin && *g == set.g) {
            break;
        }
    }
    // Over the multipliers of the last Newton solve (the set may have changed since).
    let worst_sign = lam
        .lin
        .iter()
        .chain(lam.g.iter())
        .fold(0.0_f64, |m, &v| m.min(v));
    lam.lin.iter_mut().for_each(|v| *v = v.max(0.0));
    lam.g.iter_mut().for_each(|v| *v = v.max(0.0));
    let stationarity = lam.lagrangian_gradient(&pt, d).norm();
    Ok(Some(Polished {
        violation: pt.violation(d),
        y,
        lam,
        stationarity,
        worst_sign,
        iterations,
    }))
}
