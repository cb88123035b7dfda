//! The [`NlpSolver`] contract every backend implements.

use std::time::Instant;

use nalgebra::DVector;

use crate::{NlpProblem, OptError, Problem, RawSolution, Result, Solution, Status};

/// Where a backend starts a nonlinear problem (one with nonlinear rows g or h), for the
/// backends that run more than one start (nlopt-slsqp, osqp-linearised; the others always
/// start from the given point). Problems without nonlinear rows are convex: every backend
/// starts them from the given point whatever this says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StartPolicy {
    /// From the caller's start, and from z = 0 only when that run does not solve. The default:
    /// a start the caller passes (a warm start, a classical problem's standard start) is used.
    #[default]
    Given,
    /// From z = 0 first, and from the caller's start only when that run does not solve: warm
    /// and cold solves of a step then reach the same local optimum whenever the zero start
    /// solves (the documented default start, docs/conventions.md §6).
    ZeroFirst,
}

/// Settings every backend honours (each backend may add its own).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverSettings {
    /// Iteration cap (outer iterations for nested methods). Default 100 (docs/conventions.md §2).
    pub max_iter: usize,
    /// Feasibility tolerance the backend solves to (absolute). Default 1e-7.
    pub feas_tol: f64,
    /// Optimality tolerance (absolute on the KKT stationarity). Default 1e-7.
    pub opt_tol: f64,
    /// Violation above which [`Solution::verified`] refuses a claimed success. Default 1e-6.
    pub verify_tol: f64,
    /// Relative KKT residual above which [`NlpSolver::solve`] refuses a feasible claimed
    /// success as [`crate::Status::Feasible`] ([`crate::stationarity`]). Default 1e-5.
    pub kkt_tol: f64,
    /// Where nonlinear problems start ([`StartPolicy`]). Default [`StartPolicy::Given`].
    pub start: StartPolicy,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            max_iter: crate::defaults::MAX_ITER,
            feas_tol: crate::defaults::FEAS_TOL,
            opt_tol: crate::defaults::FEAS_TOL,
            verify_tol: crate::defaults::VERIFY_TOL,
            kkt_tol: crate::defaults::KKT_TOL,
            start: StartPolicy::Given,
        }
    }
}

/// A backend for the per-step problem. Implement [`NlpSolver::name`],
/// [`NlpSolver::settings`] and [`NlpSolver::solve_raw`]; [`NlpSolver::solve`] times the call
/// and verifies the result with truss-opt's own measurements.
pub trait NlpSolver: Send {
    /// Registry name (e.g. "sqp-clarabel").
    fn name(&self) -> &str;

    /// The common settings in force.
    fn settings(&self) -> &SolverSettings;

    /// Solve any [`NlpProblem`] from `start` (length `problem.num_vars()`), returning the final iterate and the
    /// backend's verdict. `Err` only for problems the backend cannot accept or setup failures;
    /// an infeasible or unconverged solve is a status.
    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution>;

    /// [`NlpSolver::solve_raw`] into `out`, whose vectors (z and the multipliers) a backend
    /// may reuse for its answer: the same answer bit for bit. The default calls `solve_raw`
    /// and replaces `out`; a backend that can write its answer into the given buffers
    /// overrides it (sqp-clarabel does), so that [`NlpSolver::solve_into`] allocates nothing
    /// for the answer in the steady state. On `Err`, `out` is unspecified.
    fn solve_raw_into(
        &mut self,
        problem: &dyn NlpProblem,
        start: &DVector<f64>,
        out: &mut RawSolution,
    ) -> Result<()> {
        *out = self.solve_raw(problem, start)?;
        Ok(())
    }

    /// Solve a truss step problem, warm-started from `warm_start` (e.g. the previous step's z) or from zero.
    fn solve(&mut self, problem: &Problem, warm_start: Option<&DVector<f64>>) -> Result<Solution> {
        let mut out = Solution::empty();
        self.solve_into(problem, warm_start, &mut out)?;
        Ok(out)
    }

    /// [`NlpSolver::solve`] writing the verified result into `out` (any previous content, any
    /// size) instead of returning a new [`Solution`]: the same numbers bit for bit
    /// ([`Solution::verified_with_into`]), with `out`'s vectors, violation entries, backend
    /// name and verification buffers reused, so a control loop that keeps one `Solution`
    /// across steps does not allocate in the verification once warm (the backend's
    /// [`NlpSolver::solve_raw`] still returns an owned [`RawSolution`]). A warm start is
    /// passed to the backend as given (no copy); the zero start is kept in `out`. On `Err`,
    /// `out` is left partly updated and should not be read.
    fn solve_into(
        &mut self,
        problem: &Problem,
        warm_start: Option<&DVector<f64>>,
        out: &mut Solution,
    ) -> Result<()> {
        if !problem.is_assembled() {
            return Err(OptError::NoState);
        }
        let n = problem.num_vars();
        let start = match warm_start {
            Some(w) if w.len() == n && w.iter().all(|v| v.is_finite()) => w,
            Some(w) if w.len() != n => {
                return Err(OptError::SizeMismatch {
                    what: "warm start".into(),
                    expected: n,
                    got: w.len(),
                })
            }
            Some(_) => {
                return Err(OptError::NonFinite {
                    what: "warm start".into(),
                })
            }
            None => {
                let zero = &mut out.scratch.start;
                if zero.len() == n {
                    zero.fill(0.0);
                } else {
                    *zero = DVector::zeros(n);
                }
                &out.scratch.start
            }
        };
        let t0 = Instant::now();
        // The answer goes into `out`'s own z and multiplier buffers (moved out here, moved
        // back by the verification).
        let mut raw = RawSolution {
            z: std::mem::replace(&mut out.z, DVector::zeros(0)),
            status: Status::NumericalFailure,
            iterations: 0,
            multipliers: out.multipliers.take(),
        };
        self.solve_raw_into(problem as &dyn NlpProblem, start, &mut raw)?;
        let elapsed = t0.elapsed();
        let (tol, kkt_tol) = (self.settings().verify_tol, self.settings().kkt_tol);
        Solution::verified_with_into(problem, raw, elapsed, self.name(), tol, kkt_tol, out)
    }

    /// Solve any [`NlpProblem`] (e.g. a [`crate::GenericNlp`]) and verify it row by row: a
    /// claimed success with a violation above `verify_tol` becomes
    /// [`crate::Status::ConstraintViolation`]. Returns the result and its measured violation.
    fn solve_generic(
        &mut self,
        problem: &dyn NlpProblem,
        start: &DVector<f64>,
    ) -> Result<(RawSolution, f64)> {
        if start.len() != problem.num_vars() {
            return Err(OptError::SizeMismatch {
                what: "start".into(),
                expected: problem.num_vars(),
                got: start.len(),
            });
        }
        let mut raw = self.solve_raw(problem, start)?;
        let v = problem.max_violation(&raw.z)?;
        let tol = self.settings().verify_tol;
        if raw.status.is_solved() && (v.is_nan() || v > tol) {
            raw.status = crate::Status::ConstraintViolation;
        }
        Ok((raw, v))
    }
}
