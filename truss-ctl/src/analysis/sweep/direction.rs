//! The sweep along one direction: repeated periods until a stop (see
//! [`crate::analysis::sweep`] for the step and the stops).

use nalgebra::DVector;
use serde::Serialize;
use solvers::truss_opt::{NlpSolver, Problem, Solution};
use truss_model::Truss;

use super::config::{BarrierMode, SweepConfig};
use super::step::{deviation, verified_feasible};
use crate::analysis::error::AnalysisError;

/// Why the sweep along one direction ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum StopReason {
    /// The step problem was not solved by the backend nor by any fallback (status as in
    /// [`solvers::truss_opt::Status`]).
    StepFailed {
        /// The main backend's verified status, e.g. "infeasible".
        status: String,
    },
    /// The step problem could not be assembled or handed to the backend.
    StepError {
        /// The one-line error.
        message: String,
    },
    /// Threshold mode: the next pose would have σ_crit < σ_min.
    Threshold,
    /// The next tube lengths have no realisation.
    Realisation {
        /// The model's reason.
        message: String,
    },
    /// The realised target displacement deviated from the commanded one (progress stalled
    /// or the target jumped); the step was not taken.
    Deviated,
    /// The maximum distance was reached.
    MaxDistance,
    /// The step cap was reached.
    MaxSteps,
}

impl StopReason {
    /// The name with the step status when there is one: "step_failed (infeasible)", ….
    pub fn describe(&self) -> String {
        match self {
            StopReason::StepFailed { status } => format!("step_failed ({status})"),
            other => other.name().to_string(),
        }
    }

    /// Short stable name ("step_failed", "threshold", …).
    pub fn name(&self) -> &'static str {
        match self {
            StopReason::StepFailed { .. } => "step_failed",
            StopReason::StepError { .. } => "step_error",
            StopReason::Threshold => "threshold",
            StopReason::Realisation { .. } => "realisation",
            StopReason::Deviated => "deviated",
            StopReason::MaxDistance => "max_distance",
            StopReason::MaxSteps => "max_steps",
        }
    }
}

/// The sweep along one direction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DirectionSweep {
    /// Direction angle θ (degrees, from +x towards +y).
    pub angle_deg: f64,
    /// Final target position in the plane (x, y) (m).
    pub end: (f64, f64),
    /// Distance travelled along the ray, (p_end − p₀)·u (m).
    pub reach: f64,
    /// Periods taken.
    pub steps: usize,
    /// Periods the main backend did not solve and a fallback did.
    pub rescued: usize,
    /// Periods no backend solved to optimality but one returned a verified-feasible step
    /// (taken with [`SweepConfig::accept_feasible`]).
    pub unconverged: usize,
    /// Why it ended.
    pub stop: StopReason,
    /// Smallest σ_crit along the way (nominal pose included).
    pub sigma_min_seen: f64,
    /// σ_crit after every period, the nominal pose first (time k·Δt).
    #[serde(skip)]
    pub sigma_trace: Vec<f64>,
    /// Target positions in the plane after every period, the nominal first (m).
    #[serde(skip)]
    pub path: Vec<(f64, f64)>,
    /// Final roller displacements d (m, one per active roller; failed ones exactly 0).
    #[serde(skip)]
    pub end_rollers: DVector<f64>,
    /// Final pose x (D·N, m).
    #[serde(skip)]
    pub end_pose: DVector<f64>,
}

/// Sweep direction `k` for failure set `failed` (0-based): deterministic, independent of
/// every other direction. `Err` only for a setup failure (unknown solver, bad problem).
///
/// Phases: set up the step problem and backends (`Setup::new`), then periods
/// (`Sweep::period`: command, solve with fallbacks, integrate in roller space, accept or
/// stop) until a limit or a stop, then the summary of the direction (`Sweep::finish`).
pub fn sweep_direction(
    truss: &Truss,
    config: &SweepConfig,
    failed: &[usize],
    k: usize,
) -> Result<DirectionSweep, AnalysisError> {
    let mut setup = Setup::new(truss, config, failed, k)?;
    let mut sweep = Sweep::start(truss)?;
    let stop = loop {
        if let Some(stop) = sweep.limit(&setup) {
            break stop;
        }
        if let Err(stop) = sweep.period(&mut setup) {
            break stop;
        }
    };
    Ok(sweep.finish(&setup, stop))
}

/// What stays fixed along one direction: the problem, the backend, the ray and the limits.
struct Setup<'a> {
    truss: &'a Truss,
    config: &'a SweepConfig,
    failed: &'a [usize],
    k: usize,
    problem: Problem<'a>,
    solver: Box<dyn NlpSolver>,
    /// Unit direction in the plane.
    u: (f64, f64),
    /// Nominal target position.
    p0: DVector<f64>,
    max_distance: f64,
    max_steps: usize,
    /// Commanded travel per period, s·Δt (m).
    travel: f64,
}

impl<'a> Setup<'a> {
    fn new(
        truss: &'a Truss,
        config: &'a SweepConfig,
        failed: &'a [usize],
        k: usize,
    ) -> Result<Self, AnalysisError> {
        let problem = config.problem(truss, failed)?;
        let solver = solvers::backend(&config.solver)?;
        for name in &config.fallbacks {
            solvers::backend(name)?;
        }
        Ok(Self {
            truss,
            config,
            failed,
            k,
            problem,
            solver,
            u: config.direction(k),
            p0: truss.target_position(truss.nominal_pose()),
            max_distance: config.max_distance_for(truss),
            max_steps: config.max_steps_for(truss),
            travel: config.target_speed * config.dt,
        })
    }

    /// The target's position in the horizontal plane at `x`.
    fn planar(&self, x: &DVector<f64>) -> (f64, f64) {
        let p = self.truss.target_position(x);
        (p[0], p[1])
    }

    /// Distance of a planar point along the ray, (p − p₀)·u.
    fn radial(&self, p: (f64, f64)) -> f64 {
        (p.0 - self.p0[0]) * self.u.0 + (p.1 - self.p0[1]) * self.u.1
    }

    /// Solve the current step: the main backend warm-started from `warm`, then, when it does
    /// not converge, the fallbacks on fresh instances (a fallback's answer depends on this
    /// step's problem only). The first converged answer wins; failing that, with
    /// `accept_feasible`, the first verified-feasible one (the main backend's first).
    fn solve(&mut self, warm: Option<&DVector<f64>>) -> Result<(Solution, Solved), StopReason> {
        let start = warm.filter(|w| w.len() == self.problem.num_vars());
        let solution =
            self.solver
                .solve(&self.problem, start)
                .map_err(|e| StopReason::StepError {
                    message: e.to_string(),
                })?;
        if solution.status.is_solved() {
            return Ok((solution, Solved::Main));
        }
        let status = solution.status.to_string();
        let accept = self.config.accept_feasible;
        let mut feasible = (accept && verified_feasible(&solution)).then(|| solution.clone());
        for name in &self.config.fallbacks {
            let Ok(mut b) = solvers::backend(name) else {
                continue;
            };
            let Ok(s) = b.solve(&self.problem, None) else {
                continue;
            };
            if s.status.is_solved() {
                return Ok((s, Solved::Rescued));
            }
            if feasible.is_none() && accept && verified_feasible(&s) {
                feasible = Some(s);
            }
        }
        feasible
            .map(|s| (s, Solved::Unconverged))
            .ok_or(StopReason::StepFailed { status })
    }
}

/// Which backend solved a step.
enum Solved {
    /// The main backend converged.
    Main,
    /// A fallback converged.
    Rescued,
    /// No backend converged; a verified-feasible step is taken.
    Unconverged,
}

/// The state of a sweep in progress.
struct Sweep {
    x: DVector<f64>,
    /// Roller displacements (m).
    d: DVector<f64>,
    sigma_trace: Vec<f64>,
    path: Vec<(f64, f64)>,
    /// The last taken step's z, to warm-start the next.
    warm: Option<DVector<f64>>,
    rescued: usize,
    unconverged: usize,
}

impl Sweep {
    /// At the nominal pose, nothing moved.
    fn start(truss: &Truss) -> Result<Self, AnalysisError> {
        let x = truss.nominal_pose().clone();
        let p = truss.target_position(&x);
        Ok(Self {
            sigma_trace: vec![truss.sigma_crit(&x)?],
            path: vec![(p[0], p[1])],
            d: DVector::zeros(truss.num_rollers()),
            x,
            warm: None,
            rescued: 0,
            unconverged: 0,
        })
    }

    /// The maximum distance (within a micrometre: the last period is shortened to it) or the
    /// step cap, if reached.
    fn limit(&self, setup: &Setup) -> Option<StopReason> {
        let r = setup.radial(setup.planar(&self.x));
        if r >= setup.max_distance - 1e-6 {
            Some(StopReason::MaxDistance)
        } else if self.sigma_trace.len() > setup.max_steps {
            Some(StopReason::MaxSteps)
        } else {
            None
        }
    }

    /// One period: command, solve, integrate in roller space and check; the step is taken
    /// (`Ok`) or the direction ends with the returned reason.
    fn period(&mut self, setup: &mut Setup) -> Result<(), StopReason> {
        let (truss, config) = (setup.truss, setup.config);
        let input = config.step_input_from(truss, &self.x, setup.k, &setup.p0, setup.max_distance);
        let velocity = input.target_velocity.clone();
        setup
            .problem
            .set_state(&input)
            .map_err(|e| StopReason::StepError {
                message: e.to_string(),
            })?;
        let (solution, solved) = setup.solve(self.warm.as_ref())?;
        match solved {
            Solved::Main => {}
            Solved::Rescued => self.rescued += 1,
            Solved::Unconverged => self.unconverged += 1,
        }
        let (d_next, x_next, sigma_next) = self.integrate(setup, &solution)?;
        if config.barrier == BarrierMode::Threshold && sigma_next < config.sigma_min {
            return Err(StopReason::Threshold);
        }
        if deviation(truss, config, &self.x, &x_next, &velocity) > config.deviation * setup.travel {
            return Err(StopReason::Deviated);
        }
        self.warm = Some(solution.z);
        self.d = d_next;
        self.x = x_next;
        self.sigma_trace.push(sigma_next);
        self.path.push(setup.planar(&self.x));
        Ok(())
    }

    /// The exact kinematics of a step: d ← d + Δt ḋ* (failed rollers exactly 0), the pose
    /// realised from the tube lengths by continuation, and its σ_crit.
    fn integrate(
        &self,
        setup: &Setup,
        solution: &Solution,
    ) -> Result<(DVector<f64>, DVector<f64>, f64), StopReason> {
        let truss = setup.truss;
        let realisation = |e: truss_model::ModelError| StopReason::Realisation {
            message: e.to_string(),
        };
        let mut ddot = solution.roller_velocities.clone();
        for &i in setup.failed {
            ddot[i] = 0.0;
        }
        let d_next = &self.d + &ddot * setup.config.dt;
        let lengths = truss.nominal_lengths() + truss.roller_matrix() * &d_next;
        let x_next = truss.realise(&lengths, &self.x).map_err(realisation)?;
        let sigma_next = truss.sigma_crit(&x_next).map_err(realisation)?;
        Ok((d_next, x_next, sigma_next))
    }

    /// The direction's summary once it stopped.
    fn finish(self, setup: &Setup, stop: StopReason) -> DirectionSweep {
        let end = setup.planar(&self.x);
        DirectionSweep {
            angle_deg: 360.0 * setup.k as f64 / setup.config.directions as f64,
            end,
            reach: setup.radial(end),
            steps: self.sigma_trace.len() - 1,
            rescued: self.rescued,
            unconverged: self.unconverged,
            stop,
            sigma_min_seen: self
                .sigma_trace
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min),
            sigma_trace: self.sigma_trace,
            path: self.path,
            end_rollers: self.d,
            end_pose: self.x,
        }
    }
}
