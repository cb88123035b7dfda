//! The controller of the paper (§III-F): at period Δt, turn the goal into a target velocity,
//! compose and solve the step problem with any backend, map ẋ* to roller commands by inverse
//! kinematics, and halt (zero command) for a period when the solve fails.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use solvers::truss_opt::{
    defaults, Barrier, BrokenRollers, LengthRateObjective, LoopClosure, Motion, NlpSolver,
    OptError, Prediction, Problem, RigidBody, RollerSpeedLimit, SoftMotion, Solution, StepInput,
};
use truss_model::Truss;

/// Controller settings; defaults are SPEC §2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Control period Δt, s. Default 0.5.
    pub dt: f64,
    /// Largest commanded target speed, m/s. Default 0.05.
    pub target_speed: f64,
    /// Formation gain k_f. Default 1.
    pub k_f: f64,
    /// Include the DTCBF piece. Default true.
    pub barrier: bool,
    /// σ_min of the barrier. Default 0.05.
    pub sigma_min: f64,
    /// α of the barrier. Default 0.2.
    pub alpha: f64,
    /// Predict x⁺ through the kinematics (realised lengths) instead of the paper's Euler step,
    /// so the barrier holds on the exact plant. Default false (the paper's model).
    pub kinematic_prediction: bool,
    /// Add the roller speed limit piece. Default false.
    pub speed_limit: bool,
    /// Use soft motion (penalised slack) instead of the hard motion constraint. Default false.
    pub soft_motion: bool,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            dt: defaults::DT,
            target_speed: defaults::TARGET_SPEED_MAX,
            k_f: defaults::K_F,
            barrier: true,
            sigma_min: defaults::SIGMA_MIN,
            alpha: defaults::ALPHA,
            kinematic_prediction: false,
            speed_limit: false,
            soft_motion: false,
        }
    }
}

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
    warm: Option<DVector<f64>>,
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

/// The step problem the controller solves, for `config` and the known failures (0-based).
pub fn build_problem<'a>(
    truss: &'a Truss,
    c: &ControllerConfig,
    failures: &[usize],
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
        let prediction = if c.kinematic_prediction {
            Prediction::Kinematic
        } else {
            Prediction::Euler
        };
        p = p.with(Barrier::new(c.sigma_min, c.alpha)?.with_prediction(prediction));
    }
    if c.speed_limit {
        p = p.with(RollerSpeedLimit::default());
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
            config,
            solver,
            problem,
            known_failures,
            speed_factors: None,
            warm: None,
            steps: 0,
            halts: Vec::new(),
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
        self.problem = build_problem(self.truss, &self.config, &self.known_failures)?;
        self.warm = None;
        Ok(())
    }

    /// Scale commands by estimated per-roller speed factors: the command for roller i is
    /// divided by its factor so the roller achieves the planned speed (factors in (0, 1]).
    pub fn set_speed_factors(&mut self, factors: Option<DVector<f64>>) {
        self.speed_factors = factors;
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
        let index = self.steps;
        self.steps += 1;
        let m = self.truss.num_rollers();
        let n = self.truss.num_coords();
        let target_velocity =
            if goal.len() == self.truss.dim() && goal.iter().all(|g| g.is_finite()) {
                self.target_velocity(estimate, goal)
            } else {
                DVector::zeros(self.truss.dim())
            };
        let input = StepInput {
            x: estimate.clone(),
            dt: self.config.dt,
            target_velocity: target_velocity.clone(),
        };
        let halt = |this: &mut Self, reason: String, solution: Option<Solution>| {
            this.halts.push(HaltRecord {
                step: index,
                reason: reason.clone(),
            });
            this.warm = None;
            ControlStep {
                command: DVector::zeros(m),
                xdot: DVector::zeros(n),
                target_velocity: target_velocity.clone(),
                halted: true,
                solution,
                halt_reason: Some(reason),
            }
        };
        if let Err(e) = self.problem.set_state(&input) {
            return halt(self, format!("assembly failed: {e}"), None);
        }
        let warm = self
            .warm
            .as_ref()
            .filter(|w| w.len() == self.problem.num_vars())
            .cloned();
        let solution = match self.solver.solve(&self.problem, warm.as_ref()) {
            Ok(s) => s,
            Err(e) => return halt(self, format!("solver error: {e}"), None),
        };
        if !solution.status.is_solved() {
            let reason = solution.status.to_string();
            return halt(self, reason, Some(solution));
        }
        self.warm = Some(solution.z.clone());
        let mut command = solution.roller_velocities.clone();
        if let Some(f) = &self.speed_factors {
            for i in 0..m.min(f.len()) {
                if f[i] > 1e-3 {
                    command[i] /= f[i];
                }
            }
        }
        ControlStep {
            command,
            xdot: solution.xdot.clone(),
            target_velocity,
            halted: false,
            solution: Some(solution),
            halt_reason: None,
        }
    }
}
