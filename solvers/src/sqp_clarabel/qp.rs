//! One convex QP solved by Clarabel, with the Clarabel solver kept between calls.
//!
//! Clarabel's form: min ½ xᵀHx + cᵀx s.t. A x + s = b, s ∈ {0}^{m_zero} × ℝ₊^{m − m_zero}
//! (H positive semidefinite, passed as its upper triangle).
//!
//! The data come in as dense staging matrices. The CSC sparsity pattern is the union of every
//! nonzero seen since the shape last changed, plus the diagonal of H and the blocks the caller
//! declares structurally dense (the Jacobian of the nonlinear rows, the quasi-Newton H). Once
//! the pattern has settled, a solve only overwrites values (`update_P/q/A/b`): no new Clarabel
//! setup, no new symbolic factorisation. Presolve is off, so that updates are always allowed;
//! rows with an infinite bound are removed by the caller.

use std::ops::Range;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus,
    SupportedConeT::{NonnegativeConeT, ZeroConeT},
};
use nalgebra::{DMatrix, DVector};

/// Clarabel's verdict, reduced to what the SQP loop distinguishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum QpStatus {
    /// Solved to the requested (or reduced) accuracy: `x` and `z` are usable.
    Solved,
    /// Stopped early (insufficient progress, iteration cap) with the best iterate: `x` and `z`
    /// may be usable; the caller checks them against its own measures.
    Inaccurate,
    /// A certificate of primal infeasibility was found.
    PrimalInfeasible,
    /// A certificate of dual infeasibility (unbounded QP) was found.
    DualInfeasible,
    /// Setup failed or the solver broke down.
    Failed,
}

/// A dense block (rows × columns) whose entries are all structural, zero or not.
pub(super) type DenseBlock = (Range<usize>, Range<usize>);

/// One QP in Clarabel's form, as dense staging data: min ½xᵀHx + cᵀx s.t. A x + s = b with
/// the first `m_zero` rows equalities and the rest `≤`. H is symmetric (only its upper
/// triangle is read); every entry is finite.
#[derive(Debug, Clone, Copy)]
pub(super) struct QpData<'a> {
    /// H (n × n).
    pub h: &'a DMatrix<f64>,
    /// c (n).
    pub c: &'a DVector<f64>,
    /// A (m × n).
    pub a: &'a DMatrix<f64>,
    /// b (m).
    pub b: &'a DVector<f64>,
    /// Number of leading equality rows.
    pub m_zero: usize,
}

/// The Clarabel solver of one QP family, reused while the shape and pattern hold.
pub(super) struct CachedQp {
    settings: DefaultSettings<f64>,
    /// (n, m, m_zero) of the cached solver.
    shape: (usize, usize, usize),
    /// Structural pattern of H (upper triangle, column-major n × n).
    h_mask: Vec<bool>,
    /// Structural pattern of A (column-major m × n).
    a_mask: Vec<bool>,
    h_csc: CscMatrix<f64>,
    a_csc: CscMatrix<f64>,
    c_buf: Vec<f64>,
    b_buf: Vec<f64>,
    solver: Option<DefaultSolver<f64>>,
    setups: usize,
}

impl std::fmt::Debug for CachedQp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CachedQp")
            .field("shape", &self.shape)
            .field("nnz_h", &self.h_csc.nzval.len())
            .field("nnz_a", &self.a_csc.nzval.len())
            .field("setups", &self.setups)
            .finish_non_exhaustive()
    }
}

/// Clarabel settings of every QP: quiet, no presolve (so data updates are allowed), and gap
/// and residual tolerances well below the SQP's own (1e-7), so that the objective values of
/// two backends agree to ~1e-6 relative at truss scales (objective ~1e-4: a gap of 1e-11 is a
/// relative 1e-7).
pub(super) fn clarabel_settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .max_iter(100)
        .tol_gap_abs(1e-11)
        .tol_gap_rel(1e-11)
        .tol_feas(1e-10)
        .tol_infeas_abs(1e-9)
        .tol_infeas_rel(1e-9)
        .build()
        .unwrap_or_default()
}

impl CachedQp {
    /// An empty cache (the first solve sets Clarabel up).
    pub(super) fn new(settings: DefaultSettings<f64>) -> Self {
        Self {
            settings,
            shape: (usize::MAX, 0, 0),
            h_mask: Vec::new(),
            a_mask: Vec::new(),
            h_csc: CscMatrix::zeros((0, 0)),
            a_csc: CscMatrix::zeros((0, 0)),
            c_buf: Vec::new(),
            b_buf: Vec::new(),
            solver: None,
            setups: 0,
        }
    }

    /// How many times a Clarabel solver was set up (symbolic analysis included).
    pub(super) fn setups(&self) -> usize {
        self.setups
    }

    /// Solve `data`. `dense_h` and `dense_blocks` declare entries of H (all of its upper
    /// triangle) and of A that are structural even where they are zero now.
    pub(super) fn solve(
        &mut self,
        data: QpData<'_>,
        dense_h: bool,
        dense_blocks: &[DenseBlock],
    ) -> QpStatus {
        let QpData { h, c, a, b, m_zero } = data;
        let n = h.ncols();
        let m = a.nrows();
        // (Masks of another length: the cache last held a CSC solve.)
        if self.shape != (n, m, m_zero) || self.h_mask.len() != n * n || self.a_mask.len() != m * n
        {
            self.shape = (n, m, m_zero);
            self.h_mask = vec![false; n * n];
            self.a_mask = vec![false; m * n];
            self.solver = None;
        }
        let grown = self.grow_pattern(h, a, dense_h, dense_blocks);
        self.c_buf.clear();
        self.c_buf.extend_from_slice(c.as_slice());
        self.b_buf.clear();
        self.b_buf.extend_from_slice(b.as_slice());
        if grown || self.solver.is_none() {
            self.rebuild_structure(n, m);
        }
        fill_values(&mut self.h_csc, h);
        fill_values(&mut self.a_csc, a);
        let updated = match self.solver.as_mut() {
            Some(s) if !grown => {
                s.update_P(&self.h_csc.nzval).is_ok()
                    && s.update_q(&self.c_buf).is_ok()
                    && s.update_A(&self.a_csc.nzval).is_ok()
                    && s.update_b(&self.b_buf).is_ok()
            }
            _ => false,
        };
        self.setup_and_solve(updated, m, m_zero)
    }

    /// Solve the QP held in `h_csc`, `c_buf`, `a_csc`, `b_buf` (m rows, the first `m_zero`
    /// equalities): in place when `updated` (the values were given to the cached solver),
    /// otherwise with a new Clarabel setup.
    fn setup_and_solve(&mut self, updated: bool, m: usize, m_zero: usize) -> QpStatus {
        if !updated {
            let mut cones = Vec::with_capacity(2);
            if m_zero > 0 {
                cones.push(ZeroConeT(m_zero));
            }
            if m > m_zero {
                cones.push(NonnegativeConeT(m - m_zero));
            }
            match DefaultSolver::new(
                &self.h_csc,
                &self.c_buf,
                &self.a_csc,
                &self.b_buf,
                &cones,
                self.settings.clone(),
            ) {
                Ok(s) => {
                    self.solver = Some(s);
                    self.setups += 1;
                }
                Err(_) => {
                    self.solver = None;
                    return QpStatus::Failed;
                }
            }
        }
        let Some(solver) = self.solver.as_mut() else {
            return QpStatus::Failed;
        };
        solver.solve();
        let sol = &solver.solution;
        let finite = sol.x.iter().chain(sol.z.iter()).all(|v| v.is_finite());
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved if finite => QpStatus::Solved,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                QpStatus::PrimalInfeasible
            }
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
                QpStatus::DualInfeasible
            }
            SolverStatus::InsufficientProgress | SolverStatus::MaxIterations if finite => {
                QpStatus::Inaccurate
            }
            _ => QpStatus::Failed,
        }
    }

    /// Solve a QP given in CSC (the sparse path): `h` the upper triangle of H (n × n, every
    /// diagonal entry stored), `a` (m × n), `c` (n), `b` (m), the first `m_zero` rows
    /// equalities. While the shape and both sparsity patterns are those of the cached solver
    /// only the values are updated (no new setup, no new symbolic factorisation).
    pub(super) fn solve_csc(
        &mut self,
        h: &CscMatrix<f64>,
        c: &[f64],
        a: &CscMatrix<f64>,
        b: &[f64],
        m_zero: usize,
    ) -> QpStatus {
        let (n, m) = (h.n, a.m);
        let same = self.solver.is_some()
            && self.shape == (n, m, m_zero)
            && self.h_csc.colptr == h.colptr
            && self.h_csc.rowval == h.rowval
            && self.a_csc.colptr == a.colptr
            && self.a_csc.rowval == a.rowval;
        // The dense path's masks no longer describe the cached structure.
        self.h_mask.clear();
        self.a_mask.clear();
        self.shape = (n, m, m_zero);
        self.c_buf.clear();
        self.c_buf.extend_from_slice(c);
        self.b_buf.clear();
        self.b_buf.extend_from_slice(b);
        let updated = if same {
            self.h_csc.nzval.copy_from_slice(&h.nzval);
            self.a_csc.nzval.copy_from_slice(&a.nzval);
            match self.solver.as_mut() {
                Some(s) => {
                    s.update_P(&self.h_csc.nzval).is_ok()
                        && s.update_q(&self.c_buf).is_ok()
                        && s.update_A(&self.a_csc.nzval).is_ok()
                        && s.update_b(&self.b_buf).is_ok()
                }
                None => false,
            }
        } else {
            self.h_csc = h.clone();
            self.a_csc = a.clone();
            false
        };
        self.setup_and_solve(updated, m, m_zero)
    }

    /// Primal solution x of the last solve (empty before the first).
    pub(super) fn x(&self) -> &[f64] {
        self.solver.as_ref().map_or(&[], |s| &s.solution.x)
    }

    /// Dual solution z of the last solve: H x + c + Aᵀz = 0, z_i ≥ 0 on the `≤` rows.
    pub(super) fn z(&self) -> &[f64] {
        self.solver.as_ref().map_or(&[], |s| &s.solution.z)
    }

    /// Add the current nonzeros (and the declared dense blocks) to the pattern; true when it
    /// grew, which forces a new Clarabel setup.
    fn grow_pattern(
        &mut self,
        h: &DMatrix<f64>,
        a: &DMatrix<f64>,
        dense_h: bool,
        dense_blocks: &[DenseBlock],
    ) -> bool {
        let (n, m) = (h.ncols(), a.nrows());
        let mut grown = false;
        for j in 0..n {
            for i in 0..=j {
                let k = i + j * n;
                if !self.h_mask[k] && (i == j || dense_h || h[(i, j)] != 0.0) {
                    self.h_mask[k] = true;
                    grown = true;
                }
            }
        }
        for j in 0..n {
            for i in 0..m {
                let k = i + j * m;
                if !self.a_mask[k]
                    && (a[(i, j)] != 0.0
                        || dense_blocks
                            .iter()
                            .any(|(r, c)| r.contains(&i) && c.contains(&j)))
                {
                    self.a_mask[k] = true;
                    grown = true;
                }
            }
        }
        grown
    }

    /// Rebuild colptr/rowval of H and A from the masks (values are filled afterwards).
    fn rebuild_structure(&mut self, n: usize, m: usize) {
        self.h_csc = csc_from_mask(&self.h_mask, n, n);
        self.a_csc = csc_from_mask(&self.a_mask, m, n);
    }
}

/// A CSC matrix with the structure of `mask` (column-major `rows × cols`) and zero values.
fn csc_from_mask(mask: &[bool], rows: usize, cols: usize) -> CscMatrix<f64> {
    let mut colptr = Vec::with_capacity(cols + 1);
    let mut rowval = Vec::new();
    colptr.push(0);
    for j in 0..cols {
        for i in 0..rows {
            if mask[i + j * rows] {
                rowval.push(i);
            }
        }
        colptr.push(rowval.len());
    }
    let nnz = rowval.len();
    CscMatrix {
        m: rows,
        n: cols,
        colptr,
        rowval,
        nzval: vec![0.0; nnz],
    }
}

/// Copy the entries of `dense` at the structure of `csc` into its values.
fn fill_values(csc: &mut CscMatrix<f64>, dense: &DMatrix<f64>) {
    for j in 0..csc.n {
        for k in csc.colptr[j]..csc.colptr[j + 1] {
            csc.nzval[k] = dense[(csc.rowval[k], j)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min ½(x₀² + x₁²) − x₀ s.t. x₀ + x₁ = 1, x₀ ≤ 0.25: x = (0.25, 0.75), and a second solve
    /// with new values reuses the setup.
    #[test]
    fn small_qp_is_solved_and_the_setup_is_reused() {
        let mut qp = CachedQp::new(clarabel_settings());
        let h = DMatrix::identity(2, 2);
        let c = DVector::from_vec(vec![-1.0, 0.0]);
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 0.0]);
        let b = DVector::from_vec(vec![1.0, 0.25]);
        assert_eq!(
            qp.solve(
                QpData {
                    h: &h,
                    c: &c,
                    a: &a,
                    b: &b,
                    m_zero: 1
                },
                false,
                &[]
            ),
            QpStatus::Solved
        );
        // Tolerance: Clarabel is asked for residuals of 1e-10.
        assert!((qp.x()[0] - 0.25).abs() < 1e-8 && (qp.x()[1] - 0.75).abs() < 1e-8);
        // Stationarity x₀ − 1 + y_eq + y_in = 0 and x₁ + y_eq = 0: y = (−0.75, 1.5).
        assert!((qp.z()[0] + 0.75).abs() < 1e-8, "{:?}", qp.z());
        assert!((qp.z()[1] - 1.5).abs() < 1e-8, "{:?}", qp.z());
        let b2 = DVector::from_vec(vec![2.0, 0.25]);
        assert_eq!(
            qp.solve(
                QpData {
                    h: &h,
                    c: &c,
                    a: &a,
                    b: &b2,
                    m_zero: 1
                },
                false,
                &[]
            ),
            QpStatus::Solved
        );
        assert!((qp.x()[1] - 1.75).abs() < 1e-8);
        assert_eq!(qp.setups(), 1);
    }

    #[test]
    fn inconsistent_equalities_are_primal_infeasible() {
        let mut qp = CachedQp::new(clarabel_settings());
        let h = DMatrix::identity(2, 2);
        let c = DVector::zeros(2);
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        let b = DVector::from_vec(vec![1.0, 2.0]);
        assert_eq!(
            qp.solve(
                QpData {
                    h: &h,
                    c: &c,
                    a: &a,
                    b: &b,
                    m_zero: 2
                },
                false,
                &[]
            ),
            QpStatus::PrimalInfeasible
        );
    }
}
