//! The outcome of one solve: the unified [`Status`], the solution (returned even when not
//! solved) and the violations measured by truss-opt itself.

use std::time::Duration;

use nalgebra::DVector;

use crate::{Problem, Result};

/// Unified solve status of every backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Status {
    /// Converged to the requested tolerance and verified.
    Solved,
    /// Converged to a reduced tolerance and verified.
    AlmostSolved,
    /// The backend proved (or concluded) the constraints cannot all hold.
    Infeasible,
    /// The iteration cap was reached.
    IterationLimit,
    /// The backend broke down numerically (NaN, singular system, line-search failure).
    NumericalFailure,
    /// The backend claimed success but the verifier measured a violated constraint.
    ConstraintViolation,
    /// The backend claimed success and every constraint holds, but the point is not a
    /// first-order (KKT) point: its measured stationarity residual exceeds the tolerance
    /// ([`crate::stationarity`]). Feasible, never solved: it may not be applied as an optimum.
    Feasible,
}

impl Status {
    /// Solved or almost solved: the solution may be applied.
    pub fn is_solved(self) -> bool {
        matches!(self, Status::Solved | Status::AlmostSolved)
    }
    /// Stable lower-case name, as in JSON output.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Solved => "solved",
            Status::AlmostSolved => "almost_solved",
            Status::Infeasible => "infeasible",
            Status::IterationLimit => "iteration_limit",
            Status::NumericalFailure => "numerical_failure",
            Status::ConstraintViolation => "constraint_violation",
            Status::Feasible => "feasible",
        }
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Lagrange multipliers, when the backend reports them (sign conventions: the KKT form
/// ∇f + A_eqᵀ y_eq + A_inᵀ y_in − ∇gᵀ y_g = 0 with y_in, y_g ≥ 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Multipliers {
    /// Equality multipliers y_eq.
    pub eq: DVector<f64>,
    /// Linear inequality multipliers y_in ≥ 0.
    pub ineq: DVector<f64>,
    /// Nonlinear inequality multipliers y_g ≥ 0.
    pub nonlinear: DVector<f64>,
}

/// The worst violation of one piece at the returned solution.
#[derive(Debug, Clone, PartialEq)]
pub struct PieceViolation {
    /// Piece name.
    pub piece: String,
    /// Worst violation in the piece's units (0 when satisfied).
    pub worst: f64,
}

/// What a backend hands back before verification.
#[derive(Debug, Clone, PartialEq)]
pub struct RawSolution {
    /// The final iterate z (returned whatever the status).
    pub z: DVector<f64>,
    /// The backend's own verdict, mapped to [`Status`].
    pub status: Status,
    /// Iterations (outer iterations for nested methods).
    pub iterations: usize,
    /// Multipliers, when available.
    pub multipliers: Option<Multipliers>,
}

/// A verified solution.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Backend name.
    pub backend: String,
    /// Status after verification.
    pub status: Status,
    /// What the backend claimed.
    pub claimed_status: Status,
    /// All variables z.
    pub z: DVector<f64>,
    /// Joint velocities ẋ* (D·N, m/s).
    pub xdot: DVector<f64>,
    /// Roller velocities ḋ = (Bᵀ)⁺ R ẋ* (m/s).
    pub roller_velocities: DVector<f64>,
    /// Objective value at z.
    pub objective: f64,
    /// Iterations.
    pub iterations: usize,
    /// Wall time of the backend call.
    pub solve_time: Duration,
    /// Multipliers, when available.
    pub multipliers: Option<Multipliers>,
    /// Per-piece worst violations, measured by truss-opt.
    pub violations: Vec<PieceViolation>,
    /// Largest of `violations`.
    pub max_violation: f64,
    /// Relative KKT stationarity residual at z, measured by truss-opt from the problem data
    /// with the backend's multipliers as a checked certificate when they prove it within
    /// `kkt_tol`, least-squares multipliers otherwise ([`crate::stationarity_with`]); +∞ for
    /// a non-finite z.
    pub kkt_residual: f64,
    /// The multipliers behind `kkt_residual` (inequality multipliers ≥ 0, 0 on inactive rows).
    pub kkt_multipliers: Multipliers,
    /// The verification's buffers, kept with the solution they produced so that reusing a
    /// `Solution` ([`Solution::verified_with_into`], [`crate::NlpSolver::solve_into`]) reuses
    /// them too. They are kept here rather than in the [`Problem`] (behind a lock, as
    /// `Problem` must stay `Sync`) or the solver (the verification takes only the problem):
    /// the `Solution` is the one thing every reusing caller already holds mutably. No part of
    /// the result: ignored by `==`, not cloned, opaque in `Debug`.
    pub(crate) scratch: VerifyScratch,
}

/// The buffers [`Solution::verified_with_into`] reuses between calls: the pieces' residuals
/// and P z ([`Problem::verify_into`]), the stationarity measure's workspace, and the zero start
/// of [`crate::NlpSolver::solve_into`].
#[derive(Default)]
pub(crate) struct VerifyScratch {
    pub(crate) verify: crate::problem::VerifyBuffers,
    pub(crate) kkt: crate::kkt::KktWorkspace,
    pub(crate) start: DVector<f64>,
}

impl Clone for VerifyScratch {
    /// A fresh, empty scratch: buffers carry no result, so a clone need not copy them.
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl PartialEq for VerifyScratch {
    /// Always equal: buffers carry no result.
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for VerifyScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("VerifyScratch")
    }
}

/// `v` of length `n`, reallocated only when its length differs (the contents are then zeros,
/// otherwise left as they were: callers overwrite every entry).
pub(crate) fn ensure_len(v: &mut DVector<f64>, n: usize) {
    if v.len() != n {
        *v = DVector::zeros(n);
    }
}

/// `dst` set to `src`, rewritten (into its own buffer) only when it differs.
fn set_string(dst: &mut String, src: &str) {
    if dst != src {
        dst.clear();
        dst.push_str(src);
    }
}

/// Entry `k` of `out` set to (`name`, `worst`): updated in place when it exists (the name's
/// `String` reused), pushed otherwise (callers fill `k = 0, 1, …` after truncating `out`).
pub(crate) fn put_violation(out: &mut Vec<PieceViolation>, k: usize, name: &str, worst: f64) {
    match out.get_mut(k) {
        Some(v) => {
            set_string(&mut v.piece, name);
            v.worst = worst;
        }
        None => out.push(PieceViolation {
            piece: name.to_string(),
            worst,
        }),
    }
}

impl Default for Solution {
    /// [`Solution::empty`].
    fn default() -> Self {
        Self::empty()
    }
}

impl Solution {
    /// Verify a raw backend result against the problem with the default stationarity
    /// tolerance [`crate::defaults::KKT_TOL`]: see [`Solution::verified_with`].
    pub fn verified(
        problem: &Problem,
        raw: RawSolution,
        solve_time: Duration,
        backend: &str,
        tol: f64,
    ) -> Result<Self> {
        Self::verified_with(
            problem,
            raw,
            solve_time,
            backend,
            tol,
            crate::defaults::KKT_TOL,
        )
    }

    /// Verify a raw backend result against the problem: a claimed success with any piece
    /// violated by more than `tol` becomes [`Status::ConstraintViolation`]; a claimed success
    /// that is feasible but whose KKT residual exceeds `kkt_tol` becomes [`Status::Feasible`].
    /// Both measures are truss-opt's own (the pieces' violations, [`crate::stationarity_with`]
    /// with rows active within `10·tol`), never the backend's: the backend's multipliers, when
    /// it reports them, are only a certificate whose residual is computed here from the
    /// problem data (this skips the least-squares solves when they already prove the point
    /// stationary).
    pub fn verified_with(
        problem: &Problem,
        raw: RawSolution,
        solve_time: Duration,
        backend: &str,
        tol: f64,
        kkt_tol: f64,
    ) -> Result<Self> {
        let mut out = Self::empty();
        Self::verified_with_into(problem, raw, solve_time, backend, tol, kkt_tol, &mut out)?;
        Ok(out)
    }

    /// [`Solution::verified`] into an existing solution: see [`Solution::verified_with_into`].
    pub fn verified_into(
        problem: &Problem,
        raw: RawSolution,
        solve_time: Duration,
        backend: &str,
        tol: f64,
        out: &mut Solution,
    ) -> Result<()> {
        Self::verified_with_into(
            problem,
            raw,
            solve_time,
            backend,
            tol,
            crate::defaults::KKT_TOL,
            out,
        )
    }

    /// [`Solution::verified_with`] writing into `out` instead of returning a new solution:
    /// every field of `out` is overwritten with exactly the numbers `verified_with` gives (bit
    /// for bit), reusing `out`'s vectors, its `violations` entries and piece names, its
    /// `backend` string and its verification buffers. `raw.z` and `raw.multipliers` are
    /// moved in. Once `out` has held a verification of a problem of the same shape (and the
    /// same active-set size or larger), the verification itself allocates nothing on dense
    /// problems when the backend's multipliers prove stationarity; the pieces' own
    /// independent measures, the least-squares fallback and the sparse path may still
    /// allocate. `out` may have any previous content (any size). On `Err`, `out` is left
    /// partly updated and should not be read.
    pub fn verified_with_into(
        problem: &Problem,
        raw: RawSolution,
        solve_time: Duration,
        backend: &str,
        tol: f64,
        kkt_tol: f64,
        out: &mut Solution,
    ) -> Result<()> {
        out.z = raw.z;
        out.multipliers = raw.multipliers;
        problem.verify_into(&out.z, &mut out.violations, &mut out.scratch.verify)?;
        // NaN-safe: a NaN worst violation counts as +∞ (f64::max alone would drop it).
        let max_violation = out
            .violations
            .iter()
            .map(|v| {
                if v.worst.is_nan() {
                    f64::INFINITY
                } else {
                    v.worst
                }
            })
            .fold(0.0, f64::max);
        let (kkt_residual, _) = crate::kkt::stationarity_with_into(
            problem,
            &out.z,
            10.0 * tol,
            out.multipliers.as_ref(),
            kkt_tol,
            &mut out.scratch.kkt,
            &mut out.kkt_multipliers,
        )?;
        let status = if !raw.status.is_solved() {
            raw.status
        } else if max_violation.is_nan() || max_violation > tol {
            Status::ConstraintViolation
        } else if kkt_residual.is_nan() || kkt_residual > kkt_tol {
            Status::Feasible
        } else {
            raw.status
        };
        problem.xdot_into(&out.z, &mut out.xdot);
        problem.roller_velocities_into(&out.z, &mut out.roller_velocities)?;
        out.objective = problem.objective_value_with(&out.z, &mut out.scratch.verify.pz);
        set_string(&mut out.backend, backend);
        out.status = status;
        out.claimed_status = raw.status;
        out.iterations = raw.iterations;
        out.solve_time = solve_time;
        out.max_violation = max_violation;
        out.kkt_residual = kkt_residual;
        Ok(())
    }

    /// An empty solution, to be filled by [`Solution::verified_with_into`] or
    /// [`crate::NlpSolver::solve_into`] (it allocates nothing): no backend, status
    /// [`Status::NumericalFailure`] (claimed and verified), empty vectors, NaN objective,
    /// +∞ violation and KKT residual, no multipliers. Not a result: never apply it.
    pub fn empty() -> Self {
        Self {
            backend: String::new(),
            status: Status::NumericalFailure,
            claimed_status: Status::NumericalFailure,
            z: DVector::zeros(0),
            xdot: DVector::zeros(0),
            roller_velocities: DVector::zeros(0),
            objective: f64::NAN,
            iterations: 0,
            solve_time: Duration::ZERO,
            multipliers: None,
            violations: Vec::new(),
            max_violation: f64::INFINITY,
            kkt_residual: f64::INFINITY,
            kkt_multipliers: crate::kkt::empty_multipliers(),
            scratch: VerifyScratch::default(),
        }
    }

    /// The worst violation of the piece called `name` (None if absent).
    pub fn violation_of(&self, name: &str) -> Option<f64> {
        self.violations
            .iter()
            .filter(|v| v.piece == name)
            .map(|v| v.worst)
            .reduce(f64::max)
    }
}
