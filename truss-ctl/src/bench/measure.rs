//! The two measurements behind `truss bench`: repeated solves of one fixed step problem, and
//! every step of a square-path run in closed loop.
//!
//! Two times are taken per step:
//! - **solve** — [`Solution::solve_time`], the backend call alone (`NlpSolver::solve_raw`),
//!   the figure comparable with the paper's solver timing;
//! - **step** — the whole control step as the controller runs it: assembly at the new state
//!   (`Problem::set_state`, including the SVD of R(x_k) for the barrier), the backend call and
//!   truss-opt's verification of the answer (a fresh SVD at x⁺). For the square path it is
//!   the wall time of `Controller::step`.
//!
//! **Time budget.** [`time_case_within`] and [`time_square_path_within`] stop taking samples
//! once a measurement (warm-up included) has used its budget, after at least
//! [`MIN_TIMED_SOLVES`] timed solves or [`MIN_TIMED_STEPS`] timed steps; the warm-up ends at a
//! quarter of the budget (after at least one untimed solve or step). The count actually timed
//! is reported, with `budget_reached`. This keeps `truss bench` usable at its defaults on large
//! trusses, where one barrier-active solve of a dense backend takes a second, without changing
//! anything on small ones, whose measurements end long before the budget.
//!
//! Everything runs on the calling thread.

use std::time::{Duration, Instant};

use serde::Serialize;
use solvers::truss_opt::{NlpSolver, Solution};
use truss_model::Truss;

use super::cases::{barrier_of, barrier_slack, StepCase, ACTIVE_SLACK};
use super::stats::{IterationSummary, TimeSummary};
use super::BenchError;
use crate::control::controller::{ControlStep, Controller, ControllerConfig};
use crate::control::estimator::{Estimator, ForwardKinematicsEstimator, OpenLoopEstimator};
use crate::control::path::SquarePath;
use crate::control::plant::{Plant, SimulatedPlant};
use crate::control::tracking::{plant_failures, LoopMode, TrackConfig};

/// Timed solves a budgeted fixed-problem measurement takes at least (module docs).
pub const MIN_TIMED_SOLVES: usize = 3;
/// Timed square-path steps a budgeted measurement takes at least (module docs).
pub const MIN_TIMED_STEPS: usize = 3;

/// When a budgeted measurement started and when it must stop (module docs).
#[derive(Debug, Clone, Copy)]
struct Deadline {
    warmup_end: Instant,
    end: Instant,
}

impl Deadline {
    /// None without a budget, or with one too long to represent as an instant (no limit).
    fn new(budget: Option<Duration>) -> Option<Self> {
        let start = Instant::now();
        let b = budget?;
        Some(Self {
            warmup_end: start.checked_add(b / 4)?,
            end: start.checked_add(b)?,
        })
    }
}

/// Whether the warm-up may take another untimed sample after `done` of them.
fn warmup_goes_on(deadline: Option<Deadline>, done: usize) -> bool {
    done == 0 || deadline.is_none_or(|d| Instant::now() < d.warmup_end)
}

/// Whether the timed part may take another sample after `done` of them (at least `min`).
fn timing_goes_on(deadline: Option<Deadline>, done: usize, min: usize) -> bool {
    done < min || deadline.is_none_or(|d| Instant::now() < d.end)
}

/// Timings of one fixed step problem, solved `count` times from zero.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseTiming {
    /// Case label ("nominal", "near-boundary R1 broken", …).
    pub case: String,
    /// Failed rollers, labels as in the paper.
    pub failures: Vec<String>,
    /// σ_crit at the case's pose.
    pub sigma_crit: f64,
    /// Verified status of the first timed solve.
    pub status: String,
    /// Timed solves that were solved (verified).
    pub solved: usize,
    /// Timed solves.
    pub count: usize,
    /// Whether the time budget ended the measurement before the requested solves (module
    /// docs; `count` is then fewer than requested).
    pub budget_reached: bool,
    /// Backend call time (µs).
    pub solve: Option<TimeSummary>,
    /// Assembly + backend call + verification (µs).
    pub step: Option<TimeSummary>,
    /// Iterations.
    pub iterations: Option<IterationSummary>,
    /// Barrier slack h(x⁺) − (1 − α)h(x_k) at the first timed solution (None without the
    /// barrier piece).
    pub barrier_slack: Option<f64>,
    /// Whether the barrier is active there (|slack| ≤ 1e-6).
    pub barrier_active: bool,
    /// Median solve time over the fastest backend's on this case (filled by the report).
    pub ratio_to_fastest: Option<f64>,
}

/// Solve `case` `warmup` times untimed, then `count` times timed, each time re-assembling the
/// problem at the case's state (the same [`solvers::truss_opt::Problem`], so its buffers are
/// reused as in the controller) and solving from zero. No time budget: see
/// [`time_case_within`].
pub fn time_case(
    truss: &Truss,
    case: &StepCase,
    config: &ControllerConfig,
    solver: &mut dyn NlpSolver,
    warmup: usize,
    count: usize,
) -> Result<CaseTiming, BenchError> {
    time_case_within(truss, case, config, solver, warmup, count, None)
}

/// [`time_case`] within a time budget for the whole measurement, warm-up included (module
/// docs): at most `warmup` untimed and `count` timed solves, fewer when the budget runs out.
pub fn time_case_within(
    truss: &Truss,
    case: &StepCase,
    config: &ControllerConfig,
    solver: &mut dyn NlpSolver,
    warmup: usize,
    count: usize,
    budget: Option<Duration>,
) -> Result<CaseTiming, BenchError> {
    let deadline = Deadline::new(budget);
    // The case's own σ_min, if it has one (a relative-margin near-boundary case).
    let config = &case.controller(config);
    let mut problem = case.problem(truss, config)?;
    let input = case.input(config.dt);
    // One solution kept across solves (`solve_into`, the steady state of a control loop: the
    // same numbers as `solve`, without rebuilding its buffers).
    let mut sol = Solution::empty();
    let mut warmed = 0;
    while warmed < warmup && warmup_goes_on(deadline, warmed) {
        problem.set_state(&input)?;
        solver.solve_into(&problem, None, &mut sol)?;
        warmed += 1;
    }
    let mut solve_us = Vec::with_capacity(count);
    let mut step_us = Vec::with_capacity(count);
    let mut iterations = Vec::with_capacity(count);
    let mut first: Option<Solution> = None;
    let mut solved = 0;
    while step_us.len() < count && timing_goes_on(deadline, step_us.len(), MIN_TIMED_SOLVES) {
        let t0 = Instant::now();
        problem.set_state(&input)?;
        solver.solve_into(&problem, None, &mut sol)?;
        step_us.push(t0.elapsed().as_secs_f64() * 1e6);
        solve_us.push(sol.solve_time.as_secs_f64() * 1e6);
        iterations.push(sol.iterations);
        solved += usize::from(sol.status.is_solved());
        if first.is_none() {
            first = Some(sol.clone());
        }
    }
    let timed = step_us.len();
    let slack = match (&first, config.barrier) {
        (Some(sol), true) => Some(barrier_slack(&problem, &barrier_of(config)?, &sol.xdot)?),
        _ => None,
    };
    Ok(CaseTiming {
        case: case.label(),
        failures: case
            .failures
            .iter()
            .map(|&i| Truss::roller_label(i))
            .collect(),
        sigma_crit: case.sigma_crit,
        status: first
            .as_ref()
            .map_or_else(|| "not run".to_string(), |s| s.status.to_string()),
        solved,
        count: timed,
        budget_reached: timed < count,
        solve: TimeSummary::of(&solve_us),
        step: TimeSummary::of(&step_us),
        iterations: IterationSummary::of(&iterations),
        barrier_active: slack.is_some_and(|s| s.abs() <= ACTIVE_SLACK),
        barrier_slack: slack,
        ratio_to_fastest: None,
    })
}

/// Timings of every control step of one or more square-path runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PathTiming {
    /// Runs made (after one untimed warm-up run of at most 20 steps); a run cut short by the
    /// time budget counts.
    pub runs: usize,
    /// Control steps timed, over all runs.
    pub steps: usize,
    /// Steps per run, capped by `--steps` (None: the full run).
    pub steps_cap: Option<usize>,
    /// Runs that completed the square.
    pub completed_runs: usize,
    /// Whether the time budget ended the measurement before the requested runs and steps
    /// (module docs).
    pub budget_reached: bool,
    /// Steps whose solve was verified solved.
    pub solved: usize,
    /// Steps in which the controller halted.
    pub halted: usize,
    /// Steps whose solution had the barrier active (|slack| ≤ 1e-6).
    pub barrier_active_steps: usize,
    /// Backend call time per step (µs).
    pub solve: Option<TimeSummary>,
    /// Whole control step, `Controller::step` (µs).
    pub step: Option<TimeSummary>,
    /// Iterations per step.
    pub iterations: Option<IterationSummary>,
}

/// Outcome of one square-path run, per step.
#[derive(Debug, Default)]
struct PathSamples {
    solve_us: Vec<f64>,
    step_us: Vec<f64>,
    iterations: Vec<usize>,
    solved: usize,
    halted: usize,
    active: usize,
    completed: bool,
    /// The deadline stopped the run.
    cut: bool,
}

/// Run the square path of `config` with backend `solver`, `runs` times (plus one untimed
/// warm-up run of at most 20 steps), each for at most `steps_cap` steps (None: until the
/// square is completed or `config.max_steps`). The loop is `tracking::run_track`'s, with
/// the control step timed. No time budget: see [`time_square_path_within`].
pub fn time_square_path(
    truss: &Truss,
    config: &TrackConfig,
    solver: &str,
    runs: usize,
    steps_cap: Option<usize>,
) -> Result<PathTiming, BenchError> {
    time_square_path_within(truss, config, solver, runs, steps_cap, None)
}

/// [`time_square_path`] within a time budget for the whole measurement, warm-up run included
/// (module docs): the runs stop, and no further run starts, once it is used (after at least
/// [`MIN_TIMED_STEPS`] timed steps).
pub fn time_square_path_within(
    truss: &Truss,
    config: &TrackConfig,
    solver: &str,
    runs: usize,
    steps_cap: Option<usize>,
    budget: Option<Duration>,
) -> Result<PathTiming, BenchError> {
    let deadline = Deadline::new(budget);
    let warmup_stop = deadline.map(|d| Stop {
        at: d.warmup_end,
        min_steps: 1,
    });
    path_run(
        truss,
        config,
        solver,
        Some(steps_cap.unwrap_or(20).min(20)),
        warmup_stop,
    )?;
    let mut all = PathSamples::default();
    let (mut completed_runs, mut made) = (0, 0);
    for _ in 0..runs {
        if made > 0 && !timing_goes_on(deadline, all.step_us.len(), MIN_TIMED_STEPS) {
            all.cut = true;
            break;
        }
        let stop = deadline.map(|d| Stop {
            at: d.end,
            min_steps: MIN_TIMED_STEPS.saturating_sub(all.step_us.len()),
        });
        let s = path_run(truss, config, solver, steps_cap, stop)?;
        made += 1;
        all.solve_us.extend(s.solve_us);
        all.step_us.extend(s.step_us);
        all.iterations.extend(s.iterations);
        all.solved += s.solved;
        all.halted += s.halted;
        all.active += s.active;
        all.cut |= s.cut;
        completed_runs += usize::from(s.completed);
    }
    Ok(PathTiming {
        runs: made,
        steps: all.step_us.len(),
        steps_cap,
        completed_runs,
        budget_reached: all.cut,
        solved: all.solved,
        halted: all.halted,
        barrier_active_steps: all.active,
        solve: TimeSummary::of(&all.solve_us),
        step: TimeSummary::of(&all.step_us),
        iterations: IterationSummary::of(&all.iterations),
    })
}

/// Where a budgeted square-path run stops: at `at`, once it has timed `min_steps` steps.
#[derive(Debug, Clone, Copy)]
struct Stop {
    at: Instant,
    min_steps: usize,
}

fn path_run(
    truss: &Truss,
    config: &TrackConfig,
    solver: &str,
    steps_cap: Option<usize>,
    stop: Option<Stop>,
) -> Result<PathSamples, BenchError> {
    let backend = solvers::backend(solver)?;
    let known = if config.failure_aware {
        plant_failures(&config.plant)
    } else {
        Vec::new()
    };
    let barrier = config
        .controller
        .barrier
        .then(|| barrier_of(&config.controller))
        .transpose()?;
    let mut controller = Controller::new(truss, config.controller.clone(), backend, known)?;
    let mut plant = SimulatedPlant::new(truss, config.plant.clone())?;
    let mut estimator: Box<dyn Estimator> = match config.mode {
        LoopMode::Open => Box::new(OpenLoopEstimator::new(truss)),
        LoopMode::Closed => Box::new(ForwardKinematicsEstimator::new(truss, config.estimator)?),
    };
    let x0 = truss.nominal_pose().clone();
    estimator.reset(&x0, plant.encoders())?;
    let mut square = SquarePath::centred(&truss.target_position(&x0), config.side);
    square.tolerance = config.corner_tolerance;
    let limit = steps_cap.unwrap_or(config.max_steps).min(config.max_steps);
    let mut out = PathSamples::default();
    let (mut corner, mut consecutive_halts) = (0, 0);
    let mut check = build_check(truss, config)?;
    // One record kept across periods (`step_into`, the steady state of a control loop).
    let mut step = ControlStep::empty();
    while out.step_us.len() < limit {
        if stop.is_some_and(|s| out.step_us.len() >= s.min_steps && Instant::now() >= s.at) {
            out.cut = true;
            break;
        }
        let estimate = estimator.estimate().clone();
        while corner < square.corners.len()
            && (truss.target_position(&estimate) - &square.corners[corner]).norm()
                <= square.tolerance
        {
            corner += 1;
        }
        if corner == square.corners.len() {
            out.completed = true;
            break;
        }
        let t0 = Instant::now();
        controller.step_into(&estimate, &square.corners[corner], &mut step);
        out.step_us.push(t0.elapsed().as_secs_f64() * 1e6);
        if let Some(sol) = &step.solution {
            out.solve_us.push(sol.solve_time.as_secs_f64() * 1e6);
            out.iterations.push(sol.iterations);
            out.solved += usize::from(sol.status.is_solved());
            if let (Some(b), Some(p)) = (&barrier, check.as_mut()) {
                let input = solvers::truss_opt::StepInput {
                    x: estimate.clone(),
                    dt: config.controller.dt,
                    target_velocity: step.target_velocity.clone(),
                };
                if sol.status.is_solved()
                    && p.set_state(&input).is_ok()
                    && barrier_slack(p, b, &sol.xdot).is_ok_and(|s| s.abs() <= ACTIVE_SLACK)
                {
                    out.active += 1;
                }
            }
        }
        out.halted += usize::from(step.halted);
        consecutive_halts = if step.halted {
            consecutive_halts + 1
        } else {
            0
        };
        plant.apply(&step.command, config.controller.dt)?;
        estimator.update(&step.xdot, plant.encoders(), config.controller.dt)?;
        if consecutive_halts >= config.max_consecutive_halts {
            break;
        }
    }
    Ok(out)
}

/// A second problem, outside the timed call, on which the barrier slack of each step is
/// measured (a context at the same state as the controller's).
fn build_check<'a>(
    truss: &'a Truss,
    config: &TrackConfig,
) -> Result<Option<solvers::truss_opt::Problem<'a>>, BenchError> {
    if !config.controller.barrier {
        return Ok(None);
    }
    let known = if config.failure_aware {
        plant_failures(&config.plant)
    } else {
        Vec::new()
    };
    Ok(Some(crate::control::controller::build_problem(
        truss,
        &config.controller,
        &known,
    )?))
}
