//! The QP in OSQP's form l ≤ A x ≤ u, staged densely (small problems) or in CSC (large
//! ones): its shape, the linear rows, the linearised nonlinear rows, the elastic form and the
//! independent check of a solution.

use nalgebra::{DMatrix, DVector};
use truss_opt::{CscMatrix, NlpProblem};

use super::pattern::Pattern;

/// OSQP's infinity (`OSQP_INFTY` in constants.h): bounds beyond it are absent.
pub(crate) const OSQP_INFTY: f64 = 1e30;

/// The dimensions that fix the OSQP workspace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Shape {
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
            // The row counts, without the dense copies a sparse problem's dense accessors
            // would make.
            m_eq: problem.num_eq(),
            m_in: problem.num_ineq(),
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

/// Which entries of H's upper triangle the OSQP workspace stores (docs/solvers/osqp-linearised.md,
/// item 10).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum HessianPattern {
    /// Every entry: the pattern never changes while the iteration adds ρI and W, so every QP
    /// after the first is an in-place update; the KKT factor is dense (small problems).
    Dense,
    /// The structural nonzeros only (a convex problem's one QP).
    Nonzeros,
    /// The structural nonzeros and the diagonal (where ρI goes): the KKT factor stays sparse
    /// until the curvature metric W fills H, when the workspace is set up again with the union
    /// (large problems, [`super::super::SPARSE_MIN_VARS`]).
    NonzerosAndDiagonal,
}

/// The QP staged in CSC (the sparse path, docs/solvers/osqp-linearised.md item 10): every
/// operation on it is O(stored entries).
#[derive(Debug, Clone, Default)]
pub(crate) struct SparseStage {
    /// The upper triangle of H (with its diagonal), written by the backend's model.
    pub h: CscMatrix,
    /// A = [A_eq; A_in; J_g; J_h]: the linear rows by their stored entries, the nonlinear
    /// rows dense (a barrier row's gradient has no structural zeros).
    pub a: CscMatrix,
    /// Per column j, the position in `a`'s values of its first nonlinear row.
    pub nl_start: Vec<usize>,
}

impl SparseStage {
    /// A with the linear rows of `lin` (rows × n, its nonzeros: as on the dense path, so that
    /// a problem stored dense or sparse gives OSQP the same matrix) and `m_nl` dense rows
    /// below them (zero).
    pub(crate) fn with_linear(lin: &CscMatrix, m_nl: usize) -> Self {
        let (m, n) = (lin.nrows, lin.ncols);
        let mut a = CscMatrix::zeros(m + m_nl, n);
        a.colptr.clear();
        a.colptr.push(0);
        a.rowval.reserve(lin.nnz() + m_nl * n);
        a.nzval.reserve(lin.nnz() + m_nl * n);
        let mut nl_start = Vec::with_capacity(n);
        for j in 0..n {
            let (rows, vals) = lin.column(j);
            for (&i, &v) in rows.iter().zip(vals) {
                if v != 0.0 {
                    a.rowval.push(i);
                    a.nzval.push(v);
                }
            }
            nl_start.push(a.nzval.len());
            a.rowval.extend(m..m + m_nl);
            a.nzval.extend(std::iter::repeat_n(0.0, m_nl));
            a.colptr.push(a.nzval.len());
        }
        Self {
            h: CscMatrix::zeros(n, n),
            a,
            nl_start,
        }
    }
}

/// y = H x for a symmetric H given by its upper triangle (CSC), O(stored entries).
pub(crate) fn sym_upper_mul(h: &CscMatrix, x: &DVector<f64>) -> DVector<f64> {
    let mut y = DVector::zeros(h.nrows);
    for j in 0..h.ncols {
        let (rows, vals) = h.column(j);
        let mut dot = 0.0;
        for (&i, &v) in rows.iter().zip(vals) {
            y[i] += v * x[j];
            if i != j {
                dot += v * x[i];
            }
        }
        y[j] += dot;
    }
    y
}

/// The stacked CSC matrix [top; bottom] (same columns), O(stored entries).
pub(crate) fn vstack(top: &CscMatrix, bottom: &CscMatrix) -> CscMatrix {
    let n = top.ncols;
    let mut out = CscMatrix::zeros(top.nrows + bottom.nrows, n);
    out.colptr.clear();
    out.colptr.push(0);
    for j in 0..n {
        let (rows, vals) = top.column(j);
        out.rowval.extend_from_slice(rows);
        out.nzval.extend_from_slice(vals);
        let (rows, vals) = bottom.column(j);
        out.rowval.extend(rows.iter().map(|&i| i + top.nrows));
        out.nzval.extend_from_slice(vals);
        out.colptr.push(out.nzval.len());
    }
    out
}

/// The QP min ½xᵀHx + cᵀx s.t. l ≤ A x ≤ u, staged before it goes to OSQP, with its
/// solution (x, y). Rows of A: [A_eq; A_in; J_g; J_h]. Staged densely in `h` and `a` (small
/// problems), or in `sparse` (then `h` and `a` are 0 × 0).
#[derive(Debug, Clone, Default)]
pub(crate) struct QpData {
    pub shape: Shape,
    /// Model Hessian H (n × n, symmetric PSD), dense staging.
    pub h: DMatrix<f64>,
    /// Linear cost c (n).
    pub c: DVector<f64>,
    /// Constraint matrix A (rows × n), dense staging.
    pub a: DMatrix<f64>,
    /// H and A in CSC, sparse staging.
    pub sparse: Option<SparseStage>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Primal solution.
    pub x: Vec<f64>,
    /// Dual solution (OSQP's sign: Hx + c + Aᵀy = 0).
    pub y: Vec<f64>,
}

impl QpData {
    pub fn resize(&mut self, s: Shape) {
        if self.shape != s
            || self.sparse.is_some()
            || self.a.nrows() != s.rows()
            || self.a.ncols() != s.n
        {
            *self = Self {
                shape: s,
                h: DMatrix::zeros(s.n, s.n),
                c: DVector::zeros(s.n),
                a: DMatrix::zeros(s.rows(), s.n),
                sparse: None,
                lower: vec![0.0; s.rows()],
                upper: vec![0.0; s.rows()],
                x: vec![0.0; s.n],
                y: vec![0.0; s.rows()],
            };
        }
    }

    /// Sized for `s` with sparse staging: no dense matrix ([`QpData::load_linear_sparse`]
    /// fills A).
    pub fn resize_sparse(&mut self, s: Shape) {
        *self = Self {
            shape: s,
            h: DMatrix::zeros(0, 0),
            c: DVector::zeros(s.n),
            a: DMatrix::zeros(0, 0),
            sparse: Some(SparseStage::default()),
            lower: vec![0.0; s.rows()],
            upper: vec![0.0; s.rows()],
            x: vec![0.0; s.n],
            y: vec![0.0; s.rows()],
        };
    }

    /// Copy the linear rows and their bounds (once per call): from the dense matrices, or on
    /// sparse staging from the CSC ones ([`NlpProblem::a_eq_csc`], [`NlpProblem::a_ineq_csc`]).
    pub fn load_linear(&mut self, problem: &dyn NlpProblem) {
        let s = self.shape;
        if let Some(sp) = self.sparse.as_mut() {
            let lin = vstack(&problem.a_eq_csc(), &problem.a_ineq_csc());
            *sp = SparseStage::with_linear(&lin, s.nonlinear_rows());
        } else {
            self.a.rows_mut(0, s.m_eq).copy_from(problem.a_eq());
            self.a.rows_mut(s.m_eq, s.m_in).copy_from(problem.a_ineq());
        }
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
        if let Some(sp) = self.sparse.as_mut() {
            for (j, &k) in sp.nl_start.iter().enumerate() {
                for r in 0..s.m_g {
                    sp.a.nzval[k + r] = jg[(r, j)];
                }
                for r in 0..s.m_h {
                    sp.a.nzval[k + s.m_g + r] = jh[(r, j)];
                }
            }
        } else {
            self.a.rows_mut(r0, s.m_g).copy_from(jg);
            self.a.rows_mut(r0 + s.m_g, s.m_h).copy_from(jh);
        }
        for i in 0..s.m_g {
            self.lower[r0 + i] = lg[i];
            self.upper[r0 + i] = OSQP_INFTY;
        }
        let lh = jh * z - h;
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

    /// The patterns of H's upper triangle and of A: on dense staging H's as `h` says, the
    /// linear rows of A by their nonzeros and the nonlinear rows dense (dense parts never
    /// change pattern); on sparse staging the stored entries of the CSC matrices (the model
    /// decides H's, `h` is not read).
    pub(super) fn patterns(&self, h: HessianPattern) -> (Pattern, Pattern) {
        if let Some(sp) = &self.sparse {
            return (
                Pattern::from_csc(sp.h.nrows, sp.h.ncols, &sp.h.colptr, &sp.h.rowval),
                Pattern::from_csc(sp.a.nrows, sp.a.ncols, &sp.a.colptr, &sp.a.rowval),
            );
        }
        let (hm, am) = self.masks(h);
        let s = self.shape;
        (
            Pattern::from_mask(s.n, s.n, &hm),
            Pattern::from_mask(s.rows(), s.n, &am),
        )
    }

    /// H's and A's values at the entries of `hp` and `ap` (patterns that cover this QP's).
    pub(super) fn gather(
        &self,
        hp: &Pattern,
        ap: &Pattern,
        h_out: &mut Vec<f64>,
        a_out: &mut Vec<f64>,
    ) {
        if let Some(sp) = &self.sparse {
            hp.gather_columns(|j| sp.h.column(j), h_out);
            ap.gather_columns(|j| sp.a.column(j), a_out);
        } else {
            hp.gather(&self.h, h_out);
            ap.gather(&self.a, a_out);
        }
    }

    /// Nonzero masks (column-major): H's upper triangle as `h` says; the linear rows of A by
    /// their nonzeros, the nonlinear rows dense. Dense parts never change pattern.
    fn masks(&self, h: HessianPattern) -> (Vec<bool>, Vec<bool>) {
        let s = self.shape;
        let mut hm = vec![false; s.n * s.n];
        for j in 0..s.n {
            for i in 0..=j {
                hm[j * s.n + i] = match h {
                    HessianPattern::Dense => true,
                    HessianPattern::Nonzeros => self.h[(i, j)] != 0.0,
                    HessianPattern::NonzerosAndDiagonal => i == j || self.h[(i, j)] != 0.0,
                };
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
        if let Some(sp) = &self.sparse {
            self.elastic_sparse_into(sp, e, penalty, out);
            return;
        }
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

    /// [`QpData::elastic_into`] on sparse staging: the same rows and entries in CSC (the slack
    /// columns of H hold a zero diagonal, where the dense path's stored pattern has one too).
    fn elastic_sparse_into(&self, sp: &SparseStage, e: Shape, penalty: f64, out: &mut QpData) {
        let s = self.shape;
        let (n, mg, lin) = (s.n, s.m_g, s.linear_rows());
        out.resize_sparse(e);
        let mut h = sp.h.clone();
        h.nrows = n + mg;
        h.ncols = n + mg;
        for j in 0..mg {
            h.rowval.push(n + j);
            h.nzval.push(0.0);
            h.colptr.push(h.nzval.len());
        }
        // A: the linear rows, the slack rows −s ≤ 0 (linear in the elastic shape), then the
        // g rows [J_g, I] dense.
        let mut a = CscMatrix::zeros(e.rows(), e.n);
        a.colptr.clear();
        a.colptr.push(0);
        let mut nl_start = Vec::with_capacity(e.n);
        for j in 0..e.n {
            if j < n {
                let (rows, vals) = sp.a.column(j);
                for (&i, &v) in rows.iter().zip(vals) {
                    if i < lin {
                        a.rowval.push(i);
                        a.nzval.push(v);
                    }
                }
            } else {
                a.rowval.push(lin + (j - n));
                a.nzval.push(-1.0);
            }
            nl_start.push(a.nzval.len());
            for r in 0..mg {
                a.rowval.push(lin + mg + r);
                a.nzval.push(if j < n {
                    sp.a.nzval[sp.nl_start[j] + r]
                } else if j - n == r {
                    1.0
                } else {
                    0.0
                });
            }
            a.colptr.push(a.nzval.len());
        }
        out.sparse = Some(SparseStage { h, a, nl_start });
        out.c.rows_mut(0, n).copy_from(&self.c);
        out.c.rows_mut(n, mg).fill(penalty);
        out.lower[..lin].copy_from_slice(&self.lower[..lin]);
        out.upper[..lin].copy_from_slice(&self.upper[..lin]);
        for j in 0..mg {
            let (rs, rg) = (lin + j, lin + mg + j);
            out.lower[rs] = -OSQP_INFTY;
            out.upper[rs] = 0.0;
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
        let (ax, hx, aty) = match &self.sparse {
            Some(sp) => (
                sp.a.mul_vec(&x),
                sym_upper_mul(&sp.h, &x),
                sp.a.tr_mul_vec(&y),
            ),
            None => (&self.a * &x, &self.h * &x, self.a.tr_mul(&y)),
        };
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
        let stationarity = (hx + &self.c + aty).amax();
        primal
            .max(stationarity / self.c.amax().max(1.0))
            .max(complementarity / y.amax().max(1.0))
    }
}
