//! Square-path tracking in simulation (docs/conventions.md §3): the controller, a simulated plant and an
//! estimator in closed (or open) loop, with the tracking error measured on the plant's true
//! pose. Optionally a [`FailureDetector`] watches commands and encoders: a roller it flags
//! enters A_broken from the next period, and its confident speed-factor estimates are
//! compensated by the controller.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use truss_model::Truss;

use crate::control::controller::{Controller, ControllerConfig, HaltRecord};
use crate::control::detector::{
    DetectorConfig, FailureDetection, FailureDetector, SpeedFactorEstimate,
};
use crate::control::estimator::{
    Estimator, ForwardKinematicsConfig, ForwardKinematicsEstimator, OpenLoopEstimator,
};
use crate::control::goal_loop::{visit_goals, LoopLimits};
use crate::control::path::SquarePath;
use crate::control::plant::{Plant, SimulatedPlant, SimulatedPlantConfig};

/// Open loop (the estimate integrates the commanded ẋ*) or closed loop (forward kinematics
/// from the encoders).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum LoopMode {
    /// Open loop (OL).
    Open,
    /// Closed loop (CL).
    Closed,
}

/// Everything a tracking run needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackConfig {
    /// Open or closed loop.
    pub mode: LoopMode,
    /// Put the plant's failed rollers — those failed from the start and those that fail
    /// mid-run ([`SimulatedPlantConfig::failures_at`]) — into A_broken from the start
    /// (failure-aware control).
    pub failure_aware: bool,
    /// Online failure detection and speed-factor compensation in [`run_track`]; `None`
    /// (default) for none.
    pub detector: Option<DetectorConfig>,
    /// Controller settings.
    pub controller: ControllerConfig,
    /// The simulated robot.
    pub plant: SimulatedPlantConfig,
    /// Forward-kinematics estimator settings (closed loop).
    pub estimator: ForwardKinematicsConfig,
    /// Side of the square (m). Default: 0.45.
    pub side: f64,
    /// Corner tolerance (m). Default: 0.005.
    pub corner_tolerance: f64,
    /// Give up after this many periods.
    pub max_steps: usize,
    /// Give up after this many consecutive halted periods.
    pub max_consecutive_halts: usize,
}

impl Default for TrackConfig {
    fn default() -> Self {
        Self {
            mode: LoopMode::Closed,
            failure_aware: true,
            detector: None,
            controller: ControllerConfig::default(),
            plant: SimulatedPlantConfig::default(),
            estimator: ForwardKinematicsConfig::default(),
            side: 0.45,
            corner_tolerance: 0.005,
            max_steps: 600,
            max_consecutive_halts: 20,
        }
    }
}

/// The outcome of one run.
#[derive(Debug, Clone, Serialize)]
pub struct TrackResult {
    /// RMS distance from the traced (true) target path to the square, mm, from the moment the
    /// first corner was reached (per the controller's estimate) to the end.
    pub rmse_mm: f64,
    /// Final true target position (m).
    pub endpoint: Vec<f64>,
    /// Periods run.
    pub steps: usize,
    /// Periods in which the controller halted.
    pub halted_steps: usize,
    /// Smallest true σ_crit of the plant along the run.
    pub barrier_min: f64,
    /// Corners reached (per the estimate), out of 5 (the square is closed).
    pub corners_reached: usize,
    /// Whether the square was completed.
    pub completed: bool,
    /// True target positions after every period (m).
    pub traced: Vec<Vec<f64>>,
    /// Estimated target positions after every period (m).
    pub estimated: Vec<Vec<f64>>,
    /// Halted periods with their reason.
    pub halts: Vec<HaltRecord>,
    /// Median solve time (µs).
    pub median_solve_us: f64,
    /// Roller commands applied in every period (m/s, one per active roller).
    pub commands: Vec<Vec<f64>>,
    /// Encoder readings at the start (first entry) and after every period (m): one more
    /// entry than `commands`.
    pub encoders: Vec<Vec<f64>>,
    /// Failures the detector flagged, in order (empty without a detector); each entered
    /// A_broken from the period after `period`.
    pub detections: Vec<FailureDetection>,
    /// The detector's final speed-factor estimates (empty without a detector).
    pub speed_factors: Vec<SpeedFactorEstimate>,
}

impl TrackResult {
    /// Delay (s) from the injected failure of `roller` at `failure_time` (s) to its
    /// detection, if it was detected at or after that time.
    pub fn detection_delay(&self, roller: usize, failure_time: f64) -> Option<f64> {
        self.detections
            .iter()
            .find(|d| d.roller == roller && d.time >= failure_time)
            .map(|d| d.time - failure_time)
    }
}

/// The failures a failure-aware controller knows from the start: every roller the plant
/// fails, from the start or mid-run (0-based, ascending, no duplicates).
pub fn plant_failures(plant: &SimulatedPlantConfig) -> Vec<usize> {
    let mut all: Vec<usize> = plant
        .failed
        .iter()
        .copied()
        .chain(plant.failures_at.iter().map(|f| f.roller))
        .collect();
    all.sort_unstable();
    all.dedup();
    all
}

/// The loop of one run: the controller (told the plant's failures when the run is failure
/// aware), the simulated plant and the estimator of `config.mode`.
fn build_loop<'a>(
    truss: &'a Truss,
    config: &TrackConfig,
    solver: &str,
) -> Result<(Controller<'a>, SimulatedPlant, Box<dyn Estimator>), crate::Error> {
    let backend = solvers::backend(solver)?;
    let known = if config.failure_aware {
        plant_failures(&config.plant)
    } else {
        Vec::new()
    };
    let controller = Controller::new(truss, config.controller.clone(), backend, known)?;
    let plant = SimulatedPlant::new(truss, config.plant.clone())?;
    let estimator: Box<dyn Estimator> = match config.mode {
        LoopMode::Open => Box::new(OpenLoopEstimator::new(truss)),
        LoopMode::Closed => Box::new(ForwardKinematicsEstimator::new(truss, config.estimator)?),
    };
    Ok((controller, plant, estimator))
}

/// Run the square path once.
pub fn run_track(
    truss: &Truss,
    config: &TrackConfig,
    solver: &str,
) -> Result<TrackResult, crate::Error> {
    let (mut controller, mut plant, mut estimator) = build_loop(truss, config, solver)?;
    let mut detector = match &config.detector {
        Some(c) => Some(FailureDetector::new(truss.num_rollers(), c.clone())?),
        None => None,
    };
    let square = SquarePath::centred(&truss.target_position(truss.nominal_pose()), config.side);
    let limits = LoopLimits {
        max_steps: config.max_steps,
        tolerance: config.corner_tolerance,
        max_consecutive_halts: config.max_consecutive_halts,
    };
    let r = visit_goals(
        truss,
        &mut controller,
        &mut plant,
        estimator.as_mut(),
        detector.as_mut(),
        &square.corners,
        &limits,
        true,
    )?;
    let to_vec = |v: &DVector<f64>| v.iter().copied().collect::<Vec<f64>>();
    let from = r.first_reached_at.unwrap_or(r.traced.len());
    let rmse_mm = if from < r.traced.len() {
        square.rmse(&r.traced[from..]) * 1e3
    } else {
        f64::NAN
    };
    let mut times = r.solve_us;
    times.sort_by(f64::total_cmp);
    let median_solve_us = times.get(times.len() / 2).copied().unwrap_or(f64::NAN);
    Ok(TrackResult {
        rmse_mm,
        endpoint: to_vec(&truss.target_position(plant.pose())),
        steps: r.steps,
        halted_steps: controller.halts().len(),
        barrier_min: r.barrier_min,
        corners_reached: r.goals_reached,
        completed: r.goals_reached == square.corners.len(),
        traced: r.traced.iter().map(to_vec).collect(),
        estimated: r.estimated.iter().map(to_vec).collect(),
        halts: controller.halts().to_vec(),
        median_solve_us,
        commands: r.commands.iter().map(to_vec).collect(),
        encoders: r.encoders.iter().map(to_vec).collect(),
        detections: r.detections,
        speed_factors: detector
            .as_ref()
            .map_or_else(Vec::new, FailureDetector::speed_factors),
    })
}

/// The outcome of a radial push.
#[derive(Debug, Clone, Serialize)]
pub struct RadialResult {
    /// Smallest true σ_crit of the plant along the run.
    pub barrier_min: f64,
    /// Distance travelled by the true target from its nominal position (m).
    pub reach: f64,
    /// Periods run.
    pub steps: usize,
    /// Halted periods.
    pub halted_steps: usize,
    /// True σ_crit after every period.
    pub sigma: Vec<f64>,
}

/// Push the target radially along `direction` (D, normalised here) towards a goal `distance`
/// metres away, for `steps` periods, on the simulated plant: the run that exercises the
/// barrier at the rigidity boundary.
pub fn run_radial(
    truss: &Truss,
    config: &TrackConfig,
    solver: &str,
    direction: &DVector<f64>,
    distance: f64,
    steps: usize,
) -> Result<RadialResult, crate::Error> {
    let (mut controller, mut plant, mut estimator) = build_loop(truss, config, solver)?;
    let x0 = truss.nominal_pose().clone();
    estimator.reset(&x0, plant.encoders())?;
    let start = truss.target_position(&x0);
    let norm = direction.norm();
    let unit = if norm > 0.0 {
        direction / norm
    } else {
        DVector::zeros(truss.dim())
    };
    let goal = &start + unit * distance;
    let mut sigma = Vec::with_capacity(steps);
    for _ in 0..steps {
        let estimate = estimator.estimate().clone();
        let out = controller.step(&estimate, &goal);
        plant.apply(&out.command, config.controller.dt)?;
        estimator.update(&out.xdot, plant.encoders(), config.controller.dt)?;
        sigma.push(truss.sigma_crit(plant.pose())?);
    }
    Ok(RadialResult {
        barrier_min: sigma.iter().copied().fold(truss.sigma_crit(&x0)?, f64::min),
        reach: (truss.target_position(plant.pose()) - start).norm(),
        steps,
        halted_steps: controller.halts().len(),
        sigma,
    })
}
