//! Backend `osqp-linearised`: the nonlinear constraints linearised, each convex QP solved by
//! OSQP (ADMM), re-linearised until the nonlinear constraints hold.
//!
//! # Method
//!
//! **Relaxation first.** With nonlinear rows present, the first QP drops them (their bounds
//! infinite). If its optimum satisfies them to `feas_tol`, it is the NLP's *global* optimum (the
//! relaxation's feasible set contains the NLP's) and is returned after one QP: the common case
//! of an inactive barrier, whatever the nonconvexity elsewhere.
//!
//! **Starts.** Otherwise the problem is nonconvex (the barrier) and has several local optima; a
//! warm start from the previous step's z can reach a different one than z = 0. The iteration
//! runs from two starts, the given one and z_0 = 0, in the order `SolverSettings::start` sets
//! ([`truss_opt::StartPolicy`]; the given start first by default), the second only when the
//! first run does not solve (within the `max_iter` QPs left). With `StartPolicy::ZeroFirst`
//! the command is a function of the state and warm and cold solves agree whenever z = 0
//! solves. `start` warm-starts OSQP either way.
//! Problems without nonlinear rows are convex: one QP, warm-started from `start`.
//!
//! **Linearisation.** At iterate z_k the NLP
//! min F(z) = ½zᵀPz + qᵀz s.t. A_eq z = b_eq, A_in z ≤ b_in, g(z) ≥ 0, h(z) = 0 is replaced by
//! the convex QP in z (d = z − z_k)
//!
//! ```text
//! min ½zᵀPz + qᵀz + ½dᵀ(W_k + ρ_k I)d   s.t.  A_eq z = b_eq,  A_in z ≤ b_in,
//!                                           g(z_k) + J_g(z_k) d ≥ 0,  h(z_k) + J_h(z_k) d = 0,
//! ```
//!
//! handed to OSQP as l ≤ A z ≤ u with the rows stacked [A_eq; A_in; J_g; J_h]. Nonlinear
//! equalities h are linearised exactly like g. A nonlinear objective term f is refused
//! ([`truss_opt::OptError::Unsupported`]).
//!
//! **Proximal metric W_k.** The linearisation drops the curvature of g. Near the rigidity
//! boundary that curvature dominates: P = 2RᵀR is smallest exactly along the critical singular
//! direction, so the plain iteration (W = 0) overshoots along the curved constraint and
//! zigzags. W_k models the dropped term Σ_j y_j ∇²c_j
//! (y: the QP's multipliers): H_k = P + W_k is updated after every accepted step s by Powell's
//! damped BFGS formula with y_L = P s + (J(z + s) − J(z))ᵀy, starting from W_0 = 0
//! (`model::CurvatureMetric`). It costs no extra evaluations, keeps H positive semidefinite (a
//! convex QP), and gives superlinear convergence (docs/solvers/osqp-linearised.md compares it
//! with a finite-difference model). The proximal terms vanish at a fixed point, so they change the path, not the solution.
//!
//! **Safeguard: ℓ1-merit line search with a Levenberg–Marquardt weight ρ.** With
//! φ = F + μV (V the sum of all constraint violations; μ = 1.1‖y‖∞ at a feasible z_k, else by
//! Powell's rule μ_k = max(1.1‖y‖∞, ½(μ_{k−1} + 1.1‖y‖∞))) the full step is accepted when its
//! actual merit decrease is at least 0.1 of the model's,
//! pred = μV(z_k) − ∇F(z_k)ᵀd − ½dᵀ(P + W_k)d, or when it is no worse in both F and the worst
//! violation (violation allowed up to `feas_tol`): near the solution the O(‖d‖²) violation the
//! curvature adds would otherwise reject good steps (the Maratos effect). Otherwise the step is
//! halved until the Armijo condition φ(z_k + td) ≤ φ(z_k) + 10⁻⁴·t·(∇Fᵀd − μV) holds (at most
//! 30 halvings) and ρ is raised tenfold (from ρ₀ = 1e-3·max|P_ii| to at most ρ_max = 10⁶ρ₀);
//! a full step with ratio ≥ 0.75 lowers it tenfold (to 0 below ρ₀).
//!
//! **Elastic mode.** A linearisation can be inconsistent although the NLP is feasible (the
//! model is local). When OSQP reports the QP primal infeasible and there are g rows (and no h
//! rows), the step comes from the elastic QP instead: one slack s_j ≥ 0 per g row,
//! g(z_k) + J_g d + s ≥ 0, cost + 10³·max(1, ‖∇F(z_0)‖∞)·Σs, in a second cached workspace.
//!
//! **Convergence.** A full step is accepted, every row (linear and nonlinear) holds to
//! `feas_tol`, and the NLP's KKT residual at z_{k+1} is below `opt_tol`. The QP's stationarity
//! is exact for the model at z_k, so that residual is ‖(J(z_{k+1}) − J(z_k))ᵀy − (W_k + ρ_k I)d‖∞
//! together with the complementarity max_j |y_j c_j(z_{k+1})|; or, with ρ = 0, the step is
//! small (‖d‖∞ ≤ `step_tol`·max(1, ‖z‖∞)). Without nonlinear rows one QP is the answer.
//!
//! **QP accuracy.** OSQP runs at eps 1e-6 with polishing, which solves the KKT system of the
//! active set ADMM has identified exactly; the result is checked independently (primal, scaled
//! dual and complementarity residuals ≤ 1e-9, `qp::QpData::error`) and, if it fails, re-solved
//! from there at eps 1e-9 (`eps_refine`). From [`SPARSE_MIN_VARS`] variables on the polish is
//! regularised by δ = 1e-10 with 50 refinement steps (OSQP's 1e-6 and 10 below): large truss
//! steps are small and ill-conditioned, and at the defaults the polish did not converge
//! (`qp/workspace.rs`).
//!
//! **Status mapping.** [`Status::Solved`]: converged (or the relaxation was feasible), the last
//! QP Solved and checked. [`Status::AlmostSolved`]: the same with the last QP SolvedInaccurate
//! or failing the check. [`Status::Infeasible`]: inconsistent linear equalities (least-squares
//! residual of A_eq z = b_eq, before any QP: by a dense SVD, or on large problems by
//! refinement on a sparse Cholesky factor of A_eq A_eqᵀ + δI, [`Staging`]); OSQP PrimalInfeasible(Inaccurate) on the
//! relaxation or on a QP without an elastic form (inconsistent linear rows, or h rows).
//! [`Status::IterationLimit`]: `max_iter` QPs, or OSQP MaxIterationsReached /
//! TimeLimitReached on one QP. [`Status::NumericalFailure`]: OSQP DualInfeasible (unbounded
//! QP) or NonConvex, NaN from a callback or from OSQP, a failed line search, or a panic inside
//! the osqp wrapper (it panics on C error codes; caught); also a local infeasibility of the
//! nonlinear rows — the violation, above 1e3·`feas_tol`, fell by less than 1 % over 10
//! accepted steps, or no step length decreases the merit from a point that violates the
//! constraints — which is a stationary point of the violation, not a proof that the
//! nonconvex rows cannot hold elsewhere, so it is never reported as `Infeasible`.
//!
//! **Reuse.** The OSQP workspace is kept between calls and updated in place (P, q, A, l, u)
//! while the shape (n and the row counts) is unchanged and the stored sparsity pattern covers
//! the new data; the pattern only grows (union). The nonlinear rows are stored dense. With
//! nonlinear rows, H is stored dense on small problems, so the iterations never change the
//! pattern; from [`SPARSE_MIN_VARS`] variables on ([`Staging`]) it is stored by the nonzeros
//! of P and the diagonal, so the KKT factor stays sparse, and the workspace is set up again
//! (with the union) when the curvature metric fills H. The primal is warm-started
//! from `start`, the dual from the previous call's final y.
//!
//! **Multipliers.** OSQP's y of the last QP (KKT Hx + c + Aᵀy = 0) mapped to the convention of
//! [`truss_opt::Multipliers`]: y_eq = y, y_in = max(y, 0), y_g = max(−y, 0); the multipliers
//! of h are not reported (the struct has no field for them).

mod consistency;
mod iteration;
mod model;
mod qp;

use nalgebra::{DMatrix, DVector};
use truss_opt::{
    CscMatrix, NlpProblem, NlpSolver, RawSolution, Result, SolverSettings, StartPolicy, Status,
};

use crate::catalogue::OSQP_LINEARISED;
use consistency::{SparseEqualityCheck, Verdict};
use iteration::{raw, Relaxation};
use model::{dense_equalities_consistent, symmetric_upper, CurvatureMetric, NonlinearEval};
use qp::{sym_upper_mul, HessianPattern, QpData, QpWorkspace, Shape};

/// From this many variables on, [`Staging::Auto`] stages the QPs sparse: the same threshold as
/// the truss's own dense/sparse decision ([`truss_model::SPARSE_MIN_COORDS`]; a truss step has
/// one variable per coordinate), so the presets (testbed, octahedron) keep the dense path bit
/// for bit.
pub const SPARSE_MIN_VARS: usize = truss_model::SPARSE_MIN_COORDS;

/// How the QPs are handed to OSQP and how the equalities' consistency is checked
/// (docs/solvers/osqp-linearised.md, items 1 and 10).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Staging {
    /// [`Staging::Sparse`] from [`SPARSE_MIN_VARS`] variables on, [`Staging::Dense`] below.
    #[default]
    Auto,
    /// H stored dense once there are nonlinear rows (every QP of a call is an in-place update,
    /// the KKT factor is dense), consistency by a dense SVD of A_eq.
    Dense,
    /// P, A_eq and A_in read through the CSC accessors only ([`NlpProblem::p_csc`] …), the QP
    /// staged in CSC: H stored by its nonzeros and its diagonal (set up again, with the union,
    /// when the curvature metric fills it; W is implicit until then, so a barrier-free step
    /// forms no n × n matrix), consistency by refinement on a sparse Cholesky factor of
    /// A_eq A_eqᵀ + δI, falling back to the SVD when that does not decide.
    Sparse,
}

impl Staging {
    /// Whether `n` variables take the sparse path.
    pub fn is_sparse(self, n: usize) -> bool {
        match self {
            Staging::Auto => n >= SPARSE_MIN_VARS,
            Staging::Dense => false,
            Staging::Sparse => true,
        }
    }
}

/// Settings specific to this backend (the common ones are [`SolverSettings`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OsqpLinearisedOptions {
    /// OSQP's `eps_abs` = `eps_rel` of the first solve of each QP, whose polished solution is
    /// exact when ADMM has identified the active set. Default 1e-6.
    pub eps: f64,
    /// OSQP's `eps_abs` = `eps_rel` of the second solve, when the first failed the independent
    /// check. Default 1e-9, far below `feas_tol`, so that the 1e-6 verification and the 1e-6
    /// objective agreement hold although ADMM is first-order.
    pub eps_refine: f64,
    /// Tolerance of the independent check of a QP solution (primal, scaled dual and
    /// complementarity residuals). Default 1e-9.
    pub qp_tol: f64,
    /// OSQP's infeasibility tolerances `eps_prim_inf` = `eps_dual_inf`. Default 1e-6.
    pub eps_inf: f64,
    /// ADMM iteration cap of one OSQP solve. Default 50 000.
    pub admm_max_iter: u32,
    /// Relative step length below which the unweighted (ρ = 0) iteration has converged.
    /// Default 1e-9.
    pub step_tol: f64,
    /// Dense or sparse staging of the QPs (and of the equality pre-check). Default
    /// [`Staging::Auto`]: by size.
    pub staging: Staging,
}

impl Default for OsqpLinearisedOptions {
    fn default() -> Self {
        Self {
            eps: 1e-6,
            eps_refine: 1e-9,
            qp_tol: 1e-9,
            eps_inf: 1e-6,
            admm_max_iter: 50_000,
            step_tol: 1e-9,
            staging: Staging::Auto,
        }
    }
}

/// Sequential linearisation of g and h with OSQP QP subproblems (module docs: the method).
#[derive(Debug)]
pub struct OsqpLinearised {
    settings: SolverSettings,
    options: OsqpLinearisedOptions,
    qp: QpWorkspace,
    data: QpData,
    /// The elastic QP's workspace and data (used when a linearisation is inconsistent).
    elastic_qp: QpWorkspace,
    elastic_data: QpData,
    /// Symmetrised P (dense staging; 0 × 0 on the sparse path).
    p_sym: DMatrix<f64>,
    /// Sparse staging: the upper triangle of the symmetrised P with every diagonal entry
    /// stored, and the positions of the diagonal entries in its values.
    p_upper: CscMatrix,
    p_diag: Vec<usize>,
    /// Proximal metric W_k.
    metric: CurvatureMetric,
    /// Whether the OSQP workspace holds this call's QP (then it is updated, not loaded).
    loaded: bool,
    /// Nonlinear rows at z_k and at the trial point.
    current: NonlinearEval,
    trial: NonlinearEval,
    /// Whether this call stages sparse ([`Staging::is_sparse`]).
    sparse: bool,
    /// The sparse equality pre-check and its symbolic analysis.
    eq_check: SparseEqualityCheck,
}

impl OsqpLinearised {
    /// With the given common settings and default [`OsqpLinearisedOptions`].
    pub fn new(settings: SolverSettings) -> Self {
        Self::with_options(settings, OsqpLinearisedOptions::default())
    }

    /// With the given common and backend settings.
    pub fn with_options(settings: SolverSettings, options: OsqpLinearisedOptions) -> Self {
        Self {
            settings,
            options,
            qp: QpWorkspace::default(),
            data: QpData::default(),
            elastic_qp: QpWorkspace::default(),
            elastic_data: QpData::default(),
            p_sym: DMatrix::zeros(0, 0),
            p_upper: CscMatrix::default(),
            p_diag: Vec::new(),
            metric: CurvatureMetric::default(),
            loaded: false,
            current: NonlinearEval::default(),
            trial: NonlinearEval::default(),
            sparse: false,
            eq_check: SparseEqualityCheck::default(),
        }
    }

    /// The backend settings in force.
    pub fn options(&self) -> &OsqpLinearisedOptions {
        &self.options
    }

    /// ADMM iterations summed over the OSQP solves of the last call (the reported
    /// `iterations` count QPs).
    pub fn last_admm_iterations(&self) -> usize {
        self.qp.admm_iterations
    }

    /// How many OSQP workspaces have been set up (every other QP was an in-place update).
    pub fn setups(&self) -> usize {
        self.qp.setups
    }

    /// How H is staged for a QP with nonlinear rows (the relaxation, the iterations and the
    /// elastic QP) in this call.
    fn h_pattern(&self) -> HessianPattern {
        if self.sparse {
            HessianPattern::NonzerosAndDiagonal
        } else {
            HessianPattern::Dense
        }
    }

    /// The pre-check of A_eq z = b_eq: the dense SVD on the dense path; on the sparse one the
    /// refinement of [`consistency`], the SVD only when that does not decide.
    /// On the sparse path A_eq is read in CSC ([`NlpProblem::a_eq_csc`]), densified only for
    /// the SVD fallback.
    fn equalities_consistent(&mut self, problem: &dyn NlpProblem) -> bool {
        let (b, tol) = (problem.b_eq(), self.settings.feas_tol);
        if !self.sparse {
            return dense_equalities_consistent(problem.a_eq(), b, tol);
        }
        let a = problem.a_eq_csc();
        match self.eq_check.check_csc(&a, b, tol) {
            Verdict::Consistent => true,
            Verdict::Inconsistent => false,
            Verdict::Undecided => dense_equalities_consistent(&a.to_dense(), b, tol),
        }
    }

    /// Size the staging for this call and load the linear rows: dense, or on the sparse path
    /// from the CSC accessors (no n × n matrix: H's base is P's upper triangle, W is implicit).
    fn resize(&mut self, problem: &dyn NlpProblem, s: Shape) {
        self.current.resize(s);
        self.trial.resize(s);
        if self.sparse {
            self.data.resize_sparse(s);
            self.data.load_linear(problem);
            self.p_sym = DMatrix::zeros(0, 0);
            (self.p_upper, self.p_diag) = symmetric_upper(&problem.p_csc());
            self.metric.reset_sparse(s.n);
            return;
        }
        self.data.resize(s);
        self.data.load_linear(problem);
        let p = problem.p();
        self.p_sym = (p + p.transpose()) * 0.5;
        self.metric.reset(s.n);
    }

    /// P z: the problem's dense P, or on the sparse path its symmetrised upper triangle.
    fn p_times(&self, problem: &dyn NlpProblem, z: &DVector<f64>) -> DVector<f64> {
        if self.sparse {
            sym_upper_mul(&self.p_upper, z)
        } else {
            problem.p() * z
        }
    }

    /// F(z) = ½zᵀPz + qᵀz, as [`OsqpLinearised::p_times`] reads P.
    fn objective(&self, problem: &dyn NlpProblem, z: &DVector<f64>) -> f64 {
        if self.sparse {
            model::objective_sparse(&self.p_upper, problem.q(), z)
        } else {
            model::objective(problem, z)
        }
    }

    /// max_i |P_ii|.
    fn p_diag_max(&self, problem: &dyn NlpProblem) -> f64 {
        if self.sparse {
            self.p_diag
                .iter()
                .fold(0.0_f64, |w, &k| w.max(self.p_upper.nzval[k].abs()))
        } else {
            let p = problem.p();
            (0..p.nrows()).fold(0.0_f64, |w, i| w.max(p[(i, i)].abs()))
        }
    }
}

impl OsqpLinearised {
    /// One more run from `z0` after `failed` (unless it solved or used the `budget`): its
    /// answer when it solves, otherwise `failed`; the iterations of both are counted.
    fn retry(
        &mut self,
        problem: &dyn NlpProblem,
        z0: &DVector<f64>,
        budget: usize,
        failed: RawSolution,
        proximal: bool,
    ) -> Result<RawSolution> {
        let used = failed.iterations;
        if failed.status.is_solved() || used >= budget {
            return Ok(failed);
        }
        let retry = self.iterate(problem, z0, budget - used, proximal)?;
        Ok(if retry.status.is_solved() {
            RawSolution {
                iterations: used + retry.iterations,
                ..retry
            }
        } else {
            RawSolution {
                iterations: used + retry.iterations,
                ..failed
            }
        })
    }
}

impl NlpSolver for OsqpLinearised {
    fn name(&self) -> &str {
        OSQP_LINEARISED
    }
    fn settings(&self) -> &SolverSettings {
        &self.settings
    }
    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution> {
        let s = self.validate(problem, start)?;
        self.qp.admm_iterations = 0;
        self.loaded = false;
        if s.n == 0 {
            return Ok(raw(start, Status::Solved, 0, None));
        }
        self.sparse = self.options.staging.is_sparse(s.n);
        if !self.equalities_consistent(problem) {
            return Ok(raw(start, Status::Infeasible, 0, None));
        }
        self.resize(problem, s);
        if s.nonlinear_rows() == 0 {
            return self.iterate(problem, start, self.settings.max_iter, false);
        }
        if self.settings.max_iter == 0 {
            return Ok(raw(start, Status::IterationLimit, 0, None));
        }
        match self.solve_relaxation(problem, start)? {
            Relaxation::Optimal(status) => {
                let x = DVector::from_column_slice(&self.data.x);
                return Ok(raw(&x, status, 1, Some(self.multipliers())));
            }
            Relaxation::Infeasible => return Ok(raw(start, Status::Infeasible, 1, None)),
            Relaxation::Violates | Relaxation::Unavailable => {}
        }
        // Nonconvex: iterate from the start `SolverSettings::start` names first (the given
        // one by default, module docs), from the other only if that fails.
        let budget = self.settings.max_iter - 1;
        let zero = DVector::zeros(s.n);
        let (a, b) = match self.settings.start {
            StartPolicy::Given => (start, &zero),
            StartPolicy::ZeroFirst => (&zero, start),
        };
        let mut result = self.iterate(problem, a, budget, false)?;
        if a != b {
            result = self.retry(problem, b, budget, result, false)?;
        }
        if result.status != Status::Infeasible {
            // The recovery run (module docs) from the zero start, with the proximal weight.
            result = self.retry(problem, &zero, budget, result, true)?;
        }
        result.iterations += 1;
        Ok(result)
    }
}

#[cfg(test)]
mod sparse_tests;
#[cfg(test)]
mod tests;
