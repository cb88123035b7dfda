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
    /// with least-squares multipliers ([`crate::stationarity`]); +∞ for a non-finite z.
    pub kkt_residual: f64,
    /// The least-squares multipliers behind `kkt_residual` (inequality multipliers ≥ 0).
    pub kkt_multipliers: Multipliers,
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
    /// Both measures are truss-opt's own (the pieces' violations, [`crate::stationarity`]
    /// with rows active within `10·tol`), never the backend's.
    pub fn verified_with(
        problem: &Problem,
        raw: RawSolution,
        solve_time: Duration,
        backend: &str,
        tol: f64,
        kkt_tol: f64,
    ) -> Result<Self> {
        let violations = problem.verify(&raw.z)?;
        // NaN-safe: a NaN worst violation counts as +∞ (f64::max alone would drop it).
        let max_violation = violations
            .iter()
            .map(|v| {
                if v.worst.is_nan() {
                    f64::INFINITY
                } else {
                    v.worst
                }
            })
            .fold(0.0, f64::max);
        let kkt = crate::kkt::stationarity(problem, &raw.z, 10.0 * tol)?;
        let status = if !raw.status.is_solved() {
            raw.status
        } else if max_violation.is_nan() || max_violation > tol {
            Status::ConstraintViolation
        } else if kkt.residual.is_nan() || kkt.residual > kkt_tol {
            Status::Feasible
        } else {
            raw.status
        };
        let xdot = problem.xdot_of(&raw.z);
        Ok(Self {
            backend: backend.to_string(),
            status,
            claimed_status: raw.status,
            roller_velocities: problem.roller_velocities(&raw.z)?,
            objective: problem.objective_value(&raw.z),
            xdot,
            z: raw.z,
            iterations: raw.iterations,
            solve_time,
            multipliers: raw.multipliers,
            violations,
            max_violation,
            kkt_residual: kkt.residual,
            kkt_multipliers: kkt.multipliers,
        })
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
