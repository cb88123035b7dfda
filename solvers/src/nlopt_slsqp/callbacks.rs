//! The NLopt callbacks: objective, equality and inequality vector constraints, evaluated from
//! the [`NlpProblem`] into reusable buffers.
//!
//! NLopt's conventions: constraints c(x) ≤ 0 and c(x) = 0, Jacobians row-major (m × dim).
//! NLopt's variables x are z, or w = Lᵀz when `layout` scales the problem (then z = T w,
//! linear rows and the quadratic objective are pre-mapped, nonlinear Jacobians are J T).
//! The main problem passes:
//! - objective ½xᵀPx + qᵀx + f(z), gradient Px + q + ∇f(z) (f only when unscaled);
//! - equalities [A_eq x − b_eq; h(z)] (A_eq possibly in reduced form, see `layout`);
//! - inequalities [A_in x − b_in (general rows); −g(z)].
//!
//! The relaxation passes the same without g and h. Phase 1 (least infeasibility) passes x = [z; t] and minimises t subject to the same
//! equalities and the relaxed inequalities [A_in z − b_in − t; −g(z) − t] ≤ 0, t ≥ 0, where
//! A_in now has every row, bounds included (z itself is unbounded in phase 1).
//!
//! **Stopping from inside a callback.** The nlopt crate gives callbacks no handle on which to
//! call `force_stop`, so a halt is signalled through the objective instead: once halted (a
//! callback failed, the iteration cap is reached, or the run stalled) the objective returns
//! `HALT_VALUE` and the constraints return 0, which NLopt's SLSQP driver sees as a feasible
//! point below the stop value (`HALT_STOPVAL`, or phase 1's 0.1·feas_tol), ending the run at
//! once (result `StopValReached`). The halt reason is read back from [`Eval::halt`].
//!
//! **Stall.** SLSQP's ftol/xtol tests only fire at feasible points, so on an infeasible
//! problem it creeps along its relaxed subproblems until the cap. A run whose accepted
//! iterates stay infeasible for `STALL_ITERATIONS` iterations without their worst violation
//! halving is halted ([`Halt::Stalled`]) and handed to phase 1 (converging runs from an
//! infeasible start, e.g. a warm start from the previous step, halve it every 1–4
//! iterations). Phase 1 itself is never halted so: its relaxed rows can always hold, and only
//! its iteration budget bounds it.
//!
//! **Iterations.** SLSQP asks for a gradient at the first trial point of every line search and
//! at the accepted point when the first trial was rejected (it then evaluates further trials
//! without gradient). An iteration is therefore counted per gradient evaluation, minus those
//! followed by a gradient-free evaluation (rejected first trials), minus the initial point.

use std::cell::{Cell, RefCell};

use nalgebra::{DMatrix, DVector, DVectorView};
use truss_opt::{NlpProblem, Violation};

use super::layout::Layout;

/// Objective value returned once halted (finite, so NLopt still evaluates the constraints).
pub(super) const HALT_VALUE: f64 = -f64::MAX;
/// NLopt stop value: any feasible objective below it ends the run.
pub(super) const HALT_STOPVAL: f64 = -1e300;

/// Which problem a run hands to SLSQP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Mode {
    /// The problem itself.
    Main,
    /// The problem without its nonlinear rows g and h (a convex relaxation when the
    /// objective is quadratic).
    Relaxation,
    /// Least infeasibility: variables [z; t], relaxed inequalities (see the module docs).
    Phase1,
}

/// Why the callbacks halted the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Halt {
    /// Not halted.
    Running,
    /// A problem callback returned `Err` or a non-finite value.
    CallbackFailed,
    /// The iteration cap was reached.
    IterationCap,
    /// The accepted iterates stayed infeasible (some row violated by more than the row
    /// tolerance) without their violation halving for `STALL_ITERATIONS` iterations: SLSQP's
    /// relaxation of inconsistent linearisations is creeping, not converging.
    Stalled,
}

/// Infeasible accepted iterates without the violation halving after which a run stalls.
pub(super) const STALL_ITERATIONS: usize = 10;

/// Evaluation buffers, reused across solves while the shape is unchanged.
#[derive(Debug, Clone)]
pub(super) struct Buffers {
    z: DVector<f64>,
    pz: DVector<f64>,
    grad_f: DVector<f64>,
    g: DVector<f64>,
    jac_g: DMatrix<f64>,
    h: DVector<f64>,
    jac_h: DMatrix<f64>,
    /// A Jacobian mapped to scaled variables.
    jac_w: DMatrix<f64>,
    /// The latest gradient-evaluated point (a candidate iterate).
    pub candidate: DVector<f64>,
    /// The latest point known to be an accepted, fully evaluated iterate.
    pub last_good: DVector<f64>,
}

impl Buffers {
    pub fn empty() -> Self {
        Self::new(0, 0, 0)
    }

    fn new(n: usize, m_g: usize, m_h: usize) -> Self {
        Self {
            z: DVector::zeros(n),
            pz: DVector::zeros(n),
            grad_f: DVector::zeros(n),
            g: DVector::zeros(m_g),
            jac_g: DMatrix::zeros(m_g, n),
            h: DVector::zeros(m_h),
            jac_h: DMatrix::zeros(m_h, n),
            jac_w: DMatrix::zeros(m_g.max(m_h), n),
            candidate: DVector::zeros(n + 1),
            last_good: DVector::zeros(n + 1),
        }
    }

    /// Make `x` (NLopt's start) the candidate and last good iterate.
    pub fn start_at(&mut self, x: &[f64]) {
        self.candidate.rows_mut(0, x.len()).copy_from_slice(x);
        self.last_good.rows_mut(0, x.len()).copy_from_slice(x);
    }

    /// Resize for `n` variables, `m_g` nonlinear inequalities and `m_h` nonlinear equalities;
    /// allocates only when the shape changed.
    pub fn reshape(&mut self, n: usize, m_g: usize, m_h: usize) {
        if self.z.len() != n || self.g.len() != m_g || self.h.len() != m_h {
            *self = Self::new(n, m_g, m_h);
        }
    }
}

/// Everything the callbacks read; shared by reference between the objective and constraints.
pub(super) struct Eval<'a> {
    pub problem: &'a dyn NlpProblem,
    pub layout: &'a Layout,
    pub mode: Mode,
    pub max_iter: usize,
    /// Row tolerance of the stall test (NLopt's per-row feasibility tolerance).
    pub row_tol: f64,
    pub bufs: RefCell<Buffers>,
    pub halt: Cell<Halt>,
    grad_evals: Cell<usize>,
    rejected: Cell<usize>,
    last_was_grad: Cell<bool>,
    /// Worst row violation at the point being evaluated (reset by the objective).
    point_violation: Cell<f64>,
    /// Violation of the accepted iterate at which the stall count was last reset.
    stall_reference: Cell<f64>,
    /// Accepted infeasible iterates since the violation last halved.
    stalled_for: Cell<usize>,
}

impl<'a> Eval<'a> {
    pub fn new(
        problem: &'a dyn NlpProblem,
        layout: &'a Layout,
        mode: Mode,
        max_iter: usize,
        row_tol: f64,
        bufs: Buffers,
    ) -> Self {
        Self {
            problem,
            layout,
            mode,
            max_iter,
            row_tol,
            bufs: RefCell::new(bufs),
            halt: Cell::new(Halt::Running),
            grad_evals: Cell::new(0),
            rejected: Cell::new(0),
            last_was_grad: Cell::new(false),
            point_violation: Cell::new(0.0),
            stall_reference: Cell::new(f64::INFINITY),
            stalled_for: Cell::new(0),
        }
    }

    /// Phase 1: NLopt's variables are [z; t].
    fn phase1(&self) -> bool {
        self.mode == Mode::Phase1
    }

    /// Number of nonlinear equality rows h handed to NLopt.
    fn num_h(&self) -> usize {
        match self.mode {
            Mode::Relaxation => 0,
            _ => self.problem.num_nonlinear_eq(),
        }
    }

    /// Number of nonlinear inequality rows g handed to NLopt.
    fn num_g(&self) -> usize {
        match self.mode {
            Mode::Relaxation => 0,
            _ => self.problem.num_nonlinear(),
        }
    }

    /// Number of equality rows handed to NLopt.
    pub fn num_eq(&self) -> usize {
        self.layout.eq_a.nrows() + self.num_h()
    }

    /// Number of inequality rows handed to NLopt.
    pub fn num_ineq(&self) -> usize {
        self.layout.inequalities(self.phase1()).0.nrows() + self.num_g()
    }

    /// Completed SQP iterations so far.
    pub fn iterations(&self) -> usize {
        (self.grad_evals.get() - self.rejected.get()).saturating_sub(1)
    }

    fn running(&self) -> bool {
        self.halt.get() == Halt::Running
    }

    fn fail(&self) {
        self.halt.set(Halt::CallbackFailed);
    }

    /// Iteration bookkeeping on entry to the objective; false when the cap halts the run.
    fn count(&self, bufs: &mut Buffers, x: &[f64], want_grad: bool) -> bool {
        if want_grad {
            if self.last_was_grad.get() && self.grad_evals.get() > 0 {
                let Buffers {
                    candidate,
                    last_good,
                    ..
                } = bufs;
                last_good.copy_from(candidate);
                let v = self.point_violation.get();
                if v <= self.row_tol {
                    self.stall_reference.set(f64::INFINITY);
                    self.stalled_for.set(0);
                } else if v <= 0.5 * self.stall_reference.get() {
                    self.stall_reference.set(v);
                    self.stalled_for.set(0);
                } else {
                    self.stalled_for.set(self.stalled_for.get() + 1);
                }
                if self.stalled_for.get() >= STALL_ITERATIONS && !self.phase1() {
                    self.halt.set(Halt::Stalled);
                    return false;
                }
            }
            if self.grad_evals.get() - self.rejected.get() > self.max_iter {
                self.halt.set(Halt::IterationCap);
                return false;
            }
            self.grad_evals.set(self.grad_evals.get() + 1);
            bufs.candidate.rows_mut(0, x.len()).copy_from_slice(x);
        } else if self.last_was_grad.get() {
            self.rejected.set(self.rejected.get() + 1);
        }
        self.last_was_grad.set(want_grad);
        self.point_violation.set(0.0);
        true
    }

    /// The objective (see the module docs).
    pub fn objective(&self, x: &[f64], mut grad: Option<&mut [f64]>) -> f64 {
        if let Some(gr) = grad.as_deref_mut() {
            gr.fill(0.0);
        }
        if !self.running() {
            return HALT_VALUE;
        }
        let Ok(mut bufs) = self.bufs.try_borrow_mut() else {
            self.fail();
            return HALT_VALUE;
        };
        if !self.count(&mut bufs, x, grad.is_some()) {
            return HALT_VALUE;
        }
        let n = self.layout.n;
        if self.phase1() {
            if let Some(gr) = grad {
                gr[n] = 1.0;
            }
            return x[n];
        }
        let (problem, layout) = (self.problem, self.layout);
        let Buffers { z, pz, grad_f, .. } = &mut *bufs;
        let w = DVectorView::from_slice(&x[..n], n);
        pz.gemv(1.0, &layout.p, &w, 0.0);
        let mut value = 0.5 * w.dot(pz) + layout.q.dot(&w);
        // Only unscaled problems carry a nonlinear term (see `layout`): there x = z.
        let nonlinear = problem.has_nonlinear_objective();
        if nonlinear {
            z.copy_from(&w);
            match problem.nonlinear_objective(z, grad_f) {
                Ok(f) => value += f,
                Err(_) => value = f64::NAN,
            }
        }
        let mut finite = value.is_finite();
        if let Some(gr) = grad {
            for j in 0..n {
                let extra = if nonlinear { grad_f[j] } else { 0.0 };
                gr[j] = pz[j] + layout.q[j] + extra;
                finite &= gr[j].is_finite();
            }
            if !finite {
                gr.fill(0.0);
            }
        }
        if finite {
            value
        } else {
            self.fail();
            HALT_VALUE
        }
    }

    /// Equalities [A_eq z − b_eq; h(z)] = 0.
    pub fn equalities(&self, out: &mut [f64], x: &[f64], mut grad: Option<&mut [f64]>) {
        out.fill(0.0);
        if let Some(gr) = grad.as_deref_mut() {
            gr.fill(0.0);
        }
        if !self.running() {
            return;
        }
        let (a, b) = (&self.layout.eq_a, &self.layout.eq_b);
        let dim = x.len();
        linear_rows(a, b, x, out, grad.as_deref_mut());
        if self.num_h() > 0 {
            let Ok(mut bufs) = self.bufs.try_borrow_mut() else {
                return self.fail();
            };
            let Buffers {
                z, h, jac_h, jac_w, ..
            } = &mut *bufs;
            self.load_z(z, x);
            if self.problem.nonlinear_eq(z, h, jac_h).is_err() {
                return self.fail_rows(out, grad);
            }
            let jac = self.jacobian(jac_h, jac_w, grad.is_some());
            nonlinear_rows(h, jac, 1.0, a.nrows(), dim, out, grad.as_deref_mut());
        }
        self.check(out, grad, true);
    }

    /// Inequalities [A_in z − b_in; −g(z)] ≤ 0 (minus t in phase 1).
    pub fn inequalities(&self, out: &mut [f64], x: &[f64], mut grad: Option<&mut [f64]>) {
        out.fill(0.0);
        if let Some(gr) = grad.as_deref_mut() {
            gr.fill(0.0);
        }
        if !self.running() {
            return;
        }
        let (a, b) = self.layout.inequalities(self.phase1());
        linear_rows(a, b, x, out, grad.as_deref_mut());
        let dim = x.len();
        if self.num_g() > 0 {
            let Ok(mut bufs) = self.bufs.try_borrow_mut() else {
                return self.fail();
            };
            let Buffers {
                z, g, jac_g, jac_w, ..
            } = &mut *bufs;
            self.load_z(z, x);
            if self.problem.nonlinear(z, g, jac_g).is_err() {
                return self.fail_rows(out, grad);
            }
            let jac = self.jacobian(jac_g, jac_w, grad.is_some());
            nonlinear_rows(g, jac, -1.0, a.nrows(), dim, out, grad.as_deref_mut());
        }
        if self.phase1() {
            let n = self.layout.n;
            for (k, c) in out.iter_mut().enumerate() {
                *c -= x[n];
                if let Some(gr) = grad.as_deref_mut() {
                    gr[k * dim + n] = -1.0;
                }
            }
        }
        self.check(out, grad, false);
    }

    /// z of NLopt's variables x: z = T w when scaled, else the first n entries.
    fn load_z(&self, z: &mut DVector<f64>, x: &[f64]) {
        let n = self.layout.n;
        let w = DVectorView::from_slice(&x[..n], n);
        if self.layout.scaled {
            z.gemv(1.0, &self.layout.to_z, &w, 0.0);
        } else {
            z.copy_from(&w);
        }
    }

    /// The Jacobian in NLopt's variables: J T (into `scratch`) when scaled, else J itself.
    fn jacobian<'b>(
        &self,
        jac: &'b DMatrix<f64>,
        scratch: &'b mut DMatrix<f64>,
        wanted: bool,
    ) -> &'b DMatrix<f64> {
        if !(self.layout.scaled && wanted) {
            return jac;
        }
        if scratch.shape() != jac.shape() {
            *scratch = DMatrix::zeros(jac.nrows(), jac.ncols());
        }
        scratch.gemm(1.0, jac, &self.layout.to_z, 0.0);
        scratch
    }

    fn fail_rows(&self, out: &mut [f64], grad: Option<&mut [f64]>) {
        out.fill(0.0);
        if let Some(gr) = grad {
            gr.fill(0.0);
        }
        self.fail();
    }

    /// Reject non-finite rows; record the worst violation (|c| for equalities, c⁺ otherwise).
    fn check(&self, out: &mut [f64], grad: Option<&mut [f64]>, equality: bool) {
        let finite = out.iter().all(|v| v.is_finite())
            && !grad
                .as_deref()
                .is_some_and(|g| g.iter().any(|v| !v.is_finite()));
        if !finite {
            return self.fail_rows(out, grad);
        }
        let so_far = Violation {
            sum: 0.0,
            max: self.point_violation.get(),
        };
        let worst = if equality {
            so_far.equalities(out.iter())
        } else {
            so_far.at_most_zero(out.iter())
        };
        self.point_violation.set(worst.max);
    }
}

/// `out[r] = a_r · x − b_r` and row r of the Jacobian is a_r (x: NLopt's variables).
fn linear_rows(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    x: &[f64],
    out: &mut [f64],
    mut grad: Option<&mut [f64]>,
) {
    let n = a.ncols();
    let dim = x.len();
    let w = DVectorView::from_slice(&x[..n], n);
    for r in 0..a.nrows() {
        out[r] = a.row(r).transpose().dot(&w) - b[r];
        if let Some(gr) = grad.as_deref_mut() {
            for j in 0..n {
                gr[r * dim + j] = a[(r, j)];
            }
        }
    }
}

/// Rows m0.. of `out` = sign · values, of the Jacobian = sign · jac.
fn nonlinear_rows(
    values: &DVector<f64>,
    jac: &DMatrix<f64>,
    sign: f64,
    m0: usize,
    dim: usize,
    out: &mut [f64],
    mut grad: Option<&mut [f64]>,
) {
    for k in 0..values.len() {
        out[m0 + k] = sign * values[k];
        if let Some(gr) = grad.as_deref_mut() {
            for j in 0..jac.ncols() {
                gr[(m0 + k) * dim + j] = sign * jac[(k, j)];
            }
        }
    }
}

/// Objective callback in the nlopt crate's signature.
pub(super) fn objective_fn(x: &[f64], grad: Option<&mut [f64]>, eval: &mut &Eval<'_>) -> f64 {
    eval.objective(x, grad)
}

/// Equality callback in the nlopt crate's signature.
pub(super) fn equality_fn(
    out: &mut [f64],
    x: &[f64],
    grad: Option<&mut [f64]>,
    eval: &mut &Eval<'_>,
) {
    eval.equalities(out, x, grad);
}

/// Inequality callback in the nlopt crate's signature.
pub(super) fn inequality_fn(
    out: &mut [f64],
    x: &[f64],
    grad: Option<&mut [f64]>,
    eval: &mut &Eval<'_>,
) {
    eval.inequalities(out, x, grad);
}
