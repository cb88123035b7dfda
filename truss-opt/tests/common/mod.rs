//! Shared by `solve_into.rs` and `allocations.rs`: the paper's default pieces and a
//! deterministic test backend whose answer does not depend on any solver crate.

#![allow(dead_code)]

use nalgebra::{DMatrix, DVector};
use truss_model::Truss;
use truss_opt::{
    Barrier, BrokenRollers, KktOracle, LoopClosure, Motion, NlpProblem, NlpSolver, Problem,
    RawSolution, Result, RigidBody, SolverSettings, Status, StepInput, WithoutNonlinearRows,
};

/// The controller's default problem (motion, rigid body, loop closure, broken rollers,
/// barrier), with roller 1 broken.
pub fn default_problem(t: &Truss) -> Problem<'_> {
    Problem::new(t)
        .with(Motion::all_axes())
        .with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(vec![1]))
        .with(Barrier::default())
}

/// Step `k`'s state: a pose moved off the nominal one and a velocity, both depending on `k`.
pub fn state(p: &mut Problem, k: usize) {
    let t = p.truss();
    let n = t.num_coords();
    let x =
        t.nominal_pose() + DVector::from_fn(n, |i, _| 0.004 * ((i * 7 + 3 * k + 1) as f64).sin());
    let v = DVector::from_fn(t.dim(), |i, _| 0.01 * ((i + 2 * k + 1) as f64).cos());
    p.set_state(&StepInput::new(x, v)).expect("state");
}

/// How [`Fixed`] alters the oracle's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The equality-only optimum with its multipliers (the certificate path).
    Exact,
    /// The same point without multipliers (the least-squares measure).
    NoMultipliers,
    /// The optimum moved by 1e-3 (violated rows, not stationary).
    Perturbed,
    /// A NaN entry (the non-finite measures).
    NonFinite,
    /// The optimum, claimed as an iteration limit.
    Unconverged,
}

/// A test backend: the KKT oracle on the problem without its nonlinear rows (the barrier is
/// inactive at the test poses), zero multipliers for the nonlinear rows, which it then
/// evaluates at its answer as a real backend's last iterate would (this fills the problem's
/// and the barrier's memos the verification reads).
#[derive(Debug, Clone)]
pub struct Fixed {
    pub mode: Mode,
    oracle: KktOracle,
    settings: SolverSettings,
}

impl Fixed {
    pub fn new(mode: Mode) -> Self {
        Self {
            mode,
            oracle: KktOracle::new(),
            settings: SolverSettings::default(),
        }
    }
}

impl NlpSolver for Fixed {
    fn name(&self) -> &str {
        match self.mode {
            Mode::Exact => "fixed",
            _ => "fixed-altered",
        }
    }
    fn settings(&self) -> &SolverSettings {
        &self.settings
    }
    fn solve_raw(&mut self, problem: &dyn NlpProblem, start: &DVector<f64>) -> Result<RawSolution> {
        let mut raw = self
            .oracle
            .solve_raw(&WithoutNonlinearRows(problem), start)?;
        let m_g = problem.num_nonlinear();
        if let Some(m) = raw.multipliers.as_mut() {
            m.ineq = DVector::zeros(problem.num_ineq());
            m.nonlinear = DVector::zeros(m_g);
        }
        match self.mode {
            Mode::Exact => {}
            Mode::NoMultipliers => raw.multipliers = None,
            Mode::Perturbed => raw.z.add_scalar_mut(1e-3),
            Mode::NonFinite => raw.z[0] = f64::NAN,
            Mode::Unconverged => raw.status = Status::IterationLimit,
        }
        if raw.z.iter().all(|v| v.is_finite()) {
            let mut g = DVector::zeros(m_g);
            let mut jac = DMatrix::zeros(m_g, problem.num_vars());
            problem.nonlinear(&raw.z, &mut g, &mut jac)?;
        }
        Ok(raw)
    }
}
