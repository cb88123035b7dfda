//! The OSQP side of the backend: the QP staged densely, its CSC pattern, the workspace kept
//! between calls and updated in place, the two-stage solve and the independent check of its
//! result.

use std::borrow::Cow;
use std::panic::{catch_unwind, AssertUnwindSafe};

use nalgebra::{DMatrix, DVector};
use truss_opt::{NlpProblem, OptError, Result};

use super::OsqpLinearisedOptions;
use crate::registry::OSQP_LINEARISED;

/// OSQP's infinity (`OSQP_INFTY` in constants.h): bounds beyond it are absent.
pub(super) const OSQP_INFTY: f64 = 1e30;

/// The dimensions that fix the OSQP workspace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(super) struct Shape {
    pub n: usize,
    pub m_eq: usize,
    pub m_in: usize,
    pub m_g: usize,
    pub m_h: usize,
}

impl Shape {
    pub fn of(problem: &dyn NlpProblem) -> Self {
        Self {
            n: problem.num_vars(),
            m_eq: problem.a_eq().nrows(),
            m_in: problem.a_ineq().nrows(),
            m_g: problem.num_nonlinear(),
            m_h: problem.num_nonlinear_eq(),
        }
    }
    pub fn rows(&self) -> usize {
        self.m_eq + self.m_in + self.m_g + self.m_h
    }
    pub fn linear_rows(&self) -> usize {
        self.m_eq + self.m_in
    }
    pub fn nonlinear_rows(&self) -> usize {
        self.m_g + self.m_h
    }
}

/// The QP min ½xᵀHx + cᵀx s.t. l ≤ A x ≤ u, staged densely before it goes to OSQP, with its
/// solution (x, y). Rows of A: [A_eq; A_in; J_g; J_h].
#[derive(Debug, Clone, Default)]
pub(super) struct QpData {
    pub shape: Shape,
    /// Model Hessian H (n × n, symmetric PSD).
    pub h: DMatrix<f64>,
    /// Linear cost c (n).
    pub c: DVector<f64>,
    /// Constraint matrix A (rows × n).
    pub a: DMatrix<f64>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Primal solution.
    pub x: Vec<f64>,
    /// Dual solution (OSQP's sign: Hx + c + Aᵀy = 0).
    pub y: Vec<f64>,
}

impl QpData {
    pub fn resize(&mut self, s: Shape) {
        if self.shape != s || self.a.nrows() != s.rows() || self.a.ncols() != s.n {
            *self = Self {
                shape: s,
                h: DMatrix::zeros(s.n, s.n),
                c: DVector::zeros(s.n),
                a: DMatrix::zeros(s.rows(), s.n),
                lower: vec![0.0; s.rows()],
                upper: vec![0.0; s.rows()],
                x: vec![0.0; s.n],
                y: vec![0.0; s.rows()],
            };
        }
    }

    /// Copy the linear rows and their bounds (once per call).
    pub fn load_linear(&mut self, problem: &dyn NlpProblem) {
        let s = self.shape;
        self.a.rows_mut(0, s.m_eq).copy_from(problem.a_eq());
        self.a.rows_mut(s.m_eq, s.m_in).copy_from(problem.a_ineq());
        for (i, &b) in problem.b_eq().iter().enumerate() {
            self.lower[i] = b;
            self.upper[i] = b;
        }
        for (i, &b) in problem.b_ineq().iter().enumerate() {
            self.lower[s.m_eq + i] = -OSQP_INFTY;
            self.upper[s.m_eq + i] = b;
        }
    }

    /// Write the nonlinear rows linearised at z: J_g z ≥ J_g z − g, J_h z = J_h z − h.
    pub fn linearise(
        &mut self,
        z: &DVector<f64>,
        g: &DVector<f64>,
        jg: &DMatrix<f64>,
        h: &DVector<f64>,
        jh: &DMatrix<f64>,
    ) {
        let s = self.shape;
        let r0 = s.linear_rows();
        let lg = jg * z - g;
        self.a.rows_mut(r0, s.m_g).copy_from(jg);
        for i in 0..s.m_g {
            self.lower[r0 + i] = lg[i];
            self.upper[r0 + i] = OSQP_INFTY;
        }
        let lh = jh * z - h;
        self.a.rows_mut(r0 + s.m_g, s.m_h).copy_from(jh);
        for i in 0..s.m_h {
            self.lower[r0 + s.m_g + i] = lh[i];
            self.upper[r0 + s.m_g + i] = lh[i];
        }
    }

    /// Drop the nonlinear rows (keep their pattern): bounds (−∞, ∞).
    pub fn relax_nonlinear(&mut self) {
        let r0 = self.shape.linear_rows();
        for i in r0..self.shape.rows() {
            self.lower[i] = -OSQP_INFTY;
            self.upper[i] = OSQP_INFTY;
        }
    }

    /// Nonzero masks (column-major): H's upper triangle, dense when `dense_h`; the linear
    /// rows of A, the nonlinear rows dense. Dense parts never change pattern.
    fn masks(&self, dense_h: bool) -> (Vec<bool>, Vec<bool>) {
        let s = self.shape;
        let mut hm = vec![false; s.n * s.n];
        for j in 0..s.n {
            for i in 0..=j {
                hm[j * s.n + i] = dense_h || self.h[(i, j)] != 0.0;
            }
        }
        let m = s.rows();
        let mut am = vec![false; m * s.n];
        for j in 0..s.n {
            for i in 0..m {
                am[j * m + i] = i >= s.linear_rows() || self.a[(i, j)] != 0.0;
            }
        }
        (hm, am)
    }

    /// The elastic form of this QP (g rows only, no h rows): variables (x, s) with one slack
    /// s_j ≥ 0 per g row, rows [A_eq; A_in; −s ≤ 0; J_g x + s ≥ l_g], cost c + `penalty`·Σs.
    /// Always feasible when the linear rows are; `s` > 0 where the linearisation cannot hold.
    pub fn elastic_into(&self, penalty: f64, out: &mut QpData) {
        let s = self.shape;
        let (n, mg, lin) = (s.n, s.m_g, s.linear_rows());
        let e = Shape {
            n: n + mg,
            m_eq: s.m_eq,
            m_in: s.m_in + mg,
            m_g: mg,
            m_h: 0,
        };
        out.resize(e);
        out.h.fill(0.0);
        out.h.view_mut((0, 0), (n, n)).copy_from(&self.h);
        out.c.rows_mut(0, n).copy_from(&self.c);
        out.c.rows_mut(n, mg).fill(penalty);
        out.a.fill(0.0);
        out.a
            .view_mut((0, 0), (lin, n))
            .copy_from(&self.a.rows(0, lin));
        out.lower[..lin].copy_from_slice(&self.lower[..lin]);
        out.upper[..lin].copy_from_slice(&self.upper[..lin]);
        for j in 0..mg {
            let (rs, rg) = (lin + j, lin + mg + j);
            out.a[(rs, n + j)] = -1.0;
            out.lower[rs] = -OSQP_INFTY;
            out.upper[rs] = 0.0;
            out.a
                .view_mut((rg, 0), (1, n))
                .copy_from(&self.a.rows(lin + j, 1));
            out.a[(rg, n + j)] = 1.0;
            out.lower[rg] = self.lower[lin + j];
            out.upper[rg] = OSQP_INFTY;
        }
    }

    /// Copy the solution of [`QpData::elastic_into`]'s QP back: x without the slacks, y of the
    /// linear and g rows.
    pub fn take_elastic_solution(&mut self, elastic: &QpData) {
        let s = self.shape;
        let (n, mg, lin) = (s.n, s.m_g, s.linear_rows());
        self.x.copy_from_slice(&elastic.x[..n]);
        self.y[..lin].copy_from_slice(&elastic.y[..lin]);
        self.y[lin..lin + mg].copy_from_slice(&elastic.y[lin + mg..lin + 2 * mg]);
    }

    /// Independent accuracy check of (x, y): the worst of the bound violation of A x, the
    /// stationarity ‖Hx + c + Aᵀy‖∞ / max(1, ‖c‖∞) and the complementarity |y_i|·(distance of
    /// a_i x to the bound the sign of y_i selects; 1 if that bound is infinite) / max(1, ‖y‖∞).
    pub fn error(&self) -> f64 {
        let x = DVector::from_column_slice(&self.x);
        let y = DVector::from_column_slice(&self.y);
        let ax = &self.a * &x;
        let (mut primal, mut complementarity) = (0.0_f64, 0.0_f64);
        for i in 0..ax.len() {
            let (l, u) = (self.lower[i], self.upper[i]);
            primal = primal.max(l - ax[i]).max(ax[i] - u);
            if y[i] != 0.0 {
                // A multiplier may only press against a finite bound.
                let bound = if y[i] > 0.0 { u } else { l };
                let term = if bound.abs() >= OSQP_INFTY {
                    y[i].abs()
                } else {
                    y[i].abs() * (bound - ax[i]).abs()
                };
                complementarity = complementarity.max(term);
            }
        }
        let stationarity = (&self.h * &x + &self.c + self.a.tr_mul(&y)).amax();
        primal
            .max(stationarity / self.c.amax().max(1.0))
            .max(complementarity / y.amax().max(1.0))
    }
}

/// A CSC sparsity pattern with its dense mask (column-major), for subset tests.
#[derive(Debug, Clone, PartialEq)]
struct Pattern {
    nrows: usize,
    ncols: usize,
    mask: Vec<bool>,
    indptr: Vec<usize>,
    indices: Vec<usize>,
}

impl Pattern {
    fn from_mask(nrows: usize, ncols: usize, mask: Vec<bool>) -> Self {
        let mut indptr = Vec::with_capacity(ncols + 1);
        let mut indices = Vec::new();
        indptr.push(0);
        for j in 0..ncols {
            indices.extend((0..nrows).filter(|&i| mask[j * nrows + i]));
            indptr.push(indices.len());
        }
        Self {
            nrows,
            ncols,
            mask,
            indptr,
            indices,
        }
    }
    fn covers(&self, mask: &[bool]) -> bool {
        self.mask.len() == mask.len()
            && self
                .mask
                .iter()
                .zip(mask)
                .all(|(&have, &need)| have || !need)
    }
    fn union(&self, mask: &[bool]) -> Vec<bool> {
        self.mask.iter().zip(mask).map(|(&a, &b)| a || b).collect()
    }
    /// The values of the dense `m` at the pattern's entries, into `out`.
    fn gather(&self, m: &DMatrix<f64>, out: &mut Vec<f64>) {
        out.clear();
        for j in 0..self.ncols {
            let rows = &self.indices[self.indptr[j]..self.indptr[j + 1]];
            out.extend(rows.iter().map(|&i| m[(i, j)]));
        }
    }
    fn csc<'a>(&'a self, data: &'a [f64]) -> osqp::CscMatrix<'a> {
        osqp::CscMatrix {
            nrows: self.nrows,
            ncols: self.ncols,
            indptr: Cow::Borrowed(&self.indptr),
            indices: Cow::Borrowed(&self.indices),
            data: Cow::Borrowed(data),
        }
    }
}

/// What one QP gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum QpOutcome {
    /// Solved; x and y are in the [`QpData`]. `accurate` when OSQP said Solved and the
    /// independent check passed.
    Solved { accurate: bool },
    /// The constraints are inconsistent (OSQP PrimalInfeasible, exact or inaccurate).
    Infeasible,
    /// ADMM hit its cap (MaxIterationsReached, TimeLimitReached); x is in the [`QpData`].
    Unconverged,
    /// DualInfeasible (unbounded), NonConvex, NaN or a failure inside the wrapper.
    Failure,
}

/// The OSQP workspace and the patterns it was built with.
struct Cache {
    shape: Shape,
    h_pattern: Pattern,
    a_pattern: Pattern,
    solver: osqp::Problem,
    /// Last dual, the next call's dual warm start.
    y: Vec<f64>,
}

/// The reusable OSQP workspace. The osqp wrapper panics when the C library returns an error
/// code; every call into it is guarded, a caught panic drops the workspace and reads as a
/// [`QpOutcome::Failure`].
#[derive(Default)]
pub(super) struct QpWorkspace {
    cache: Option<Cache>,
    h_values: Vec<f64>,
    a_values: Vec<f64>,
    /// Workspaces set up so far (every other QP was an in-place update).
    pub setups: usize,
    /// ADMM iterations since the counter was last reset.
    pub admm_iterations: usize,
}

impl std::fmt::Debug for QpWorkspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QpWorkspace")
            .field("shape", &self.cache.as_ref().map(|c| c.shape))
            .field("setups", &self.setups)
            .finish_non_exhaustive()
    }
}

fn guarded(f: impl FnOnce()) -> bool {
    catch_unwind(AssertUnwindSafe(f)).is_ok()
}

impl QpWorkspace {
    /// Load the whole QP: update the cached workspace in place when its shape matches and its
    /// pattern covers the data, set a new one up otherwise (pattern = union with the old one,
    /// so it only grows). H is stored dense when `dense_h`. Primal warm start `start`; dual
    /// warm start the previous call's y. `Ok(false)` on a wrapper failure.
    pub fn load(
        &mut self,
        data: &QpData,
        dense_h: bool,
        start: &DVector<f64>,
        options: &OsqpLinearisedOptions,
    ) -> Result<bool> {
        let s = data.shape;
        let (hm, am) = data.masks(dense_h);
        if let Some(c) = self
            .cache
            .as_mut()
            .filter(|c| c.shape == s && c.h_pattern.covers(&hm) && c.a_pattern.covers(&am))
        {
            c.h_pattern.gather(&data.h, &mut self.h_values);
            c.a_pattern.gather(&data.a, &mut self.a_values);
            let (hp, ap, solver, y) = (&c.h_pattern, &c.a_pattern, &mut c.solver, &c.y);
            let (hv, av) = (&self.h_values, &self.a_values);
            let ok = guarded(|| {
                solver.update_P_A(hp.csc(hv), ap.csc(av));
                solver.update_lin_cost(data.c.as_slice());
                solver.update_bounds(&data.lower, &data.upper);
                solver.warm_start(start.as_slice(), y);
            });
            if !ok {
                self.cache = None;
            }
            return Ok(ok);
        }
        let (hm, am) = match self.cache.take() {
            Some(c) if c.shape == s => (c.h_pattern.union(&hm), c.a_pattern.union(&am)),
            _ => (hm, am),
        };
        let h_pattern = Pattern::from_mask(s.n, s.n, hm);
        let a_pattern = Pattern::from_mask(s.rows(), s.n, am);
        h_pattern.gather(&data.h, &mut self.h_values);
        a_pattern.gather(&data.a, &mut self.a_values);
        let settings = osqp_settings(options);
        let (hv, av) = (&self.h_values, &self.a_values);
        let mut built = None;
        let ok = guarded(|| {
            built = Some(
                osqp::Problem::new(
                    h_pattern.csc(hv),
                    data.c.as_slice(),
                    a_pattern.csc(av),
                    &data.lower,
                    &data.upper,
                    &settings,
                )
                .map(|mut solver| {
                    solver.warm_start_x(start.as_slice());
                    solver
                }),
            );
        });
        match built {
            Some(Ok(solver)) if ok => {
                self.setups += 1;
                self.cache = Some(Cache {
                    shape: s,
                    h_pattern,
                    a_pattern,
                    solver,
                    y: vec![0.0; s.rows()],
                });
                Ok(true)
            }
            Some(Err(osqp::SetupError::NonConvex)) => Err(OptError::Unsupported {
                backend: OSQP_LINEARISED.into(),
                reason: "P is not positive semidefinite".into(),
            }),
            Some(Err(e)) => Err(OptError::Backend {
                backend: OSQP_LINEARISED.into(),
                message: e.to_string(),
            }),
            _ => Ok(false),
        }
    }

    /// In-place update after [`QpWorkspace::load`] of everything that changes between the
    /// iterations: H, c, the nonlinear rows and their bounds. False on a wrapper failure.
    pub fn update(&mut self, data: &QpData) -> bool {
        let Some(c) = self.cache.as_mut() else {
            return false;
        };
        c.h_pattern.gather(&data.h, &mut self.h_values);
        c.a_pattern.gather(&data.a, &mut self.a_values);
        let (hp, ap, solver) = (&c.h_pattern, &c.a_pattern, &mut c.solver);
        let (hv, av) = (&self.h_values, &self.a_values);
        let ok = guarded(|| {
            solver.update_P_A(hp.csc(hv), ap.csc(av));
            solver.update_bounds(&data.lower, &data.upper);
            solver.update_lin_cost(data.c.as_slice());
        });
        if !ok {
            self.cache = None;
        }
        ok
    }

    /// Solve: first at `options.eps` with polishing, which is exact when ADMM has identified
    /// the active set; if the result is inaccurate or fails [`QpData::error`] ≤ `qp_tol`, once
    /// more from there at `eps_refine` (not after an ADMM cap: a tighter tolerance would not
    /// help). x and y land in `data`.
    pub fn solve(&mut self, data: &mut QpData, options: &OsqpLinearisedOptions) -> QpOutcome {
        match self.run(data) {
            QpOutcome::Solved { .. } if data.error() <= options.qp_tol => {
                return QpOutcome::Solved { accurate: true }
            }
            o @ (QpOutcome::Infeasible | QpOutcome::Failure | QpOutcome::Unconverged) => return o,
            _ => {}
        }
        if !self.set_eps(options.eps_refine) {
            return QpOutcome::Failure;
        }
        let outcome = match self.run(data) {
            QpOutcome::Solved { accurate } => QpOutcome::Solved {
                accurate: accurate && data.error() <= options.qp_tol,
            },
            o => o,
        };
        if !self.set_eps(options.eps) {
            return QpOutcome::Failure;
        }
        outcome
    }

    fn set_eps(&mut self, eps: f64) -> bool {
        let Some(c) = self.cache.as_mut() else {
            return false;
        };
        let solver = &mut c.solver;
        let ok = guarded(|| {
            solver.update_eps_abs(eps);
            solver.update_eps_rel(eps);
        });
        if !ok {
            self.cache = None;
        }
        ok
    }

    /// One OSQP run at the tolerances in force.
    fn run(&mut self, data: &mut QpData) -> QpOutcome {
        let Some(c) = self.cache.as_mut() else {
            return QpOutcome::Failure;
        };
        let (x, y) = (&mut data.x, &mut data.y);
        let solver = &mut c.solver;
        let mut result = (QpOutcome::Failure, 0);
        let ok = guarded(|| {
            let status = solver.solve();
            let iterations = status.iter() as usize;
            let mut copy = |sol: &osqp::Solution| {
                x.copy_from_slice(sol.x());
                y.copy_from_slice(sol.y());
            };
            let outcome = match &status {
                osqp::Status::Solved(sol) => {
                    copy(sol);
                    QpOutcome::Solved { accurate: true }
                }
                osqp::Status::SolvedInaccurate(sol) => {
                    copy(sol);
                    QpOutcome::Solved { accurate: false }
                }
                osqp::Status::MaxIterationsReached(sol) | osqp::Status::TimeLimitReached(sol) => {
                    copy(sol);
                    QpOutcome::Unconverged
                }
                osqp::Status::PrimalInfeasible(_) | osqp::Status::PrimalInfeasibleInaccurate(_) => {
                    QpOutcome::Infeasible
                }
                _ => QpOutcome::Failure,
            };
            result = (outcome, iterations);
        });
        let (mut outcome, iterations) = result;
        self.admm_iterations += iterations;
        let finite = x.iter().chain(y.iter()).all(|v| v.is_finite());
        if !ok || (!finite && matches!(outcome, QpOutcome::Solved { .. } | QpOutcome::Unconverged))
        {
            outcome = QpOutcome::Failure;
        }
        match (outcome, self.cache.as_mut()) {
            (QpOutcome::Failure, _) => self.cache = None,
            (_, Some(c)) => c.y.copy_from_slice(y),
            (_, None) => {}
        }
        outcome
    }
}

fn osqp_settings(o: &OsqpLinearisedOptions) -> osqp::Settings {
    osqp::Settings::default()
        .verbose(false)
        .eps_abs(o.eps)
        .eps_rel(o.eps)
        .eps_prim_inf(o.eps_inf)
        .eps_dual_inf(o.eps_inf)
        .max_iter(o.admm_max_iter)
        .polish(true)
        .polish_refine_iter(10)
        .warm_start(true)
        // A fixed interval: the default (a fraction of the measured setup time) makes the
        // iterates depend on the machine's timing.
        .adaptive_rho_interval(Some(25))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min ½‖x‖² − x₁ s.t. x₁ + x₂ = 1, x₁ ≤ 0.4: solution (0.4, 0.6); stationarity
    /// x + c + Aᵀy = 0 gives y_eq = −0.6 (second component) and y_in = 1.2 (first).
    fn small_qp() -> QpData {
        let shape = Shape {
            n: 2,
            m_eq: 1,
            m_in: 1,
            m_g: 0,
            m_h: 0,
        };
        let mut d = QpData::default();
        d.resize(shape);
        d.h = DMatrix::identity(2, 2);
        d.c = DVector::from_vec(vec![-1.0, 0.0]);
        d.a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 0.0]);
        d.lower = vec![1.0, -OSQP_INFTY];
        d.upper = vec![1.0, 0.4];
        d
    }

    #[test]
    fn the_polished_solution_passes_the_independent_check_and_a_wrong_one_fails() {
        let options = OsqpLinearisedOptions::default();
        let mut data = small_qp();
        let mut ws = QpWorkspace::default();
        assert!(ws
            .load(&data, false, &DVector::zeros(2), &options)
            .expect("load"));
        assert_eq!(
            ws.solve(&mut data, &options),
            QpOutcome::Solved { accurate: true }
        );
        // Exact answer by hand; the check's own tolerance is 1e-9.
        assert!((data.x[0] - 0.4).abs() < 1e-9 && (data.x[1] - 0.6).abs() < 1e-9);
        assert!((data.y[0] + 0.6).abs() < 1e-9 && (data.y[1] - 1.2).abs() < 1e-9);
        assert!(data.error() < 1e-9);
        let exact = data.clone();
        data.x[0] += 1e-6;
        assert!(data.error() > 1e-7, "a primal error of 1e-6 is seen");
        let mut wrong_sign = exact.clone();
        wrong_sign.y[1] = -1.2;
        assert!(
            wrong_sign.error() > 0.1,
            "a multiplier of the wrong sign is seen"
        );
    }

    #[test]
    fn the_workspace_is_updated_in_place_until_the_pattern_grows() {
        let options = OsqpLinearisedOptions::default();
        let mut data = small_qp();
        let mut ws = QpWorkspace::default();
        let start = DVector::zeros(2);
        assert!(ws.load(&data, false, &start, &options).expect("load"));
        // New values on the same pattern: in place.
        data.c[0] = -2.0;
        assert!(ws.load(&data, false, &start, &options).expect("load"));
        assert_eq!(ws.setups, 1);
        assert_eq!(
            ws.solve(&mut data, &options),
            QpOutcome::Solved { accurate: true }
        );
        // A new nonzero (H off-diagonal): set up again with the union pattern ...
        data.h[(0, 1)] = 0.5;
        data.h[(1, 0)] = 0.5;
        assert!(ws.load(&data, false, &start, &options).expect("load"));
        assert_eq!(ws.setups, 2);
        assert_eq!(
            ws.solve(&mut data, &options),
            QpOutcome::Solved { accurate: true }
        );
        assert!(data.error() < 1e-9);
        // ... which then also covers the old, sparser data.
        data.h[(0, 1)] = 0.0;
        data.h[(1, 0)] = 0.0;
        assert!(ws.load(&data, false, &start, &options).expect("load"));
        assert_eq!(ws.setups, 2);
        assert_eq!(
            ws.solve(&mut data, &options),
            QpOutcome::Solved { accurate: true }
        );
        assert!(data.error() < 1e-9);
    }

    #[test]
    fn the_elastic_qp_is_feasible_where_the_linearisation_is_not() {
        // One g row x₁ ≥ 2 against x₁ ≤ 0.4: inconsistent; elastic: slack 1.6.
        let shape = Shape {
            n: 2,
            m_eq: 1,
            m_in: 1,
            m_g: 1,
            m_h: 0,
        };
        let mut d = small_qp();
        let base = d.clone();
        d.resize(shape);
        d.h = base.h;
        d.c = base.c;
        d.a = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, 1.0, 0.0, 1.0, 0.0]);
        d.lower = vec![1.0, -OSQP_INFTY, 2.0];
        d.upper = vec![1.0, 0.4, OSQP_INFTY];
        let options = OsqpLinearisedOptions::default();
        let mut ws = QpWorkspace::default();
        assert!(ws
            .load(&d, true, &DVector::zeros(2), &options)
            .expect("load"));
        assert_eq!(ws.solve(&mut d, &options), QpOutcome::Infeasible);
        let mut e = QpData::default();
        d.elastic_into(1e3, &mut e);
        let mut ews = QpWorkspace::default();
        assert!(ews
            .load(&e, true, &DVector::zeros(3), &options)
            .expect("load"));
        assert!(matches!(
            ews.solve(&mut e, &options),
            QpOutcome::Solved { .. }
        ));
        assert!(
            (e.x[0] - 0.4).abs() < 1e-7 && (e.x[2] - 1.6).abs() < 1e-7,
            "{:?}",
            e.x
        );
        d.take_elastic_solution(&e);
        assert!((d.x[0] - 0.4).abs() < 1e-7);
    }
}
