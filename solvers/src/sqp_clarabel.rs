//! Backend `sqp-clarabel`: sequential quadratic programming, each QP solved by Clarabel or,
//! where the answer can be proven, by a direct active-set solve (**Active set** below).
//!
//! At an iterate z the step comes from the QP in the new point z⁺ = z + d
//!
//! min ½ z⁺ᵀ H z⁺ + (∇F(z) − H z)ᵀ z⁺
//! s.t. A_eq z⁺ = b_eq,  A_in z⁺ ≤ b_in,  g(z) + ∇g(z)(z⁺ − z) ≥ 0,  h(z) + ∇h(z)(z⁺ − z) = 0,
//!
//! F(z) = ½zᵀPz + qᵀz + f(z), H = P + B, and B approximates the curvature of the nonlinear
//! terms of the Lagrangian (Powell-damped BFGS on H seeded with the exact P, module `bfgs`).
//! B starts at 0 when P is positive definite on the null space of A_eq (every truss step),
//! otherwise at I. No other regularisation is used (Clarabel accepts a semidefinite H), except
//! max(1, ‖H‖)·I, added once, if a QP comes out unbounded.
//!
//! **Sparse problems** ([`truss_opt::NlpProblem::is_sparse`], the large-truss storage). BFGS
//! fills H, and a dense H makes Clarabel's KKT factor dense: on strip-101 (306 variables) one
//! barrier-binding solve took 0.3 s, nearly all in factorising that dense block. So for the
//! first [`SPARSE_CURVATURE_FREE_ITERS`] iterations of a run on a sparse problem without a
//! nonlinear objective term, B stays at its initial value (H = P, or P + I): the QP then uses
//! the objective's exact Hessian and the linearised constraints, and its KKT matrix keeps P's
//! sparsity. The constraints' curvature is left out, so the local rate is linear instead of
//! superlinear, with a contraction set by the barrier's multiplier times its curvature over P
//! (small on truss steps: the measured iteration counts did not change). If a run has not
//! ended by then, the damped BFGS update starts (from H₀) and H is dense from there on, as
//! on dense problems. On strip-101's near-boundary step: 0.30 s → 0.05 s, 4 iterations
//! both ways (docs/performance.md, "Seventh round").
//!
//! **Phase 0.** (a) Without a nonlinear objective term, the first QP is the convex relaxation
//! min ½zᵀPz + qᵀz s.t. the linear rows. For a linear-only problem it is the problem (one
//! iteration). Otherwise, if its minimiser also satisfies the nonlinear rows and the KKT
//! test, it is a global minimiser and is returned, whatever the start. (b) Otherwise a start
//! that violates the linear rows is projected onto them (min ½‖z − start‖², not counted as an
//! iteration), so every iterate satisfies the linear rows exactly. (c) A nonzero start is
//! replaced by the projected zero vector when that violates the nonlinear rows less, or as
//! little with a lower objective.
//!
//! **Fast path.** Before phase 0a, the equality-constrained QP (the linear equalities alone)
//! is solved directly by two Cholesky factorisations; when its solution leaves every linear
//! inequality and every nonlinear row (the barrier) inactive with a margin, and passes the
//! KKT test, it is the unique global minimiser of the whole problem and is returned without
//! calling Clarabel (the proof is in module `fast`). Otherwise the method above runs
//! unchanged. It applies without a nonlinear objective term or nonlinear equalities, below
//! 100 variables (dense, it is slower than Clarabel's sparse solve beyond: strip-101, 306
//! variables, 31.7 ms against 18.5 ms), i.e. on the small trusses' steps where the barrier
//! does not bind.
//!
//! **Active set.** On dense problems below 100 variables, every regular QP (the second-order
//! correction's included) is first solved directly: a working set of inequality rows is taken
//! as equalities and the equality-constrained QP solved by the fast path's Schur-complement
//! solve; a row of the set with a negative multiplier leaves it, the most violated row
//! outside joins it, at most 8 solves per QP. The working set starts each run empty and is
//! carried from one QP to the next, so once the barrier's row has joined it, the later
//! iterations of a barrier-binding step take one solve each. An answer is accepted only when
//! the QP is proven strictly convex on its feasible set (a Cholesky factorisation) and the
//! answer satisfies the QP's KKT conditions to rounding; it is then the QP's unique minimiser
//! (the proof is in module `active`). Otherwise Clarabel solves the QP, as before. The elastic
//! QP, the relaxation and the projection always go to Clarabel. The direct answer is exact
//! where Clarabel's is an interior-point approximation (residuals 1e-10), so the iterates
//! differ from a Clarabel-only run at about that level (measured on 96 barrier-binding
//! conformance scenarios: where both end Solved, ẋ within 8.4e-8 relative and the objective
//! within 8.8e-12, the same iteration count in 67 of 68; 72 Solved against 69;
//! `tests/tests/sqp_active_set.rs`).
//! [`SqpClarabel::with_active_set`] turns it off.
//!
//! **Globalisation.** Backtracking Armijo search on the ℓ1 merit φ = F + ρ‖c(z)‖₁, with
//! ρ ≥ 1.5 max|y| and large enough for d to descend on φ. One second-order correction (the
//! QP re-solved with the nonlinear rows evaluated at z + d) counters the Maratos effect. The
//! multipliers are the QP's (Clarabel's duals z, or the direct solve's), in the sign convention of
//! [`truss_opt::Multipliers`].
//!
//! **Recovery run.** When the run (and the second start, if any) ends
//! neither solved nor `Infeasible` with iterations left, one more run starts from the phase-0
//! start with H₀ + μI, μ = max|P_ij|, a proximal term that keeps the early steps short; its
//! answer is taken only if solved. It recovers steps where the unweighted first step jumps
//! across a discontinuity of the barrier row (the kinematic prediction's realisation changes
//! branch) and the run then stalls at the edge of that region, feasible but not stationary
//! (docs/solvers/sqp-clarabel.md).
//!
//! **Infeasibility.** If the linearisation is inconsistent (Clarabel's certificate) or nearly
//! so (multipliers above ρ_e = 1e5·max(1, ‖∇F‖∞)), the nonlinear rows are relaxed by ℓ1
//! elastic slacks costing ρ_e each (a second, separately cached QP). Two things end
//! [`Status::Infeasible`](truss_opt::Status::Infeasible). First, linear rows that cannot hold: a certificate of a QP on the
//! linear rows, or, if Clarabel fails, a least-squares residual of A_eq z = b_eq. Second, an
//! elastic iteration with positive slacks that stops moving, or whose ℓ1 violation stops
//! falling for 10 iterations. The second case is a local conclusion, as for any SQP.
//!
//! **Convergence.** ‖∇F + A_eqᵀy_eq + A_inᵀy_in − ∇gᵀy_g + ∇hᵀy_h‖∞ ≤ `opt_tol`,
//! complementarity max|y·slack| ≤ `opt_tol` and every constraint within `feas_tol`, all
//! measured from the problem data at the new iterate. Clarabel itself runs to gaps of 1e-11
//! and residuals of 1e-10 (`qp::clarabel_settings`). If the steps vanish first (for three
//! iterations), the result is AlmostSolved when within 1e3·`opt_tol` and `kkt_tol` (the
//! verification's stationarity tolerance, so that the claim is never one it refuses); that happens at
//! optima on coalescing singular values, where the barrier is not smooth.
//!
//! **Reuse.** The three Clarabel solvers (regular, elastic, linear rows) are kept together
//! with their sparsity patterns. A pattern only grows (the union of every nonzero seen), so on
//! steps of one shape the data are overwritten in place and no setup or symbolic
//! factorisation is repeated. The multipliers of nonlinear equalities are not reported,
//! because [`truss_opt::Multipliers`] has no field for them.

mod active;
mod bfgs;
mod eval;
mod fast;
pub use fast::SPARSE_FAST_MIN_VARS;
mod input;
mod iteration;
mod qp;
mod step;
mod workspace;

use nalgebra::DVector;
use truss_opt::{NlpProblem, NlpSolver, RawSolution, Result, SolverSettings};

use crate::catalogue::SQP_CLARABEL;
use crate::common::{self, input::Accepts};
use qp::CachedQp;
use workspace::Workspace;

/// SQP with Clarabel QP subproblems. Keeps the Clarabel solvers, the quasi-Newton matrix and
/// every buffer between calls: on problems of identical shape (the controller's steps) no
/// Clarabel setup is repeated once the sparsity pattern has settled.
pub struct SqpClarabel {
    settings: SolverSettings,
    qp: CachedQp,
    elastic: CachedQp,
    linear: CachedQp,
    ws: Workspace,
    /// Solves answered by the fast path (module `fast`).
    fast_path_taken: usize,
    /// Whether the fast path is tried (default true).
    fast_path: bool,
    /// The sparse fast path's symbolic factorisations, reused while the pattern holds.
    fast_symbolic: Option<fast::FastSymbolic>,
    /// The dense fast path's buffers (kept so that a routine step allocates nothing there).
    kkt: fast::KktScratch,
    /// The caller's answer buffers during `solve_raw_into`, filled by `finish`.
    spare: Option<RawSolution>,
    /// Whether the current iteration keeps H at H₀ (module docs, **Sparse problems**).
    curvature_free: bool,
    /// The regular QP's direct active-set solve (module `active`), and whether it is tried.
    active: active::ActiveSetQp,
    /// The same for the linear-rows QPs (relaxation, projection).
    linear_active: active::ActiveSetQp,
    active_set: bool,
    /// Whether the current run tries the direct solve (dense problems below
    /// `fast::FAST_MAX_VARS` variables, with `active_set` on).
    direct_qp: bool,
}

/// Iterations of a run on a sparse problem during which H stays at H₀, so that the QPs stay
/// sparse (module docs, **Sparse problems**).
pub const SPARSE_CURVATURE_FREE_ITERS: usize = 10;

impl std::fmt::Debug for SqpClarabel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SqpClarabel")
            .field("settings", &self.settings)
            .field("qp", &self.qp)
            .field("elastic", &self.elastic)
            .field("linear", &self.linear)
            .finish_non_exhaustive()
    }
}

impl SqpClarabel {
    /// With the given settings.
    pub fn new(settings: SolverSettings) -> Self {
        Self {
            settings,
            qp: CachedQp::new(qp::clarabel_settings()),
            elastic: CachedQp::new(qp::clarabel_settings()),
            linear: CachedQp::new(qp::clarabel_settings()),
            ws: Workspace::empty(),
            fast_path_taken: 0,
            fast_path: true,
            fast_symbolic: None,
            kkt: fast::KktScratch::allocation_free(),
            spare: None,
            curvature_free: false,
            active: active::ActiveSetQp::default(),
            linear_active: active::ActiveSetQp::default(),
            active_set: true,
            direct_qp: false,
        }
    }

    /// With the fast path on (the default) or off; off, every solve runs the full method
    /// (the reference the fast path is tested against).
    pub fn with_fast_path(mut self, on: bool) -> Self {
        self.fast_path = on;
        self
    }

    /// With the regular QP's direct active-set solve on (the default) or off; off, Clarabel
    /// solves every QP (the reference the direct solve is tested against). See **Active set**
    /// above.
    pub fn with_active_set(mut self, on: bool) -> Self {
        self.active_set = on;
        self
    }

    /// QPs so far answered by the direct active-set solve, and those it handed to Clarabel
    /// (regular and linear-rows QPs together; see **Active set** above).
    pub fn active_set_solves(&self) -> (usize, usize) {
        let (a, b) = (self.active.counts(), self.linear_active.counts());
        (a.0 + b.0, a.1 + b.1)
    }

    /// Whether the direct solve is tried on `problem` (dense, below the fast path's size
    /// limit, and on).
    fn direct_dense(&self, problem: &dyn NlpProblem) -> bool {
        self.active_set && !problem.is_sparse() && problem.num_vars() < fast::FAST_MAX_VARS
    }

    /// Solves so far answered by the fast path: the equality-constrained QP solved directly
    /// and accepted, without Clarabel, because it leaves every inequality and the barrier
    /// inactive (see **Fast path** above).
    pub fn fast_path_solves(&self) -> usize {
        self.fast_path_taken
    }

    /// Clarabel setups so far (regular, elastic and linear-rows QPs): a measure of
    /// workspace reuse.
    pub fn clarabel_setups(&self) -> [usize; 3] {
        [
            self.qp.setups(),
            self.elastic.setups(),
            self.linear.setups(),
        ]
    }
}

impl NlpSolver for SqpClarabel {
    fn name(&self) -> &str {
        SQP_CLARABEL
    }
    fn settings(&self) -> &SolverSettings {
        &self.settings
    }
    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution> {
        // b_in may hold +∞ (a row that is dropped) or −∞ (a row that cannot hold).
        let accepts = Accepts {
            no_variables: false,
            infinite_b_ineq: true,
        };
        common::input::check(SQP_CLARABEL, problem, start, accepts)?;
        let keep: Vec<usize> = (0..problem.b_ineq().len())
            .filter(|&i| problem.b_ineq()[i] < f64::INFINITY)
            .collect();
        if !self.ws.fits(problem, &keep) {
            self.ws = Workspace::new(problem, keep);
        }
        let answer = self.run(problem, start);
        self.spare = None;
        Ok(answer)
    }

    /// [`NlpSolver::solve_raw`] with the answer copied into `out`'s vectors (reused when
    /// their lengths fit): the same answer bit for bit, without allocating it.
    fn solve_raw_into(
        &mut self,
        problem: &dyn NlpProblem,
        start: &DVector<f64>,
        out: &mut RawSolution,
    ) -> Result<()> {
        self.spare = Some(std::mem::replace(
            out,
            RawSolution {
                z: DVector::zeros(0),
                status: truss_opt::Status::NumericalFailure,
                iterations: 0,
                multipliers: None,
            },
        ));
        *out = self.solve_raw(problem, start)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests;
