//! The controller of the paper (§III-F): at period Δt, turn the goal into a target velocity,
//! compose and solve the step problem with any backend, map ẋ* to roller commands by inverse
//! kinematics, and halt (zero command) for a period when the solve fails.
//!
//! Speed factors ([`Controller::set_speed_factors`]): a roller that moves at f_i times its
//! command turns the roller kinematics L̇ = Bᵀ ḋ into L̇ = Bᵀ F u (F = diag f, u the command),
//! i.e. scales roller i's column of Bᵀ by f_i. Because Bᵀ has full column rank,
//! (Bᵀ F)⁺ = F⁻¹ (Bᵀ)⁺, so the inverse kinematics with scaled columns is the unscaled one
//! followed by u_i = ḋ_i / f_i: the controller plans ẋ* (and hence the planned roller motion
//! ḋ*) exactly as before and divides each command by its factor. The broken-roller rows
//! ḋ_i = 0 ⇔ u_i = 0 are unchanged; the one piece that does change is the roller speed limit,
//! which bounds the command: |u_i| ≤ ḋ_max becomes |ḋ_i| ≤ f_i ḋ_max.

use nalgebra::DVector;
use serde::Serialize;
use solvers::truss_opt::{
    Barrier, BrokenRollers, Clearance, ConstraintSet, LengthRateObjective, LinearRowsMut,
    LoopClosure, Motion, NlpSolver, OptError, Problem, RigidBody, RollerSpeedLimit, RowCounts,
    SoftMotion, Solution, StepContext, StepInput, VarLayout,
};
use truss_model::Truss;

pub use crate::control::config::ControllerConfig;

/// What one control period produced.
#[derive(Debug, Clone)]
pub struct ControlStep {
    /// Roller velocity command for the period (m/s; zero when halted).
    pub command: DVector<f64>,
    /// Commanded joint velocity ẋ* (m/s; zero when halted).
    pub xdot: DVector<f64>,
    /// Target velocity b_move requested (m/s).
    pub target_velocity: DVector<f64>,
    /// Whether the controller halted this period.
    pub halted: bool,
    /// The verified solution (absent only if assembly failed).
    pub solution: Option<Solution>,
    /// Why it halted, if it did.
    pub halt_reason: Option<String>,
}

impl ControlStep {
    /// An empty record (no vectors, not halted), to be filled by
    /// [`Controller::step_into`].
    pub fn empty() -> Self {
        Self {
            command: DVector::zeros(0),
            xdot: DVector::zeros(0),
            target_velocity: DVector::zeros(0),
            halted: false,
            solution: None,
            halt_reason: None,
        }
    }
}

/// `v` with `n` entries, reallocated only when its length differs.
fn resize(v: &mut DVector<f64>, n: usize) {
    if v.len() != n {
        *v = DVector::zeros(n);
    }
}

/// A halted period, for the log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HaltRecord {
    /// Period index.
    pub step: usize,
    /// Status or assembly error.
    pub reason: String,
}

/// The failure-aware (or -unaware) kinematic controller.
pub struct Controller<'a> {
    truss: &'a Truss,
    config: ControllerConfig,
    solver: Box<dyn NlpSolver>,
    problem: Problem<'a>,
    known_failures: Vec<usize>,
    speed_factors: Option<DVector<f64>>,
    /// The last solved step's z, the next step's warm start when `warm_valid`.
    warm: DVector<f64>,
    warm_valid: bool,
    /// The step input, rebuilt in place each period.
    input: StepInput,
    steps: usize,
    halts: Vec<HaltRecord>,
}

impl std::fmt::Debug for Controller<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("solver", &self.solver.name())
            .field("known_failures", &self.known_failures)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

/// The roller speed limit on the command of rollers with speed factors f (module
/// documentation): |[(Bᵀ)⁺ R ẋ]_i| ≤ f_i ḋ_max, as 2·N_rollers linear rows.
#[derive(Debug, Clone, PartialEq)]
struct CommandSpeedLimit {
    factors: Vec<f64>,
}

impl ConstraintSet for CommandSpeedLimit {
    fn name(&self) -> &str {
        "roller-command-limit"
    }
    fn counts(&self, ctx: &StepContext) -> Result<RowCounts, OptError> {
        let m = ctx.truss.num_rollers();
        if self.factors.len() != m {
            return Err(OptError::SizeMismatch {
                what: "roller-command-limit factors".into(),
                expected: m,
                got: self.factors.len(),
            });
        }
        Ok(RowCounts {
            ineq: 2 * m,
            ..Default::default()
        })
    }
    fn linear(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        _: LinearRowsMut<'_>,
        mut ineq: LinearRowsMut<'_>,
    ) -> Result<(), OptError> {
        let (n, max) = (vars.xdot.len(), ctx.truss.limits().roller_speed_max);
        for (i, f) in self.factors.iter().enumerate() {
            let row = ctx.inverse_kinematics().row(i);
            ineq.a
                .view_mut((2 * i, vars.xdot.start), (1, n))
                .copy_from(&row);
            ineq.a
                .view_mut((2 * i + 1, vars.xdot.start), (1, n))
                .copy_from(&(-row));
            ineq.b[2 * i] = f * max;
            ineq.b[2 * i + 1] = f * max;
        }
        Ok(())
    }
    /// No objective terms (overrides the dense fallback, which would scan n² entries).
    fn objective_sparse(
        &self,
        _: &StepContext,
        _: &VarLayout,
        _: &mut solvers::truss_opt::SparseObjectiveMut<'_>,
    ) {
    }
    /// The same rows from the sparse rows of (Bᵀ)⁺R (large trusses: no dense matrix).
    fn linear_sparse(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        _: solvers::truss_opt::SparseRowsMut<'_>,
        mut ineq: solvers::truss_opt::SparseRowsMut<'_>,
    ) -> Result<(), OptError> {
        let max = ctx.truss.limits().roller_speed_max;
        let ik = ctx.inverse_kinematics_rows();
        for (i, f) in self.factors.iter().enumerate() {
            let (cols, vals) = ik.row(i);
            for (&c, &v) in cols.iter().zip(vals) {
                ineq.add(2 * i, vars.xdot.start + c, v);
                ineq.add(2 * i + 1, vars.xdot.start + c, -v);
            }
            ineq.b[2 * i] = f * max;
            ineq.b[2 * i + 1] = f * max;
        }
        Ok(())
    }
}

/// The step problem the controller solves, for `config` and the known failures (0-based).
pub fn build_problem<'a>(
    truss: &'a Truss,
    c: &ControllerConfig,
    failures: &[usize],
) -> Result<Problem<'a>, OptError> {
    problem_with_factors(truss, c, failures, None)
}

/// [`build_problem`] for rollers with speed factors: the speed limit bounds the commands.
fn problem_with_factors<'a>(
    truss: &'a Truss,
    c: &ControllerConfig,
    failures: &[usize],
    factors: Option<&DVector<f64>>,
) -> Result<Problem<'a>, OptError> {
    let mut p = Problem::new(truss).with_objective(LengthRateObjective::with_k_f(c.k_f)?);
    p = if c.soft_motion {
        p.with(SoftMotion::default())
    } else {
        p.with(Motion::all_axes())
    };
    p = p
        .with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(failures.to_vec()));
    if c.barrier {
        p = p.with(Barrier::new(c.sigma_min, c.alpha)?.with_prediction(c.prediction));
    }
    if let Some(distance) = c.clearance {
        p = p.with(Clearance::new(distance, c.alpha)?);
    }
    if c.speed_limit {
        p = match factors {
            None => p.with(RollerSpeedLimit::default()),
            Some(f) => p.with(CommandSpeedLimit {
                factors: f.iter().copied().collect(),
            }),
        };
    }
    Ok(p)
}

impl<'a> Controller<'a> {
    /// A controller on `truss` with backend `solver`; `known_failures` (0-based) enter
    /// A_broken (pass an empty list for failure-unaware control).
    pub fn new(
        truss: &'a Truss,
        config: ControllerConfig,
        solver: Box<dyn NlpSolver>,
        known_failures: Vec<usize>,
    ) -> Result<Self, OptError> {
        for (name, v) in [("dt", config.dt), ("target_speed", config.target_speed)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(OptError::InvalidParameter {
                    name: name.into(),
                    value: v,
                    reason: "must be positive".into(),
                });
            }
        }
        truss.roller_indices(&known_failures.iter().map(|i| i + 1).collect::<Vec<_>>())?;
        let problem = build_problem(truss, &config, &known_failures)?;
        Ok(Self {
            truss,
            solver,
            problem,
            known_failures,
            speed_factors: None,
            warm: DVector::zeros(0),
            warm_valid: false,
            input: StepInput {
                x: DVector::zeros(truss.num_coords()),
                dt: config.dt,
                target_velocity: DVector::zeros(truss.dim()),
            },
            steps: 0,
            halts: Vec::new(),
            config,
        })
    }

    /// Settings in force.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }
    /// Backend name.
    pub fn solver_name(&self) -> &str {
        self.solver.name()
    }
    /// Failures the controller knows about (0-based).
    pub fn known_failures(&self) -> &[usize] {
        &self.known_failures
    }
    /// Every halted period so far.
    pub fn halts(&self) -> &[HaltRecord] {
        &self.halts
    }
    /// Periods run so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Declare roller `i` (0-based) failed from the next period on.
    pub fn add_failure(&mut self, i: usize) -> Result<(), OptError> {
        if self.known_failures.contains(&i) {
            return Ok(());
        }
        self.known_failures.push(i);
        self.known_failures.sort_unstable();
        self.problem = problem_with_factors(
            self.truss,
            &self.config,
            &self.known_failures,
            self.speed_factors.as_ref(),
        )?;
        self.warm_valid = false;
        Ok(())
    }

    /// Compensate per-roller speed factors f (one per active roller, finite and > 0; `None`
    /// for none) from the next period on: roller i's column of the roller kinematics is
    /// scaled by f_i, i.e. its command is divided by f_i and, with the speed limit on, its
    /// planned speed is bounded by f_i ḋ_max (module documentation). On error nothing changes.
    pub fn set_speed_factors(&mut self, factors: Option<DVector<f64>>) -> Result<(), OptError> {
        if factors == self.speed_factors {
            return Ok(());
        }
        if let Some(f) = &factors {
            let m = self.truss.num_rollers();
            if f.len() != m {
                return Err(OptError::SizeMismatch {
                    what: "speed factors".into(),
                    expected: m,
                    got: f.len(),
                });
            }
            if let Some(&bad) = f.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(OptError::InvalidParameter {
                    name: "speed factor".into(),
                    value: bad,
                    reason: "must be finite and > 0".into(),
                });
            }
        }
        if self.config.speed_limit {
            self.problem = problem_with_factors(
                self.truss,
                &self.config,
                &self.known_failures,
                factors.as_ref(),
            )?;
        }
        self.speed_factors = factors;
        Ok(())
    }

    /// The speed factors being compensated, if any.
    pub fn speed_factors(&self) -> Option<&DVector<f64>> {
        self.speed_factors.as_ref()
    }

    /// The target velocity for the current estimate and goal: the vector to the goal over one
    /// period, scaled to at most the target speed (m/s).
    pub fn target_velocity(&self, estimate: &DVector<f64>, goal: &DVector<f64>) -> DVector<f64> {
        let p = self.truss.target_position(estimate);
        let v = (goal - p) / self.config.dt;
        let speed = v.norm();
        if speed > self.config.target_speed {
            v * (self.config.target_speed / speed)
        } else {
            v
        }
    }

    /// One control period from the estimate x̂ towards `goal` (D, m).
    pub fn step(&mut self, estimate: &DVector<f64>, goal: &DVector<f64>) -> ControlStep {
        let mut out = ControlStep::empty();
        self.step_into(estimate, goal, &mut out);
        out
    }

    /// [`Controller::step`] writing into `out` (any previous content): the same period bit
    /// for bit, with `out`'s vectors and its [`Solution`] reused
    /// ([`truss_opt::NlpSolver::solve_into`]), so that a loop keeping one `ControlStep`
    /// across periods allocates nothing in the controller's own bookkeeping once warm
    /// (docs/performance.md, "Allocations per step", says what still allocates). A halted
    /// period writes its reason, a `String`.
    pub fn step_into(
        &mut self,
        estimate: &DVector<f64>,
        goal: &DVector<f64>,
        out: &mut ControlStep,
    ) {
        let index = self.steps;
        self.steps += 1;
        let m = self.truss.num_rollers();
        let n = self.truss.num_coords();
        let dim = self.truss.dim();
        // The target velocity, into the step input (entry by entry as
        // [`Controller::target_velocity`]); zero for an unusable goal or estimate.
        let tv = &mut self.input.target_velocity;
        resize(tv, dim);
        let usable = goal.len() == dim
            && goal.iter().all(|g| g.is_finite())
            && self.truss.target_position_into(estimate, tv).is_ok();
        if usable {
            for (v, g) in tv.iter_mut().zip(goal.iter()) {
                *v = (*g - *v) / self.config.dt;
            }
            let speed = tv.norm();
            if speed > self.config.target_speed {
                *tv *= self.config.target_speed / speed;
            }
        } else {
            tv.fill(0.0);
        }
        if self.input.x.len() == estimate.len() {
            self.input.x.copy_from(estimate);
        } else {
            self.input.x = estimate.clone();
        }
        self.input.dt = self.config.dt;
        resize(&mut out.target_velocity, dim);
        out.target_velocity.copy_from(&self.input.target_velocity);
        let mut solution = out.solution.take().unwrap_or_else(Solution::empty);
        let outcome = match self.problem.set_state(&self.input) {
            Err(e) => Err((format!("assembly failed: {e}"), false)),
            Ok(()) => {
                let warm = (self.warm_valid && self.warm.len() == self.problem.num_vars())
                    .then_some(&self.warm);
                match self.solver.solve_into(&self.problem, warm, &mut solution) {
                    Err(e) => Err((format!("solver error: {e}"), false)),
                    Ok(()) if !solution.status.is_solved() => {
                        Err((solution.status.to_string(), true))
                    }
                    Ok(()) => Ok(()),
                }
            }
        };
        resize(&mut out.command, m);
        resize(&mut out.xdot, n);
        match outcome {
            Err((reason, with_solution)) => {
                self.halts.push(HaltRecord {
                    step: index,
                    reason: reason.clone(),
                });
                self.warm_valid = false;
                out.command.fill(0.0);
                out.xdot.fill(0.0);
                out.halted = true;
                out.solution = with_solution.then_some(solution);
                out.halt_reason = Some(reason);
            }
            Ok(()) => {
                resize(&mut self.warm, solution.z.len());
                self.warm.copy_from(&solution.z);
                self.warm_valid = true;
                if out.command.len() == solution.roller_velocities.len() {
                    out.command.copy_from(&solution.roller_velocities);
                } else {
                    out.command = solution.roller_velocities.clone();
                }
                if let Some(f) = &self.speed_factors {
                    out.command.component_div_assign(f);
                }
                if out.xdot.len() == solution.xdot.len() {
                    out.xdot.copy_from(&solution.xdot);
                } else {
                    out.xdot = solution.xdot.clone();
                }
                out.halted = false;
                out.solution = Some(solution);
                out.halt_reason = None;
            }
        }
    }
}
