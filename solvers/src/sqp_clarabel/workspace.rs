//! The buffers of one problem shape and the staging of the three QPs in Clarabel's row
//! order (zero cone first, then the orthant):
//!
//! - regular: [A_eq; ∇h] z⁺ = [b_eq; ∇h z − h], [A_in; −∇g] z⁺ ≤ [b_in; g − ∇g z];
//! - elastic: the same with slacks t ≥ 0 on the g rows and u, v ≥ 0 on the h rows
//!   (h + ∇h d = u − v, g + ∇g d + t ≥ 0), costing ρ_e each;
//! - linear: the linear rows only, with H = P and c = q (the relaxation that drops the
//!   nonlinear rows) or H = I and c = −z (the projection of z onto the linear rows).

use nalgebra::{DMatrix, DVector};
use truss_opt::NlpProblem;

use super::eval::{Duals, Point};
use super::qp::{clarabel_settings, CachedQp, DenseBlock, QpData};

/// Row layout of the regular QP (Clarabel rows: zero cone first, then the orthant).
#[derive(Debug, Clone, Copy)]
pub(super) struct Layout {
    pub n: usize,
    pub m_eq: usize,
    pub m_h: usize,
    pub m_g: usize,
    /// Linear inequality rows with a finite bound.
    pub k_in: usize,
}

impl Layout {
    pub(super) fn m_zero(&self) -> usize {
        self.m_eq + self.m_h
    }
    pub(super) fn rows(&self) -> usize {
        self.m_zero() + self.k_in + self.m_g
    }
    /// First row of the linearised g.
    pub(super) fn g_row(&self) -> usize {
        self.m_zero() + self.k_in
    }
    /// Variables of the elastic QP: z⁺, t (g), u and v (h = u − v).
    pub(super) fn elastic_vars(&self) -> usize {
        self.n + self.m_g + 2 * self.m_h
    }
    /// Rows of the elastic QP: the regular rows plus t, u, v ≥ 0.
    pub(super) fn elastic_rows(&self) -> usize {
        self.rows() + self.m_g + 2 * self.m_h
    }
}

/// Buffers of one problem shape.
#[derive(Debug)]
pub(super) struct Workspace {
    pub(super) lay: Layout,
    /// Indices of the linear inequality rows with a finite bound.
    pub(super) keep: Vec<usize>,
    pub(super) cur: Point,
    pub(super) trial: Point,
    /// The Hessian model H = P + B, and its initial value.
    pub(super) h: DMatrix<f64>,
    pub(super) h0: DMatrix<f64>,
    /// Regular QP staging: A, b, c.
    pub(super) a: DMatrix<f64>,
    pub(super) b: DVector<f64>,
    pub(super) c: DVector<f64>,
    /// Elastic QP staging: H, A, b, c.
    pub(super) eh: DMatrix<f64>,
    pub(super) ea: DMatrix<f64>,
    pub(super) eb: DVector<f64>,
    pub(super) ec: DVector<f64>,
    /// Linear-rows QP staging: H, A, b, c.
    pub(super) lh: DMatrix<f64>,
    pub(super) la: DMatrix<f64>,
    pub(super) lb: DVector<f64>,
    pub(super) lc: DVector<f64>,
    pub(super) blocks: Vec<DenseBlock>,
    pub(super) elastic_blocks: Vec<DenseBlock>,
    /// QP solution z⁺ and multipliers; the step d.
    pub(super) zqp: DVector<f64>,
    pub(super) yqp: Duals,
    pub(super) d: DVector<f64>,
    /// n-vector buffers.
    pub(super) gl_cur: DVector<f64>,
    pub(super) gl_new: DVector<f64>,
    pub(super) hs: DVector<f64>,
    /// The relaxation on the sparse path ([`Workspace::stage_relaxation_csc`]): its own
    /// Clarabel solver, H's upper triangle and A = [A_eq; kept A_in] in CSC, c and b.
    pub(super) sparse_linear: CachedQp,
    pub(super) sh: clarabel::algebra::CscMatrix<f64>,
    pub(super) sa: clarabel::algebra::CscMatrix<f64>,
    pub(super) sc: Vec<f64>,
    pub(super) sb: Vec<f64>,
    /// Position of each A_in row among the kept ones (usize::MAX: dropped).
    keep_pos: Vec<usize>,
}

impl Workspace {
    /// Buffers of `problem`'s shape; `keep` are the linear inequality rows with a finite
    /// bound.
    pub(super) fn new(problem: &dyn NlpProblem, keep: Vec<usize>) -> Self {
        let lay = Layout {
            n: problem.num_vars(),
            m_eq: problem.num_eq(),
            m_h: problem.num_nonlinear_eq(),
            m_g: problem.num_nonlinear(),
            k_in: keep.len(),
        };
        Self::with_layout(lay, problem.num_ineq(), keep)
    }

    /// Buffers of no problem (n = 0), which fit none (every problem has n > 0).
    pub(super) fn empty() -> Self {
        let lay = Layout {
            n: 0,
            m_eq: 0,
            m_h: 0,
            m_g: 0,
            k_in: 0,
        };
        Self::with_layout(lay, 0, Vec::new())
    }

    fn with_layout(lay: Layout, m_in: usize, keep: Vec<usize>) -> Self {
        let n = lay.n;
        let (ne, me) = (lay.elastic_vars(), lay.elastic_rows());
        let g0 = lay.g_row();
        let blocks = vec![(lay.m_eq..lay.m_zero(), 0..n), (g0..g0 + lay.m_g, 0..n)];
        let point = || Point::sized(n, lay.m_g, lay.m_h, lay.m_eq, m_in);
        Self {
            lay,
            cur: point(),
            trial: point(),
            h: DMatrix::zeros(n, n),
            h0: DMatrix::zeros(n, n),
            a: DMatrix::zeros(lay.rows(), n),
            b: DVector::zeros(lay.rows()),
            c: DVector::zeros(n),
            eh: DMatrix::zeros(ne, ne),
            ea: DMatrix::zeros(me, ne),
            eb: DVector::zeros(me),
            ec: DVector::zeros(ne),
            lh: DMatrix::zeros(n, n),
            la: DMatrix::zeros(lay.m_eq + lay.k_in, n),
            lb: DVector::zeros(lay.m_eq + lay.k_in),
            lc: DVector::zeros(n),
            elastic_blocks: blocks.clone(),
            blocks,
            zqp: DVector::zeros(n),
            yqp: Duals::zeros(lay.m_eq, m_in, lay.m_g, lay.m_h),
            d: DVector::zeros(n),
            gl_cur: DVector::zeros(n),
            gl_new: DVector::zeros(n),
            hs: DVector::zeros(n),
            sparse_linear: CachedQp::new(clarabel_settings()),
            sh: clarabel::algebra::CscMatrix::zeros((0, 0)),
            sa: clarabel::algebra::CscMatrix::zeros((0, 0)),
            sc: Vec::new(),
            sb: Vec::new(),
            keep_pos: {
                let mut pos = vec![usize::MAX; m_in];
                for (k, &i) in keep.iter().enumerate() {
                    pos[i] = k;
                }
                pos
            },
            keep,
        }
    }

    pub(super) fn fits(&self, problem: &dyn NlpProblem, keep: &[usize]) -> bool {
        self.cur.fits(problem) && self.keep == keep
    }

    /// The linear rows of both QPs (constant during one solve).
    pub(super) fn fill_linear_rows(&mut self, problem: &dyn NlpProblem) {
        let lay = self.lay;
        let (a_eq, b_eq) = (problem.a_eq(), problem.b_eq());
        let (a_in, b_in) = (problem.a_ineq(), problem.b_ineq());
        self.a.fill(0.0);
        self.ea.fill(0.0);
        self.eb.fill(0.0);
        for (target, rhs) in [(&mut self.a, &mut self.b), (&mut self.ea, &mut self.eb)] {
            target.view_mut((0, 0), (lay.m_eq, lay.n)).copy_from(a_eq);
            rhs.rows_mut(0, lay.m_eq).copy_from(b_eq);
            for (k, &i) in self.keep.iter().enumerate() {
                let row = lay.m_zero() + k;
                target
                    .view_mut((row, 0), (1, lay.n))
                    .copy_from(&a_in.row(i));
                rhs[row] = b_in[i];
            }
        }
        self.la.view_mut((0, 0), (lay.m_eq, lay.n)).copy_from(a_eq);
        self.lb.rows_mut(0, lay.m_eq).copy_from(b_eq);
        for (k, &i) in self.keep.iter().enumerate() {
            self.la
                .view_mut((lay.m_eq + k, 0), (1, lay.n))
                .copy_from(&a_in.row(i));
            self.lb[lay.m_eq + k] = b_in[i];
        }
        // Elastic slacks: h + ∇h d = u − v, g + ∇g d + t ≥ 0, and t, u, v ≥ 0.
        let (t0, u0, v0) = (lay.n, lay.n + lay.m_g, lay.n + lay.m_g + lay.m_h);
        for j in 0..lay.m_h {
            self.ea[(lay.m_eq + j, u0 + j)] = -1.0;
            self.ea[(lay.m_eq + j, v0 + j)] = 1.0;
        }
        let bound0 = lay.rows();
        for j in 0..lay.m_g {
            self.ea[(lay.g_row() + j, t0 + j)] = -1.0;
            self.ea[(bound0 + j, t0 + j)] = -1.0;
        }
        for j in 0..2 * lay.m_h {
            self.ea[(bound0 + lay.m_g + j, u0 + j)] = -1.0;
        }
    }

    /// Nonlinear rows linearised with the Jacobians of `cur`, values of `at` and
    /// linearisation point `at.z`: ∇h(z⁺ − z_at) = −h_at, −∇g z⁺ ≤ g_at − ∇g z_at.
    /// `at_trial` selects the trial point (second-order correction) instead of `cur`.
    pub(super) fn fill_nonlinear_rows(&mut self, at_trial: bool) {
        let lay = self.lay;
        let at = if at_trial { &self.trial } else { &self.cur };
        let cur = &self.cur;
        for j in 0..lay.m_h {
            let row = lay.m_eq + j;
            let mut rhs = -at.h[j];
            for k in 0..lay.n {
                let v = cur.jh[(j, k)];
                self.a[(row, k)] = v;
                rhs += v * at.z[k];
            }
            self.b[row] = rhs;
        }
        for j in 0..lay.m_g {
            let row = lay.g_row() + j;
            let mut rhs = at.g[j];
            for k in 0..lay.n {
                let v = cur.jg[(j, k)];
                self.a[(row, k)] = -v;
                rhs -= v * at.z[k];
            }
            self.b[row] = rhs;
        }
        // c = ∇F(z) − H z (the QP is in z⁺, not in d).
        self.c.copy_from(&cur.grad);
        self.c.gemv(-1.0, &self.h, &cur.z, 1.0);
    }

    /// Copy the regular QP's nonlinear rows, H and c into the elastic QP with penalty `rho_e`.
    pub(super) fn fill_elastic(&mut self, rho_e: f64) {
        let lay = self.lay;
        let n = lay.n;
        for row in (lay.m_eq..lay.m_zero()).chain(lay.g_row()..lay.rows()) {
            self.ea
                .view_mut((row, 0), (1, n))
                .copy_from(&self.a.view((row, 0), (1, n)));
            self.eb[row] = self.b[row];
        }
        self.eh.fill(0.0);
        self.eh.view_mut((0, 0), (n, n)).copy_from(&self.h);
        self.ec.fill(rho_e);
        self.ec.rows_mut(0, n).copy_from(&self.c);
    }

    /// The regular QP as staged.
    pub(super) fn regular_qp(&self) -> QpData<'_> {
        QpData {
            h: &self.h,
            c: &self.c,
            a: &self.a,
            b: &self.b,
            m_zero: self.lay.m_zero(),
        }
    }

    /// The elastic QP as staged.
    pub(super) fn elastic_qp(&self) -> QpData<'_> {
        QpData {
            h: &self.eh,
            c: &self.ec,
            a: &self.ea,
            b: &self.eb,
            m_zero: self.lay.m_zero(),
        }
    }

    /// The linear-rows QP as staged.
    pub(super) fn linear_qp(&self) -> QpData<'_> {
        QpData {
            h: &self.lh,
            c: &self.lc,
            a: &self.la,
            b: &self.lb,
            m_zero: self.lay.m_eq,
        }
    }

    /// Stage the relaxation: min ½zᵀPz + qᵀz s.t. the linear rows.
    pub(super) fn stage_relaxation(&mut self, problem: &dyn NlpProblem) {
        self.lh.copy_from(problem.p());
        self.lc.copy_from(problem.q());
    }

    /// Stage the relaxation from the problem's CSC matrices (a problem stored sparse): H = P
    /// (upper triangle, every diagonal entry stored, zero where P has none), c = q,
    /// A = [A_eq; the kept rows of A_in], b likewise, in O(nonzeros) and without a dense
    /// intermediate. The rows are those of [`Workspace::linear_qp`], so its duals are read
    /// with [`Workspace::read_linear_duals`].
    pub(super) fn stage_relaxation_csc(&mut self, problem: &dyn NlpProblem) {
        let lay = self.lay;
        let n = lay.n;
        let p = problem.p_csc();
        let (sh, sa) = (&mut self.sh, &mut self.sa);
        sh.m = n;
        sh.n = n;
        sh.colptr.clear();
        sh.rowval.clear();
        sh.nzval.clear();
        sh.colptr.push(0);
        for j in 0..n {
            let (rows, vals) = p.column(j);
            for (&i, &v) in rows.iter().zip(vals) {
                if i <= j {
                    sh.rowval.push(i);
                    sh.nzval.push(v);
                }
            }
            if sh.rowval.last() != Some(&j) || sh.colptr[j] == sh.rowval.len() {
                sh.rowval.push(j);
                sh.nzval.push(0.0);
            }
            sh.colptr.push(sh.rowval.len());
        }
        let (a_eq, a_in) = (problem.a_eq_csc(), problem.a_ineq_csc());
        sa.m = lay.m_eq + lay.k_in;
        sa.n = n;
        sa.colptr.clear();
        sa.rowval.clear();
        sa.nzval.clear();
        sa.colptr.push(0);
        for j in 0..n {
            let (rows, vals) = a_eq.column(j);
            sa.rowval.extend_from_slice(rows);
            sa.nzval.extend_from_slice(vals);
            let (rows, vals) = a_in.column(j);
            for (&i, &v) in rows.iter().zip(vals) {
                let k = self.keep_pos[i];
                if k != usize::MAX {
                    sa.rowval.push(lay.m_eq + k);
                    sa.nzval.push(v);
                }
            }
            sa.colptr.push(sa.rowval.len());
        }
        self.sc.clear();
        self.sc.extend_from_slice(problem.q().as_slice());
        self.sb.clear();
        self.sb.extend_from_slice(problem.b_eq().as_slice());
        let b_in = problem.b_ineq();
        self.sb.extend(self.keep.iter().map(|&i| b_in[i]));
    }

    /// Solve the relaxation staged by [`Workspace::stage_relaxation_csc`].
    pub(super) fn solve_relaxation_csc(&mut self) -> super::qp::QpStatus {
        self.sparse_linear
            .solve_csc(&self.sh, &self.sc, &self.sa, &self.sb, self.lay.m_eq)
    }

    /// Stage the projection of `cur.z` (or of `trial.z`): min ½‖z⁺ − z‖² s.t. the linear
    /// rows.
    pub(super) fn stage_projection(&mut self, of_trial: bool) {
        self.lh.fill_with_identity();
        self.lc
            .copy_from(if of_trial { &self.trial.z } else { &self.cur.z });
        self.lc.neg_mut();
    }

    /// Read the duals of the linear-rows QP (zero for the nonlinear rows).
    pub(super) fn read_linear_duals(&mut self, z: &[f64]) {
        let m_eq = self.lay.m_eq;
        let y = &mut self.yqp;
        y.eq.copy_from_slice(&z[..m_eq]);
        y.ineq.fill(0.0);
        for (k, &i) in self.keep.iter().enumerate() {
            y.ineq[i] = z[m_eq + k];
        }
        y.g.fill(0.0);
        y.h.fill(0.0);
    }

    /// Read Clarabel's z into the multipliers (rows laid out as in [`Layout`]).
    pub(super) fn read_duals(&mut self, z: &[f64]) {
        let lay = self.lay;
        let y = &mut self.yqp;
        y.eq.copy_from_slice(&z[..lay.m_eq]);
        y.h.copy_from_slice(&z[lay.m_eq..lay.m_zero()]);
        y.ineq.fill(0.0);
        for (k, &i) in self.keep.iter().enumerate() {
            y.ineq[i] = z[lay.m_zero() + k];
        }
        y.g.copy_from_slice(&z[lay.g_row()..lay.rows()]);
    }
}
