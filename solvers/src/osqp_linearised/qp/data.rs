//! The QP in OSQP's form l ≤ A x ≤ u, staged densely: its shape, the linear rows, the
//! linearised nonlinear rows, the elastic form and the independent check of a solution.

use nalgebra::{DMatrix, DVector};
use truss_opt::NlpProblem;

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

/// The QP min ½xᵀHx + cᵀx s.t. l ≤ A x ≤ u, staged densely before it goes to OSQP, with its
/// solution (x, y). Rows of A: [A_eq; A_in; J_g; J_h].
#[derive(Debug, Clone, Default)]
pub(crate) struct QpData {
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

    /// Nonzero masks (column-major): H's upper triangle as `h` says; the linear rows of A by
    /// their nonzeros, the nonlinear rows dense. Dense parts never change pattern.
    pub(super) fn masks(&self, h: HessianPattern) -> (Vec<bool>, Vec<bool>) {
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
