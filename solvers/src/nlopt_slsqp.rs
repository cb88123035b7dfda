//! Backend `nlopt-slsqp`: NLopt's SLSQP (Kraft's sequential least-squares QP, the method the
//! paper used through SciPy), through the nlopt crate (NLopt 2.9).
//!
//! Problem handed to SLSQP (NLopt's conventions, c(x) ≤ 0):
//!
//! min ½zᵀPz + qᵀz + f(z)
//! s.t. [A_eq z − b_eq; h(z)] = 0,  [A_in z − b_in; −g(z)] ≤ 0,  lo ≤ z ≤ hi,
//!
//! where the rows of A_in with a single nonzero become the bounds lo, hi and A_eq is replaced
//! by an equivalent full-rank system when it has redundant rows (see `layout`).
//!
//! **Hessian scaling.** SLSQP's BFGS model of the Lagrangian's Hessian starts at the identity,
//! so on a quadratic objective it spends about one iteration per variable learning P (numbers
//! in docs/solvers/nlopt-slsqp.md). When the objective is exactly quadratic
//! and there are no bounds (every truss step), SLSQP is handed w = Lᵀz with L Lᵀ =
//! P + ρ A_eqᵀA_eq + εI, for which the identity is the exact reduced Hessian: equality-only
//! steps then converge in 2 iterations at any size. The optimum is unchanged (a linear change
//! of variables); [`NloptSlsqp::with_hessian_scaling`] turns it off (SLSQP on z, as SciPy ran
//! it for the paper).
//!
//! **Run.**
//! 1. Preprocessing: inconsistent linear equalities (least-squares residual above feas_tol),
//!    crossed bounds, a violated constant row or b_in = −∞ → [`Status::Infeasible`] without
//!    calling NLopt.
//! 2. Relaxation first: with nonlinear rows and a quadratic objective, SLSQP first solves the
//!    convex relaxation without g and h (2 iterations when scaled). If its minimiser
//!    satisfies g and h within feas_tol it is a global minimiser of the whole problem and is
//!    returned, whatever the start (the barrier is not binding at most steps; sqp-clarabel
//!    does the same). Otherwise the whole problem is solved with the iterations left.
//! 3. Starts on nonconvex problems: with nonlinear rows (the barrier) there are several local
//!    optima, and a warm start from the previous step's z can land in a different one than
//!    z = 0 (examples in docs/solvers/nlopt-slsqp.md). Steps 4–5 run from two starts, the
//!    given one and z = 0, in the order `SolverSettings::start` sets
//!    ([`truss_opt::StartPolicy`]): by default the given start first (so that a caller's start
//!    is used: HS39 from its standard start reaches the optimum, while from z = 0 SLSQP stops
//!    at a feasible non-KKT point), z = 0 only when that does not solve and no callback
//!    failed. With `StartPolicy::ZeroFirst` the order is reversed: the command is then a
//!    function of the state alone and warm and cold solves agree whenever the zero start
//!    solves. A zero start runs once. Problems without nonlinear rows are convex and start
//!    from `start` as given.
//! 4. SLSQP (start clamped into the bounds). Stopping: |Δf| < `FTOL_ABS` or relative
//!    `FTOL_REL`, or every |Δx_i| < `XTOL_ABS` (or relative `XTOL_REL`), tested by NLopt after
//!    each line search at points feasible within feas_tol per row; at most `max_iter` SQP
//!    iterations (counted exactly, see `callbacks`), at most `EVALS_PER_ITERATION` evaluations
//!    per iteration as a safety net.
//! 5. The verdict is taken from the violation measured here (a non-finite row counts as
//!    +∞), not from NLopt's code. A run that stops at a point violating some row by more than
//!    feas_tol, or whose iterates stay infeasible for `STALL_ITERATIONS` (10) iterations
//!    without their violation halving (on an infeasible problem SLSQP's ftol/xtol tests,
//!    which only fire at feasible points, never stop it), goes to phase 1: min t s.t. the same
//!    equalities, [A_in z − b_in; −g(z)] ≤ t (every row of A_in, bounds included) and t ≥ 0,
//!    from the final iterate. If phase 1 cannot bring the violation below feas_tol the problem
//!    is reported infeasible (a proof for linear constraints; for the nonconvex barrier, a
//!    local certificate: no feasible point is reachable from there by descent on the
//!    violation). If it can, SLSQP is restarted once from the feasible point it found.
//!
//! **Status.** FtolReached / XtolReached at a feasible point → `Solved`; RoundoffLimited
//! (positive directional derivative in the line search, singular LSQ subproblem) at a
//! feasible point → `AlmostSolved`; iteration cap or NLopt's MaxEvalReached →
//! `IterationLimit`; a callback returning `Err` or NaN, NLopt's InvalidArgs / OutOfMemory, or
//! any stop at a feasible point that is not a convergence → `NumericalFailure`.
//!
//! **Iterations** are SQP iterations (accepted line searches), not function evaluations,
//! summed over the runs of one solve (relaxation, main, phase 1, restart, warm-start
//! fallback), which share the `max_iter` budget. **Multipliers** are not exposed by NLopt: always `None`. **z** is
//! the last accepted iterate (or the start when none was).
//!
//! **Reuse.** The NLopt object borrows the problem through its callbacks, so it is rebuilt
//! every solve; the evaluation buffers live in the struct and the callbacks do not allocate.
//! Preprocessing allocates small per-solve temporaries (the SVD of A_eq, the Cholesky factor,
//! the mapped rows). The nlopt 0.8 crate leaks the box it allocates per vector constraint
//! (here one pointer each), i.e. up to two allocations of 8 bytes per SLSQP run.

mod callbacks;
mod layout;

use nalgebra::DVector;
use nlopt::{Algorithm, FailState, Nlopt, SuccessState, Target};
use truss_opt::{
    NlpProblem, NlpSolver, OptError, RawSolution, Result, Rows, SolverSettings, StartPolicy, Status,
};

use crate::catalogue::NLOPT_SLSQP;
use crate::common::{self, input::Accepts};

use callbacks::{
    equality_fn, inequality_fn, objective_fn, Buffers, Eval, Halt, Mode, HALT_STOPVAL,
};
use layout::{Layout, Preprocessed};

/// Absolute objective-change tolerance (objective scale of a truss step: 1e-4…1e-2).
const FTOL_ABS: f64 = 1e-14;
/// Relative objective-change tolerance.
const FTOL_REL: f64 = 1e-12;
/// Absolute per-variable step tolerance (m/s for ẋ).
const XTOL_ABS: f64 = 1e-12;
/// Relative per-variable step tolerance.
const XTOL_REL: f64 = 1e-10;
/// Evaluation budget per allowed iteration (SLSQP's line search takes at most ~11 trials).
const EVALS_PER_ITERATION: usize = 20;
/// Phase 1 stops at a slack below this fraction of feas_tol, with row tolerances the same
/// fraction, so that its point is feasible within feas_tol for the restart.
const PHASE1_FRACTION: f64 = 0.1;

/// NLopt's SLSQP behind the [`NlpSolver`] contract.
#[derive(Debug, Clone)]
pub struct NloptSlsqp {
    settings: SolverSettings,
    scaling: bool,
    layout: Layout,
    bufs: Buffers,
    x: Vec<f64>,
    tol_eq: Vec<f64>,
    tol_in: Vec<f64>,
}

/// How one SLSQP run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum End {
    /// FtolReached, XtolReached, Success, or a stop value reached without a halt.
    Converged,
    /// RoundoffLimited.
    Roundoff,
    /// NLopt's generic failure (SLSQP: incompatible linearised constraints).
    Failure,
    /// InvalidArgs, OutOfMemory, ForcedStop.
    Broken,
    /// The iteration cap or the evaluation budget.
    Capped,
    /// Infeasible iterates whose violation stopped decreasing (see `callbacks`).
    Stalled,
    /// A problem callback failed.
    CallbackFailed,
}

/// One SLSQP run: its end, final iterate z (problem variables) and iterations.
#[derive(Debug, Clone)]
struct Run {
    end: End,
    z: DVector<f64>,
    iterations: usize,
}

/// The outcome of [`NloptSlsqp::attempt`].
#[derive(Debug, Clone)]
struct Attempt {
    z: DVector<f64>,
    status: Status,
    iterations: usize,
    /// A problem callback returned `Err` or NaN in the main run: the solve ends there.
    callback_failed: bool,
}

impl NloptSlsqp {
    /// With the given settings.
    pub fn new(settings: SolverSettings) -> Self {
        Self {
            settings,
            scaling: true,
            layout: Layout::empty(),
            bufs: Buffers::empty(),
            x: Vec::new(),
            tol_eq: Vec::new(),
            tol_in: Vec::new(),
        }
    }

    /// Whether to hand SLSQP the Hessian-scaled variables w = Lᵀz (default true; see
    /// `layout`). `false` runs SLSQP on z itself, as SciPy did for the paper.
    pub fn with_hessian_scaling(mut self, on: bool) -> Self {
        self.scaling = on;
        self
    }

    /// One SLSQP run from the point `start` (length n; in phase 1 with slack t = `slack`).
    fn run(
        &mut self,
        problem: &dyn NlpProblem,
        mode: Mode,
        start: &[f64],
        slack: f64,
        max_iter: usize,
    ) -> Result<Run> {
        let feas_tol = self.settings.feas_tol;
        let phase1 = mode == Mode::Phase1;
        let row_tol = if phase1 {
            PHASE1_FRACTION * feas_tol
        } else {
            feas_tol
        };
        let dim = self.layout.n + usize::from(phase1);
        let (lower, upper) = self.layout.bounds(phase1, dim);
        self.x.clear();
        self.x.resize(dim, slack);
        self.layout.to_nlopt(start, &mut self.x);
        for (j, v) in self.x.iter_mut().enumerate() {
            *v = v.clamp(lower[j], upper[j]);
        }
        let mut bufs = std::mem::replace(&mut self.bufs, Buffers::empty());
        bufs.start_at(&self.x);
        let eval = Eval::new(problem, &self.layout, mode, max_iter, row_tol, bufs);
        self.tol_eq.clear();
        self.tol_eq.resize(eval.num_eq(), row_tol);
        self.tol_in.clear();
        self.tol_in.resize(eval.num_ineq(), row_tol);
        let outcome = {
            let ev = &eval;
            let mut opt = Nlopt::new(Algorithm::Slsqp, dim, objective_fn, Target::Minimize, ev);
            let setup = (|| {
                opt.set_lower_bounds(lower)?;
                opt.set_upper_bounds(upper)?;
                if !self.tol_eq.is_empty() {
                    opt.add_equality_mconstraint(self.tol_eq.len(), equality_fn, ev, &self.tol_eq)?;
                }
                if !self.tol_in.is_empty() {
                    opt.add_inequality_mconstraint(
                        self.tol_in.len(),
                        inequality_fn,
                        ev,
                        &self.tol_in,
                    )?;
                }
                opt.set_ftol_abs(FTOL_ABS)?;
                opt.set_ftol_rel(FTOL_REL)?;
                opt.set_xtol_abs1(XTOL_ABS)?;
                opt.set_xtol_rel(XTOL_REL)?;
                let budget = EVALS_PER_ITERATION * (max_iter + 1);
                opt.set_maxeval(u32::try_from(budget).unwrap_or(u32::MAX))?;
                opt.set_stopval(if phase1 {
                    PHASE1_FRACTION * feas_tol
                } else {
                    HALT_STOPVAL
                })
            })();
            match setup {
                Ok(_) => Ok(opt.optimize(&mut self.x)),
                Err(e) => Err(e),
            }
        };
        let halt = eval.halt.get();
        let iterations = eval.iterations();
        let bufs = eval.bufs.into_inner();
        let end = match (halt, outcome) {
            (_, Err(state)) => {
                self.bufs = bufs;
                return Err(OptError::Backend {
                    backend: NLOPT_SLSQP.into(),
                    message: format!("NLopt setup failed: {state:?}"),
                });
            }
            (Halt::CallbackFailed, _) => End::CallbackFailed,
            (Halt::IterationCap, _) => End::Capped,
            (Halt::Stalled, _) => End::Stalled,
            (Halt::Running, Ok(result)) => match result {
                Ok((SuccessState::MaxEvalReached | SuccessState::MaxTimeReached, _)) => End::Capped,
                Ok(_) => End::Converged,
                Err((FailState::RoundoffLimited, _)) => End::Roundoff,
                Err((FailState::Failure, _)) => End::Failure,
                Err(_) => End::Broken,
            },
        };
        // Main run: the last accepted iterate; phase 1: NLopt's best point (least slack t),
        // which may be a gradient-free line-search trial that met the stop value.
        let z = match end {
            End::Capped | End::Stalled | End::CallbackFailed => {
                self.layout.to_problem(&bufs.last_good)
            }
            _ if phase1 => self.layout.to_problem(&DVector::from_column_slice(&self.x)),
            _ => self.layout.to_problem(&bufs.candidate),
        };
        self.bufs = bufs;
        Ok(Run { end, z, iterations })
    }

    /// SLSQP from `start`, then phase 1 and a restart if it stopped infeasible, within
    /// `budget` iterations.
    fn attempt(
        &mut self,
        problem: &dyn NlpProblem,
        start: &DVector<f64>,
        budget: usize,
    ) -> Result<Attempt> {
        let main = self.run(problem, Mode::Main, start.as_slice(), 0.0, budget)?;
        let callback_failed = main.end == End::CallbackFailed;
        if let Some(status) = self.verdict(problem, main.end, &main.z) {
            return Ok(Attempt {
                z: main.z,
                status,
                iterations: main.iterations,
                callback_failed,
            });
        }
        let left = budget - main.iterations.min(budget);
        let (z, status, more) = self.recover(problem, main.z, left)?;
        Ok(Attempt {
            z,
            status,
            iterations: main.iterations + more,
            callback_failed,
        })
    }

    /// The status of a main run ending at `z`, or None when it stopped infeasible.
    fn verdict(&self, problem: &dyn NlpProblem, end: End, z: &DVector<f64>) -> Option<Status> {
        match end {
            End::CallbackFailed | End::Broken => return Some(Status::NumericalFailure),
            End::Capped => return Some(Status::IterationLimit),
            End::Stalled => return None,
            _ => {}
        }
        let feasible = violation(problem, z, false) <= self.settings.feas_tol;
        match (feasible, end) {
            (true, End::Converged) if !self.stationary(problem, z) => Some(Status::Feasible),
            (true, End::Converged) => Some(Status::Solved),
            (true, End::Roundoff) => Some(Status::AlmostSolved),
            (true, _) => Some(Status::NumericalFailure),
            (false, _) => None,
        }
    }

    /// Whether a converged run's `z` is a KKT point: truss-opt's least-squares stationarity
    /// measure (rows active within 10·feas_tol) within [`truss_opt::defaults::KKT_TOL`] on problems with
    /// nonlinear rows. SLSQP's own test is on the change in the objective and in z
    /// (ftol/xtol), which on a nonconvex problem can stop it short of a stationary point (a
    /// lattice step was measured at a relative KKT residual of 1.1e-3); such an end is then
    /// reported as [`Status::Feasible`], not as solved. Convex problems (no nonlinear rows)
    /// are not re-checked.
    fn stationary(&self, problem: &dyn NlpProblem, z: &DVector<f64>) -> bool {
        if problem.num_nonlinear() + problem.num_nonlinear_eq() == 0 {
            return true;
        }
        truss_opt::stationarity(problem, z, 10.0 * self.settings.feas_tol)
            .is_ok_and(|s| s.residual <= truss_opt::defaults::KKT_TOL)
    }

    /// Phase 1 from an infeasible `z`, then one restart, within the `budget` iterations left;
    /// returns (z, status, iterations).
    fn recover(
        &mut self,
        problem: &dyn NlpProblem,
        z: DVector<f64>,
        budget: usize,
    ) -> Result<(DVector<f64>, Status, usize)> {
        let feas_tol = self.settings.feas_tol;
        let slack = violation(problem, &z, false);
        if !slack.is_finite() {
            return Ok((z, Status::NumericalFailure, 0));
        }
        if budget == 0 {
            return Ok((z, Status::IterationLimit, 0));
        }
        let phase1 = self.run(problem, Mode::Phase1, z.as_slice(), slack, budget)?;
        let z1 = phase1.z;
        let worst = violation(problem, &z1, false);
        let left = budget - phase1.iterations.min(budget);
        if worst <= feas_tol && left == 0 {
            return Ok((z1, Status::IterationLimit, phase1.iterations));
        }
        if worst <= feas_tol {
            let retry = self.run(problem, Mode::Main, z1.as_slice(), 0.0, left)?;
            let status = self
                .verdict(problem, retry.end, &retry.z)
                .unwrap_or(Status::NumericalFailure);
            return Ok((retry.z, status, phase1.iterations + retry.iterations));
        }
        let eq_violation = violation(problem, &z1, true);
        let status = match phase1.end {
            End::Converged | End::Roundoff | End::Failure if eq_violation <= feas_tol => {
                Status::Infeasible
            }
            End::Capped => Status::IterationLimit,
            _ => Status::NumericalFailure,
        };
        Ok((z1, status, phase1.iterations))
    }
}

/// Worst violation at z of every row (`equalities_only`: of the equality rows), measured from
/// the problem data by [`NlpProblem::violation`]; +∞ when a callback fails.
fn violation(problem: &dyn NlpProblem, z: &DVector<f64>, equalities_only: bool) -> f64 {
    let rows = if equalities_only {
        Rows::Equalities
    } else {
        Rows::All
    };
    problem.violation(z, rows).map_or(f64::INFINITY, |v| v.max)
}

impl NlpSolver for NloptSlsqp {
    fn name(&self) -> &str {
        NLOPT_SLSQP
    }

    fn settings(&self) -> &SolverSettings {
        &self.settings
    }

    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution> {
        // n = 0 is answered below; b_in = ±∞ is handled by the preprocessing.
        let accepts = Accepts {
            no_variables: true,
            infinite_b_ineq: true,
        };
        common::input::check(NLOPT_SLSQP, problem, start, accepts)?;
        let n = problem.num_vars();
        let answer = |z: DVector<f64>, status, iterations| RawSolution {
            z,
            status,
            iterations,
            multipliers: None,
        };
        let prepared = self
            .layout
            .prepare(problem, self.settings.feas_tol, self.scaling)?;
        if prepared == Preprocessed::Infeasible {
            return Ok(answer(start.clone(), Status::Infeasible, 0));
        }
        if n == 0 {
            let status = match violation(problem, start, false) {
                v if v <= self.settings.feas_tol => Status::Solved,
                v if v.is_finite() => Status::Infeasible,
                _ => Status::NumericalFailure,
            };
            return Ok(answer(start.clone(), status, 0));
        }
        self.bufs
            .reshape(n, problem.num_nonlinear(), problem.num_nonlinear_eq());
        let max_iter = self.settings.max_iter;
        let nonconvex = problem.num_nonlinear() + problem.num_nonlinear_eq() > 0;
        if !nonconvex {
            let first = self.attempt(problem, start, max_iter)?;
            return Ok(answer(first.z, first.status, first.iterations));
        }
        let mut used = 0;
        if !problem.has_nonlinear_objective() {
            // The convex relaxation without g and h: if its minimiser satisfies them too, it
            // is a global minimiser of the whole problem, whatever the start.
            let relaxed = self.run(problem, Mode::Relaxation, start.as_slice(), 0.0, max_iter)?;
            used = relaxed.iterations;
            let feasible = violation(problem, &relaxed.z, false) <= self.settings.feas_tol;
            match relaxed.end {
                End::Converged if feasible => {
                    return Ok(answer(relaxed.z, Status::Solved, used));
                }
                End::Capped => return Ok(answer(relaxed.z, Status::IterationLimit, used)),
                _ => {}
            }
        }
        let budget = max_iter - used.min(max_iter);
        if start.amax() == 0.0 {
            let first = self.attempt(problem, start, budget)?;
            return Ok(answer(first.z, first.status, used + first.iterations));
        }
        // Nonlinear rows and a non-zero start: the order of the two starts is the setting
        // `SolverSettings::start` (the given start first by default), the other the fallback.
        let zero = DVector::zeros(n);
        let (a, b) = match self.settings.start {
            StartPolicy::Given => (start, &zero),
            StartPolicy::ZeroFirst => (&zero, start),
        };
        let first = self.attempt(problem, a, budget)?;
        used += first.iterations;
        if first.status.is_solved() || first.callback_failed || used >= max_iter {
            return Ok(answer(first.z, first.status, used));
        }
        let second = self.attempt(problem, b, max_iter - used)?;
        let total = used + second.iterations;
        if second.status.is_solved() {
            Ok(answer(second.z, second.status, total))
        } else {
            Ok(answer(first.z, first.status, total))
        }
    }
}

#[cfg(test)]
mod tests;
